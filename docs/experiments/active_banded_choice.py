"""The second rule of 2026-12-22-active-soft-classes.md: a correlation matrix per band of k (F, G).

Usage: python docs/experiments/active_banded_choice.py [OUT_JSON]

F: ``active``'s preposterior uses the correlation matrix of the validation objects in the band
of true k (edges BAND_EDGES) that holds the current fused mean; the fusion keeps the whole
grid's. G: the fusion also uses a band's matrix, the band of the mean fused with the whole
grid's. Both fitted on ``val_log`` (as the shipped A), run with the hand-over on all of
``val_dense``, paired with A. No test split is read.
"""

from __future__ import annotations

import bisect
import json
import sys
from pathlib import Path

import numpy as np
from active_dense_choice import load, paired

import decide.active as active_module
from decide import (
    ActivePlanner,
    CostConfig,
    GripConfig,
    ProfileErrorModel,
    estimate_profile_correlation,
    fuse_profiles,
)
from decide.profile_sources import bank_profile
from scenarios.active import _run, active_planner, expected_cost_planner, profile_banks

BAND_EDGES = (5.0, 30.0, 110.0)  # N/m: the profile screen's bands (docs/profiles.md)


def banded(banks: dict) -> list:
    """One correlation matrix per band of true k, estimated on that band's objects."""
    k = next(iter(banks.values())).stiffness
    bands = np.array([bisect.bisect_right(BAND_EDGES, v) for v in k])
    return [
        estimate_profile_correlation({bank_profile(b): b.objects(np.flatnonzero(bands == i)) for b in banks.values()})
        for i in range(len(BAND_EDGES) + 1)
    ]


class BandedActive(ActivePlanner):
    """``active`` whose preposterior takes the correlation matrix of the band of the belief's mean."""

    def __init__(self, *args, bands: list, **kwargs) -> None:
        self._bands = None  # the first choice, worked out while building, has no grasps: the whole grid's C
        super().__init__(*args, **kwargs)
        self._bands = [np.array(c.subset(self.correlation.profiles).matrix) for c in bands]
        self._whole = self._c

    def preposterior(self, belief, grasps, profile):
        """As ``active``'s, with the band's correlation matrix once a grasp is made."""
        if self._bands is None or not grasps:
            return super().preposterior(belief, grasps, profile)
        self._c = self._bands[bisect.bisect_right(BAND_EDGES, belief.stiffness_mean)]
        try:
            return super().preposterior(belief, grasps, profile)
        finally:
            self._c = self._whole


def banded_fusion(bands: list):
    """``fuse_profiles`` that refuses with the band's matrix of the whole grid's fused mean."""

    def fuse(grasps, prior=None, *, correlation):
        first = fuse_profiles(grasps, prior, correlation=correlation)
        c = bands[bisect.bisect_right(BAND_EDGES, first.stiffness_mean)]
        return fuse_profiles(grasps, prior, correlation=c.subset(correlation.profiles))

    return fuse


def main(out: str | None = None) -> dict:
    """Run A, F and G on val_dense; print and return the figures."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    fit = profile_banks(list(val_log.values()))
    held = profile_banks(list(dense.values()), val=fit)
    errors = ProfileErrorModel.fit(fit)
    bands = banded(val_log)
    result = {"band_edges": BAND_EDGES, "band_correlations": [c.to_dict() for c in bands]}
    for i, c in enumerate(bands):
        print("band", i, np.round(np.array(c.matrix), 3).tolist())

    def make(kind: str):
        base = active_planner(held, errors, costs.c_probe, costs, grip, True, horizon=1)
        if kind == "A":
            return base
        return BandedActive(
            errors,
            base.correlation,
            base.prior,
            base.costs,
            grip,
            durations={p: held.duration(p) for p in held.profiles},
            max_probes=held.max_probes,
            abstain=True,
            bands=bands,
        )

    costs_by: dict[str, np.ndarray] = {}
    k = np.array([held.truth(i).stiffness for i in range(held.n_objects)])
    for kind in ("A", "F", "G"):
        original = active_module.fuse_profiles
        if kind == "G":
            active_module.fuse_profiles = banded_fusion(bands)
        try:
            # before any grasp F and G are A: its own choice (the opening A tuned on val_log)
            res = _run(make(kind), held, grip, costs)
        finally:
            active_module.fuse_profiles = original
        c = np.array([r.cost for r in res])
        failed = np.array([r.outcome.failed for r in res])
        soft = k < 2.0
        costs_by[kind] = c
        result[kind] = {
            "cost": float(c.mean()),
            "failure": float(failed.mean()),
            "failures_below_2": int(failed[soft].sum()),
            "mean_probes": float(np.mean([r.probes for r in res])),
            "openings": sorted({r.profiles[0] for r in res}),
        }
        print(kind, result[kind])
    for p in held.profiles:
        res = _run(expected_cost_planner(held, p, costs.c_probe, costs, grip, True), held, grip, costs)
        costs_by[f"expected-cost@{p}"] = np.array([r.cost for r in res])
    for kind in ("F", "G"):
        result[kind]["minus_A"] = paired(costs_by[kind], costs_by["A"])
        result[kind]["minus_stair"] = paired(costs_by[kind], costs_by["expected-cost@stair"])
        print(kind, "minus A", result[kind]["minus_A"], "minus stair", result[kind]["minus_stair"])
    tol = costs.c_fail / held.n_objects
    winners = [x for x in ("F", "G") if result[x]["cost"] < result["A"]["cost"] - tol]
    result["chosen"] = min(winners, key=lambda x: result[x]["cost"]) if winners else "A"
    print("chosen", result["chosen"])
    if out:
        Path(out).write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
