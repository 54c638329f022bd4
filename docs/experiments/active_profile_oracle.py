"""How much choosing among the four profiles could gain at all (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/active_profile_oracle.py [OUT_JSON]

A diagnostic that decides nothing, on validation objects only: ``val_dense`` cross-fitted as in
the first rule, with the fitting L (shipped when it ran). On each held-out fold, with the hand-over at
c_probe, the expected cost per object of expected-cost with each single profile, of ``active``
as shipped, and of two policies that know what no planner can:

- by band: each object is grasped with the single profile whose expected-cost policy was the
  cheapest on the fitting objects of its band of true k (``scenarios.active.K_BANDS``), so the
  choice of profile is made knowing the object's stiffness;
- in hindsight: each object's cost is the lowest of the four single-profile policies' costs on
  it, noise included (a bound no policy that picks one profile per object can beat).

Their gap to ``quickstair`` alone is what choosing the profile per object could be worth here.
"""

from __future__ import annotations

import bisect
import json
import sys
from pathlib import Path

import numpy as np
from active_dense_choice import PROFILES, cross_fit, folds, load, paired

import scenarios.active as sa
from decide import CostConfig, GripConfig


def _band(k: float) -> int:
    return bisect.bisect_right(sa.K_BANDS, k)


def _label(b: int) -> str:
    edges = sa.K_BANDS
    return f"< {edges[0]:g}" if b == 0 else f">= {edges[-1]:g}" if b == len(edges) else f"{edges[b - 1]:g}-{edges[b]:g}"


def _costs(source, planner, grip, costs) -> np.ndarray:
    return np.array([r.cost for r in sa._run(planner, source, grip, costs)])


def main(out: str | None = None) -> dict:
    """Per fold and over both: every policy's mean expected cost with the hand-over; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, list[np.ndarray]] = {}
    result: dict = {"bands": list(sa.K_BANDS), "folds": []}
    for f in (0, 1):
        cal, fit, held, errors = cross_fit(val_log, dense, parts, f)
        band_fit = np.array([_band(fit.truth(i).stiffness) for i in range(fit.n_objects)])
        band_held = np.array([_band(held.truth(i).stiffness) for i in range(held.n_objects)])
        single_fit, single = {}, {}
        for p in held.profiles:
            single_fit[p] = _costs(fit, sa.expected_cost_planner(fit, p, costs.c_probe, costs, grip, True), grip, costs)
            single[p] = _costs(held, sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True), grip, costs)
        choice = {}
        for b in range(len(sa.K_BANDS) + 1):
            here = band_fit == b
            if here.any():
                choice[b] = min(held.profiles, key=lambda p, h=here: float(single_fit[p][h].mean()))
        by_band = np.array([single[choice.get(b, "quickstair")][i] for i, b in enumerate(band_held)])
        hindsight = np.min(np.stack([single[p] for p in held.profiles]), axis=0)
        opening = sa.tune_opening(fit, errors, grip, costs)
        active = _costs(held, sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening), grip, costs)
        fold = {f"expected-cost@{p}": single[p] for p in held.profiles}
        fold |= {"active": active, "by band": by_band, "in hindsight": hindsight}
        for name, c in fold.items():
            per.setdefault(name, []).append(c)
        result["folds"].append(
            {
                "band_choice": {_label(b): p for b, p in choice.items()},
                "mean_cost": {name: float(c.mean()) for name, c in fold.items()},
            }
        )
        print(f"fold {f}: band choice {result['folds'][-1]['band_choice']}")
        print("   " + ", ".join(f"{n} {c.mean():.4f}" for n, c in fold.items()))
    both = {name: np.concatenate(cs) for name, cs in per.items()}
    ref = both["expected-cost@quickstair"]
    result["both"] = {
        name: {"mean_cost": float(c.mean()), "minus_quickstair": paired(c, ref)} for name, c in both.items()
    }
    for name, r in result["both"].items():
        d = r["minus_quickstair"]
        print(f"{name:26s} {r['mean_cost']:.4f}  minus quickstair {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    if out:
        Path(out).write_text(json.dumps(result, indent=1, default=float) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
