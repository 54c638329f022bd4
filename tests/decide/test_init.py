import subprocess
import sys

import decide

FORBIDDEN = ("torch", "mujoco", "sim", "percept", "scenarios")


def test_import_loads_no_simulator_estimator_or_scenarios():
    # A fresh interpreter: this test session may already have imported them.
    code = (
        "import sys, decide; "
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}); "
        "print(' '.join(bad)); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f"import decide loaded: {result.stdout.strip()} {result.stderr.strip()}"


def test_public_api():
    for name in (
        "SHAPES",
        "Belief",
        "fuse",
        "GripConfig",
        "CostConfig",
        "WINDOW_SWEEP",
        "Outcome",
        "grip_outcome",
        "realised_reward",
        "grip_rule",
        "success_probability",
        "Reprobe",
        "Grip",
        "Planner",
        "PLANNERS",
        "make_planner",
        "Abstain",
        "C_ABSTAIN",
        "ABSTAIN_COST_SWEEP",
        "DEFAULT_ABSTAIN_BELOW",
        "TYPICAL_SHIFT",
        "MixedSource",
        "ENV_ID_V1",
        "RegraspAbstainEnv",
        "BANK_SCHEMA",
    ):
        assert hasattr(decide, name), name
        assert name in decide.__all__
    assert sorted(decide.__all__) == sorted(set(decide.__all__))
    assert all(hasattr(decide, name) for name in decide.__all__)
