"""The size-aware epistemic variance against the prior's, cross-fitted on a model's validation pool.

Usage: python docs/experiments/size_aware_variance.py [MODEL]   (2026-12-17-size-aware-variance.md)

Final-chunk beliefs of ``models/MODEL`` (default ``standard``) with its shipped shift score
(nearest neighbours and size reading) on its familiarity's validation splits (``standard``:
``val``, ``val`` with the augmentation's noise, ``shift_val`` and ``shift_val_offset``;
``world``: the same with ``world_val`` first). Every part is halved by episode (three seeds, both halves); the
:class:`percept.size_variance.SizeVariance` reference is built from one half and read on the
other, for K in 3, 5, 10, 20, beside the prior's term. The map ``w`` is the shipped one. No
test split is read.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from percept.checkpoint import load_checkpoint
from percept.epistemic import augmentation_noise
from percept.evaluation import predict
from percept.familiarity import EpistemicMap, Familiarity, epistemic_belief
from percept.size_variance import SizeVariance
from sim.dataset import load_split

Z90_SQ = 1.6448536269514722**2
NEIGHBOURS = (3, 5, 10, 20)
SEEDS = (0, 1, 2)


def _pool(model, fam: Familiarity) -> dict[str, dict[str, np.ndarray]]:
    """Final-chunk beliefs, shift scores, read scales and truths of every part (the familiar one first)."""
    first, *rest = fam.fitted["validation"]
    familiar = load_split(first)
    sources = {
        first: (familiar, familiar.obs),
        f"{first}+noise": (familiar, augmentation_noise(familiar.obs, (-4.0, -1.0))),
    }
    for name in rest:
        ds = load_split(name)
        sources[name] = (ds, ds.obs)
    pool = {}
    for name, (ds, obs) in sources.items():
        mu, var, probs, _ = predict(model, obs)
        shift, read = fam.scores_and_reads(obs)
        lam = shift.shape[1]
        pool[name] = {
            "mu": mu[:, lam - 1], "var": var[:, lam - 1], "probs": probs[:, lam - 1], "shift": shift[:, -1],
            "read": read[:, -1], "k": ds.stiffness.astype(float), "scale": ds.scale.astype(float),
        }  # fmt: skip
    return pool


def _cat(pool: dict, index: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {key: np.concatenate([pool[p][key][index[p]] for p in pool]) for key in next(iter(pool.values()))}


def _nll(mu: np.ndarray, var: np.ndarray, k: np.ndarray) -> np.ndarray:
    return 0.5 * np.log(2 * np.pi * var) + 0.5 * (k - mu) ** 2 / var


def main() -> None:
    """Print the cross-fitted pooled NLL, and shift_val's r and coverage, per K."""
    folder = Path("models") / (sys.argv[1] if len(sys.argv) > 1 else "standard")
    model, _ = load_checkpoint(folder)
    fam = Familiarity.load(folder)
    e = fam.epistemic
    pool = _pool(model, fam)
    parts = list(pool)
    scales = (min(pool[p]["scale"].min() for p in parts), max(pool[p]["scale"].max() for p in parts))
    rows = {kk: [] for kk in (None, *NEIGHBOURS)}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        halves = {p: np.array_split(rng.permutation(len(pool[p]["k"])), 2) for p in parts}
        for fold in (0, 1):
            fit = _cat(pool, {p: halves[p][fold] for p in parts})
            read_on = {p: halves[p][1 - fold] for p in parts}
            test = _cat(pool, read_on)
            shifted = {key: v[read_on["shift_val"]] for key, v in pool["shift_val"].items()}
            w = EpistemicMap.weight(fit["shift"], e.a, e.s0, e.s_min)
            for kk in rows:
                sv = None if kk is None else SizeVariance.fit(fit["mu"], fit["read"], fit["k"], w, scales, kk)
                args = (fam.prior, e, test["read"], sv)
                _, v, _ = epistemic_belief(test["mu"], test["var"], test["probs"], test["shift"], *args)
                args = (fam.prior, e, shifted["read"], sv)
                _, vs, _ = epistemic_belief(shifted["mu"], shifted["var"], shifted["probs"], shifted["shift"], *args)
                err = np.abs(shifted["k"] - shifted["mu"])
                rows[kk].append((
                    _nll(test["mu"], v, test["k"]).mean(),
                    np.corrcoef(np.sqrt(vs), err)[0, 1],
                    (err**2 / vs <= Z90_SQ).mean(),
                ))  # fmt: skip
    base = np.array(rows[None])
    print(f"prior's term: pooled NLL {base[:, 0].mean():.4f}, shift_val r {base[:, 1].mean():.3f},"
          f" 90 % coverage {base[:, 2].mean():.3f}")  # fmt: skip
    for kk in NEIGHBOURS:
        r = np.array(rows[kk])
        better = int((r[:, 0] < base[:, 0]).sum())
        print(
            f"K = {kk:2d}: pooled NLL {r[:, 0].mean():.4f} (better in {better} of {len(r)} folds),"
            f" shift_val r {r[:, 1].mean():.3f}, 90 % coverage {r[:, 2].mean():.3f}"
        )


if __name__ == "__main__":
    main()
