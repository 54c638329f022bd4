"""Other forms of the epistemic variance, fitted by likelihood on standard's validation pool.

Usage: python docs/experiments/epistemic_forms.py   (2026-12-17-size-reading.md)

Final-chunk beliefs of ``models/standard`` and its shift scores on ``val``, ``val`` with the
augmentation's noise, ``shift_val`` and ``shift_val_offset``; each form's parameters by
Nelder-Mead from several starts, its pooled Gaussian NLL and, per part, mean z^2, 90 %
coverage and r (sigma against |error|). No test split is read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from percept.checkpoint import load_checkpoint
from percept.epistemic import augmentation_noise
from percept.evaluation import predict
from percept.familiarity import Familiarity
from sim.dataset import load_split

Z90 = 1.6448536269514722
FORMS = {  # name: (number of parameters, variance given (theta, weight w, mu, var, m0, v0))
    "mixture": (2, lambda th, w, mu, var, m0, v0: (1 - w) * var + w * (v0 + (mu - m0) ** 2)),
    "scaled": (3, lambda th, w, mu, var, m0, v0: var * (1 + np.exp(th[2]) * w)),
    "scaled+floor": (4, lambda th, w, mu, var, m0, v0: var * (1 + np.exp(th[2]) * w) + np.exp(th[3]) * w),
    "prop_mu2": (4, lambda th, w, mu, var, m0, v0: (1 - w) * var + w * (np.exp(th[2]) * mu**2 + np.exp(th[3]))),
}


def main() -> None:
    """Fit and print every form."""
    model, _ = load_checkpoint(Path("models/standard"))
    fam = Familiarity.load(Path("models/standard"))
    val, sv, svo = load_split("val"), load_split("shift_val"), load_split("shift_val_offset")
    parts = {}
    for name, obs, k in (
        ("val", val.obs, val.stiffness),
        ("val+noise", augmentation_noise(val.obs, (-4.0, -1.0)), val.stiffness),
        ("shift_val", sv.obs, sv.stiffness),
        ("shift_val_offset", svo.obs, svo.stiffness),
    ):
        mu, var, _, _ = predict(model, obs)
        s = fam.scores(obs)
        lam = s.shape[1]
        parts[name] = (mu[:, lam - 1], var[:, lam - 1], s[:, -1], k)
    mu, var, s, k = (np.concatenate([p[i] for p in parts.values()]) for i in range(4))
    m0, v0, s_min = fam.prior.k_mean, fam.prior.k_var, fam.epistemic.s_min

    def variance(form: str, th: np.ndarray) -> np.ndarray:
        a, s0 = np.exp(th[:2])
        excess = np.maximum(s - s_min, 1e-300)
        with np.errstate(over="ignore", divide="ignore"):
            w = np.where(s > s_min, 1.0 / (1.0 + (s0 / excess) ** a), 0.0)
        return FORMS[form][1](th, w, mu, var, m0, v0)

    def nll(form: str, th: np.ndarray) -> float:
        v2 = variance(form, th)
        return float((0.5 * np.log(2 * np.pi * v2) + (k - mu) ** 2 / (2 * v2)).mean())

    for form, (n, _) in FORMS.items():
        starts = [np.array([np.log(a), np.log(s0), 3.0, 3.0][:n]) for a in (0.5, 1, 3) for s0 in (0.1, 1, 10)]
        runs = [
            minimize(lambda th, f=form: nll(f, th), x0, method="Nelder-Mead", options={"maxiter": 4000})
            for x0 in starts
        ]
        best = min(runs, key=lambda r: r.fun)
        v2 = variance(form, best.x)
        print(f"{form:13s} pooled NLL {best.fun:.4f}, parameters {np.round(np.exp(best.x), 4).tolist()}")
        start = 0
        for name, (pm, _, _, pk) in parts.items():
            part = slice(start, start + len(pm))
            start += len(pm)
            z2 = (pk - pm) ** 2 / v2[part]
            r = np.corrcoef(np.sqrt(v2[part]), np.abs(pk - pm))[0, 1]
            print(f"   {name:17s} z2 {z2.mean():.2f}, 90 % coverage {(z2 <= Z90**2).mean():.3f}, r {r:.3f}")


if __name__ == "__main__":
    main()
