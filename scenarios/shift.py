"""The distribution-shift report: how honest a model's beliefs stay on a split it was not trained for.

``grasp-belief shift --model M --split S`` compares S with ``iid`` (the paper's in-distribution
test split) for one checkpoint: final-chunk MAE, 90 % coverage, mean z^2, the paper's r
(Table 3) and shape accuracy, each with its 95 % bootstrap interval over episodes, for the
network's own beliefs and, when the checkpoint carries a familiarity, with the epistemic
term; plus the AUROC of the final shift score between ``iid`` episodes and S's (interval from
resampling both sets) and the share of S's episodes above the familiarity's flag threshold.
It writes ``shift_{S}.json`` and two PNGs: sigma against |error| and a reliability diagram.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from percept.checkpoint import load_checkpoint  # noqa: E402
from percept.evaluation import predict_with_familiarity  # noqa: E402
from percept.familiarity import Familiarity, auroc  # noqa: E402
from percept.metrics import BOOTSTRAP, Predictions, bootstrap, point_metrics  # noqa: E402
from scenarios.figures import RELIABILITY_LEVELS, reliability  # noqa: E402
from sim.files import save_figure_atomic, write_text_atomic  # noqa: E402

REPORT_KEYS = ("mae", "coverage_90", "mean_z2", "r", "shape_accuracy", "rel_mae", "nll")
IN_DISTRIBUTION = "iid"


def _describe(fam: Familiarity) -> dict:
    """What a report says of the familiarity that produced its epistemic beliefs."""
    out = {"config": fam.config.__dict__, "epistemic": fam.epistemic.__dict__, "size_reading": None}
    if fam.size is not None:
        out["size_reading"] = {"features": fam.size.features, "trained": list(fam.size.trained), "unit": fam.size_unit}
    sv = fam.size_variance
    out["size_variance"] = None if sv is None else {"neighbours": sv.neighbours, "episodes": len(sv.mu)}
    return out


def _metrics(p: Predictions, n_boot: int) -> dict:
    return bootstrap(p, lambda q: {k: v for k, v in point_metrics(q).items() if k in REPORT_KEYS}, n_boot)


def auroc_interval(familiar: np.ndarray, shifted: np.ndarray, n_boot: int, seed: int = 0) -> dict:
    """AUROC with a 95 % percentile interval from resampling both sets of episodes."""
    rng = np.random.default_rng(seed)
    draws = [
        auroc(rng.choice(familiar, len(familiar)), rng.choice(shifted, len(shifted))) for _ in range(max(n_boot, 0))
    ]
    lo, hi = np.percentile(draws, [2.5, 97.5]) if draws else (np.nan, np.nan)
    return {"value": auroc(familiar, shifted), "lo": float(lo), "hi": float(hi)}


def shift_report(
    model_dir: Path,
    split: str,
    out: Path,
    *,
    data_dir: Path | None = None,
    limit: int | None = None,
    n_boot: int = BOOTSTRAP,
    workers: int | None = None,
) -> dict:
    """Write the shift report of one model on one split (module docstring); return it."""
    from sim.dataset import load_split
    from sim.splits import get_split

    get_split(split)  # unknown names are refused before any work
    model_dir = Path(model_dir)
    model, meta = load_checkpoint(model_dir)
    if not model.config.variance_head:
        raise ValueError(f"{model_dir}: a model without a variance head (the eq. 13 baseline) has no sigma to report")
    fam = Familiarity.load(model_dir)
    sets = {IN_DISTRIBUTION: load_split(IN_DISTRIBUTION, data_dir, limit, generate_missing=True, workers=workers)}
    if split != IN_DISTRIBUTION:
        sets[split] = load_split(split, data_dir, limit, generate_missing=True, workers=workers)
    preds: dict[str, dict[str, Predictions]] = {"network": {}, "epistemic": {}}
    shift: dict[str, np.ndarray] = {}
    for name, ds in sets.items():
        k, shape = ds.stiffness, ds.shape.astype(int)
        mu, var, probs, times, _ = predict_with_familiarity(model, ds.obs, None)
        preds["network"][name] = Predictions(mu, var, probs, k, shape, times)
        if fam is not None:
            mu, var, probs, times, s = predict_with_familiarity(model, ds.obs, fam)
            preds["epistemic"][name] = Predictions(mu, var, probs, k, shape, times)
            shift[name] = s[:, -1]
    result = {
        "model": str(model_dir),
        "split": split,
        "episodes": {name: len(ds) for name, ds in sets.items()},
        "complete": all(ds.metadata["complete"] for ds in sets.values()),
        "trained_on": meta.get("data", {}).get("split"),
        "familiarity": None if fam is None else _describe(fam),
        "network": {name: _metrics(p, n_boot) for name, p in preds["network"].items()},
    }
    if fam is not None:
        threshold = fam.fitted.get("flag_threshold")
        result["epistemic"] = {name: _metrics(p, n_boot) for name, p in preds["epistemic"].items()}
        result["shift_score"] = {
            name: {
                "median": float(np.median(s)),
                "flagged": None if threshold is None else float((s > threshold).mean()),
            }
            for name, s in shift.items()
        }
        result["flag_threshold"] = threshold
        result["auroc"] = auroc_interval(shift[IN_DISTRIBUTION], shift[split], n_boot) if split in shift else None
    else:
        result["auroc"] = None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    chosen = preds["epistemic"] if fam is not None else preds["network"]
    name = model_dir.name
    result["figures"] = [
        str(plot_sigma_error(chosen, f"{name}: sigma against |error|", out / f"shift_{split}_sigma.png")),
        str(plot_reliability_pair(preds, f"{name}: reliability", out / f"shift_{split}_reliability.png")),
    ]
    path = out / f"shift_{split}.json"
    write_text_atomic(path, json.dumps(result, indent=2) + "\n")
    return result


def plot_sigma_error(preds: dict[str, Predictions], title: str, path: Path) -> Path:
    """Final-chunk sigma against |k - mu| per split, log-log, with the 90 % line |e| = 1.645 sigma."""
    fig, ax = plt.subplots(figsize=(5.2, 4.2), constrained_layout=True)
    hi = 1.0
    for name, p in preds.items():
        sigma, err = np.sqrt(p.var[:, -1]), np.abs(p.k - p.mu[:, -1])
        ax.scatter(sigma, np.maximum(err, 1e-2), s=8, alpha=0.6, label=name)
        hi = max(hi, sigma.max(), err.max())
    line = np.geomspace(0.1, hi * 1.2, 50)
    ax.plot(line, 1.6449 * line, "k--", lw=1, label="|error| = 1.645 sigma (90 %)")
    ax.set(xscale="log", yscale="log", xlabel="sigma (N/m)", ylabel="|k - mu| (N/m)", title=title)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_reliability_pair(preds: dict[str, dict[str, Predictions]], title: str, path: Path) -> Path:
    """Observed against nominal coverage of central intervals, network beside epistemic."""
    panels = [(kind, p) for kind, p in preds.items() if p]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2), constrained_layout=True, squeeze=False)
    for ax, (kind, by_split) in zip(axes[0], panels, strict=True):
        ax.plot([0, 1], [0, 1], "k:", lw=1)
        for name, p in by_split.items():
            ax.plot(RELIABILITY_LEVELS, reliability(p), "o-", ms=3, label=name)
        ax.set(
            xlabel="nominal coverage", ylabel="observed coverage", title=f"{title} ({kind})", xlim=(0, 1), ylim=(0, 1)
        )
        ax.legend(fontsize=7)
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        return save_figure_atomic(fig, path, dpi=80)
    finally:
        plt.close(fig)


def format_shift(result: dict) -> str:
    """A few lines for the terminal."""
    lines = [f"{result['model']} on {result['split']} against {IN_DISTRIBUTION} ({result['episodes']})"]
    for kind in ("network", "epistemic"):
        if kind not in result:
            continue
        for name, m in result[kind].items():
            cells = ", ".join(
                f"{key} {m[key]['value']:.3g} [{m[key]['lo']:.3g}, {m[key]['hi']:.3g}]"
                for key in ("mae", "coverage_90", "mean_z2", "r", "shape_accuracy")
            )
            lines.append(f"  {kind:9s} {name:14s} {cells}")
    a = result.get("auroc")
    if a is not None:
        pair = f"{IN_DISTRIBUTION} vs {result['split']}"
        lines.append(f"  shift-score AUROC ({pair}): {a['value']:.3f} [{a['lo']:.3f}, {a['hi']:.3f}]")
    for name, s in (result.get("shift_score") or {}).items():
        flagged = "" if s["flagged"] is None else f", flagged {s['flagged']:.3f}"
        lines.append(f"  shift score on {name}: median {s['median']:.2f}{flagged}")
    return "\n".join(lines)
