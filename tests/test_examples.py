"""The examples/ folder: the fusion script runs, the user planner plugs into the API and the CLI."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from decide import Abstain, Belief, Grip, Planner, Reprobe, grip_rule, make_planner
from examples.my_planner import MyPlanner
from scenarios.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SPEC = "examples.my_planner:MyPlanner"


def test_the_fusion_script_runs_from_any_folder(tmp_path):
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "fuse_beliefs.py")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split(":")[0] for line in lines[::2]] == ["after 1 grasp", "after 2 grasps", "after 3 grasps"]
    assert all("threshold: " in line and "MyPlanner: " in line for line in lines[1::2])
    # the example's planner asks for a second grasp of the first, wide belief and grips on the fused one
    assert lines[1].endswith("MyPlanner: grasp again") and "MyPlanner: grip" in lines[3]


def belief(mean=50.0, std=5.0, shift=None):
    return Belief.from_std(mean, std, (0.8, 0.1, 0.1), shift=shift)


def test_the_example_planner_is_a_planner_built_by_make_planner():
    planner = make_planner(SPEC, max_rel_std=0.2, max_probes=3)
    assert isinstance(planner, MyPlanner) and isinstance(planner, Planner)
    assert (planner.max_rel_std, planner.max_probes) == (0.2, 3)


def test_the_example_planner_grips_when_tight_reprobes_when_wide_and_hands_over_the_unfamiliar():
    planner = MyPlanner(max_rel_std=0.1, max_shift=2.0, max_probes=3)
    planner.reset()
    tight, wide = belief(std=4.0), belief(std=10.0)
    assert planner.decide(tight, 1) == Grip(grip_rule(tight).depth_m)
    assert planner.decide(wide, 1) == Reprobe()
    assert planner.decide(wide, 3) == Grip(grip_rule(wide).depth_m)  # at its maximum it grips whatever the spread
    assert planner.decide(belief(std=4.0, shift=2.5), 1) == Abstain()
    assert planner.decide(belief(std=4.0, shift=1.9), 1) == Grip(grip_rule(tight).depth_m)


@pytest.mark.parametrize(
    "kwargs", [{"max_rel_std": 0.0}, {"max_rel_std": math.nan}, {"max_shift": -1.0}, {"max_probes": 0}, {"window": 1.0}]
)
def test_the_example_planner_refuses_bad_settings(kwargs):
    with pytest.raises(ValueError):
        MyPlanner(**kwargs)


def test_the_cli_compares_the_example_planner_on_the_shipped_bank(tmp_path, capsys):
    argv = ["closed-loop", "--policies", f"single-shot,{SPEC}", "--policy-arg", f"{SPEC}.max_rel_std=0.2"]
    assert main([*argv, "--bootstrap", "20", "--orders", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("  ") and len(line.split()) == 11]
    assert [r[0] for r in rows] == ["single-shot", SPEC]
    assert f"plug-in {SPEC}: built with max_rel_std=0.2 (not tuned)" in out
    result = json.loads((tmp_path / "closed_loop_W2.25.json").read_text())
    assert list(result["policies"]) == ["single-shot", SPEC]
    assert result["policy_args"] == {SPEC: {"max_rel_std": 0.2}}
    assert 1.0 < result["policies"][SPEC]["mean_probes"]["value"] <= MyPlanner().max_probes
