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
    from decide.outcome import PROBE_DURATION_S
    from sim.profiles import TABLE1

    assert BOOTSTRAP == percept.metrics.BOOTSTRAP
    assert PROBE_DURATION_S == TABLE1.duration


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


def test_decides_copy_of_the_file_helpers_agrees_with_sims():
    # decide may not import sim, so it keeps a copy of sim/files.py's helpers: the same code.
    import inspect

    import decide.files
    import sim.files

    for name in ("describe_head", "file_head", "temp_path", "remove_stale_temps", "pid_alive"):
        assert inspect.getsource(getattr(decide.files, name)) == inspect.getsource(getattr(sim.files, name)), name
    for name in ("check_file", "read_npz"):  # the same bodies; only sim's defaults name its own error
        body = [inspect.getsource(getattr(m, name)).split('"""', 1)[1] for m in (decide.files, sim.files)]
        assert body[0] == body[1], name
    for name in ("ZIP_MAGIC", "STALE_AGE_S", "DEAD_WRITER_GRACE_S", "_TEMP_NAME", "_DAMAGED"):
        assert getattr(decide.files, name) == getattr(sim.files, name), name
