"""The rules of 2026-12-25-shape-calibration.md: S (per profile and shape), and SE (S, errors per shape), against O.

Usage: python docs/experiments/active_shape_calibration_choice.py [OUT_JSON]

On ``val_dense`` cross-fitted as in 2026-12-25-ease-off-probe.md (fitting on ``val_log`` and the
other fold), the five shipped profiles, with the hand-over: ``active`` (the shipped look-ahead,
its opening tuned on the fitting banks) with every grasp calibrated by O (shipped,
``decide.ReadingCalibration``), by S (``decide.ShapeReadingCalibration``), and by S with the
planner's error model per shape as well (SE, ``ProfileErrorModel.fit(by_shape=True)``). Over
both folds' 240 held-out objects: the expected cost per object, paired against O. The rules: S
(then SE) is chosen if its paired interval lies below zero. Reported beside it, deciding
nothing: each profile's ``lookahead@p`` and expected-cost planners, and the held-out mean log
error per profile, shape and band of k. Validation only; no test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import dump, folds, load, paired
from active_easeoff_choice import FIVE

import scenarios.active as sa
from decide import (
    SHAPES,
    CostConfig,
    GripConfig,
    ProbeBank,
    ProfileErrorModel,
    ReadingCalibration,
    ShapeReadingCalibration,
)
from decide.profile_sources import bank_profile

BANDS = ((0.0, 5.0), (5.0, 30.0), (30.0, np.inf))  # N/m: the log's table
CANDIDATES = {"O": ReadingCalibration, "S": ShapeReadingCalibration, "SE": ShapeReadingCalibration}
BY_SHAPE_ERRORS = {"SE"}  # candidates whose planner's error model is per shape as well (the second rule)


def cross_fit(val_log: dict, dense: dict, parts: list[np.ndarray], f: int, kind, by_shape: bool = False):
    """Fold ``f``: the calibration ``kind`` fitted on val_log and the other fold, the fitting and held-out sources."""
    raw = {bank_profile(val_log[p]): ProbeBank.concatenate([val_log[p], dense[p].objects(parts[1 - f])]) for p in FIVE}
    cal = kind.fit(raw, two_sided=True, exponents=None)
    fit = sa.profile_banks(list(raw.values()), calibration=cal)
    held = sa.profile_banks([dense[p].objects(parts[f]) for p in FIVE], val=fit, calibration=cal)
    return fit, held, ProfileErrorModel.fit(fit, by_shape=by_shape)


def log_errors(held) -> dict:
    """Per profile, shape and band: the held-out objects' mean of their grasps' mean log error."""
    out = {}
    for p in held.profiles:
        bank = held.bank(p)
        err = (np.log(np.maximum(bank.mean, 1e-3)) - np.log(bank.stiffness)[:, None]).mean(1)
        out[p] = {
            f"{lo:g}-{hi:g}": {
                shape: float(err[(bank.stiffness > lo) & (bank.stiffness <= hi) & (bank.shape == s)].mean())
                for s, shape in enumerate(SHAPES)
            }
            for lo, hi in BANDS
        }
    return out


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log", FIVE), load("val_dense", FIVE)
    parts = folds(dense[FIVE[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {c: {} for c in CANDIDATES}
    result: dict = {"folds": []}
    for f in (0, 1):
        fold: dict = {}
        for name, kind in CANDIDATES.items():
            fit, held, errors = cross_fit(val_log, dense, parts, f, kind, name in BY_SHAPE_ERRORS)
            opening = sa.tune_opening(fit, errors, grip, costs)
            planners = {"active": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening)}
            for p in held.profiles:
                planners[f"lookahead@{p}"] = sa.active_planner(
                    held, errors, costs.c_probe, costs, grip, True, profiles=[p]
                )
                planners[f"expected-cost@{p}"] = sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True)
            runs = {n: sa._run(pl, held, grip, costs) for n, pl in planners.items()}
            for n, rs in runs.items():
                per[name].setdefault(n, []).append(np.array([r.cost for r in rs]))
            act = runs["active"]
            fold[name] = {
                "opening": opening,
                "cost_with_abstain": {n: float(np.mean([r.cost for r in rs])) for n, rs in runs.items()},
                "active_failures": sum(r.outcome.failed for r in act),
                "active_hand_overs": sum(r.outcome.value == "abstain" for r in act),
                "active_grasps": float(np.mean([r.probes for r in act])),
                "active_grasps_by_profile": {
                    p: float(np.mean([sum(q == p for q in r.profiles) for r in act])) for p in held.profiles
                },
                "log_error": log_errors(held),
            }
            print(f"fold {f} {name}: { {k: v for k, v in fold[name].items() if k != 'log_error'} }", flush=True)
        result["folds"].append(fold)
    summary: dict = {name: {n: float(np.concatenate(c).mean()) for n, c in runs.items()} for name, runs in per.items()}
    summary["active_S_minus_O"] = paired(np.concatenate(per["S"]["active"]), np.concatenate(per["O"]["active"]))
    summary["chosen"] = bool(summary["active_S_minus_O"]["hi"] < 0.0)
    summary["active_SE_minus_O"] = paired(np.concatenate(per["SE"]["active"]), np.concatenate(per["O"]["active"]))
    summary["active_SE_minus_S"] = paired(np.concatenate(per["SE"]["active"]), np.concatenate(per["S"]["active"]))
    summary["SE_chosen"] = bool(summary["active_SE_minus_O"]["hi"] < 0.0)
    summary["single_S_minus_O"] = {
        n: paired(np.concatenate(per["S"][n]), np.concatenate(per["O"][n])) for n in per["S"] if n != "active"
    }
    summary["single_SE_minus_S"] = {
        n: paired(np.concatenate(per["SE"][n]), np.concatenate(per["S"][n])) for n in per["SE"] if n != "active"
    }
    for name in CANDIDATES:  # active against each single profile, under each calibration
        summary[f"active_minus_single_{name}"] = {
            n: paired(np.concatenate(per[name]["active"]), np.concatenate(per[name][n]))
            for n in per[name]
            if n != "active"
        }
    for k, v in summary.items():
        print(k, v)
    result["summary"] = summary
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
