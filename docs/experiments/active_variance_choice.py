"""The seventh rule of 2026-12-22-active-soft-classes.md: a reading calibration that may narrow.

Usage: python docs/experiments/active_variance_choice.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule, with the fitting L (shipped until this rule: ``val_log`` and
the other fold, reading-calibrated, the variance step floored at 1) and with N (the same, the
variance step two-sided): the whole comparison (``scenarios.active.compare_active``, the shipped
look-ahead) on each held-out fold. Per candidate, over both folds' 240 objects: ``active``'s
expected cost with the hand-over (per object, paired N minus L), each single profile's
expected-cost policy with the hand-over, ``active``'s failure at the best single profile's
point, and where the cost is (objects below and above 3 N/m: hand-overs, failures). The rule: N
replaces L if ``active`` costs less by more than c_fail / 240. Validation only; no test split
is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, paired

import scenarios.active as sa
from decide import CostConfig, GripConfig

CANDIDATES = {"L": False, "N": True}  # name: two_sided
SOFT = 3.0  # N/m: where quickstair alone spends most of its validation cost
N_BOOT = 200


def _where(results, stiffness: np.ndarray) -> dict:
    soft = stiffness < SOFT
    out = {}
    for name, m in (("below", soft), ("above", ~soft)):
        rs = [r for r, s in zip(results, m, strict=True) if s]
        out[name] = {
            "objects": len(rs),
            "cost_share": float(sum(r.cost for r in rs) / len(results)),
            "hand_overs": sum(r.outcome.value == "abstain" for r in rs),
            "failures": sum(r.outcome.failed for r in rs),
            "grasps": float(np.mean([r.probes for r in rs])),
        }
    return out


def main(out: str | None = None) -> dict:
    """Run the rule's comparison per fold and candidate; print and return it."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    per: dict[str, dict[str, list[np.ndarray]]] = {c: {} for c in CANDIDATES}
    result: dict = {"candidates": CANDIDATES, "folds": []}
    for f in (0, 1):
        fold: dict = {}
        for name, two_sided in CANDIDATES.items():
            cal, fit, held, errors = cross_fit(val_log, dense, parts, f, two_sided)
            res = sa.compare_active(held, fit, grip=grip, costs=costs, n_boot=N_BOOT, calibration=cal)
            planner = sa.active_planner(held, errors, costs.c_probe, costs, grip, True, res["opening"])
            runs = {"active": sa._run(planner, held, grip, costs)}
            for p in held.profiles:
                single = sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True)
                runs[f"expected-cost@{p}"] = sa._run(single, held, grip, costs)
            for policy, rs in runs.items():
                per[name].setdefault(policy, []).append(np.array([r.cost for r in rs]))
            singles = {p: float(np.mean([r.cost for r in runs[f"expected-cost@{p}"]])) for p in held.profiles}
            best = min(singles, key=singles.get)
            row = next(r for r in res["equal_cost"] if r["policy"].startswith(f"expected-cost@{best} "))
            stiffness = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
            fold[name] = {
                "opening": res["opening"],
                "active_cost_with_abstain": float(np.mean([r.cost for r in runs["active"]])),
                "single_cost_with_abstain": singles,
                "best_single": best,
                "at_best_single": row,
                "where": {policy: _where(rs, stiffness) for policy, rs in runs.items()},
            }
            gap = row["active_minus_policy"]["failure"] if row["active"] is not None else None
            print(
                f"fold {f} {name}: opening {res['opening']}; active {fold[name]['active_cost_with_abstain']:.4f};"
                f" singles {', '.join(f'{p} {c:.4f}' for p, c in singles.items())};"
                f" at expected-cost@{best}'s point {'n/a' if gap is None else f'{100 * gap:+.1f} pp'}"
            )
            for policy in ("active", "expected-cost@quickstair"):
                w = fold[name]["where"][policy]
                print(f"   {policy}: {w}")
        result["folds"].append(fold)
    summary: dict = {}
    for name in CANDIDATES:
        both = {policy: np.concatenate(cs) for policy, cs in per[name].items()}
        summary[name] = {policy: float(c.mean()) for policy, c in both.items()}
    a_l, a_n = (np.concatenate(per[c]["active"]) for c in ("L", "N"))
    summary["active_N_minus_L"] = paired(a_n, a_l)
    for name in CANDIDATES:
        both = {policy: np.concatenate(cs) for policy, cs in per[name].items()}
        best = min((p for p in both if p != "active"), key=lambda p: both[p].mean())
        summary[f"{name}_active_minus_best_single"] = {"policy": best, **paired(both["active"], both[best])}
    tol = costs.c_fail / 240
    summary["chosen"] = bool(summary["active_N_minus_L"]["value"] < -tol)
    for k, v in summary.items():
        print(k, v)
    result["summary"] = summary
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
