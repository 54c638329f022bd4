"""A deep ensemble in one command: train its members, calibrate each, mix them.

``grasp-belief train --members N`` runs the recipe the shipped ensemble was built with
(docs/estimator.md): N members of one training recipe, seeds ``seed, seed + 1, ...`` and one
shared split seed (so they hold out the same episodes), each calibrated on those held-out
episodes (mean shift, per-chunk and per-mean variance), then mixed into one
:class:`percept.ensemble.Ensemble` whose variance factor is fitted on the same episodes
(:func:`percept.calibration.calibrate_ensemble`). Members train one after another on this
machine (``backend="local"``) or as Ray Tune trials of one CPU each (``"ray"``,
:mod:`scenarios.tune_runs`); either way each member's training resumes where it stopped.
The members stay in ``OUT/members/memberI``; the ensemble is written to ``OUT``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from percept.train import TrainConfig
from scenarios.tune_runs import TrainRun
from sim.profiles import TABLE1

MEMBERS_DIR = "members"


def member_runs(
    split: str,
    out: Path,
    cfg: TrainConfig,
    n: int,
    *,
    data_dir: Path | None = None,
    limit: int | None = None,
    profile: str = TABLE1.name,
) -> list[TrainRun]:
    """The N members' runs: seeds ``cfg.seed + i``, all holding out the episodes of one split seed."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"an ensemble needs members >= 2, got {n!r}")
    shared = cfg.split_seed if cfg.split_seed is not None else cfg.seed
    return [
        TrainRun(
            split,
            Path(out) / MEMBERS_DIR / f"member{i}",
            replace(cfg, seed=cfg.seed + i, split_seed=shared),
            data_dir,
            limit,
            profile,
        )
        for i in range(n)
    ]


def train_ensemble(
    runs: list[TrainRun],
    out: Path,
    *,
    backend: str = "local",
    resume: bool = False,
    device: str | None = None,
    workers: int | None = None,
) -> dict:
    """Train ``runs`` (from :func:`member_runs`), calibrate each member, mix them into ``out``.

    Returns ``{"members": [folders], "calibration": the ensemble's calibration record}``.
    """
    from percept.calibration import calibrate_checkpoint, calibrate_ensemble
    from percept.train import train_on_split
    from sim.backends import BACKENDS
    from sim.dataset import load_split
    from sim.profiles import get_profile

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    first = runs[0]
    # The data set once, before any member reads it (Tune trials would otherwise simulate it side by side).
    load_split(first.split, first.data_dir, first.limit, generate_missing=True, workers=workers,
               profile=get_profile(first.profile))  # fmt: skip
    if backend == "ray":
        from scenarios.tune_runs import train_on_ray

        folders = train_on_ray(runs, Path(out) / MEMBERS_DIR / "tune", name="members")
    else:
        folders = []
        for run in runs:
            train_on_split(
                run.split, run.out_dir, run.cfg, data_dir=run.data_dir, limit=run.limit, resume=resume,
                device=device, workers=workers, profile=run.profile,
            )  # fmt: skip
            folders.append(run.out_dir)
    for folder in folders:
        calibrate_checkpoint(folder, "held-out", data_dir=first.data_dir, workers=workers)
    cal = calibrate_ensemble(folders, Path(out), first.data_dir)
    return {"members": [str(f) for f in folders], "calibration": cal}


__all__ = ["MEMBERS_DIR", "member_runs", "train_ensemble"]
