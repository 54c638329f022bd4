"""The floor form of the size-aware variance against the prior's spread, cross-fitted by object.

Usage: python docs/experiments/size_variance_floor.py [MODEL] [--by-pair]   (2026-12-17-size-aware-variance.md)

Final-chunk beliefs of ``models/MODEL`` (default ``world``) with its shipped shift score on
its familiarity's validation splits (the first with the augmentation's noise too). Halves are
drawn by object (an object, its noisy copy and its offset twin in one half; three seeds, both
halves). On the fitting half: the baseline refits the map (a, s0) with the prior's spread;
the floor form takes the flagged episodes read inside the validation scales as the reference
and gives a flagged belief read inside it the variance max(network variance, V). Both are read
on the other half. No test split is read.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from size_aware_variance import _pool  # the same pool as the mixture form's script

from percept.checkpoint import load_checkpoint
from percept.familiarity import EpistemicMap, Familiarity, epistemic_belief
from percept.size_variance import SizeVariance
from sim.dataset import load_split

Z90_SQ = 1.6448536269514722**2
NEIGHBOURS = (3, 5, 10, 20)
SEEDS = (0, 1, 2)


def _nll(k: np.ndarray, mu: np.ndarray, var: np.ndarray) -> np.ndarray:
    return 0.5 * np.log(2 * np.pi * var) + 0.5 * (k - mu) ** 2 / var


def _refit_map(d: dict, fam: Familiarity) -> EpistemicMap:
    """(a, s0) by likelihood on these episodes with the prior's spread, the flag threshold kept."""
    e = fam.epistemic

    def f(theta: np.ndarray) -> float:
        m = EpistemicMap(math.exp(theta[0]), math.exp(theta[1]), keep_mean=True, s_min=e.s_min)
        _, v, _ = epistemic_belief(d["mu"], d["var"], d["probs"], d["shift"], fam.prior, m)
        return float(_nll(d["k"], d["mu"], v).mean())

    log_s = np.log(d["shift"][d["shift"] > e.s_min] - e.s_min)
    starts = [(math.log(a), q) for a in (1.0, 3.0, 8.0) for q in np.percentile(log_s, [50, 80, 95])]
    best = min(
        (minimize(f, np.array(s), method="L-BFGS-B", bounds=[(-3, 4), (-6, 8)]) for s in starts), key=lambda r: r.fun
    )
    return EpistemicMap(math.exp(best.x[0]), math.exp(best.x[1]), keep_mean=True, s_min=e.s_min)


def main() -> None:
    """Print the cross-fitted pooled NLL, folds better than the baseline, and shift_val's r and coverage."""
    names = [a for a in sys.argv[1:] if not a.startswith("--")]
    folder = Path("models") / (names[0] if names else "world")
    model, _ = load_checkpoint(folder)
    fam = Familiarity.load(folder)
    pool = _pool(model, fam)
    parts = list(pool)
    scales = (min(pool[p]["scale"].min() for p in parts), max(pool[p]["scale"].max() for p in parts))
    whole = {key: np.concatenate([pool[p][key] for p in parts]) for key in pool[parts[0]]}
    owner = np.concatenate([[p] * len(pool[p]["k"]) for p in parts])
    base = np.array([p.replace("+noise", "").replace("_offset", "") for p in owner])
    shape = np.concatenate([load_split(p.replace("+noise", "")).shape.astype(int) for p in parts])
    keys = zip(base, whole["k"], whole["scale"], shape, strict=True)
    # an object: its split (an offset twin and a noisy copy count as the same), stiffness, scale and shape;
    # with --by-pair, the three shapes of one (stiffness, scale) pair go together too
    pair = "--by-pair" in sys.argv
    objects = np.array([f"{b}|{k:.6f}|{sc:.6f}" + ("" if pair else f"|{sh}") for b, k, sc, sh in keys])
    rows: dict[str, list] = {}
    for seed in SEEDS:
        names = np.unique(objects)
        np.random.default_rng(seed).shuffle(names)
        in_a = np.isin(objects, names[: len(names) // 2])
        for fit_mask in (in_a, ~in_a):
            fit = {key: v[fit_mask] for key, v in whole.items()}
            test = {key: v[~fit_mask] for key, v in whole.items()}
            on_sv = owner[~fit_mask] == "shift_val"
            emap = _refit_map(fit, fam)
            _, v_base, _ = epistemic_belief(test["mu"], test["var"], test["probs"], test["shift"], fam.prior, emap)
            forms = {"prior's spread, map refitted": v_base}
            flagged = (fit["shift"] > emap.s_min).astype(float)
            for kk in NEIGHBOURS:
                sv = SizeVariance.fit(fit["mu"], fit["read"], fit["k"], flagged, scales, kk, "floor")
                _, v, _ = epistemic_belief(
                    test["mu"], test["var"], test["probs"], test["shift"], fam.prior, emap, test["read"], sv
                )
                forms[f"floor, K = {kk}"] = v
            err = np.abs(test["k"] - test["mu"])
            for name, v in forms.items():
                rows.setdefault(name, []).append((
                    _nll(test["k"], test["mu"], v).mean(),
                    np.corrcoef(np.sqrt(v[on_sv]), err[on_sv])[0, 1],
                    (err[on_sv] ** 2 / v[on_sv] <= Z90_SQ).mean(),
                ))  # fmt: skip
    baseline = np.array(rows["prior's spread, map refitted"])[:, 0]
    for name, r in rows.items():
        r = np.array(r)
        better = int((r[:, 0] < baseline).sum())
        print(
            f"{name:30s} pooled NLL {r[:, 0].mean():.4f} (better in {better} of {len(r)} folds),"
            f" shift_val r {r[:, 1].mean():.3f}, 90 % coverage {r[:, 2].mean():.3f}"
        )


if __name__ == "__main__":
    main()
