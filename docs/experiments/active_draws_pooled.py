"""The six ``iid_log`` draws taken together, with the hand-over (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/active_draws_pooled.py [OUT_JSON]

A report that decides nothing: every draw was read before (``iid_log`` to ``iid_log_d`` for
earlier choices, ``iid_log_e`` and ``iid_log_f`` for the seventh and ninth rules'
confirmations). On each draw, as
``grasp-belief active`` runs them (validation banks ``val_log`` and ``val_dense``; opening
tuned on them), the expected cost per object with the hand-over at c_probe of ``active`` and
of expected-cost with each single profile, with each reading calibration: O (shipped: each
variance bin keeps a share of the reported variance), N (the reported variance scaled either
way) and L (only widened). Over the 1,260 objects: each policy's mean, and ``active``'s paired
difference to each single profile (95 % bootstrap over objects, resampled within each draw).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProfileErrorModel
from decide.env import BANKS_DIR

DRAWS = ("iid_log", "iid_log_b", "iid_log_c", "iid_log_d", "iid_log_e", "iid_log_f")
MODELS = ("standard", "stair", "quickstair", "tap")
VAL_BANKS = tuple(f"{split}_{m}" for split in ("val_log", "val_dense") for m in MODELS)  # the four profiles' own
BOOT = 2000


CALIBRATIONS = {"O": (True, None), "N": (True, (1.0,)), "L": (False, None)}  # name: two_sided, exponents


def _costs(name: str, grip: GripConfig, costs: CostConfig) -> dict[str, list[np.ndarray]]:
    val = [BANKS_DIR / f"{n}.npz" for n in VAL_BANKS]
    out: dict[str, list[np.ndarray]] = {}
    for draw in DRAWS:
        two_sided, exponents = CALIBRATIONS[name]
        paths = [BANKS_DIR / f"{draw}_{m}.npz" for m in MODELS]
        test, fit, _ = sa.sources(paths, val, two_sided=two_sided, exponents=exponents)
        errors = ProfileErrorModel.fit(fit)
        opening = sa.tune_opening(fit, errors, grip, costs)
        planners = {"active": sa.active_planner(test, errors, costs.c_probe, costs, grip, True, opening)}
        for p in test.profiles:
            planners[f"expected-cost@{p}"] = sa.expected_cost_planner(test, p, costs.c_probe, costs, grip, True)
        for policy, planner in planners.items():
            out.setdefault(policy, []).append(np.array([r.cost for r in sa._run(planner, test, grip, costs)]))
        print(f"{draw} {name}: " + ", ".join(f"{n} {c[-1].mean():.4f}" for n, c in out.items()))
    return out


def _paired(a: list[np.ndarray], b: list[np.ndarray]) -> dict:
    """Mean of a - b over every object, 95 % bootstrap resampling objects within each draw."""
    d = [x - y for x, y in zip(a, b, strict=True)]
    rng = np.random.default_rng(0)
    boots = [np.concatenate([x[rng.integers(0, len(x), len(x))] for x in d]).mean() for _ in range(BOOT)]
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return {"value": float(np.concatenate(d).mean()), "lo": float(lo), "hi": float(hi)}


def main(out: str | None = None) -> dict:
    """Both calibrations on the five draws; print and return the pooled figures."""
    grip, costs = GripConfig(), CostConfig()
    result: dict = {"draws": list(DRAWS)}
    runs = {name: _costs(name, grip, costs) for name in CALIBRATIONS}
    for name, per in runs.items():
        result[name] = {
            "per_draw": {p: [float(c.mean()) for c in cs] for p, cs in per.items()},
            "mean_cost": {p: float(np.concatenate(cs).mean()) for p, cs in per.items()},
            "active_minus": {p: _paired(per["active"], cs) for p, cs in per.items() if p != "active"},
        }
        print(name, {p: round(v, 4) for p, v in result[name]["mean_cost"].items()})
        for p, d in result[name]["active_minus"].items():
            print(f"   active minus {p}: {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    for a, b in (("O", "N"), ("N", "L"), ("O", "L")):
        result[f"active_{a}_minus_{b}"] = _paired(runs[a]["active"], runs[b]["active"])
        print(f"active {a} minus {b}:", result[f"active_{a}_minus_{b}"])
    if out:
        Path(out).write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
