"""Training sweeps as Ray Tune trials: a two-run baseline sweep in the folders and JSON of a local one."""

import json
import logging
from dataclasses import replace

import pytest

from percept.train import TrainConfig
from scenarios.baseline_sweep import SweepConfig, quick, run_sweep
from scenarios.tune_runs import TrainRun, train_on_ray

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield
    ray.shutdown()


def test_a_two_trial_sweep_trains_both_runs_then_evaluates_them(tmp_path, monkeypatch):
    cfg = quick(SweepConfig(runs_dir=tmp_path / "runs", alphas=(1e-3,), data_dir=tmp_path / "data", backend="ray"))
    cfg = replace(cfg, limit=6, eval_limit=2)  # fewer episodes than quick's: the smallest sweep that trains
    result = run_sweep(cfg, progress=False)
    assert [(r["run"], r["epochs"]) for r in result["runs"]] == [("nll", 2), ("baseline_alpha0.001", 2)]
    for folder in ("nll", "baseline_alpha0.001"):  # the folders of a local run
        assert (tmp_path / "runs" / folder / "history.json").exists()
        assert (tmp_path / "runs" / folder / "config.json").exists()
    assert json.loads((tmp_path / "runs" / "sweep.json").read_text()) == result

    import scenarios.baseline_sweep as sweep
    import scenarios.tune_runs as tune_runs

    def forbidden(*args, **kwargs):
        raise AssertionError("finished runs must not be trained again")

    monkeypatch.setattr(sweep, "train_on_split", forbidden)
    monkeypatch.setattr(tune_runs, "train_on_ray", forbidden)  # nothing left to train: Tune is not even started
    assert run_sweep(cfg, progress=False) == result


def test_a_failed_trial_is_named(tmp_path):
    bad = TrainRun("standard", tmp_path / "run", TrainConfig(epochs=1), tmp_path / "data", limit=10**6)
    with pytest.raises(RuntimeError, match=r"1 of 1 training run\(s\) failed on Ray:\n  .*run: "):
        train_on_ray([bad], tmp_path / ".tune", max_failures=0)


def test_live_first_grasps_run_as_ray_tasks_and_give_the_lazy_beliefs():
    from scenarios.probes import LiveSource
    from sim.backends import RayBackend
    from tests.percept.test_shipped_model import MODEL

    fetched, lazy = LiveSource("iid", MODEL, n_objects=2), LiveSource("iid", MODEL, n_objects=2)
    assert fetched.fetch_first_grasps(RayBackend()) == 2
    assert [fetched.probe(i, 0) for i in (0, 1)] == [lazy.probe(i, 0) for i in (0, 1)]
