r"""A user's planner: grip once the fused belief is tight enough, re-probe until then, hand unfamiliar objects over.

Written only against the public :mod:`decide` API. It satisfies :class:`decide.Planner`
(``reset()`` and ``decide(belief, probes_used)``), so it runs wherever a built-in planner does::

    from decide import make_planner
    planner = make_planner("examples.my_planner:MyPlanner", max_rel_std=0.2)

or on the command line, from the repository root, beside single-shot (``--policy-arg`` sets a
constructor argument, its value as JSON)::

    grasp-belief closed-loop --policies single-shot,examples.my_planner:MyPlanner \
        --policy-arg examples.my_planner:MyPlanner.max_rel_std=0.2
"""

from __future__ import annotations

import math

from decide import (
    DEFAULT_MAX_PROBES,
    DEFAULT_WINDOW,
    TYPICAL_SHIFT,
    Abstain,
    Belief,
    Grip,
    GripConfig,
    Reprobe,
    grip_rule,
)


class MyPlanner:
    """Abstain above a shift score; otherwise re-probe until the stiffness spread is under a bound, then grip.

    The spread is the fused belief's standard deviation relative to its mean: the grip
    succeeds when the stiffness lies in a window whose ends have a fixed ratio, so a relative
    bound asks the same of soft and stiff objects.

    Args:
        max_rel_std: Grip once ``std / |mean|`` of the fused stiffness is at most this (> 0).
        max_shift: Hand the object over when the fused shift score exceeds this (>= 0); a
            belief without a score is taken as familiar. Default: twice the score typical of
            the estimator's training data.
        max_probes: Grip at this many probes whatever the spread (>= 1).
        window: Crush-to-hold force ratio W the grip depth is chosen for (> 1); the closed
            loop's ``--window`` is not passed to a plug-in, so give it here if it differs.
    """

    def __init__(
        self,
        max_rel_std: float = 0.1,
        max_shift: float = 2.0 * TYPICAL_SHIFT,
        max_probes: int = DEFAULT_MAX_PROBES,
        window: float = DEFAULT_WINDOW,
    ) -> None:
        if not (isinstance(max_rel_std, int | float) and 0.0 < max_rel_std < math.inf):
            raise ValueError(f"max_rel_std must be a finite number > 0, got {max_rel_std!r}")
        if not (isinstance(max_shift, int | float) and 0.0 <= max_shift < math.inf):
            raise ValueError(f"max_shift must be a finite shift score >= 0, got {max_shift!r}")
        if isinstance(max_probes, bool) or not isinstance(max_probes, int) or max_probes < 1:
            raise ValueError(f"max_probes must be an integer >= 1, got {max_probes!r}")
        self.max_rel_std = float(max_rel_std)
        self.max_shift = float(max_shift)
        self.max_probes = max_probes
        self.grip = GripConfig(window=window)  # checks the window

    def reset(self) -> None:
        """Stateless: every decision reads the fused belief alone."""

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip | Abstain:
        """Abstain, re-probe or grip, given the fused belief after ``probes_used`` probes."""
        if belief.shift is not None and belief.shift > self.max_shift:
            return Abstain()  # another grasp of an unfamiliar object would not make its belief trustworthy
        rel_std = belief.std / max(abs(belief.stiffness_mean), 1e-9)
        if rel_std > self.max_rel_std and probes_used < self.max_probes:
            return Reprobe()
        return Grip(grip_rule(belief, self.grip).depth_m)

    def __repr__(self) -> str:
        return (
            f"MyPlanner(max_rel_std={self.max_rel_std:g}, max_shift={self.max_shift:g},"
            f" max_probes={self.max_probes}, window={self.grip.window:g})"
        )
