"""Planners: after each grasp, grasp the object again, grip it, or hand it over.

Protocol: the closed loop calls ``reset()`` once per object, then, after every probe,
``decide(belief, probes_used)`` with the *fused* belief of all probes so far (the caller
fuses, with :func:`decide.fuse` and its own prior and rho: fusion is a separate layer, so a
planner never re-fuses and cannot disagree with the loop about the posterior) and the number
of probes made on the object so far (>= 1). The answer is :class:`Reprobe`, :class:`Grip`
or :class:`Abstain`. Every planner grips or abstains once ``probes_used`` reaches its
maximum.

Built in, by name (:data:`PLANNERS`, :func:`make_planner`): ``single-shot``, ``fixed-2``,
``fixed-3``, ``fixed-5``, ``threshold``, ``expected-cost`` and ``oracle``; and, for
comparisons with and without the hand-over, ``threshold-no-abstain`` and
``expected-cost-no-abstain``: the same planners restricted to re-probe and grip. The fixed-N
planners and the oracle never abstain. A user's planner plugs in as ``"module:Class"`` and
may answer any of the three actions.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from decide.beliefs import Belief
from decide.grip import BestSuccessAtMeans, grip_rule
from decide.outcome import C_ABSTAIN, C_FAIL, CostConfig, GripConfig

DEFAULT_MAX_PROBES = 5
"""Most probes per object when a planner or source sets no other limit: fixed-5's budget, the
largest of the built-in fixed-N policies (the shipped banks hold 10, and the closed loop lets
planners use every grasp a bank holds)."""

QUADRATURE_NODES = 16
"""Gauss-Hermite nodes over the next probe's posterior mean (expected-cost planner)."""

DEFAULT_ABSTAIN_BELOW = 1.0 - C_ABSTAIN / C_FAIL
"""The threshold planner's default floor on the grip rule's success probability (0.7): below
it, a grip's expected failure cost ``c_fail (1 - p)`` exceeds the hand-over's ``c_abstain``
at the default costs, so handing over is the cheaper end. Comparisons tune it on validation
objects (the claimed probability may be miscalibrated)."""


@dataclass(frozen=True, slots=True)
class Reprobe:
    """Grasp the object again (a new pose jitter) before deciding."""


@dataclass(frozen=True, slots=True)
class Grip:
    """Grip the object, squeezing ``depth_m`` (m) beyond contact."""

    depth_m: float

    def __post_init__(self) -> None:
        depth = float(self.depth_m)
        if not 0.0 < depth < math.inf:
            raise ValueError(f"grip depth must be a finite number > 0 (m), got {self.depth_m!r}")
        object.__setattr__(self, "depth_m", depth)


@dataclass(frozen=True, slots=True)
class Abstain:
    """Do not grip: hand the object over (to a person, or to another sensor)."""


Action = Reprobe | Grip | Abstain


@runtime_checkable
class Planner(Protocol):
    """What the closed loop needs of a planner."""

    def reset(self) -> None:
        """Forget any per-object state; called before each new object."""
        ...

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip | Abstain:
        """Re-probe, grip or abstain, given the fused belief after ``probes_used`` (>= 1) probes."""
        ...


class FixedProbesPlanner:
    """Probe exactly ``n_probes`` times, then grip at the grip rule's depth.

    Args:
        n_probes: Probes per object, >= 1 (1 is ``single-shot``).
        grip: Outcome parameters of the grip rule (default :class:`GripConfig()`).
    """

    def __init__(self, n_probes: int = 1, *, grip: GripConfig | None = None) -> None:
        self.n_probes = _check_count(n_probes, "n_probes")
        self.grip = grip if grip is not None else GripConfig()
        self.name = "single-shot" if self.n_probes == 1 else f"fixed-{self.n_probes}"

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip:
        """Re-probe until ``n_probes`` probes are made, then grip."""
        _check_belief(belief)
        if _check_count(probes_used, "probes_used") < self.n_probes:
            return Reprobe()
        return Grip(grip_rule(belief, self.grip).depth_m)

    def __repr__(self) -> str:
        return f"FixedProbesPlanner(n_probes={self.n_probes})"


class ThresholdPlanner:
    """Re-probe while sigma, entropy or the grip's success probability misses its threshold.

    Checks run cheapest first (sigma, entropy, then the grip rule), up to ``max_probes``.
    Where it would grip (every threshold met, or the maximum reached) it hands the object over
    instead if the grip rule's success probability is under ``abstain_below``: the floor
    turns a grip into an abstention at the same point and never changes when it re-probes.
    Before any of that, a fused shift score above ``max_shift`` hands the object over at
    once: the belief of an object unlike the estimator's training data is not to be trusted,
    and another grasp of the same object would not make it familiar.

    Args:
        max_std: Largest acceptable stiffness standard deviation (N/m); ``inf`` ignores it.
        max_entropy: Largest acceptable shape entropy (eq. 12, in [0, 1]); 1 ignores it.
        min_success: Smallest acceptable success probability of the grip rule's depth.
        max_probes: Grip (or abstain) at this many probes whatever the belief, >= 1.
        abstain_below: Floor on the success probability of a grip, in [0, 1]; 0 never
            abstains on it. Default :data:`DEFAULT_ABSTAIN_BELOW` (the default costs'
            break-even, 0.7).
        max_shift: Largest acceptable fused shift score (finite, >= 0), or None (default) to
            ignore the score. A belief without a score is never refused by it.
        grip: Outcome parameters of the grip rule (default :class:`GripConfig()`).
    """

    def __init__(
        self,
        max_std: float = math.inf,
        max_entropy: float = 1.0,
        min_success: float = 0.9,
        *,
        max_probes: int = DEFAULT_MAX_PROBES,
        abstain_below: float = DEFAULT_ABSTAIN_BELOW,
        max_shift: float | None = None,
        grip: GripConfig | None = None,
    ) -> None:
        self.max_std = float(max_std)
        self.max_entropy = float(max_entropy)
        self.min_success = float(min_success)
        if not self.max_std > 0.0:
            raise ValueError(f"max_std must be > 0 (N/m), got {max_std!r}")
        if not 0.0 <= self.max_entropy <= 1.0:
            raise ValueError(f"max_entropy must be in [0, 1], got {max_entropy!r}")
        if not 0.0 <= self.min_success <= 1.0:
            raise ValueError(f"min_success must be a probability in [0, 1], got {min_success!r}")
        self.abstain_below = _check_probability(abstain_below, "abstain_below")
        self.max_shift = _check_max_shift(max_shift)
        self.max_probes = _check_count(max_probes, "max_probes")
        self.grip = grip if grip is not None else GripConfig()
        self.name = "threshold" if self.abstains else "threshold-no-abstain"

    @property
    def abstains(self) -> bool:
        """Whether this planner can answer :class:`Abstain` at all."""
        return self.abstain_below > 0.0 or self.max_shift is not None

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip | Abstain:
        """Abstain on an unfamiliar belief; grip when every threshold is met or the maximum is reached, else re-probe.

        A grip whose success probability is under ``abstain_below`` is an abstention instead.
        """
        _check_belief(belief)
        at_max = _check_count(probes_used, "probes_used") >= self.max_probes
        if _too_unfamiliar(belief, self.max_shift):
            return Abstain()
        if not at_max and (
            (self.max_std < math.inf and belief.std > self.max_std)  # inf and 1 ignore: skip the work
            or (self.max_entropy < 1.0 and belief.entropy > self.max_entropy)
        ):
            return Reprobe()
        choice = grip_rule(belief, self.grip)
        if not at_max and choice.p_success < self.min_success:
            return Reprobe()
        if choice.p_success < self.abstain_below:
            return Abstain()
        return Grip(choice.depth_m)

    def __repr__(self) -> str:
        return (
            f"ThresholdPlanner(max_std={self.max_std}, max_entropy={self.max_entropy}, "
            f"min_success={self.min_success}, max_probes={self.max_probes}, "
            f"abstain_below={self.abstain_below}, max_shift={self.max_shift})"
        )


class ExpectedCostPlanner:
    r"""Grip, re-probe or hand over: whichever the one-step preposterior expects to cost least.

    One-step preposterior of the fusion model. After n probes the belief is ``N(mu, s^2)``.
    The next probe is one more grasp whose likelihood has precision g (below), its error
    equicorrelated at ``rho`` with the n before; under :func:`decide.fuse`'s GLS with n + 1
    equally precise grasps (exact then; an approximation when the grasps' variances differ)
    its precision adds::

        dLambda = g (1 - rho) / ((1 + n rho) (1 + (n - 1) rho))        # = g when rho = 0

    so the posterior variance is ``s'^2 = 1 / (1 / s^2 + dLambda)`` and, before the probe,
    the posterior mean is distributed ``N(mu, s^2 - s'^2)`` (the preposterior predictive;
    law of total variance). The shape probabilities are held fixed (the preposterior ignores
    what the probe would add about shape, so it undervalues a probe when shape is uncertain).
    With ``P*(m, v)`` the grip rule's success probability::

        drop = c_fail (E_{m ~ N(mu, s^2 - s'^2)}[P*(m, s'^2)] - P*(mu, s^2))

    by Gauss-Hermite quadrature over m, and the planner re-probes iff ``drop > c_probe``.
    It grips without quadrature when ``c_fail (1 - P*(mu, s^2)) <= c_probe`` (no probe can
    save more than the whole failure cost), so a near-certain grip is never re-probed.

    Three-way (``abstain=True``, the default). Ending now costs
    ``stop = min(c_fail (1 - P*(mu, s^2)), c_abstain)``: grip, or hand over when that is
    cheaper (a tie grips). A probe costs ``c_probe`` and leads, under the same preposterior,
    to the same choice one grasp later::

        E[cost | re-probe] = c_probe + E_m[min(c_fail (1 - P*(m, s'^2)), c_abstain)]

    so the planner re-probes iff ``saving = stop - E_m[min(...)] > c_probe``
    (:meth:`expected_saving`), and otherwise ends by the cheaper of grip and abstain; at
    ``max_probes`` it ends. It ends without quadrature when ``stop <= c_probe``. With the
    hand-over unavailable (``abstain=False``) every ``min`` is the grip's cost and this is
    the two-way rule above, exactly. The model of the next probe (the preposterior) is the
    same in both. A floor ``abstain_below`` replaces every ``min`` by "hand over below the
    floor, else grip" (the break-even ``1 - c_abstain / c_fail`` is the ``min``): comparisons
    tune it on validation objects, as the threshold planner's.

    g, the likelihood precision of one grasp: from ``probe_var`` when given (the variance of
    one grasp's belief, as the estimator outputs it): ``g = 1 / probe_var - 1 / prior_var``
    (``1 / probe_var`` without a prior); else inferred from the belief itself under the
    equal-precision model: ``g = (1 / s^2 - 1 / prior_var) (1 + (n - 1) rho) / n`` (the first
    probe's own gain at n = 1). Clamped at 0, as in :func:`decide.fuse`.

    Args:
        costs: Probe and failure costs (default :class:`CostConfig()`).
        grip: Outcome parameters of the grip rule (default :class:`GripConfig()`).
        rho: Equicorrelation of the grasps' stiffness errors, in [0, 1), as given to fuse.
        prior: The prior given to fuse (None if fuse runs without one).
        probe_var: Variance of one grasp's belief ((N/m)^2); None infers it (above).
        max_probes: End (grip or abstain) at this many probes whatever the belief, >= 1.
        nodes: Gauss-Hermite nodes (default :data:`QUADRATURE_NODES`).
        abstain: Whether handing over (cost ``costs.c_abstain``) is one of the choices.
        max_shift: Hand over at once when the fused shift score exceeds this (finite, >= 0);
            None (default) ignores the score. A belief without a score is never refused by it.
        abstain_below: With the hand-over, end by handing over only where the grip rule's
            success probability is under this floor, in [0, 1], and grip otherwise (in the
            preposterior too); None (default) takes the break-even of the costs, the cheaper of
            the two by the belief. A floor tuned on validation objects corrects claims that are
            miscalibrated where the choice is made.
        bounded: Whether a decision stops working quadrature nodes out once those it has
            settle it (default True); False sums every node, for checking and timing: the same
            decisions, slower.
    """

    def __init__(
        self,
        costs: CostConfig | None = None,
        grip: GripConfig | None = None,
        *,
        rho: float = 0.0,
        prior: Belief | None = None,
        probe_var: float | None = None,
        max_probes: int = DEFAULT_MAX_PROBES,
        nodes: int = QUADRATURE_NODES,
        abstain: bool = True,
        max_shift: float | None = None,
        abstain_below: float | None = None,
        bounded: bool = True,
    ) -> None:
        if not isinstance(abstain, bool):
            raise ValueError(f"abstain must be True or False, got {abstain!r}")
        if not isinstance(bounded, bool):
            raise ValueError(f"bounded must be True or False, got {bounded!r}")
        self.abstain, self.bounded = abstain, bounded
        self.max_shift = _check_max_shift(max_shift)
        if abstain_below is not None and not abstain:
            raise ValueError("abstain_below is a floor of the hand-over: it needs abstain=True")
        self.abstain_below = None if abstain_below is None else _check_probability(abstain_below, "abstain_below")
        self.name = "expected-cost" if abstain or self.max_shift is not None else "expected-cost-no-abstain"
        self.costs = costs if costs is not None else CostConfig()
        self.grip = grip if grip is not None else GripConfig()
        self.rho = float(rho)
        if not 0.0 <= self.rho < 1.0:
            raise ValueError(f"rho must be in [0, 1), got {rho!r}")
        if prior is not None and not isinstance(prior, Belief):
            raise TypeError(f"prior must be a Belief or None, got {type(prior).__name__}")
        self.prior = prior
        if probe_var is not None and not 0.0 < float(probe_var) < math.inf:
            raise ValueError(f"probe_var must be a finite variance > 0 ((N/m)^2) or None, got {probe_var!r}")
        self.probe_var = None if probe_var is None else float(probe_var)
        self.max_probes = _check_count(max_probes, "max_probes")
        n_nodes = _check_count(nodes, "nodes")
        x, w = np.polynomial.hermite_e.hermegauss(n_nodes)  # weight exp(-x^2 / 2)
        self._nodes = tuple(float(v) for v in x)
        self._weights = tuple(float(v) for v in w / w.sum())
        self._node_order = tuple(int(j) for j in np.argsort(-np.asarray(self._weights), kind="stable"))

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip | Abstain:
        """End now (grip or abstain, the cheaper) unless one more probe is expected to save more than it costs."""
        _check_belief(belief)
        n = _check_count(probes_used, "probes_used")
        if _too_unfamiliar(belief, self.max_shift):
            return Abstain()
        costs = self.costs
        # The grip rule's remembered answer (the same numbers as best_log_inverse_depth's, depth
        # exp(-t)): a sweep asks this belief once per setting, and the threshold planner asks it too.
        choice = grip_rule(belief, self.grip)
        p_now = choice.p_success
        grip_cost = costs.c_fail * (1.0 - p_now)
        if not self.abstain:
            grip = Grip(choice.depth_m)
            if n >= self.max_probes or grip_cost <= costs.c_probe:
                return grip
            return Reprobe() if self._probe_pays(belief, n, p_now) else grip
        hand_over = self._hands_over(p_now)
        stop: Grip | Abstain = Abstain() if hand_over else Grip(choice.depth_m)
        if n >= self.max_probes or (costs.c_abstain if hand_over else grip_cost) <= costs.c_probe:
            return stop
        return Reprobe() if self._probe_pays(belief, n, p_now) else stop

    def _probe_pays(self, belief: Belief, probes_used: int, p_now: float) -> bool:
        """Whether ``expected_saving > c_probe`` (``expected_drop`` without the hand-over), from few nodes.

        Each node's term lies in ``[0, top]`` (a success probability, or a cost of ending no
        more than ``max(c_fail, c_abstain)``), so the nodes worked out bound the expectation
        on both sides; nodes are worked out in the order of their weight until the bounds
        agree on the answer by more than rounding, and otherwise the expectation is summed
        as :meth:`expected_saving` sums it (the same answer, to the bit).
        """
        costs = self.costs
        sd_mean, var_post = self.preposterior(belief, probes_used)
        if sd_mean == 0.0:
            return 0.0 > costs.c_probe
        values = _node_values(belief, sd_mean, var_post, self.grip, self._nodes)
        weights = self._weights
        if self.abstain:
            stop, term, top = self._end_cost(p_now), self._end_cost, max(costs.c_fail, costs.c_abstain)
        else:
            term, top = float, 1.0
        slack = PRUNE_SLACK * max(costs.c_fail, 1.0)
        terms = [0.0] * len(weights)
        known, left = 0.0, 1.0
        for j in self._node_order if self.bounded else range(len(weights)):
            terms[j] = weights[j] * term(values[j])
            if not self.bounded:
                continue
            known += terms[j]
            left -= weights[j]
            lo, hi = known, known + max(left, 0.0) * top
            if self.abstain:
                if stop - lo <= costs.c_probe - slack:
                    return False
                if stop - hi > costs.c_probe + slack:
                    return True
            else:
                if costs.c_fail * (hi - p_now) <= costs.c_probe - slack:
                    return False
                if costs.c_fail * (lo - p_now) > costs.c_probe + slack:
                    return True
        expected = 0.0
        for t in terms:  # in node order, as expected_saving / _expected_success sum
            expected += t
        if self.abstain:
            return stop - expected > costs.c_probe
        return costs.c_fail * (expected - p_now) > costs.c_probe

    def _hands_over(self, p: float) -> bool:
        """Whether ending at success probability ``p`` hands over (the floor, else the cheaper end)."""
        if self.abstain_below is None:
            return self.costs.c_abstain < self.costs.c_fail * (1.0 - p)
        return p < self.abstain_below

    def _end_cost(self, p: float) -> float:
        """The cost of ending at success probability ``p``: the hand-over's or the grip's expected failure."""
        return self.costs.c_abstain if self._hands_over(p) else self.costs.c_fail * (1.0 - p)

    def expected_saving(self, belief: Belief, probes_used: int, p_now: float | None = None) -> float:
        """Predicted drop in the cost of ending (grip or abstain) from one more probe (class docstring).

        Args:
            belief: Fused belief after ``probes_used`` probes.
            probes_used: Probes made so far, >= 1.
            p_now: The grip rule's success probability under ``belief``, if known.

        Returns:
            ``end(P*) - E[end(P*')]`` with ``end(p) = min(c_fail (1 - p), c_abstain)`` (with a
            floor ``abstain_below``: ``c_abstain`` below it, else ``c_fail (1 - p)``); without
            the hand-over, ``c_abstain`` drops out (:meth:`expected_drop`). With the break-even
            >= 0 up to rounding; a floor may make it negative.
        """
        if not self.abstain:
            return self.expected_drop(belief, probes_used, p_now)
        cfg = self.grip
        if p_now is None:
            p_now = grip_rule(belief, cfg).p_success
        stop = self._end_cost(p_now)
        sd_mean, var_post = self.preposterior(belief, probes_used)
        if sd_mean == 0.0:
            return 0.0
        after = _node_success(belief, sd_mean, var_post, cfg, self._nodes)
        expected = 0.0
        for p, w in zip(after, self._weights, strict=True):
            expected += w * self._end_cost(p)
        return stop - expected

    def expected_drop(self, belief: Belief, probes_used: int, p_now: float | None = None) -> float:
        """Predicted drop in failure cost from one more probe (see the class docstring).

        Args:
            belief: Fused belief after ``probes_used`` probes.
            probes_used: Probes made so far, >= 1.
            p_now: The grip rule's success probability under ``belief``, if known.

        Returns:
            ``c_fail (E[P* after the probe] - P* now)``; ~0 when the probe is uninformative.
        """
        cfg = self.grip
        if p_now is None:
            p_now = grip_rule(belief, cfg).p_success
        sd_mean, var_post = self.preposterior(belief, probes_used)
        if sd_mean == 0.0:
            return 0.0
        expected = _expected_success(belief, sd_mean, var_post, cfg, self._nodes, self._weights)
        return self.costs.c_fail * (expected - p_now)

    def preposterior(self, belief: Belief, probes_used: int) -> tuple[float, float]:
        """The model of the next probe: spread of the next posterior mean, and the next variance.

        Args:
            belief: Fused belief after ``probes_used`` probes.
            probes_used: Probes made so far, >= 1.

        Returns:
            ``(sd, var)``: the next fused mean is ``N(mean, sd^2)`` before the probe, and the
            next fused variance is ``var`` (``(0, current variance)`` for an uninformative probe).
        """
        n = _check_count(probes_used, "probes_used")
        var = belief.stiffness_var
        rho = self.rho
        lam0 = 0.0 if self.prior is None else 1.0 / self.prior.stiffness_var
        if self.probe_var is not None:
            gain = 1.0 / self.probe_var - lam0
        else:
            gain = (1.0 / var - lam0) * (1.0 + (n - 1) * rho) / n
        if gain <= 0.0:
            return 0.0, var
        d_lambda = gain * (1.0 - rho) / ((1.0 + n * rho) * (1.0 + (n - 1) * rho))
        var_post = 1.0 / (1.0 / var + d_lambda)
        return math.sqrt(var * d_lambda * var_post), var_post  # sd = sqrt(var - var_post), no cancellation

    def __repr__(self) -> str:
        return (
            f"ExpectedCostPlanner(costs={self.costs}, rho={self.rho}, probe_var={self.probe_var}, "
            f"max_probes={self.max_probes}, nodes={len(self._nodes)}, abstain={self.abstain}, "
            f"max_shift={self.max_shift}, abstain_below={self.abstain_below})"
        )


PRUNE_SLACK = 1e-12
"""A decision settled from some quadrature nodes must clear its threshold by more than this
(times c_fail): the rounding of the partial sums, never a real margin."""


PREPOSTERIOR_CACHE_SIZE = 1 << 15
"""Preposterior nodes remembered: a sweep of the expected-cost planner's probe price (or of the
hand-over's cost) asks the same (belief, next-probe model) once per setting."""


@functools.lru_cache(maxsize=PREPOSTERIOR_CACHE_SIZE)
def _node_values(
    belief: Belief, sd_mean: float, var_post: float, cfg: GripConfig, nodes: tuple[float, ...]
) -> BestSuccessAtMeans:
    """The grip rule's success probability after the next probe at each quadrature node of the next mean, on demand."""
    mu = belief.stiffness_mean
    means = [mu + sd_mean * x for x in nodes]
    return BestSuccessAtMeans(means, math.sqrt(var_post), belief.shape_probs, cfg.f_hold_n, cfg.window)


def _node_success(
    belief: Belief, sd_mean: float, var_post: float, cfg: GripConfig, nodes: tuple[float, ...]
) -> tuple[float, ...]:
    """The grip rule's success probability after the next probe, at each quadrature node of the next mean."""
    return _node_values(belief, sd_mean, var_post, cfg, nodes).all()


def _expected_success(
    belief: Belief,
    sd_mean: float,
    var_post: float,
    cfg: GripConfig,
    nodes: tuple[float, ...],
    weights: tuple[float, ...],
) -> float:
    """E[P*] after the next probe: the quadrature over :func:`_node_success`."""
    expected = 0.0
    for p, w in zip(_node_success(belief, sd_mean, var_post, cfg, nodes), weights, strict=True):
        expected += w * p
    return expected


def clear_preposterior_cache() -> None:
    """Forget remembered preposterior nodes (benchmarks time the planner uncached)."""
    _node_values.cache_clear()


class OraclePlanner:
    """Knows the true stiffness and shape; grips at once, mid-window in log space.

    The depth ``sqrt(W) F_hold(shape) / k`` puts the true k at the geometric middle of its
    success window, so the grip always succeeds. It still pays for the first probe (the
    loop probes before asking). Truth comes from the constructor (kept across ``reset``)
    or from :meth:`observe_truth` (cleared by ``reset``: call it after ``reset``, per object).

    Args:
        stiffness: True stiffness (N/m), or None to wait for :meth:`observe_truth`.
        shape: True shape, one of :data:`decide.SHAPES`.
        grip: Outcome parameters (default :class:`GripConfig()`).
    """

    name = "oracle"

    def __init__(
        self, stiffness: float | None = None, shape: str | None = None, *, grip: GripConfig | None = None
    ) -> None:
        self.grip = grip if grip is not None else GripConfig()
        if (stiffness is None) != (shape is None):
            raise ValueError("give both stiffness and shape, or neither")
        self._fixed = None if stiffness is None else self._checked(stiffness, shape)
        self._truth = self._fixed

    def observe_truth(self, stiffness: float, shape: str) -> None:
        """Tell the oracle the current object's true stiffness (N/m) and shape."""
        self._truth = self._checked(stiffness, shape)

    def reset(self) -> None:
        """Forget the truth given by :meth:`observe_truth` (constructor truth is kept)."""
        self._truth = self._fixed

    def decide(self, belief: Belief, probes_used: int) -> Reprobe | Grip:
        """Grip at the true window's log-space middle (the belief is ignored)."""
        _check_belief(belief)
        _check_count(probes_used, "probes_used")
        if self._truth is None:
            raise RuntimeError("oracle planner has no truth: call observe_truth(stiffness, shape) after reset()")
        k, shape = self._truth
        return Grip(self.grip.centre_depth(k, shape))

    def _checked(self, stiffness: float | None, shape: str | None) -> tuple[float, str]:
        assert stiffness is not None and shape is not None
        self.grip.f_hold(shape)  # raises on an unknown shape
        k = float(stiffness)
        if not 0.0 < k < math.inf:
            raise ValueError(f"true stiffness must be a finite number > 0 (N/m), got {stiffness!r}")
        return k, shape

    def __repr__(self) -> str:
        return f"OraclePlanner(truth={self._truth})"


PLANNERS: dict[str, Callable[..., Planner]] = {
    "single-shot": functools.partial(FixedProbesPlanner, n_probes=1),
    "fixed-2": functools.partial(FixedProbesPlanner, n_probes=2),
    "fixed-3": functools.partial(FixedProbesPlanner, n_probes=3),
    "fixed-5": functools.partial(FixedProbesPlanner, n_probes=5),
    "threshold-no-abstain": functools.partial(ThresholdPlanner, abstain_below=0.0),
    "threshold": ThresholdPlanner,
    "expected-cost-no-abstain": functools.partial(ExpectedCostPlanner, abstain=False),
    "expected-cost": ExpectedCostPlanner,
    "oracle": OraclePlanner,
}
"""Built-in planners by name; each value is called with :func:`make_planner`'s keyword arguments."""
PLANNER_NAMES: tuple[str, ...] = tuple(PLANNERS)
"""The built-in planners' names in report order (each planner that may hand over after itself without it)."""


def make_planner(name_or_spec: str, **kwargs: object) -> Planner:
    """Build a planner by built-in name or as ``"module:Class"``.

    Args:
        name_or_spec: A key of :data:`PLANNERS`, or ``"package.module:Class"`` (the class, or
            any callable returning a planner; dots after the colon walk attributes).
        **kwargs: Passed to the planner's constructor.

    Returns:
        The planner (anything with ``reset()`` and ``decide(belief, probes_used)``).

    Raises:
        ValueError: For an unknown name, or a spec whose module or attribute does not exist.
        TypeError: If the built object lacks a callable ``decide`` or ``reset``.
    """
    if not isinstance(name_or_spec, str):
        raise TypeError(f"planner must be named by a string, got {type(name_or_spec).__name__}")
    if name_or_spec in PLANNERS:
        return PLANNERS[name_or_spec](**kwargs)
    module_name, colon, attr_path = name_or_spec.partition(":")
    if not colon or not module_name or not attr_path:
        raise ValueError(f"unknown planner {name_or_spec!r}: expected one of {sorted(PLANNERS)} or 'module:Class'")
    try:
        target: object = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"planner {name_or_spec!r}: cannot import module {module_name!r} ({exc})") from exc
    for part in attr_path.split("."):
        try:
            target = getattr(target, part)
        except AttributeError:
            raise ValueError(f"planner {name_or_spec!r}: {module_name!r} has no attribute {attr_path!r}") from None
    if not callable(target):
        raise TypeError(f"planner {name_or_spec!r} is not a class or factory (got {type(target).__name__})")
    planner = target(**kwargs)
    for method in ("decide", "reset"):
        if not callable(getattr(planner, method, None)):
            raise TypeError(
                f"planner {name_or_spec!r} builds a {type(planner).__name__} without a {method}() method; "
                "a planner needs decide(belief, probes_used) -> Reprobe() | Grip(depth_m) | Abstain() and reset()"
            )
    return planner  # type: ignore[return-value]


def _check_belief(belief: Belief) -> None:
    if type(belief) is not Belief and not isinstance(belief, Belief):
        raise TypeError(f"belief must be a Belief, got {type(belief).__name__}")


def _check_probability(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    p = float(value)
    if not 0.0 <= p <= 1.0:  # also refuses NaN
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return p


def _check_max_shift(value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"max_shift must be a finite shift score >= 0 or None (no bound), got {value!r}")
    bound = float(value)
    if not 0.0 <= bound < math.inf:  # also refuses NaN
        raise ValueError(f"max_shift must be a finite shift score >= 0 or None (no bound), got {value!r}")
    return bound


def _too_unfamiliar(belief: Belief, max_shift: float | None) -> bool:
    """Whether the belief's shift score is above the bound (never for a missing score or bound)."""
    return max_shift is not None and belief.shift is not None and belief.shift > max_shift


def _check_count(value: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)
