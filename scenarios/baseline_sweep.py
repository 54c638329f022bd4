"""Figure 8: the eq. 13 baseline over its weight alpha against the proposed NLL + CE loss.

Every run (the proposed loss and one baseline per alpha) uses the same recipe, training
split and time budget, so the comparison is side by side. Runs live in their own folders
and resume after an interruption; a finished run is not trained again.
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
from sim.files import temp_path  # noqa: E402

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

    def __post_init__(self) -> None:
        if self.epochs is None and self.time_budget_min is None:
            raise ValueError("give a per-run time budget or a number of epochs")
        if any(not (a > 0 and np.isfinite(a)) for a in self.alphas):
            raise ValueError(f"alphas must be finite and > 0, got {self.alphas}")


def _runs(cfg: SweepConfig) -> list[tuple[str, str, float | None]]:
    return [("nll", "nll", None)] + [(f"baseline_alpha{a:g}", "baseline", a) for a in cfg.alphas]


def _point_metrics(q: Predictions) -> dict[str, float]:
    return {
        "mae": float(np.abs(q.k - q.mu[:, -1]).mean()),
        "shape_accuracy": float((q.probs[:, -1].argmax(-1) == q.shape).mean()),
    }


def run_sweep(cfg: SweepConfig, figure: Path | None = None, progress: bool = True) -> dict:
    """Train (or resume) every run, evaluate on ``cfg.eval_split``, write ``sweep.json`` and the plot."""
    runs_dir = Path(cfg.runs_dir)
    test = load_split(cfg.eval_split, cfg.data_dir, cfg.eval_limit, generate_missing=True, workers=cfg.workers)
    rows, episodes = [], None
    for folder, loss, alpha in tqdm(_runs(cfg), desc="baseline sweep", unit="run", disable=not progress):
        out = runs_dir / folder
        tc = TrainConfig(
            loss=loss,
            alpha=alpha if alpha is not None else TrainConfig.alpha,
            epochs=cfg.epochs,
            time_budget_min=None if cfg.epochs is not None else cfg.time_budget_min,
            seed=cfg.seed,
            model=EstimatorConfig(variance_head=loss != "baseline"),
        )
        if not ((out / "history.json").exists() and (out / "config.json").exists()):  # finished runs are kept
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
    runs_dir.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(runs_dir / "sweep.json")  # also removes the temp files of killed writes here
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(runs_dir / "sweep.json")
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
