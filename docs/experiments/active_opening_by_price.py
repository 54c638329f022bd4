"""The exploration at the end of 2026-12-22-active-soft-classes.md: ``active``'s opening tuned per decision price.

Usage: python docs/experiments/active_opening_by_price.py [OUT_JSON]

On ``val_dense`` cross-fitted as in the first rule, with the fitting L (shipped when it ran: ``val_log`` and
the other fold, reading-calibrated): ``active``'s curve with the opening tuned once at c_probe
(as shipped) and with the opening tuned at each price of the curve, both read at each single
profile's operating points on the held-out fold (``scenarios.active.equal_cost``). Validation
only; no test split is read.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from active_dense_choice import PROFILES, cross_fit, folds, load

from decide import BankSource, CostConfig, GripConfig
from scenarios.active import (
    ACTIVE_PROBE_PRICES,
    _curve,
    _run,
    active_planner,
    curves,
    equal_cost,
    threshold_planner,
    tune_opening,
)
from scenarios.closed_loop import tune_threshold


def main(out: str | None = None) -> dict:
    """Both curves per fold; print and return the equal-cost readings."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    result: dict = {"prices": list(ACTIVE_PROBE_PRICES), "folds": []}
    for f in (0, 1):
        cal, fit, held, errors = cross_fit(val_log, dense, parts, f)
        shipped = tune_opening(fit, errors, grip, costs, horizon=1)
        test_curves = curves(held, errors, grip, costs, shipped, horizon=1)
        openings = []
        runs = []
        for c in ACTIVE_PROBE_PRICES:
            priced = CostConfig(c_probe=c, c_fail=costs.c_fail, c_abstain=costs.c_abstain)
            opening = tune_opening(fit, errors, grip, priced, horizon=1)
            openings.append(opening)
            runs.append(
                _run(active_planner(held, errors, c, costs, grip, False, opening, horizon=1), held, grip, costs)
            )
        by_price = _curve("active", ACTIVE_PROBE_PRICES, runs, held, costs)
        points = {}
        for p in held.profiles:
            min_success, max_probes = tune_threshold(
                BankSource(fit.bank(p), rho=fit.correlation.rho(p, p)), grip, costs, "cost"
            )
            r = [_run(threshold_planner(held, p, min_success, max_probes, grip), held, grip, costs)]
            test_curves[f"threshold@{p} (tuned)"] = _curve(f"threshold@{p}", [min_success], r, held, costs)
            points[f"threshold@{p}"] = (f"threshold@{p} (tuned)", 0)
            ec = test_curves[f"expected-cost@{p}"]
            points[f"expected-cost@{p}"] = (f"expected-cost@{p}", list(ec.settings).index(costs.c_probe))
        fold = {"shipped_opening": shipped, "openings_by_price": openings, "rows": {}}
        for label, variant in (("shipped", test_curves["active"]), ("by price", by_price)):
            rows = equal_cost({**test_curves, "active": variant}, points, 200)
            fold["rows"][label] = rows
            x, fail, _ = variant.point()
            curve = sorted((round(float(c), 2), round(100 * float(v), 1)) for c, v in zip(x, fail, strict=True))
            print(f"fold {f} {label:8s} curve", curve)
            for row in rows:
                a = row.get("active_minus_policy")
                if a is None:
                    read = "out of reach"
                else:
                    lo, hi = (100 * v for v in a["failure_interval"])
                    read = f"{100 * a['failure']:+.1f} pp [{lo:+.1f}, {hi:+.1f}]"
                print(
                    f"   {row['policy']:26s} cost {row['mean_cost']:.2f} fail {100 * row['failure']:4.1f} % -> {read}"
                )
        print(f"fold {f} openings by price:", openings)
        result["folds"].append(fold)
    if out:
        Path(out).write_text(json.dumps(result, indent=1, default=float) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
