"""The eleventh rule of 2026-12-22-active-soft-classes.md: the claim map fitted on every belief its profile leads.

Usage: python docs/experiments/active_claim_pairs_choice.py [OUT_JSON]

As the tenth rule's comparison (``active_claim_choice.py``: ``val_dense`` cross-fitted, reading
calibration O, ``active`` with the look-ahead and the hand-over on each held-out fold), O
against P2, where ``active``'s claim is mapped by ``decide.SuccessCalibration.fit(sequences=
"pairs")`` on the fitting banks: each profile's map fitted on the prefixes of every sequence p,
q, q, q, q of two profiles that it leads. Over both folds' 240 objects: ``active``'s expected
cost (paired P2 minus O) and by band of true k, and ``lookahead@p`` under both beside
expected-cost under O. The rule: P2 replaces O if ``active`` costs less
by more than c_fail / 240. Validation only; no test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, rule_summary

import scenarios.active as sa
from decide import CostConfig, GripConfig, SuccessCalibration
from decide.outcome import Outcome


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold and candidate; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {"O": {}, "P2": {}}
    result: dict = {"folds": []}
    for f in (0, 1):
        _, fit, held, errors = cross_fit(val_log, dense, parts, f, True, None)
        success = SuccessCalibration.fit(fit, grip, sequences="pairs")
        fold: dict = {"success": success.to_dict()}
        stiffness = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
        for name, cal in (("O", None), ("P2", success)):
            opening = sa.tune_opening(fit, errors, grip, costs, success=cal)
            planners = {
                "active": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening, success=cal)
            }
            for p in held.profiles:
                if cal is None:
                    planners[f"expected-cost@{p}"] = sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True)
                planners[f"lookahead@{p}"] = sa.active_planner(
                    held, errors, costs.c_probe, costs, grip, True, success=cal, profiles=[p]
                )
            runs = {n: sa._run(pl, held, grip, costs) for n, pl in planners.items()}
            for n, rs in runs.items():
                per[name].setdefault(n, []).append(np.array([r.cost for r in rs]))
            act = runs["active"]
            bands = {
                "below 3": stiffness < 3.0,
                "3 to 10": (stiffness >= 3.0) & (stiffness < 10.0),
                "10 up": stiffness >= 10.0,
            }
            fold[name] = {
                "opening": opening,
                "cost_with_abstain": {n: float(np.mean([r.cost for r in rs])) for n, rs in runs.items()},
                "active_by_band": {
                    b: {
                        "objects": int(m.sum()),
                        "cost": float(np.mean([r.cost for r, s in zip(act, m, strict=True) if s])),
                        "failures": sum(r.outcome.failed for r, s in zip(act, m, strict=True) if s),
                        "hand_overs": sum(r.outcome == Outcome.ABSTAIN for r, s in zip(act, m, strict=True) if s),
                    }
                    for b, m in bands.items()
                },
                "active_grasps": float(np.mean([r.probes for r in act])),
            }
            print(f"fold {f} {name}: {fold[name]}", flush=True)
        result["folds"].append(fold)
    result["summary"] = rule_summary(per, "P2", "O", costs.c_fail / 240)
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
