"""What the soft end could be worth to a belief that pools grasps in log k (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/active_soft_headroom.py

A diagnostic that decides nothing, on validation objects only (``val_dense`` cross-fitted with
O, as shipped): for the objects below 3 N/m, the expected cost per object of ``active`` with the
hand-over, beside a fixed rule told which objects are that soft: a ``tap``, then n
``quickstair`` grasps, and a grip centred on the geometric mean of the n ``quickstair`` readings
(it holds when k lies within a factor sqrt(W) of it), never handing over.
"""

from __future__ import annotations

import numpy as np
from active_dense_choice import PROFILES, cross_fit, folds, load

import scenarios.active as sa
from decide import CostConfig, GripConfig


def main() -> dict[str, float]:
    """Mean cost per soft object of ``active`` and of the fixed rule for n = 1 to 4; print and return them."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    W = grip.window
    tot: dict[str, list[float]] = {}
    for f in (0, 1):
        _, fit, held, errors = cross_fit(val_log, dense, parts, f, True, None)
        opening = sa.tune_opening(fit, errors, grip, costs)
        res = sa._run(sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening), held, grip, costs)
        tapc, qc = held.probe_cost("tap", costs), held.probe_cost("quickstair", costs)
        for i, r in enumerate(res):
            k = held.truth(i).stiffness
            if k >= 3:
                continue
            tot.setdefault("active", []).append(r.cost)
            q = np.array([held.probe(i, "quickstair", j).stiffness_mean for j in range(1, 5)])
            for n in range(1, 5):
                g = np.exp(np.log(q[:n]).mean())  # geometric mean of n quickstair grasps after the tap
                ok = g / np.sqrt(W) <= k <= g * np.sqrt(W)  # grip centred at g holds iff k within a factor sqrt(W)
                tot.setdefault(f"tap+{n}q geo", []).append(tapc + n * qc + (0 if ok else costs.c_fail))
    for name, v in tot.items():
        print(f"{name}: {len(v)} objects, {np.mean(v):.4f} per object")
    return {name: float(np.mean(v)) for name, v in tot.items()}


if __name__ == "__main__":
    main()
