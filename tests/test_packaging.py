"""The wheel: it holds every package, the shipped models and the banks, and runs from any folder once installed.

The wheel is built from a copy of the working tree (no build isolation, no index: the
build backend is the one installed here), so nothing is written into the repository.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

from decide.env import DEFAULT_MODEL_NAME

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "percept", "decide", "scenarios")
SOURCES = ("pyproject.toml", "README.md", "LICENSE", *PACKAGES, "models")


def _build_tool_missing() -> str | None:
    for module in ("pip", "setuptools"):
        if importlib.util.find_spec(module) is None:
            return f"{module} is not installed in this environment, so no wheel can be built without an index"
    return None


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A copy of what the build reads from the working tree."""
    reason = _build_tool_missing()
    if reason:
        pytest.skip(reason)
    src = tmp_path_factory.mktemp("src")
    ignore = shutil.ignore_patterns("__pycache__", ".*", "*.tmp*", "training_state.pt", "*.egg-info")
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=ignore)
        else:
            shutil.copy2(REPO / name, src / name)
    return src


@pytest.fixture(scope="module")
def wheel(source, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "--no-index"]
    built = subprocess.run([*cmd, "-q", "-w", str(out)], capture_output=True, text=True, timeout=120)
    assert built.returncode == 0, built.stdout + built.stderr
    (found,) = out.glob("grasp_belief-*.whl")
    return found


def _fresh_venv(folder: Path, *target: str) -> tuple[Path, str]:
    """A virtual environment with only this project installed (``target``: pip's, --no-deps); its python, its site.

    Its dependencies come from this environment's site-packages through a .pth file (the
    folders, not their .pth files: this checkout's editable install is not seen there).
    """
    venv.create(folder, with_pip=False)
    python = folder / "bin" / "python"
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    outer = [p for p in sys.path if p.endswith(("site-packages", "dist-packages")) and os.path.isdir(p)]
    Path(site, "_outer_dependencies.pth").write_text("".join(f"{p}\n" for p in outer))
    install = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index"]
    installed = subprocess.run([*install, "--no-build-isolation", *target], capture_output=True, text=True, timeout=120)
    assert installed.returncode == 0, installed.stdout + installed.stderr
    return python, site


def _runner(tmp_path: Path):
    """Run a command in a folder that is not the repository, with a clean environment; also write a log there."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    log = np.zeros((2200, 33), np.float32)
    log[:, :22] = np.random.default_rng(0).normal(0.0, 0.3, (2200, 22))
    np.savez(work / "log.npz", obs=log)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env |= {"OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "GRASP_BELIEF_DATA": str(tmp_path / "data")}

    def run(*argv: str | Path) -> subprocess.CompletedProcess:
        return subprocess.run([str(a) for a in argv], cwd=work, env=env, capture_output=True, text=True, timeout=120)

    return work, run


def test_the_wheel_holds_every_module_the_models_and_the_banks(source, wheel):
    # Checked against the copy it was built from (the working tree changes under other hands).
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in PACKAGES:  # the package list in pyproject.toml is written by hand
        for module in (source / package).rglob("*.py"):
            assert module.relative_to(source).as_posix() in names, module
    shipped = [p for p in sorted((source / "models").iterdir()) if (p / "config.json").is_file()]
    assert {"standard", "full", "world", DEFAULT_MODEL_NAME} <= {p.name for p in shipped}
    for model in shipped:
        for file in ("config.json", "weights.pt", "familiarity.npz", "familiarity_fit.json", "reference.npz"):
            if file in ("config.json", "weights.pt") or (model / file).exists():
                assert f"grasp_belief_models/{model.name}/{file}" in names, (model.name, file)
    assert not [n for n in names if n.endswith("training_state.pt")]
    banks = sorted((source / "decide" / "banks").glob("*.npz"))
    assert {f"iid_{DEFAULT_MODEL_NAME}.npz", f"val_log_{DEFAULT_MODEL_NAME}.npz"} <= {b.name for b in banks}
    for bank in banks:
        assert f"decide/banks/{bank.name}" in names, bank.name
    assert any(n.endswith("entry_points.txt") for n in names)


def test_the_installed_wheel_runs_its_defaults_from_another_folder(wheel, tmp_path):
    python, site = _fresh_venv(tmp_path / "venv", str(wheel))
    work, run = _runner(tmp_path)
    where = run(python, "-c", "import percept; print(percept.__file__)")
    assert where.returncode == 0, where.stderr
    assert where.stdout.strip().startswith(site), where.stdout  # the installed copy, not this checkout
    script = python.parent / "grasp-belief"
    estimate = run(script, "estimate", "--input", "log.npz", "--out", "est")
    assert estimate.returncode == 0, estimate.stderr
    assert (work / "est" / "beliefs.csv").is_file() and "shift score" in estimate.stdout
    named = run(script, "estimate", "--model", "standard", "--input", "log.npz", "--out", "est_standard")
    assert named.returncode == 0, named.stderr
    demo = run(script, "demo", "--limit", "1", "--workers", "1", "--out", "demo")
    assert demo.returncode == 0, demo.stderr
    assert f"estimates of {Path(site, 'grasp_belief_models', DEFAULT_MODEL_NAME)}" in demo.stdout
    unknown = run(script, "estimate", "--model", "wrold", "--input", "log.npz")
    assert unknown.returncode == 2
    assert "'wrold' is neither a checkpoint folder nor a shipped model" in unknown.stderr
    assert "Traceback" not in unknown.stderr


def test_an_editable_install_finds_the_models_of_its_checkout(source, tmp_path):
    python, _ = _fresh_venv(tmp_path / "venv", "-e", str(source))
    work, run = _runner(tmp_path)
    code = "from scenarios.cli import build_parser; print(build_parser().parse_args(['demo']).model)"
    default = run(python, "-c", code)
    assert default.returncode == 0, default.stderr
    assert default.stdout.strip() == str(source / "models" / DEFAULT_MODEL_NAME)
    estimate = run(python.parent / "grasp-belief", "estimate", "--model", "standard", "--input", "log.npz")
    assert estimate.returncode == 0, estimate.stderr
    assert (work / "results" / "estimate" / "beliefs.csv").is_file()
