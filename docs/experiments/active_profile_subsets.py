"""What the choice among profiles adds to ``active``'s look-ahead (a diagnostic; decides nothing).

Usage: python docs/experiments/active_profile_subsets.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule, reading-calibrated by O (shipped): ``active``
(the shipped look-ahead, with the hand-over) allowed only a subset of the profiles: each profile
alone, every pair and triple with ``quickstair``, and all four (the shipped planner); each with
its claim as it is (O) and mapped per profile (the tenth rule's P). A subset of two or more
profiles has its opening tuned on the fitting banks as the shipped planner's is. Over both
folds' 240 held-out objects: each subset's mean expected cost, and the paired difference of
every subset to all four. Validation only; no test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, paired

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProfileErrorModel, SuccessCalibration

SUBSETS = (
    ("table1",),
    ("stair",),
    ("quickstair",),
    ("tap",),
    ("quickstair", "table1"),
    ("quickstair", "stair"),
    ("quickstair", "tap"),
    ("quickstair", "stair", "tap"),
    ("quickstair", "table1", "tap"),
    ("quickstair", "table1", "stair"),
    ("table1", "stair", "quickstair", "tap"),
)


def _restricted(errors: ProfileErrorModel, names: tuple[str, ...]) -> ProfileErrorModel:
    rows = tuple(errors.log_var[errors.profiles.index(p)] for p in names)
    return ProfileErrorModel(names, errors.log_k, rows)


def main(out: str | None = None) -> dict:
    """Each subset's cost per fold and candidate, pooled; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {"O": {}, "P": {}}
    result: dict = {"folds": []}
    for f in (0, 1):
        _, fit, held, errors = cross_fit(val_log, dense, parts, f, True, None)
        success = SuccessCalibration.fit(fit, grip, sequences="alone")
        fold: dict = {}
        for name, cal in (("O", None), ("P", success)):
            fold[name] = {}
            for subset in SUBSETS:
                key = "+".join(subset)
                fit_s, held_s, err_s = fit.select(subset), held.select(subset), _restricted(errors, subset)
                opening = sa.tune_opening(fit_s, err_s, grip, costs, success=cal) if len(subset) > 1 else None
                planner = sa.active_planner(held_s, err_s, costs.c_probe, costs, grip, True, opening, success=cal)
                runs = sa._run(planner, held_s, grip, costs)
                cost = np.array([r.cost for r in runs])
                per[name].setdefault(key, []).append(cost)
                fold[name][key] = {
                    "opening": opening,
                    "cost": float(cost.mean()),
                    "failures": sum(r.outcome.failed for r in runs),
                    "hand_overs": sum(r.outcome.value == "abstain" for r in runs),
                    "grasps": float(np.mean([r.probes for r in runs])),
                }
                print(f"fold {f} {name} {key}: {fold[name][key]}", flush=True)
        result["folds"].append(fold)
    everything = "+".join(SUBSETS[-1])
    summary: dict = {}
    for name in per:
        all4 = np.concatenate(per[name][everything])
        summary[name] = {
            k: {"cost": float(np.concatenate(v).mean()), "minus_all_four": paired(np.concatenate(v), all4)}
            for k, v in per[name].items()
        }
    for name, rows in summary.items():
        for k, v in rows.items():
            d = v["minus_all_four"]
            print(f"{name} {k}: {v['cost']:.4f}  minus all four {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    result["summary"] = summary
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
