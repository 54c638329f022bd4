"""The ninth rule of 2026-12-22-active-soft-classes.md: how much of the estimator's own variance to keep.

Usage: python docs/experiments/active_exponent_choice.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule (fitting on ``val_log`` and the other fold),
``active`` (the shipped look-ahead) with the hand-over on each held-out fold, its grasps
calibrated by N (``decide.ReadingCalibration.fit(exponents=(1.0,))``, shipped when it ran: the
reported variance scaled by each bin's mean z^2) or by O (N's mean step; in each of its
variance bins the variance ``s * mean^(2 (1 - b)) * var^b`` with the b of lowest Gaussian NLL
among ``VAR_EXPONENTS`` and s that form's mean z^2). O ran first as a class of this script;
it is ``decide.ReadingCalibration.fit`` since, and gives the same variances to the bit. Over both folds' 240 objects:
``active``'s expected cost per object (paired O minus N), each single profile's, and the
held-out grasps' Gaussian NLL per profile. The rule: O replaces N if ``active`` costs less by
more than c_fail / 240. Validation only; no test split is read.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from active_dense_choice import PROFILES, dump, folds, load, paired

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProbeBank, ProfileErrorModel, ReadingCalibration
from decide.calibration import VAR_EXPONENTS
from decide.profile_sources import bank_profile


def _nll(bank: ProbeBank) -> float:
    z2 = (bank.mean - bank.stiffness[:, None]) ** 2 / bank.var
    return float(np.mean(0.5 * np.log(2 * math.pi * bank.var) + 0.5 * z2))


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold and candidate; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {"N": {}, "O": {}}
    result: dict = {"exponents": list(VAR_EXPONENTS), "folds": []}
    for f in (0, 1):
        raw = {
            bank_profile(val_log[p]): ProbeBank.concatenate([val_log[p], dense[p].objects(parts[1 - f])])
            for p in PROFILES
        }
        held_raw = [dense[p].objects(parts[f]) for p in PROFILES]
        fold: dict = {}
        candidates = (("N", ReadingCalibration.fit(raw, exponents=(1.0,))), ("O", ReadingCalibration.fit(raw)))
        for name, cal in candidates:
            fit = sa.profile_banks(list(raw.values()), calibration=cal)
            held = sa.profile_banks(held_raw, val=fit, calibration=cal)
            errors = ProfileErrorModel.fit(fit)
            opening = sa.tune_opening(fit, errors, grip, costs)
            planners = {"active": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening)}
            for p in held.profiles:
                planners[f"expected-cost@{p}"] = sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True)
            runs = {n: sa._run(pl, held, grip, costs) for n, pl in planners.items()}
            for n, rs in runs.items():
                per[name].setdefault(n, []).append(np.array([r.cost for r in rs]))
            stiffness = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
            soft = stiffness < 3.0
            act = runs["active"]
            fold[name] = {
                "opening": opening,
                "cost_with_abstain": {n: float(np.mean([r.cost for r in rs])) for n, rs in runs.items()},
                "nll": {p: _nll(held.bank(p)) for p in held.profiles},
                "active_below_3": {
                    "hand_overs": sum(r.outcome.value == "abstain" for r, s in zip(act, soft, strict=True) if s),
                    "failures": sum(r.outcome.failed for r, s in zip(act, soft, strict=True) if s),
                },
                "active_above_3_failures": sum(r.outcome.failed for r, s in zip(act, soft, strict=True) if not s),
            }
            if name == "O":
                fold[name]["calibration"] = cal.to_dict()
            print(f"fold {f} {name}: {fold[name]['cost_with_abstain']}")
            print(f"   nll {fold[name]['nll']}; below 3 N/m {fold[name]['active_below_3']}")
        result["folds"].append(fold)
    summary: dict = {}
    for name in per:
        summary[name] = {n: float(np.concatenate(c).mean()) for n, c in per[name].items()}
    summary["active_O_minus_N"] = paired(np.concatenate(per["O"]["active"]), np.concatenate(per["N"]["active"]))
    summary["chosen"] = bool(summary["active_O_minus_N"]["value"] < -costs.c_fail / 240)
    for k, v in summary.items():
        print(k, v)
    result["summary"] = summary
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
