"""The packages' one-way data flow: sim -> percept -> decide -> scenarios."""

import subprocess
import sys

import pytest

import decide
from sim.constants import SHAPES

ABOVE = {
    "sim": {"percept", "decide", "scenarios"},
    "percept": {"decide", "scenarios"},
    "decide": {"sim", "percept", "scenarios", "torch", "mujoco"},
    "scenarios": set(),
}


def test_one_shape_order_for_the_whole_project():
    assert decide.SHAPES == SHAPES == ("cylinder", "box", "sphere")


@pytest.mark.parametrize("package", ["sim", "percept", "decide"])
def test_no_package_imports_one_above_it(package):
    import importlib
    import pkgutil

    pkg = importlib.import_module(package)
    modules = [f"{package}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)]
    code = (
        f"import sys, importlib\nfor m in {modules!r}: importlib.import_module(m)\n"
        f"print(sorted({{n.split('.')[0] for n in sys.modules}} & set({sorted(ABOVE[package])!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"{package} imports {out}"


def test_decides_own_copies_agree_with_the_layers_below():
    """decide may not import percept or sim, so it keeps its own copy of these values."""
    import percept.metrics
    from decide.closed_loop import BOOTSTRAP

    assert BOOTSTRAP == percept.metrics.BOOTSTRAP


def test_one_home_for_the_policy_names():
    from decide.planners import PLANNER_NAMES, PLANNERS
    from scenarios.closed_loop import POLICIES

    assert POLICIES is PLANNER_NAMES and set(PLANNER_NAMES) == set(PLANNERS)


def test_observation_sizes_come_from_sim():
    import percept.model
    import percept.reference
    from sim.constants import CHANNELS, OBS_DIM, SENSED_SLICE

    assert percept.model.OBS_DIM == OBS_DIM == len(CHANNELS) == 33
    assert percept.model.SENSED_DIM == SENSED_SLICE.stop == 22 and percept.reference.SENSED == SENSED_SLICE
