"""The sixth rule of 2026-12-22-active-soft-classes.md: ``active`` looking further than one grasp.

Usage: python docs/experiments/active_lookahead.py [OUT_JSON] [WINDOW] [CALIBRATION]

(WINDOW: the grip window W, default 2.25, the rule's; 1.5 is a diagnostic run after it.
CALIBRATION: L, default, the one-sided reading calibration the sixth rule ran with; N, the
two-sided one, for the eighth rule.)

On ``val_dense`` cross-fitted as in the first rule, with the fitting L (shipped when it ran: ``val_log`` and
the other fold, reading-calibrated): the whole comparison (``scenarios.active.compare_active``)
on each held-out fold with the one-step ``active`` (h = 1, shipped) and with plans of up to h
grasps of one profile (``decide.ActivePlanner(horizon=h)``; M is h = 5, h = 2 a diagnostic).
Per fold: each variant's curve read at the best single-profile policy's point (by cost with the
hand-over), and its mean expected cost with the hand-over, paired with the one-step's. A
diagnostic: the planner restricted to one profile, at h = 1 and h = 5, read at the same point.
Validation only; no test split is read.
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import PROFILES, cross_fit, dump, folds, load, paired

import scenarios.active as sa
from decide import ActivePlanner, CostConfig, GripConfig

HORIZONS = (1, 2, 5)  # 1: shipped; 5: candidate M (max_probes); 2: a diagnostic
CANDIDATE = 5
N_BOOT = 200


def _restricted(held, errors, profile: str, price: float, costs: CostConfig, grip: GripConfig, abstain: bool, h: int):
    priced = CostConfig(c_probe=price, c_fail=costs.c_fail, c_abstain=costs.c_abstain)
    return ActivePlanner(
        errors,
        held.correlation,
        held.prior,
        priced,
        grip,
        profiles=(profile,),
        durations={p: held.duration(p) for p in held.profiles},
        max_probes=held.max_probes,
        abstain=abstain,
        horizon=h,
    )


def main(out: str | None = None, window: str = "2.25", calibration: str = "L") -> dict:
    """Run the rule's comparison per fold; print and return it."""
    if calibration not in ("L", "N"):
        raise ValueError(f"calibration must be L or N, got {calibration!r}")
    grip, costs = GripConfig(window=float(window)), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    result: dict = {"horizons": list(HORIZONS), "candidate": CANDIDATE, "folds": []}
    op_costs: dict[int, list[np.ndarray]] = {h: [] for h in HORIZONS}
    gaps: dict[int, list[float]] = {h: [] for h in HORIZONS}
    for f in (0, 1):
        cal, fit, held, errors = cross_fit(val_log, dense, parts, f, two_sided=calibration == "N")
        fold: dict = {"objects": held.n_objects, "variants": {}}
        best = None
        for h in HORIZONS:
            res = sa.compare_active(held, fit, grip=grip, costs=costs, n_boot=N_BOOT, calibration=cal, horizon=h)
            planner = sa.active_planner(held, errors, costs.c_probe, costs, grip, True, res["opening"], h)
            op_costs[h].append(np.array([r.cost for r in sa._run(planner, held, grip, costs)]))
            if best is None:
                singles = {
                    p: res["with_abstain"][f"expected-cost@{p}"]["expected_cost"]["value"] for p in held.profiles
                }
                best = min(singles, key=singles.get)
                fold["best_single"] = {"profile": best, "cost_with_abstain": singles[best], "all": singles}
            row = next(r for r in res["equal_cost"] if r["policy"].startswith(f"expected-cost@{best} "))
            gap = None if row["active"] is None else row["active_minus_policy"]["failure"]
            gaps[h].append(gap)
            fold["variants"][h] = {
                "opening": res["opening"],
                "curve_openings": res["curve_openings"],
                "curve": res["curves"]["active"],
                "with_abstain": res["with_abstain"]["active"],
                "at_best_single": row,
                "equal_cost": res["equal_cost"],
            }
            wa = res["with_abstain"]["active"]["expected_cost"]["value"]
            print(
                f"fold {f} h={h}: with hand-over {wa:.4f}; at expected-cost@{best} ({row['mean_cost']:.2f},"
                f" {100 * row['failure']:.1f} %): active minus it {'n/a' if gap is None else f'{100 * gap:+.1f} pp'}"
            )
        # Diagnostic: one profile only, one step and the candidate's horizon.
        row = fold["variants"][1]["at_best_single"]
        fold["restricted"] = {}
        for p in held.profiles:
            for h in (1, CANDIDATE):
                runs = [
                    sa._run(_restricted(held, errors, p, c, costs, grip, False, h), held, grip, costs)
                    for c in sa.ACTIVE_PROBE_PRICES
                ]
                curve = sa._curve(f"active@{p}", sa.ACTIVE_PROBE_PRICES, runs, held, costs)
                read = sa._read(curve, row["mean_cost"])
                ab = sa._run(_restricted(held, errors, p, costs.c_probe, costs, grip, True, h), held, grip, costs)
                cost = float(np.mean([r.cost for r in ab]))
                fold["restricted"][f"{p} h={h}"] = {
                    "failure_at_best_single_cost": None if read is None else read[0],
                    "cost_with_abstain": cost,
                }
                print(
                    f"   only {p:10s} h={h}: at that cost {'n/a' if read is None else f'{100 * read[0]:.1f} %'};"
                    f" with hand-over {cost:.4f}"
                )
        result["folds"].append(fold)
    summary = {}
    for h in HORIZONS:
        both = np.concatenate(op_costs[h])
        one = np.concatenate(op_costs[1])
        g = gaps[h]
        summary[h] = {
            "cost_with_abstain": float(both.mean()),
            "minus_one_step": paired(both, one),
            "gap_at_best_single": g,
            "gap_minus_one_step": None if None in g or None in gaps[1] else float(np.mean(g) - np.mean(gaps[1])),
        }
        print(
            f"h={h}: with hand-over {both.mean():.4f}, minus one-step {summary[h]['minus_one_step']};"
            f" gaps {g} -> minus one-step {summary[h]['gap_minus_one_step']}"
        )
    m = summary[CANDIDATE]
    tol = 1.0 / 240
    chosen = (
        m["gap_minus_one_step"] is not None
        and m["gap_minus_one_step"] < -tol
        and m["minus_one_step"]["value"] <= costs.c_fail * tol
    )
    summary["chosen"] = bool(chosen)
    print("M chosen by the rule:", chosen)
    if calibration == "N":  # the eighth rule: the sixth rule's measures with the roles swapped
        gap = m["gap_minus_one_step"]
        gap = None if gap is None else -gap  # one-step's mean gap minus M's
        dearer = -m["minus_one_step"]["value"]  # one-step's cost with the hand-over minus M's
        summary["one_step_minus_m"] = {"gap": gap, "cost_with_abstain": dearer}
        summary["one_step_replaces_m"] = bool(
            gap is not None
            and ((gap < -tol and dearer <= costs.c_fail * tol) or (dearer < -costs.c_fail * tol and gap <= tol))
        )
        print("one-step minus M:", summary["one_step_minus_m"], "-> replaces M:", summary["one_step_replaces_m"])
    result["summary"] = summary
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
