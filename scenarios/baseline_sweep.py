"""Figure 8: the eq. 13 baseline over its weight alpha against the proposed NLL + CE loss.

Every run (the proposed loss and one baseline per alpha) uses the same recipe, training
split and time budget, so the comparison is side by side. Runs live in their own folders
and resume after an interruption; a finished run is not trained again. With
``backend="ray"`` the unfinished runs are trained side by side as Ray Tune trials of one
CPU each (:mod:`scenarios.tune_runs`), into the same folders, before the evaluation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from percept.checkpoint import load_checkpoint  # noqa: E402
from percept.evaluation import predict  # noqa: E402
from percept.metrics import BOOTSTRAP, Predictions, bootstrap  # noqa: E402
from percept.model import EstimatorConfig  # noqa: E402
from percept.train import TrainConfig, train_on_split  # noqa: E402
from sim.dataset import load_split  # noqa: E402
from sim.files import write_text_atomic  # noqa: E402

SWEEP_ALPHAS = (1e1, 1e0, 1e-3, 1e-4, 1e-5)  # Figure 8 (the authors' scripts)
DEFAULT_RUNS_DIR = Path("results/baseline_sweep")


@dataclass(frozen=True)
class SweepConfig:
    """The runs of the sweep and what they are evaluated on."""

    runs_dir: Path = DEFAULT_RUNS_DIR
    split: str = "standard"
    limit: int | None = None  # training episodes (None: the whole split)
    time_budget_min: float | None = 10.0  # per run
    epochs: int | None = None  # instead of a budget (quick runs)
    alphas: tuple[float, ...] = SWEEP_ALPHAS
    eval_split: str = "iid"
    eval_limit: int | None = None
    n_boot: int = BOOTSTRAP
    data_dir: Path | None = None
    workers: int | None = None
    seed: int = 0
    backend: str = "local"  # or "ray": runs as Tune trials, splits simulated as Ray tasks

    def __post_init__(self) -> None:
        if self.epochs is None and self.time_budget_min is None:
            raise ValueError("give a per-run time budget or a number of epochs")
        if any(not (a > 0 and np.isfinite(a)) for a in self.alphas):
            raise ValueError(f"alphas must be finite and > 0, got {self.alphas}")
        if self.backend not in ("local", "ray"):
            raise ValueError(f"backend {self.backend!r} unknown; expected 'local' or 'ray'")


def _runs(cfg: SweepConfig) -> list[tuple[str, str, float | None]]:
    return [("nll", "nll", None)] + [(f"baseline_alpha{a:g}", "baseline", a) for a in cfg.alphas]


def _point_metrics(q: Predictions) -> dict[str, float]:
    return {
        "mae": float(np.abs(q.k - q.mu[:, -1]).mean()),
        "shape_accuracy": float((q.probs[:, -1].argmax(-1) == q.shape).mean()),
    }


def _train_config(cfg: SweepConfig, loss: str, alpha: float | None) -> TrainConfig:
    return TrainConfig(
        loss=loss,
        alpha=alpha if alpha is not None else TrainConfig.alpha,
        epochs=cfg.epochs,
        time_budget_min=None if cfg.epochs is not None else cfg.time_budget_min,
        seed=cfg.seed,
        model=EstimatorConfig(variance_head=loss != "baseline"),
    )


def _finished(out: Path) -> bool:
    return (out / "history.json").exists() and (out / "config.json").exists()


def _train_on_ray(cfg: SweepConfig, runs_dir: Path) -> None:
    """Simulate the sweep's splits as Ray tasks, then train its unfinished runs as Tune trials."""
    from scenarios.tune_runs import TrainRun, train_on_ray
    from sim.backends import open_backend

    with open_backend("ray", cfg.workers) as backend:
        for split, limit in ((cfg.split, cfg.limit), (cfg.eval_split, cfg.eval_limit)):  # on disk before the trials
            load_split(split, cfg.data_dir, limit, generate_missing=True, backend=backend)
        todo = [
            TrainRun(cfg.split, runs_dir / folder, _train_config(cfg, loss, alpha), cfg.data_dir, cfg.limit)
            for folder, loss, alpha in _runs(cfg)
            if not _finished(runs_dir / folder)
        ]
        if todo:
            train_on_ray(todo, runs_dir / ".tune", name="baseline_sweep")


def run_sweep(cfg: SweepConfig, figure: Path | None = None, progress: bool = True) -> dict:
    """Train (or resume) every run, evaluate on ``cfg.eval_split``, write ``sweep.json`` and the plot."""
    runs_dir = Path(cfg.runs_dir)
    if cfg.backend == "ray":
        _train_on_ray(cfg, runs_dir)  # the loop below then finds every run finished
    test = load_split(cfg.eval_split, cfg.data_dir, cfg.eval_limit, generate_missing=True, workers=cfg.workers)
    rows, episodes = [], None
    for folder, loss, alpha in tqdm(_runs(cfg), desc="baseline sweep", unit="run", disable=not progress):
        out = runs_dir / folder
        tc = _train_config(cfg, loss, alpha)
        if not _finished(out):  # finished runs are kept
            train_on_split(
                cfg.split,
                out,
                tc,
                data_dir=cfg.data_dir,
                limit=cfg.limit,
                resume=True,
                workers=cfg.workers,
                progress=progress,
            )
        model, meta = load_checkpoint(out)
        episodes = meta["data"]["episodes"]
        mu, _var, probs, times = predict(model, test.obs)
        p = Predictions(mu, np.ones_like(mu), probs, test.stiffness, test.shape.astype(int), times)
        rows.append(
            {
                "run": folder,
                "loss": loss,
                "alpha": alpha,
                "epochs": meta["train"]["epochs_run"],
                "elapsed_min": meta["train"]["elapsed_s"] / 60,
                **bootstrap(p, _point_metrics, cfg.n_boot),
            }
        )
    result = {
        "split": cfg.split,
        "episodes": episodes,
        "time_budget_min": cfg.time_budget_min if cfg.epochs is None else 0.0,
        "epochs": cfg.epochs,
        "eval_split": cfg.eval_split,
        "eval_episodes": len(test),
        "runs": rows,
    }
    write_text_atomic(runs_dir / "sweep.json", json.dumps(result, indent=2) + "\n")
    if figure is not None:
        plot_sweep(result, figure)
    return result


def plot_sweep(result: dict, path: Path) -> Path:
    """Figure 8: stiffness MAE and shape accuracy per alpha, the proposed loss as a band."""
    base = [r for r in result["runs"] if r["loss"] == "baseline"]
    prop = next(r for r in result["runs"] if r["loss"] == "nll")
    x = np.arange(len(base))
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for a, key, label in ((ax[0], "mae", "final-chunk MAE (N/m)"), (ax[1], "shape_accuracy", "shape accuracy")):
        v = np.array([r[key]["value"] for r in base])
        err = np.array([[r[key]["value"] - r[key]["lo"], r[key]["hi"] - r[key]["value"]] for r in base]).T
        a.bar(x, v, yerr=err, color="tab:grey", capsize=3, label="baseline (eq. 13)")
        a.axhline(prop[key]["value"], color="tab:red", label="proposed (eq. 10)")
        a.axhspan(prop[key]["lo"], prop[key]["hi"], color="tab:red", alpha=0.15, lw=0)
        a.set_xticks(x, [f"{r['alpha']:g}" for r in base])
        a.set(xlabel="alpha", ylabel=label)
    ax[0].legend(fontsize=8)
    fig.suptitle(f"Figure 8: trained on {result['split']}, evaluated on {result['eval_split']} (95 % intervals)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def quick(cfg: SweepConfig) -> SweepConfig:
    """A tiny sweep for tests: two epochs per run on a few episodes."""
    return replace(cfg, epochs=2, time_budget_min=None, limit=12, eval_limit=6, n_boot=20)
