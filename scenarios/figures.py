"""The paper report's figures (PNG), drawn from estimator predictions on the test splits.

Each function takes :class:`percept.metrics.Predictions` (one split) or a dict of them
(split name -> predictions) and writes one PNG. Colours encode the true stiffness, as in the
paper's Figures 6 to 13.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from percept.metrics import LATE_S, Predictions, by_stiffness  # noqa: E402
from sim.constants import SHAPES  # noqa: E402
from sim.files import save_figure_atomic  # noqa: E402

BEFORE_TOUCH_S = 0.4  # the hand reaches the object at about 0.5 s (Fig. 7): before this, no contact
RELIABILITY_LEVELS = np.linspace(0.05, 0.95, 19)
FIGURE_DPI = 80  # the committed report's PNGs stay small


def _k_colours(k_values: np.ndarray) -> dict[float, tuple]:
    cmap = plt.get_cmap("viridis")
    lo, hi = float(np.min(k_values)), float(np.max(k_values))
    return {float(k): cmap(0.0 if hi == lo else (k - lo) / (hi - lo)) for k in np.unique(k_values)}


def _k_colourbar(fig: plt.Figure, ax: np.ndarray, k_values: np.ndarray) -> None:
    norm = matplotlib.colors.Normalize(float(np.min(k_values)), float(np.max(k_values)))
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, label="true k (N/m)", shrink=0.8)


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        return save_figure_atomic(fig, path, dpi=FIGURE_DPI)
    finally:
        plt.close(fig)


def _first_episode(p: Predictions, shape: int, k: float) -> int | None:
    idx = np.flatnonzero((p.shape == shape) & (p.k == k))
    return int(idx[0]) if len(idx) else None


def plot_estimates(p: Predictions, title: str, path: Path) -> Path:
    """Figures 6, 9, 10, 11: estimates over time for each shape and stiffness, plus summaries.

    Top row: mu +- sigma of one episode per (shape, k) (dashed: true k). Middle row: the
    probability of the true shape. Bottom row: final mu against true k, and mean sigma and
    shape entropy after 0.75 s against true k.
    """
    colours = _k_colours(p.k)
    fig, ax = plt.subplots(3, 3, figsize=(13, 10), constrained_layout=True)
    for c, shape in enumerate(SHAPES):
        for k, col in colours.items():
            i = _first_episode(p, c, k)
            if i is None:
                continue
            sd = np.sqrt(p.var[i])
            ax[0, c].plot(p.times, p.mu[i], color=col, lw=1.2)
            ax[0, c].fill_between(p.times, p.mu[i] - sd, p.mu[i] + sd, color=col, alpha=0.15, lw=0)
            ax[0, c].axhline(k, color=col, ls="--", lw=0.8)
            ax[1, c].plot(p.times, p.probs[i, :, c], color=col, lw=1.2, label=f"k = {k:g}")
        ax[0, c].set(title=shape, xlabel="time (s)", ylabel="stiffness (N/m)", ylim=(-40, 260))
        ax[1, c].set(xlabel="time (s)", ylabel=f"p({shape})", ylim=(-0.02, 1.02))
    ax[1, 2].legend(fontsize=7, loc="lower right")
    kmax = float(np.max(p.k)) * 1.1
    for c, shape in enumerate(SHAPES):
        m = p.shape == c
        ax[2, 0].scatter(p.k[m], p.mu[m, -1], s=10, alpha=0.6, label=shape)
    ax[2, 0].plot([0, kmax], [0, kmax], color="black", lw=0.8)
    ax[2, 0].set(xlabel="true k (N/m)", ylabel="final mu (N/m)")
    ax[2, 0].legend(fontsize=7)
    for c, shape in enumerate(SHAPES):
        m = p.shape == c
        if not m.any():
            continue
        rows = by_stiffness(p.take(np.flatnonzero(m)))
        ks = [r["k"] for r in rows]
        ax[2, 1].plot(ks, [r["mean_sigma"] for r in rows], "o-", label=shape)
        ax[2, 2].plot(ks, [r["mean_entropy"] for r in rows], "o-", label=shape)
    ax[2, 1].set(xlabel="true k (N/m)", ylabel=f"mean sigma after {LATE_S} s (N/m)")
    ax[2, 2].set(xlabel="true k (N/m)", ylabel=f"mean entropy after {LATE_S} s")
    ax[2, 1].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_touch(p: Predictions, episode: int, title: str, path: Path) -> Path:
    """Figure 7: one episode's mu +- sigma and shape probabilities before and after touch."""
    sd = np.sqrt(p.var[episode])
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
    ax[0].plot(p.times, p.mu[episode], label="mu")
    ax[0].fill_between(p.times, p.mu[episode] - sd, p.mu[episode] + sd, alpha=0.25, label="mu +- sigma")
    ax[0].axhline(p.k[episode], color="black", ls="--", lw=0.8, label=f"true k = {p.k[episode]:g}")
    for c, shape in enumerate(SHAPES):
        ax[1].plot(p.times, p.probs[episode, :, c], label=shape, lw=2 if c == p.shape[episode] else 1)
    for a in ax:
        a.axvspan(0, BEFORE_TOUCH_S, color="grey", alpha=0.15, lw=0)
        a.set_xlabel("time (s)")
    ax[0].set(ylabel="stiffness (N/m)")
    ax[1].set(ylabel="shape probability", ylim=(-0.02, 1.02))
    ax[0].legend(fontsize=8)
    ax[1].legend(fontsize=8)
    fig.suptitle(f"{title} (grey: before touch)")
    return _save(fig, path)


def plot_sigma_vs_error(preds: dict[str, Predictions], title: str, path: Path) -> Path:
    """Figure 12: sigma against |k - mu| for every chunk after 0.75 s, one panel per split."""
    n = len(preds)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, ax = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False, constrained_layout=True)
    for a, (name, p) in zip(ax.flat, preds.items(), strict=False):
        late = p.times > LATE_S
        sig = np.sqrt(p.var[:, late])
        err = np.abs(p.k[:, None] - p.mu[:, late])
        colours = _k_colours(p.k)
        c = np.array([colours[float(k)] for k in p.k])
        a.scatter(sig.ravel(), err.ravel(), s=2, c=np.repeat(c, late.sum(), axis=0), alpha=0.3)
        top = max(float(sig.max()), float(err.max())) * 1.05
        a.plot([0, top], [0, top], color="black", lw=0.8)
        r = stats.pearsonr(sig.ravel(), err.ravel()).statistic if sig.std() > 0 and err.std() > 0 else float("nan")
        a.set(title=f"{name}: r = {r:.3f}", xlabel="sigma (N/m)", ylabel="|k - mu| (N/m)")
    for a in ax.flat[n:]:
        a.set_visible(False)
    _k_colourbar(fig, ax, np.concatenate([p.k for p in preds.values()]))
    fig.suptitle(title)
    return _save(fig, path)


def plot_sigma_entropy(preds: dict[str, Predictions], title: str, path: Path) -> Path:
    """Figure 13: mean sigma and mean shape entropy after 0.75 s against true k, per split."""
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, p in preds.items():
        rows = by_stiffness(p)
        ks = [r["k"] for r in rows]
        ax[0].plot(ks, [r["mean_sigma"] for r in rows], "o-", label=name)
        ax[1].plot(ks, [r["mean_entropy"] for r in rows], "o-", label=name)
    ax[0].set(xlabel="true k (N/m)", ylabel="mean sigma (N/m)")
    ax[1].set(xlabel="true k (N/m)", ylabel="mean shape entropy (eq. 12)")
    ax[0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def reliability(p: Predictions, levels: np.ndarray = RELIABILITY_LEVELS) -> np.ndarray:
    """Observed coverage of the final chunk's central intervals at each nominal level."""
    err = np.abs(p.k - p.mu[:, -1])
    sigma = np.sqrt(p.var[:, -1])
    half = stats.norm.ppf(0.5 + np.asarray(levels)[:, None] / 2) * sigma[None, :]
    return (err[None, :] <= half).mean(1)


def plot_reliability(preds: dict[str, Predictions], title: str, path: Path) -> Path:
    """Reliability diagram: observed against nominal coverage of central intervals, per split."""
    fig, ax = plt.subplots(figsize=(5, 5), constrained_layout=True)
    ax.plot([0, 1], [0, 1], color="black", lw=0.8, label="calibrated")
    for name, p in preds.items():
        ax.plot(RELIABILITY_LEVELS, reliability(p), "o-", ms=3, label=name)
    ax.set(xlabel="nominal coverage", ylabel="observed coverage (final chunk)", xlim=(0, 1), ylim=(0, 1))
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_fused_coverage(rows: dict[str, list[dict]], title: str, path: Path, level: float = 0.9) -> Path:
    """Coverage of the fused interval after n grasps, independent (rho = 0) and with rho."""
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    for name, table in rows.items():
        n = [r["grasps"] for r in table]
        (line,) = ax.plot(n, [r["rho_0"] for r in table], "o--", label=f"{name}, rho = 0")
        ax.plot(
            n, [r["rho_est"] for r in table], "o-", color=line.get_color(), label=f"{name}, rho = {table[0]['rho']:.2f}"
        )
    ax.axhline(level, color="black", lw=0.8)
    ax.set(xlabel="grasps fused", ylabel=f"coverage of the {level:.0%} interval", ylim=(0, 1.02))
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)
