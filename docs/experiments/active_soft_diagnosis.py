"""The validation diagnostics of 2026-12-22-active-soft-classes.md (shipped A, before any calibration).

Usage: python docs/experiments/active_soft_diagnosis.py

On ``val_log`` and ``val_dense`` (validation only): per band of true k and profile, the relative
bias, relative RMSE and mean z^2 of a grasp's mean; the non-centred share of a grasp's z^2 that
another grasp of the same object repeats (the mean product of two grasps' z at different poses
over the mean z^2) below and above 5 N/m; then ``active`` (fitted on ``val_log``) and
expected-cost with each profile on ``val_dense`` with the hand-over, failures and hand-overs per
band, and every failure of ``active`` below 3 N/m with its grasps.
"""

from __future__ import annotations

import numpy as np
from active_dense_choice import load

from decide import CostConfig, GripConfig, Outcome, ProfileErrorModel, fuse_profiles
from scenarios.active import _run, active_planner, expected_cost_planner, profile_banks

BANDS = ((0, 2), (2, 3), (3, 4), (4, 5), (5, 10), (10, 30), (30, 110), (110, 300))  # N/m


def main() -> None:
    """Print the diagnostics."""
    val_log, dense = load("val_log"), load("val_dense")
    for name, banks in (("val_log", val_log), ("val_dense", dense)):
        print(name, "- per band: relative bias b, relative RMSE r, mean z^2 z")
        for p, b in banks.items():
            k = b.stiffness
            rel = (b.mean - k[:, None]) / k[:, None]
            z2 = (b.mean - k[:, None]) ** 2 / b.var
            cells = []
            for lo, hi in BANDS:
                m = (k >= lo) & (k < hi)
                if m.any():
                    cells.append(
                        f"[{lo}-{hi}) b{rel[m].mean():+.2f} r{np.sqrt((rel[m] ** 2).mean()):.2f} z{z2[m].mean():.1f}"
                    )
            print(f"  {p:10s}", " | ".join(cells))
        for lo, hi in ((0, 5), (5, 300)):
            shares = {}
            for p, b in banks.items():
                m = (b.stiffness >= lo) & (b.stiffness < hi)
                z = (b.mean[m] - b.stiffness[m, None]) / np.sqrt(b.var[m])
                n = z.shape[1]
                pairs = (z.sum(1) ** 2 - (z**2).sum(1)) / (n * (n - 1))
                shares[p] = round(float(pairs.mean() / (z**2).mean()), 2)
            print(f"  repeated share of z^2, k in [{lo}, {hi}):", shares)

    grip, costs = GripConfig(), CostConfig()
    fit = profile_banks(list(val_log.values()))
    held = profile_banks(list(dense.values()), val=fit)
    errors = ProfileErrorModel.fit(fit)
    k = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
    runs = {
        "active": _run(active_planner(held, errors, costs.c_probe, costs, grip, True, horizon=1), held, grip, costs)
    }
    for p in held.profiles:
        runs[f"expected-cost@{p}"] = _run(
            expected_cost_planner(held, p, costs.c_probe, costs, grip, True), held, grip, costs
        )
    print("val_dense with the hand-over (fitted on val_log): failures / hand-overs / objects per band")
    for n, res in runs.items():
        failed = np.array([r.outcome.failed for r in res])
        handed = np.array([r.outcome is Outcome.ABSTAIN for r in res])
        cells = [
            f"[{lo}-{hi}) {failed[m].sum()}/{handed[m].sum()}/{m.sum()}"
            for lo, hi in ((0, 2), (2, 3), (3, 5), (5, 10), (10, 300))
            for m in [(k >= lo) & (k < hi)]
        ]
        print(f"  {n:24s} cost {np.mean([r.cost for r in res]):.4f}", " ".join(cells))
    stair = runs["expected-cost@stair"]
    print("active's failures below 3 N/m")
    for i, r in enumerate(runs["active"]):
        if k[i] < 3 and r.outcome.failed:
            grasps = [(p, held.probe(i, p, j)) for j, p in enumerate(r.profiles)]
            fused = fuse_profiles(grasps, held.prior, correlation=held.correlation)
            reads = [round(b.stiffness_mean, 2) for _, b in grasps]
            print(
                f"  k {k[i]:.2f} {held.truth(i).shape}: {r.outcome.name} after {r.profiles}, reads {reads},"
                f" fused {fused.stiffness_mean:.2f} +- {fused.std:.2f}; expected-cost@stair {stair[i].outcome.name}"
                f" after {stair[i].probes}"
            )


if __name__ == "__main__":
    main()
