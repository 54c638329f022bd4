"""The rule of 2026-12-25-ease-off-probe.md: does ``easeoff`` join ``active``'s profiles?

Usage: python docs/experiments/active_easeoff_choice.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule of 2026-12-22-active-soft-classes.md
(fitting on ``val_log`` and the other fold), reading-calibrated by O (shipped), with the
hand-over: ``active`` (the shipped look-ahead, its opening tuned on the fitting banks) over the
four shipped profiles (``four``) against the same planner over the four and ``easeoff``
(``five``). Over both folds' 240 held-out objects: ``active``'s expected cost per object (paired
five minus four); reported beside it, deciding nothing: each profile's ``lookahead@p`` and
expected-cost planners, how often ``five`` grasps with ``easeoff``, and the per-grasp relative
error of every profile's calibrated beliefs per band of k on the held-out objects. The rule: five replaces four if
``active`` costs less by more than c_fail / 240. Validation only; no test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, paired, rule_summary
from active_profile_subsets import _restricted

import scenarios.active as sa
from decide import CostConfig, GripConfig

FIVE = (*PROFILES, "easeoff")
BANDS = ((0.0, 5.0), (5.0, 20.0), (20.0, 60.0), (60.0, np.inf))  # N/m: the screen's bands


def _object_errors(held) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """True k per object, and per profile each object's mean relative error over its grasps."""
    k = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
    rel = {}
    for p in held.profiles:
        bank = held.bank(p)
        rel[p] = (np.abs(bank.mean - bank.stiffness[:, None]) / bank.stiffness[:, None]).mean(1)
    return k, rel


def _pooled_band_errors(k: np.ndarray, rel: dict[str, np.ndarray]) -> dict:
    """Per band over both folds' objects: each profile's mean relative error; easeoff minus quickstair, paired."""
    out = {}
    for lo, hi in BANDS:
        m = (k > lo) & (k <= hi)
        row: dict = {p: float(r[m].mean()) for p, r in rel.items()}
        row["objects"] = int(m.sum())
        row["easeoff_minus_quickstair"] = paired(rel["easeoff"][m], rel["quickstair"][m])
        out[f"{lo:g}-{hi:g}"] = row
    return out


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log", FIVE), load("val_dense", FIVE)
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {"four": {}, "five": {}}
    result: dict = {"folds": []}
    pooled_k: list[np.ndarray] = []
    pooled_rel: dict[str, list[np.ndarray]] = {}
    for f in (0, 1):
        _, fit5, held5, errors5 = cross_fit(val_log, dense, parts, f, True, None, profiles=FIVE)
        fold: dict = {
            "correlation": {
                f"{p}/{q}": held5.correlation.rho(p, q) for p in held5.profiles for q in held5.profiles if p <= q
            },
        }
        k, rel = _object_errors(held5)
        fold["relative_error"] = {
            p: {f"{lo:g}-{hi:g}": float(r[(k > lo) & (k <= hi)].mean()) for lo, hi in BANDS} for p, r in rel.items()
        }
        pooled_k.append(k)
        for p, r in rel.items():
            pooled_rel.setdefault(p, []).append(r)
        four = tuple(p for p in held5.profiles if p != "easeoff")
        for name, names in (("four", four), ("five", held5.profiles)):
            fit, held, errors = fit5.select(names), held5.select(names), _restricted(errors5, names)
            opening = sa.tune_opening(fit, errors, grip, costs)
            planners = {"active": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, opening)}
            if name == "five":  # the single profiles, each alone (every one of the four is in five)
                for p in names:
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
                    p: float(np.mean([sum(q == p for q in r.profiles) for r in act])) for p in names
                },
            }
            print(f"fold {f} {name}: {fold[name]}", flush=True)
        print(f"fold {f} relative error: {fold['relative_error']}")
        print(f"fold {f} correlation: {fold['correlation']}")
        result["folds"].append(fold)
    result["summary"] = rule_summary(per, "five", "four", costs.c_fail / 240)
    five = per["five"]
    result["summary"]["active_five_minus_single"] = {
        n: paired(np.concatenate(five["active"]), np.concatenate(c)) for n, c in five.items() if n != "active"
    }
    print("active (five) minus each single profile:", result["summary"]["active_five_minus_single"])
    result["summary"]["relative_error_by_band"] = _pooled_band_errors(
        np.concatenate(pooled_k), {p: np.concatenate(r) for p, r in pooled_rel.items()}
    )
    print("relative error by band (calibrated, both folds):", result["summary"]["relative_error_by_band"])
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
