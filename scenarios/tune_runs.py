"""Training runs as Ray Tune trials: one CPU (or GPU) each, every run resumable in its own folder.

A sweep (Figure 8's alphas, seeds, ensemble members) is a list of :class:`TrainRun`; each
trial is :func:`percept.train.train_on_split` with ``resume=True`` into the run's folder,
so a trial that Tune restarts after its worker died (``max_failures``) goes on from the
run's own resume state instead of a Tune checkpoint, and the folders and JSON are those of
a local run. Tune keeps its experiment state under ``storage`` (beside the runs); on a
cluster the runs, that state and the data directory must be on storage every node shares.

Ray is imported only here, through :func:`sim.backends.connect_ray` (``RAY_ADDRESS`` or a
local Ray; a missing install or an unreachable cluster is a :class:`sim.backends.BackendError`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from percept.train import TrainConfig, train_on_split
from sim.backends import connect_ray, import_ray
from sim.dataset import default_data_dir
from sim.profiles import TABLE1

MAX_FAILURES = 2
"""Times Tune restarts a trial whose worker died; the restart resumes the run's training."""


@dataclass(frozen=True)
class TrainRun:
    """One training run: a split, a folder and the recipe (what ``grasp-belief train`` takes)."""

    split: str
    out_dir: Path
    cfg: TrainConfig
    data_dir: Path | None = None
    limit: int | None = None
    profile: str = TABLE1.name  # probe profile of the training grasps (sim.profiles)

    def absolute(self) -> TrainRun:
        """This run with absolute paths: a Tune trial runs in a folder of its own, maybe on another node."""
        data = Path(self.data_dir) if self.data_dir is not None else default_data_dir()
        return replace(self, out_dir=Path(self.out_dir).resolve(), data_dir=data.resolve())


def _trial(config: dict, runs: Sequence[TrainRun]) -> None:
    """What one Tune trial runs: the resumable training of run ``config['index']``."""
    from ray import tune

    run = runs[config["index"]]
    summary = train_on_split(
        run.split, run.out_dir, run.cfg, data_dir=run.data_dir, limit=run.limit, resume=True, workers=1,
        progress=False, profile=run.profile,
    )  # fmt: skip
    tune.report({"epochs": summary["train"]["epochs_run"], "best_val_loss": summary["train"]["best_val_loss"]})


def train_on_ray(
    runs: Sequence[TrainRun],
    storage: Path,
    *,
    name: str = "train",
    cpus_per_trial: float = 1,
    gpus_per_trial: float = 0,
    max_failures: int = MAX_FAILURES,
) -> list[Path]:
    """Train every run as a Tune trial on the connected (or a new local) Ray; return their folders.

    The data sets the runs read should be on disk first (:func:`sim.dataset.load_split`
    with ``generate_missing``), so that trials do not simulate them side by side. Raises
    RuntimeError naming every run whose trial failed after its restarts.
    """
    runs = [r.absolute() for r in runs]
    if not runs:
        return []
    started = connect_ray()
    ray = import_ray()
    try:
        from ray import tune

        trainable = tune.with_resources(
            tune.with_parameters(_trial, runs=runs), {"cpu": cpus_per_trial, "gpu": gpus_per_trial}
        )
        tuner = tune.Tuner(
            trainable,
            param_space={"index": tune.grid_search(list(range(len(runs))))},
            run_config=tune.RunConfig(
                name=name,
                storage_path=str(Path(storage).resolve()),
                failure_config=tune.FailureConfig(max_failures=max_failures),
                verbose=0,  # each run's folder and the caller's bar say how far it is
            ),
        )
        logging.getLogger("ray.tune").setLevel(logging.WARNING)
        results = tuner.fit()
        failed = [(runs[r.config["index"]].out_dir, r.error) for r in results if r.error is not None]
    finally:
        if started:
            ray.shutdown()
    if failed:
        lines = "\n".join(f"  {path}: {type(err).__name__}: {err}" for path, err in failed)
        raise RuntimeError(f"{len(failed)} of {len(runs)} training run(s) failed on Ray:\n{lines}")
    return [r.out_dir for r in runs]


__all__ = ["MAX_FAILURES", "TrainRun", "train_on_ray"]
