"""``active`` with ``easeoff`` against ``active`` without it, on the test splits (a report; decides nothing).

Usage: python docs/experiments/active_easeoff_draws.py [OUT_JSON] [SPLIT,SPLIT,...]

(2026-12-25-ease-off-probe.md; by default ``iid_log_g``, the confirmation, then ``iid`` and the
six earlier draws.) On each split, as ``grasp-belief active`` runs it (validation banks
``val_log`` and ``val_dense`` of the same profiles, reading calibration O, opening tuned on
them), the expected cost per object with the hand-over at c_probe of ``active`` over the five
profiles ("five"), over the four shipped before ("four", with the four's own validation banks),
and of ``lookahead@p`` for ``quickstair`` and ``easeoff``. Per split and over the seven draws'
1,470 objects: each policy's mean cost, and five's paired difference to each (95 % bootstrap
over objects, resampled within each draw).
"""

from __future__ import annotations

import sys

import numpy as np
from active_dense_choice import dump
from active_draws_pooled import MODELS, _paired

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProfileErrorModel
from decide.env import BANKS_DIR

DRAWS = ("iid_log_g", "iid_log", "iid_log_b", "iid_log_c", "iid_log_d", "iid_log_e", "iid_log_f")
SPLITS = (DRAWS[0], "iid", *DRAWS[1:])
FIVE = (*MODELS, "easeoff")


def _val(models: tuple[str, ...]) -> list:
    return [BANKS_DIR / f"{split}_{m}.npz" for split in ("val_log", "val_dense") for m in models]


def _active(split: str, models: tuple[str, ...], grip: GripConfig, costs: CostConfig, alone: tuple[str, ...] = ()):
    """Per object of ``split``: the cost of ``active`` over ``models``' banks, and of ``lookahead@p`` for ``alone``."""
    test, fit, _ = sa.sources([BANKS_DIR / f"{split}_{m}.npz" for m in models], _val(models))
    errors = ProfileErrorModel.fit(fit)
    opening = sa.tune_opening(fit, errors, grip, costs)
    planners = {"active": sa.active_planner(test, errors, costs.c_probe, costs, grip, True, opening)}
    for p in alone:
        planners[f"lookahead@{p}"] = sa.active_planner(test, errors, costs.c_probe, costs, grip, True, profiles=[p])
    runs = {n: sa._run(pl, test, grip, costs) for n, pl in planners.items()}
    out = {n: np.array([r.cost for r in rs]) for n, rs in runs.items()}
    out["failed"] = np.array([r.outcome.failed for r in runs["active"]], dtype=float)
    out["handed_over"] = np.array([r.outcome.value == "abstain" for r in runs["active"]], dtype=float)
    return opening, out


def main(out: str | None = None, splits: str | None = None) -> dict:
    """Every split's costs, and the draws pooled; print and return them."""
    grip, costs = GripConfig(), CostConfig()
    names = tuple(splits.split(",")) if splits else SPLITS
    per: dict[str, dict[str, np.ndarray]] = {}
    result: dict = {"splits": {}}
    for split in names:
        open5, five = _active(split, FIVE, grip, costs, alone=("quickstair", "easeoff"))
        open4, four = _active(split, MODELS, grip, costs)
        per[split] = {
            "five": five["active"],
            "four": four["active"],
            "lookahead@quickstair": five["lookahead@quickstair"],
            "lookahead@easeoff": five["lookahead@easeoff"],
        }
        row: dict = {n: float(c.mean()) for n, c in per[split].items()}
        row["openings"] = {"five": open5, "four": open4}
        row["failures"] = {"five": int(five["failed"].sum()), "four": int(four["failed"].sum())}
        row["hand_overs"] = {"five": int(five["handed_over"].sum()), "four": int(four["handed_over"].sum())}
        row["five_minus"] = {n: _paired([per[split]["five"]], [c]) for n, c in per[split].items() if n != "five"}
        result["splits"][split] = row
        d = row["five_minus"]["four"]
        print(f"{split}: {row}\n  five minus four {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]", flush=True)
    draws = [s for s in names if s in DRAWS]
    if len(draws) > 1:
        result["draws_pooled"] = {
            "draws": draws,
            "mean_cost": {n: float(np.concatenate([per[s][n] for s in draws]).mean()) for n in per[draws[0]]},
            "five_minus": {
                n: _paired([per[s]["five"] for s in draws], [per[s][n] for s in draws])
                for n in per[draws[0]]
                if n != "five"
            },
        }
        for n, d in result["draws_pooled"]["five_minus"].items():
            print(f"{len(draws)} draws: five minus {n}: {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    dump(out, result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
