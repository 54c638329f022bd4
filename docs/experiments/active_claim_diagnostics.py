"""Why the soft end costs what it does: three diagnostics on validation banks (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/active_claim_diagnostics.py

Decides nothing; validation only (``val_dense`` cross-fitted with O, as shipped, both folds).
Every prefix of five grasps of one profile (``quickstair``, ``stair``, Table 1, ``tap``) and of
a ``tap`` then four ``quickstair`` is fused as the loop fuses and gripped at the grip rule's
depth, then:

1. a robust fusion (a Student-t likelihood per grasp, nu = 3, 5, 10, by ten reweightings)
   against the Gaussian one, over prefixes of two to five grasps of ``quickstair``, the ``tap``
   then ``quickstair`` sequence, Table 1 and ``stair``: mean z^2 and realised success;
2. the same beliefs as log-normals of the same mean and variance, gripped at that belief's best
   depth, over prefixes of one to five grasps of the same sequences: realised success;
3. the grip rule's claim against the realised success, by bins of the claim, per profile.
"""

from __future__ import annotations

import math

import numpy as np
from active_dense_choice import PROFILES, cross_fit, folds, load
from scipy.special import ndtr

from decide import Belief, GripConfig, fuse_profiles, grip_rule
from decide.outcome import Outcome, grip_outcome

SEQUENCES = {
    "quickstair": ["quickstair"] * 5,
    "tap then quickstair": ["tap"] + ["quickstair"] * 4,
    "table1": ["table1"] * 5,
    "stair": ["stair"] * 5,
}
NUS = (3.0, 5.0, 10.0)
CLAIM_EDGES = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0001)


def robust_fusion(grasps, prior, corr, nu: float, iters: int = 10) -> Belief:
    """Student-t likelihoods (the calibrated variance as the t's): residual weights (nu + 1) / (nu + r^2)."""
    scale = (nu - 2.0) / nu  # a unit-variance t's squared scale
    base = [(p, Belief(b.stiffness_mean, b.stiffness_var * scale, b.shape_probs, b.shift)) for p, b in grasps]
    weights = np.ones(len(grasps))
    for _ in range(iters):
        current = [
            (p, Belief(b.stiffness_mean, b.stiffness_var / w, b.shape_probs, b.shift))
            for (p, b), w in zip(base, weights, strict=True)
        ]
        fused = fuse_profiles(current, prior, correlation=corr)
        r2 = np.array(
            [(b.stiffness_mean - fused.stiffness_mean) ** 2 / (b.stiffness_var * (1 - corr.rho(p, p))) for p, b in base]
        )
        weights = (nu + 1.0) / (nu + r2)
    return fused


def lognormal_depth(belief: Belief, grip: GripConfig) -> float:
    """The depth of highest success under a log-normal of the belief's mean and variance (a grid in log depth)."""
    mu, var = belief.stiffness_mean, belief.stiffness_var
    s2 = math.log1p(var / mu**2)
    s, loc = math.sqrt(s2), math.log(mu) - s2 / 2
    centres = [loc - math.log(grip.window) / 2 - math.log(f) for f in grip.f_hold_n]
    t = np.linspace(min(centres) - 1, max(centres) + 1, 801)  # log(1 / depth)
    success = np.zeros_like(t)
    for p, f in zip(belief.shape_probs, grip.f_hold_n, strict=True):
        lo = np.log(f) + t
        success += p * (ndtr((lo + math.log(grip.window) - loc) / s) - ndtr((lo - loc) / s))
    return math.exp(-t[int(success.argmax())])


def main() -> dict:
    """Print the three diagnostics; return their raw rows."""
    grip = GripConfig()
    val_log, dense = load("val_log"), load("val_dense")
    parts = folds(dense[PROFILES[0]])
    robust: dict = {}
    lognormal: dict = {}
    claims: dict = {}
    for f in (0, 1):
        _, _, held, _ = cross_fit(val_log, dense, parts, f, True, None)
        for i in range(held.n_objects):
            truth = held.truth(i)
            band = "below 3 N/m" if truth.stiffness < 3 else "all"
            for name, seq in (*SEQUENCES.items(), ("tap", ["tap"] * 5)):
                grasps = []
                for j, p in enumerate(seq):
                    grasps.append((p, held.probe(i, p, j)))
                    fused = fuse_profiles(grasps, held.prior, correlation=held.correlation)
                    choice = grip_rule(fused, grip)
                    held_ok = grip_outcome(truth.stiffness, truth.shape, choice.depth_m, grip) == Outcome.SUCCESS
                    claims.setdefault(name, []).append((choice.p_success, held_ok))
                    if name == "tap":
                        continue
                    log_ok = grip_outcome(truth.stiffness, truth.shape, lognormal_depth(fused, grip), grip)
                    for key in {band, "all"}:
                        lognormal.setdefault(key, []).append((held_ok, log_ok == Outcome.SUCCESS))
                    if name == "stair" and j == 0 and band != "all":
                        lognormal.setdefault("stair's first grasp, below 3 N/m", []).append(
                            (held_ok, log_ok == Outcome.SUCCESS)
                        )
                    if j == 0:
                        continue
                    for nu in (None, *NUS):
                        b = fused if nu is None else robust_fusion(grasps, held.prior, held.correlation, nu)
                        ok = grip_outcome(truth.stiffness, truth.shape, grip_rule(b, grip).depth_m, grip)
                        z2 = (b.stiffness_mean - truth.stiffness) ** 2 / b.stiffness_var
                        for key in {band, "all"}:
                            robust.setdefault((key, nu), []).append((z2, ok == Outcome.SUCCESS))
    print("1. robust fusion (prefixes of 2-5 grasps): mean z^2, realised success")
    for (key, nu), rows in sorted(robust.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0.0)):
        a = np.array(rows, dtype=float)
        print(
            f"   {key:12s} nu {'Gaussian' if nu is None else nu:>8}:"
            f" z^2 {a[:, 0].mean():.2f}, success {a[:, 1].mean():.3f}"
        )
    print("2. log-normal belief (prefixes of 1-5 grasps): realised success, Gaussian -> log-normal")
    for key, rows in lognormal.items():
        a = np.array(rows, dtype=float)
        print(f"   {key}: {a[:, 0].mean():.3f} -> {a[:, 1].mean():.3f} ({len(a)} prefixes)")
    print("3. the claim against the realised success, by bins of the claim")
    edges = np.array(CLAIM_EDGES)
    for name, rows in claims.items():
        a = np.array(rows, dtype=float)
        which = np.searchsorted(edges, a[:, 0], side="right") - 1
        cells = [
            f"[{edges[b]:.2f}, {min(edges[b + 1], 1):.2f}) {int((which == b).sum())}: {a[which == b, 1].mean():.2f}"
            for b in range(len(edges) - 1)
            if (which == b).any()
        ]
        print(f"   {name}: " + "; ".join(cells))
    return {"robust": robust, "lognormal": lognormal, "claims": claims}


if __name__ == "__main__":
    main()
