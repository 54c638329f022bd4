"""Evaluation metrics of a stiffness/shape estimator, with bootstrap intervals over episodes.

Input: per-episode, per-chunk predictions ``mu (N, L)``, ``var (N, L)``, ``probs (N, L, C)``,
the truth ``k (N,)``, ``shape (N,)`` and the chunk times ``times (L,)``. Every metric is
computed from whole episodes, so its 95 % interval comes from resampling episodes.

Keys of :func:`evaluate` (fractions in [0, 1], stiffness in N/m; each an
``{"value", "lo", "hi"}`` dict, the bootstrap percentile interval):

=====================  =====================================================================
``mae``, ``rmse``      final-chunk stiffness error
``rel_mae``            final-chunk mean |k - mu| / k: the error a grip window (a force ratio)
                       sees, which weights the soft objects that ``mae`` hardly registers
``shape_accuracy``     final-chunk argmax accuracy
``shape_nll``          final-chunk -log p(true shape)
``r``, ``spearman``    Table 3: correlation of sigma with |k - mu| over all chunks after
                       ``late_s`` (0.75 s)
``r_ref``              r that a perfectly calibrated predictor with the same sigmas reaches
                       (errors drawn e ~ N(0, sigma^2)); ``r_ratio`` = r / r_ref
``nll``, ``crps``      final-chunk Gaussian NLL (with its log 2 pi / 2) and CRPS
``mean_z2``            final-chunk mean (k - mu)^2 / sigma^2 (1 is ideal)
``ence``               final-chunk expected normalised calibration error, 10 equal-count
                       sigma bins (Levi et al. 2019)
``coverage_50/90/95``  final-chunk fraction of k inside the central interval
=====================  =====================================================================

plus ``by_stiffness``: mean sigma and mean entropy after ``late_s`` per true k (Fig. 13),
and ``episodes``, ``chunks_after_late``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

LATE_S = 0.75  # Table 3: correlations over time steps after 0.75 s
COVERAGE_LEVELS = (0.5, 0.9, 0.95)
ENCE_BINS = 10
BOOTSTRAP = 1000
R_REF_DRAWS = 20


@dataclass(frozen=True)
class Predictions:
    """Estimator outputs over a set of episodes, with the truth."""

    mu: np.ndarray  # (N, L)
    var: np.ndarray  # (N, L)
    probs: np.ndarray  # (N, L, C)
    k: np.ndarray  # (N,)
    shape: np.ndarray  # (N,)
    times: np.ndarray  # (L,)

    def __post_init__(self) -> None:
        n, lam = np.shape(self.mu)
        for name, want in (("var", (n, lam)), ("k", (n,)), ("shape", (n,)), ("times", (lam,))):
            if np.shape(getattr(self, name)) != want:
                raise ValueError(f"{name} must have shape {want}, got {np.shape(getattr(self, name))}")
        if np.ndim(self.probs) != 3 or np.shape(self.probs)[:2] != (n, lam):
            raise ValueError(f"probs must have shape ({n}, {lam}, C), got {np.shape(self.probs)}")
        for name in ("mu", "var", "probs", "k"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name} holds non-finite values")
        if np.any(np.asarray(self.var) <= 0):
            raise ValueError("var must be > 0 everywhere")
        if np.any(np.asarray(self.k) <= 0):
            raise ValueError("k (true stiffness) must be > 0 N/m everywhere")

    def take(self, idx: np.ndarray) -> Predictions:
        """The predictions of episodes ``idx`` (with repeats, for the bootstrap)."""
        return Predictions(self.mu[idx], self.var[idx], self.probs[idx], self.k[idx], self.shape[idx], self.times)


def gaussian_crps(k: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """CRPS of N(mu, sigma^2) at k (Gneiting and Raftery 2007)."""
    z = (k - mu) / sigma
    return sigma * (z * (2 * stats.norm.cdf(z) - 1) + 2 * stats.norm.pdf(z) - 1 / math.sqrt(math.pi))


def ence(err: np.ndarray, var: np.ndarray, bins: int = ENCE_BINS) -> float:
    """Mean over equal-count sigma bins of |RMV - RMSE| / RMV."""
    order = np.argsort(var)
    parts = np.array_split(order, min(bins, len(order)))
    vals = []
    for p in parts:
        rmv, rmse = math.sqrt(var[p].mean()), math.sqrt((err[p] ** 2).mean())
        vals.append(abs(rmv - rmse) / rmv)
    return float(np.mean(vals))


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def point_metrics(p: Predictions, late_s: float = LATE_S, rng: np.random.Generator | None = None) -> dict[str, float]:
    """Every scalar metric on one set of episodes (no intervals)."""
    rng = rng or np.random.default_rng(0)
    mu, var, k = p.mu[:, -1], p.var[:, -1], p.k
    sigma, err = np.sqrt(var), k - mu
    probs = p.probs[:, -1]
    late = p.times > late_s
    s_late = np.sqrt(p.var[:, late]).ravel()
    e_late = np.abs(p.k[:, None] - p.mu[:, late]).ravel()
    r_ref = np.mean([_pearson(s_late, np.abs(rng.normal(0.0, s_late))) for _ in range(R_REF_DRAWS)])
    r = _pearson(s_late, e_late)
    out = {
        "mae": float(np.abs(err).mean()),
        "rmse": float(np.sqrt((err**2).mean())),
        "rel_mae": float((np.abs(err) / k).mean()),
        "shape_accuracy": float((probs.argmax(-1) == p.shape).mean()),
        "shape_nll": float(-np.log(np.clip(probs[np.arange(len(k)), p.shape], 1e-12, 1)).mean()),
        "r": r,
        "spearman": float(stats.spearmanr(s_late, e_late).statistic) if s_late.std() > 0 else float("nan"),
        "r_ref": float(r_ref),
        "r_ratio": float(r / r_ref) if r_ref > 0 else float("nan"),
        "nll": float((0.5 * np.log(2 * np.pi * var) + err**2 / (2 * var)).mean()),
        "crps": float(gaussian_crps(k, mu, sigma).mean()),
        "mean_z2": float((err**2 / var).mean()),
        "ence": ence(err, var),
    }
    for level in COVERAGE_LEVELS:
        half = stats.norm.ppf(0.5 + level / 2) * sigma
        out[f"coverage_{round(level * 100)}"] = float((np.abs(err) <= half).mean())
    return out


def bootstrap(
    p: Predictions, fn: Callable[[Predictions], dict[str, float]], n: int = BOOTSTRAP, seed: int = 0
) -> dict[str, dict[str, float]]:
    """``fn`` on all episodes plus its 2.5 / 97.5 % percentiles over episode resamples."""
    value = fn(p)
    rng = np.random.default_rng(seed)
    draws = {key: [] for key in value}
    for _ in range(n):
        res = fn(p.take(rng.integers(0, len(p.k), len(p.k))))
        for key, v in res.items():
            draws[key].append(v)
    out = {}
    for key, v in value.items():
        d = np.asarray(draws[key], dtype=float)
        d = d[np.isfinite(d)]
        lo, hi = np.percentile(d, [2.5, 97.5]) if len(d) else (float("nan"), float("nan"))
        out[key] = {"value": float(v), "lo": float(lo), "hi": float(hi)}
    return out


def by_stiffness(p: Predictions, late_s: float = LATE_S) -> list[dict[str, float]]:
    """Mean sigma and mean shape entropy after ``late_s`` for each true k (Fig. 13)."""
    late = p.times > late_s
    c = p.probs.shape[-1]
    ent = -(np.clip(p.probs, 1e-300, 1) * np.log(np.clip(p.probs, 1e-300, 1))).sum(-1) / math.log(c)
    rows = []
    for kv in np.unique(p.k):
        m = p.k == kv
        rows.append(
            {
                "k": float(kv),
                "episodes": int(m.sum()),
                "mean_sigma": float(np.sqrt(p.var[m][:, late]).mean()),
                "mean_entropy": float(ent[m][:, late].mean()),
                "mae": float(np.abs(p.k[m] - p.mu[m, -1]).mean()),
            }
        )
    return rows


def evaluate(p: Predictions, late_s: float = LATE_S, n_boot: int = BOOTSTRAP, seed: int = 0) -> dict:
    """All metrics with 95 % bootstrap intervals over episodes (see the module docstring)."""
    if not np.any(p.times > late_s):
        raise ValueError(f"no chunk ends after late_s={late_s} s (last at {p.times[-1]} s)")
    out: dict = bootstrap(p, lambda q: point_metrics(q, late_s), n_boot, seed)
    out["by_stiffness"] = by_stiffness(p, late_s)
    out["episodes"] = int(len(p.k))
    out["chunks_after_late"] = int((p.times > late_s).sum())
    return out
