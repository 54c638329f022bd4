"""The tenth rule of 2026-12-22-active-soft-classes.md: a success claim calibrated per profile.

Usage: python docs/experiments/active_claim_choice.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule (fitting on ``val_log`` and the other fold),
reading-calibrated by O (shipped), ``active`` (the shipped look-ahead) with the hand-over on
each held-out fold: O as shipped, against P, where ``active``'s success claim is mapped per
profile by ``decide.SuccessCalibration.fit`` on the fitting banks (its opening tuned with the
map). Over both folds' 240 objects: ``active``'s expected cost per object (paired P minus O);
each single profile's cost under O (expected-cost) and under P (``active`` allowed that one
profile, its claim mapped), and the held-out claims' Brier score before and after the map.
The rule: P replaces O if ``active`` costs less by more than c_fail / 240. Validation only; no
test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, rule_summary

import scenarios.active as sa
from decide import CostConfig, GripConfig, SuccessCalibration, fuse_profiles, grip_rule
from decide.outcome import Outcome, grip_outcome
from decide.success_calibration import leading_profile, profile_gains


def _brier(held, success: SuccessCalibration, grip: GripConfig) -> dict[str, dict[str, float]]:
    """Per profile, over every prefix of its grasps on ``held``: Brier score of the claim, raw and mapped."""
    out = {}
    for p in held.profiles:
        raw, mapped = [], []
        for i in range(held.n_objects):
            truth, grasps = held.truth(i), []
            for j in range(held.max_probes):
                grasps.append((p, held.probe(i, p, j)))
                choice = grip_rule(fuse_profiles(grasps, held.prior, correlation=held.correlation), grip)
                ok = float(grip_outcome(truth.stiffness, truth.shape, choice.depth_m, grip) == Outcome.SUCCESS)
                lead = leading_profile(profile_gains(grasps, held.prior)) or p
                raw.append((choice.p_success - ok) ** 2)
                mapped.append((success.rate(lead, choice.p_success) - ok) ** 2)
        out[p] = {"raw": float(np.mean(raw)), "mapped": float(np.mean(mapped))}
    return out


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold and candidate; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {"O": {}, "P": {}}
    result: dict = {"folds": []}
    for f in (0, 1):
        _, fit, held, errors = cross_fit(val_log, dense, parts, f, True, None)
        success = SuccessCalibration.fit(fit, grip, sequences="alone")
        fold: dict = {"success": success.to_dict(), "brier": _brier(held, success, grip)}
        for name, cal in (("O", None), ("P", success)):
            opening = sa.tune_opening(fit, errors, grip, costs, success=cal)
            planners = {
                "active": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening, success=cal)
            }
            for p in held.profiles:
                if cal is None:
                    planners[f"expected-cost@{p}"] = sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True)
                else:  # the look-ahead allowed this profile alone (lookahead@p)
                    planners[f"active@{p}"] = sa.active_planner(
                        held, errors, costs.c_probe, costs, grip, True, success=cal, profiles=[p]
                    )
            runs = {n: sa._run(pl, held, grip, costs) for n, pl in planners.items()}
            for n, rs in runs.items():
                per[name].setdefault(n, []).append(np.array([r.cost for r in rs]))
            stiffness = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
            soft = stiffness < 3.0
            act = runs["active"]
            fold[name] = {
                "opening": opening,
                "cost_with_abstain": {n: float(np.mean([r.cost for r in rs])) for n, rs in runs.items()},
                "active_below_3": {
                    "hand_overs": sum(r.outcome == Outcome.ABSTAIN for r, s in zip(act, soft, strict=True) if s),
                    "failures": sum(r.outcome.failed for r, s in zip(act, soft, strict=True) if s),
                },
                "active_above_3": {
                    "hand_overs": sum(r.outcome == Outcome.ABSTAIN for r, s in zip(act, soft, strict=True) if not s),
                    "failures": sum(r.outcome.failed for r, s in zip(act, soft, strict=True) if not s),
                },
                "active_grasps": float(np.mean([r.probes for r in act])),
            }
            print(f"fold {f} {name}: {fold[name]}")
        print(f"fold {f} brier: {fold['brier']}")
        result["folds"].append(fold)
    result["summary"] = rule_summary(per, "P", "O", costs.c_fail / 240)
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
