"""Would the claim map serve the closed loop's planners? A diagnostic on validation banks (decides nothing).

Usage: python docs/experiments/claim_map_closed_loop.py

On ``val_log_world`` (the main job's validation bank: the shipped ``world`` estimator, Table 1's
probe, 240 objects, ten grasps each), cross-fitted in two folds of alternate objects: the claim
map (``decide.SuccessCalibration``, fitted on the other fold's prefixes of one to five grasps) and
the planners fitted there, with the hand-over, W = 2.25, c_probe 0.05, at most five grasps:
expected-cost (the closed loop's one-step planner), ``lookahead@table1`` (its look-ahead) and
``lookahead@table1`` acting on mapped claims. Per planner over the 240 held-out objects: the
mean expected cost, failures and hand-overs, and the paired differences. Validation only.
"""

from __future__ import annotations

import numpy as np
from active_dense_choice import paired

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProbeBank, ProfileErrorModel, SuccessCalibration
from decide.env import BANKS_DIR

GRASPS = 5


def main() -> dict:
    """Print and return each planner's pooled cost and the paired differences."""
    grip, costs = GripConfig(), CostConfig()
    raw = ProbeBank.load(BANKS_DIR / "val_log_world.npz")
    bank = ProbeBank(
        raw.stiffness,
        raw.shape,
        raw.mean[:, :GRASPS],
        raw.var[:, :GRASPS],
        raw.probs[:, :GRASPS],
        raw.seed[:, :GRASPS],
        raw.metadata | {"probes": GRASPS},
    )
    index = np.arange(bank.n_objects)
    parts = [index[index % 2 == f] for f in (0, 1)]
    per: dict[str, list[np.ndarray]] = {}
    counts: dict[str, list[int]] = {}
    for f in (0, 1):
        fit = sa.profile_banks([bank.objects(parts[1 - f])])
        held = sa.profile_banks([bank.objects(parts[f])], val=fit)
        errors = ProfileErrorModel.fit(fit)
        success = SuccessCalibration.fit(fit, grip)
        p = held.profiles[0]
        planners = {
            "expected-cost": sa.expected_cost_planner(held, p, costs.c_probe, costs, grip, True),
            "lookahead": sa.active_planner(held, errors, costs.c_probe, costs, grip, True, profiles=[p]),
            "lookahead, claims mapped": sa.active_planner(
                held, errors, costs.c_probe, costs, grip, True, success=success, profiles=[p]
            ),
        }
        for name, planner in planners.items():
            runs = sa._run(planner, held, grip, costs)
            per.setdefault(name, []).append(np.array([r.cost for r in runs]))
            c = counts.setdefault(name, [0, 0])
            c[0] += sum(r.outcome.failed for r in runs)
            c[1] += sum(r.outcome.value == "abstain" for r in runs)
    out = {name: float(np.concatenate(v).mean()) for name, v in per.items()}
    for name, v in out.items():
        print(f"{name}: {v:.4f} per object, {counts[name][0]} failures, {counts[name][1]} hand-overs")
    base = np.concatenate(per["expected-cost"])
    for name in ("lookahead", "lookahead, claims mapped"):
        d = paired(np.concatenate(per[name]), base)
        print(f"{name} minus expected-cost: {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
        out[f"{name} minus expected-cost"] = d
    d = paired(np.concatenate(per["lookahead, claims mapped"]), np.concatenate(per["lookahead"]))
    print(f"mapped minus lookahead: {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    return out


if __name__ == "__main__":
    main()
