"""Fuse three grasps of one object, then ask the grip rule and three planners what to do.

Uses only the public :mod:`decide` API (numpy and scipy; no torch, no MuJoCo). Run it from
anywhere::

    python examples/fuse_beliefs.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from decide import SHAPES, Abstain, Belief, Grip, Planner, fuse, grip_rule, make_planner

# So that the plug-in spec "examples.my_planner:MyPlanner" imports however this file is run.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

# The estimator's training prior, about the shipped one's (a BankSource's .prior holds it
# exactly): each grasp's belief contains it, so fuse divides it out of all but one.
PRIOR = Belief(100.0, 3350.0, (1 / 3, 1 / 3, 1 / 3))
# Correlation of the grasps' stiffness errors (the shipped banks estimate about 0.3).
RHO = 0.3
# Three grasps of one soft cylinder, as the estimator reports them (mean, std in N/m; shapes;
# shift score, about 1 or below on objects like its training data).
GRASPS = (
    Belief.from_std(42.0, 9.0, (0.70, 0.20, 0.10), shift=0.6),
    Belief.from_std(51.0, 8.0, (0.80, 0.15, 0.05), shift=0.5),
    Belief.from_std(47.0, 10.0, (0.60, 0.30, 0.10), shift=0.7),
)


def planners() -> dict[str, Planner]:
    """Two built-in planners, told the fusion's prior and rho where they model the next grasp, and the example one."""
    return {
        "threshold": make_planner("threshold", min_success=0.95),
        "expected-cost": make_planner("expected-cost", prior=PRIOR, rho=RHO),
        "MyPlanner": make_planner("examples.my_planner:MyPlanner", max_rel_std=0.15),
    }


def answer(action: object) -> str:
    """A planner's action in words."""
    if isinstance(action, Grip):
        return f"grip {action.depth_m * 1e3:.2f} mm"
    return "hand over" if isinstance(action, Abstain) else "grasp again"


def main() -> None:
    """Print the fused belief, the grip rule's choice and each planner's answer after 1, 2 and 3 grasps."""
    chosen = planners()
    for planner in chosen.values():
        planner.reset()  # a new object
    for n in range(1, len(GRASPS) + 1):
        fused = fuse(GRASPS[:n], PRIOR, rho=RHO)
        best = max(range(len(SHAPES)), key=lambda c: fused.shape_probs[c])
        grip = grip_rule(fused)
        print(
            f"after {n} grasp{'s' if n > 1 else ''}: k = {fused.stiffness_mean:.1f} +- {fused.std:.1f} N/m,"
            f" {SHAPES[best]} (p = {fused.shape_probs[best]:.2f}), shift {fused.shift:.2f};"
            f" grip rule: {grip.depth_m * 1e3:.2f} mm, success {grip.p_success:.3f}"
        )
        print("  " + ", ".join(f"{name}: {answer(p.decide(fused, n))}" for name, p in chosen.items()))


if __name__ == "__main__":
    main()
