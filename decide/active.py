r"""Active probing: before each grasp, choose how to touch - which probe profile, or none.

The loop (:func:`run_active_object`) asks the planner before every grasp, the first included,
with the fused belief so far (the sources' prior before any grasp) and the grasps so far as
``(profile, belief)`` pairs; the planner answers :class:`Probe` (grasp again with that
profile), :class:`decide.Grip` or :class:`decide.Abstain`. Beliefs of mixed profiles fuse by
:func:`decide.fuse_profiles` with the source's correlation matrix; a grasp costs
:meth:`decide.CostConfig.probe_cost` of its profile's duration.

:class:`ActivePlanner` (``active``) is :class:`decide.ExpectedCostPlanner`'s preposterior
with one candidate per profile, looking ahead over plans of n grasps of it. For profile q,
the next grasp's likelihood precision ``g_q = 1 / v_q - 1 / v_0`` comes from ``v_q``, the
mean squared error of one q grasp's stiffness mean on validation objects of that stiffness
(:class:`ProfileErrorModel`: the error, not the variance the estimator reports, so a profile
that reads some objects confidently wrong is worth what it is), its precision averaged over
the current belief's stiffness. Its error correlates with the grasps made so far by the
correlation matrix C, so under generalised least squares (R the correlation of the kept
grasps, ``r_i = C[p_i, q]``, ``a_i = sqrt(g_i)``) the fused precision gains (Schur
complement of R extended by the new grasp)::

    dLambda_q = (sqrt(g_q) - r^T R^-1 a)^2 / (1 - r^T R^-1 r)

which is the expected-cost planner's ``g (1 - rho) / ((1 + n rho) (1 + (n - 1) rho))`` for n
equally precise grasps of one profile. The next posterior mean is then distributed
``N(mu, s^2 - s'^2)`` with ``s'^2 = 1 / (1 / s^2 + dLambda_q)``, and

    saving_q = stop - E_m[min(c_fail (1 - P*(m, s'^2)), c_abstain)]

with ``stop = min(c_fail (1 - P*(mu, s^2)), c_abstain)`` the cost of ending now (without the
hand-over, ``c_abstain`` drops out). Before any grasp the expectation is also over the shape,
which the grasp reveals: ``sum_s p_s E_m[...]`` with ``P*`` of shape s alone (``reveal_shape``).
A plan of n more grasps of q, each correlated ``C[q, q]`` with the others, gains::

    dLambda_q(n) = (sqrt(g_q) - t)^2 n / ((1 - C[q, q]) + n (C[q, q] - s))

with ``t = r^T R^-1 a`` and ``s = r^T R^-1 r`` as above (at n = 1, ``dLambda_q``), and
``saving_q(n)`` follows from it the same way. A profile is worth ``max_n saving_q(n) - n
cost_q`` over n = 1 to ``horizon`` (by default as many grasps as the budget leaves): the value
of information is not concave in the grasps bought, so a profile whose one grasp is not worth
its price may be worth a few (KG(*), Frazier and Powell 2010). The planner probes with the
profile of the largest such net saving if that is > 0, else ends by the cheaper of grip and
hand-over (``horizon=1``: the one-step planner). It finds that profile without working most
plans out in full: a plan's net saving is at most ``stop`` less the part of the
expectation already summed less its cost, so a plan is given up once that bound falls below
the best found (the same choice, to the bit, as ranking :meth:`ActivePlanner.net_savings`). So a
profile is chosen for what it is expected to add to the grasps already made: a second grasp
of a profile that shares the first one's bias (a large ``C[p, p]``) is worth less than a
grasp of a profile whose error is nearly independent, even if that one is noisier.

:class:`SingleProfile` runs any single-profile planner (``threshold``, ``expected-cost``, ...)
in the same loop with one profile, so every policy is compared on the same objects, grasps
and fusion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from decide.bank import ProbeBank
from decide.beliefs import N_SHAPES, SHAPES, Belief
from decide.closed_loop import ObjectResult, episode_step
from decide.grip import BestSuccessAtMeans, grip_rule
from decide.outcome import CostConfig, GripConfig, Outcome, realised_cost
from decide.planners import (
    DEFAULT_MAX_PROBES,
    PRUNE_SLACK,
    QUADRATURE_NODES,
    Abstain,
    Grip,
    Planner,
    Reprobe,
    _check_belief,
    _check_count,
    _check_max_shift,
    _node_success,
    _node_values,
    _too_unfamiliar,
)
from decide.profile_fusion import ProfileCorrelation, checked_profile_names, fuse_profiles
from decide.profile_sources import ProfileBanks
from decide.success_calibration import SuccessCalibration, leading_profile, profile_gains

MAX_KNOTS = 16
"""Most stiffness knots of a :class:`ProfileErrorModel`: a split with more distinct k values
(sizes and stiffnesses on a continuum) is binned into this many quantile bins of log k."""


BOUND_NODES = 2
"""Quadrature nodes (those of largest weight) worked out for every plan before the plans are
ranked by their bound (:meth:`ActivePlanner._best_probe`)."""

MSE_FLOOR = 1e-8
"""Floor of a fitted mean squared error, relative to k^2 (a bank of exact readings still has a finite log)."""


class _Plan(NamedTuple):
    """A plan of ``count`` more grasps of one profile while :meth:`ActivePlanner._best_probe` sums its nodes."""

    index: int  # the profile's place in the planner's profiles (ties go to the first)
    profile: str
    cost: float  # its probes' cost
    values: list[BestSuccessAtMeans]  # per end: the grip rule's success at each node, worked out on demand
    lead: str | None  # the profile whose success map reads its claims (None: as they are)
    known: list[list[float]]  # per end, each node's weighted cost of ending summed so far (fsum: any order)


@dataclass(frozen=True, slots=True)
class Probe:
    """Grasp the object (again) with probe profile ``profile``."""

    profile: str

    def __post_init__(self) -> None:
        if not isinstance(self.profile, str) or not self.profile:
            raise ValueError(f"a probe names its profile, got {self.profile!r}")


ActiveAction = Probe | Grip | Abstain
Grasps = Sequence[tuple[str, Belief]]


@dataclass(frozen=True)
class ProfileErrorModel:
    """How far a grasp of each profile reads from the truth, against true stiffness (fitted on validation banks).

    The model of a grasp's error is its mean squared error, bias included: what the estimator
    reports (its variance) is what fusion weighs a grasp by, but what a probe will reveal is
    bounded by how wrong it reads, and a profile that reads soft objects confidently too stiff
    is worth less than its variance says. The share of the error a profile repeats on every
    grasp of one object is the correlation matrix's (:class:`decide.ProfileCorrelation`).

    Attributes:
        profiles: Profile names, in the order of ``log_var``'s rows.
        log_k: Stiffness knots, natural log of N/m, strictly increasing.
        log_var: Per profile, per knot: the log of the mean squared error ((N/m)^2) of its
            grasps' stiffness means on the validation objects of that stiffness. Between
            knots it is interpolated linearly in log k; beyond them it is held at the end knots.
            With ``by_shape``, one row per profile and shape (profile-major, shapes in the
            order of :data:`decide.SHAPES`), each fitted on the objects of that shape.
        by_shape: Whether the error is modelled per shape as well (a grasp's precision is then
            averaged over the belief's shape probabilities too, :meth:`precision`).
    """

    profiles: tuple[str, ...]
    log_k: tuple[float, ...]
    log_var: tuple[tuple[float, ...], ...]
    by_shape: bool = False

    def __post_init__(self) -> None:
        names = checked_profile_names(self.profiles)
        if not isinstance(self.by_shape, bool):
            raise ValueError(f"by_shape must be True or False, got {self.by_shape!r}")
        knots = np.asarray(self.log_k, dtype=float)
        if knots.ndim != 1 or len(knots) < 1 or not np.isfinite(knots).all() or np.any(np.diff(knots) <= 0):
            raise ValueError(f"log_k must be finite and strictly increasing, got {self.log_k!r}")
        rows = np.asarray(self.log_var, dtype=float)
        per = N_SHAPES if self.by_shape else 1
        if rows.shape != (len(names) * per, len(knots)) or not np.isfinite(rows).all():
            what = (
                f"{per} per profile ({len(names) * per} rows)" if self.by_shape else f"per profile ({len(names)} rows)"
            )
            raise ValueError(f"log_var must be finite, one row of {len(knots)} {what}, got shape {rows.shape}")
        object.__setattr__(self, "profiles", names)
        object.__setattr__(self, "log_k", tuple(float(v) for v in knots))
        object.__setattr__(self, "log_var", tuple(tuple(float(v) for v in row) for row in rows))
        object.__setattr__(self, "_knots", knots)
        object.__setattr__(self, "_rows", {n: rows[i * per : (i + 1) * per] for i, n in enumerate(names)})

    @classmethod
    def fit(
        cls, banks: ProfileBanks | Mapping[str, ProbeBank], max_knots: int = MAX_KNOTS, *, by_shape: bool = False
    ) -> ProfileErrorModel:
        """Fit on validation banks (never a test split's): per stiffness, the mean squared error of every grasp.

        Knots are the objects' distinct stiffnesses, or with more than ``max_knots`` of them the
        mean log k of ``max_knots`` quantile bins of log k. ``by_shape``: a row per profile and
        shape, each knot's error taken over that shape's objects (over every shape's where the
        knot has none of it).
        """
        if isinstance(banks, ProfileBanks):
            named = {p: banks.bank(p) for p in banks.profiles}
        else:
            named = dict(banks)
        if not named:
            raise ValueError("fitting a profile error model needs at least one bank")
        names = tuple(named)
        stiffness = named[names[0]].stiffness
        for p in names[1:]:
            if not np.array_equal(named[p].stiffness, stiffness):
                raise ValueError(f"the banks of {names[0]!r} and {p!r} hold different objects")
        log_k = np.log(stiffness)
        distinct = np.unique(log_k)
        if len(distinct) <= max_knots:
            groups = [log_k == v for v in distinct]
            knots = distinct
        else:
            edges = np.quantile(log_k, np.linspace(0.0, 1.0, max_knots + 1))
            index = np.clip(np.searchsorted(edges, log_k, side="right") - 1, 0, max_knots - 1)
            groups = [index == b for b in range(max_knots) if np.any(index == b)]
            knots = np.array([log_k[g].mean() for g in groups])
        shape = named[names[0]].shape
        if by_shape and not all(np.array_equal(named[p].shape, shape) for p in names):
            raise ValueError("a per-shape error model needs banks of the same objects, shapes included")
        cells = [np.ones_like(shape, dtype=bool)] if not by_shape else [shape == s for s in range(N_SHAPES)]
        rows = []
        for p in names:
            sq = (named[p].mean - named[p].stiffness[:, None]) ** 2
            for cell in cells:
                row = []
                for g in groups:
                    members = g & cell if np.any(g & cell) else g
                    floor = MSE_FLOOR * float(np.exp(2 * log_k[members].mean()))
                    row.append(float(np.log(max(sq[members].mean(), floor))))
                rows.append(row)
        return cls(names, tuple(float(v) for v in knots), tuple(tuple(r) for r in rows), by_shape)

    def variance(self, profile: str, stiffness: float | np.ndarray, shape: str | None = None) -> float | np.ndarray:
        """The mean squared error ((N/m)^2) of a ``profile`` grasp at true ``stiffness`` (N/m, > 0).

        ``shape``: one of :data:`decide.SHAPES`, needed by a model fitted ``by_shape`` (and
        refused by one that is not).
        """
        row = self._row(profile, shape)
        k = np.maximum(np.asarray(stiffness, dtype=float), np.exp(self.log_k[0]))
        out = np.exp(np.interp(np.log(k), self._knots, row))
        return float(out) if np.ndim(out) == 0 else out

    def precision(
        self, profile: str, stiffness: np.ndarray, weights: np.ndarray, shape_probs: Sequence[float]
    ) -> float:
        """``weights @ (1 / variance)``: a grasp's precision averaged over stiffness nodes (and shapes, by_shape)."""
        if not self.by_shape:
            return float(weights @ (1.0 / self.variance(profile, stiffness)))
        total = 0.0
        for shape, p in zip(SHAPES, shape_probs, strict=True):
            if p > 0.0:
                total += p * float(weights @ (1.0 / self.variance(profile, stiffness, shape)))
        return total

    def check_profile(self, profile: str) -> None:
        """Raise a clear error unless the model was fitted on ``profile``."""
        if profile not in self._rows:
            raise ValueError(f"the error model has no profile {profile!r}; it was fitted on {list(self.profiles)}")

    def _row(self, profile: str, shape: str | None = None) -> np.ndarray:
        self.check_profile(profile)
        rows = self._rows[profile]
        if not self.by_shape:
            if shape is not None:
                raise ValueError(f"this error model is not per shape; got shape {shape!r}")
            return rows[0]
        if shape not in SHAPES:
            raise ValueError(f"a per-shape error model needs a shape of {list(SHAPES)}, got {shape!r}")
        return rows[SHAPES.index(shape)]

    def to_dict(self) -> dict:
        """Plain data (JSON)."""
        out = {"profiles": list(self.profiles), "log_k": list(self.log_k), "log_var": [list(r) for r in self.log_var]}
        if self.by_shape:
            out["by_shape"] = True
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> ProfileErrorModel:
        """The inverse of :meth:`to_dict` (every value checked; without ``by_shape``, one row per profile)."""
        keys = {"profiles", "log_k", "log_var"}
        if not isinstance(data, Mapping) or not keys <= set(data) <= keys | {"by_shape"}:
            raise ValueError(f"expected a mapping with 'profiles', 'log_k', 'log_var' (and 'by_shape'), got {data!r}")
        rows = tuple(tuple(r) for r in data["log_var"])
        return cls(tuple(data["profiles"]), tuple(data["log_k"]), rows, data.get("by_shape", False))


class ActivePlanner:
    """Probe with the profile whose next grasp is expected to save the most, or end (module docstring).

    Args:
        errors: How far each profile's grasp reads from the truth (:meth:`ProfileErrorModel.fit`
            on validation banks).
        correlation: Error correlations between and within the profiles (the loop's fusion's).
        prior: The estimators' prior, as the loop fuses with it (None: none).
        costs: Probe, failure and hand-over costs (default :class:`CostConfig()`).
        grip: Outcome parameters of the grip rule (default :class:`GripConfig()`).
        profiles: The profiles it may probe with (default every profile of ``errors``); each
            must be in ``errors`` and ``correlation``.
        durations: Seconds per probe of each profile; None: every probe costs ``c_probe``.
        max_probes: End at this many grasps whatever the belief, >= 1.
        nodes: Gauss-Hermite nodes of the preposterior (and of the belief's stiffness when
            averaging the next grasp's variance).
        abstain: Whether handing over (``costs.c_abstain``) is one of the ends.
        max_shift: Hand over at once when the fused shift score exceeds this; None ignores it.
        opening: The profile of the first grasp, or None (default) to choose it as every
            other grasp. Before any grasp the belief is the prior, the same for every object,
            so the first choice is one number to tune on validation objects; and a one-step
            preposterior is myopic there: it values a cheap first touch without counting the
            decisive grasp that must follow it on the objects it cannot settle.
        reveal_shape: Whether, before any grasp, the preposterior takes the next grasp to
            reveal the shape (default True): the cost of ending after it is averaged over
            the shape probabilities with the shape known, as every profile's estimator names
            the shape of (nearly) every grasp. After a grasp the belief's shape probabilities
            already carry that, and they are used as they are.
        horizon: The most grasps of one profile a probe's plan looks ahead; None (default):
            ``max_probes``, any plan the budget allows; 1: the one-step preposterior. A profile
            is worth the best of its plans of 1 to h more grasps (no more than ``max_probes``
            leaves), each valued as one grasp is (:meth:`preposterior` with ``count``) less
            that many probes' cost: the value of information is not concave in the grasps
            bought, so one grasp can be worth less than its price where two or three are
            worth more (the KG(*) policy of Frazier and Powell, 2010). A plan that beats
            ending now is a policy that does, so probing on it is never worse by the model.
        success: How often a grip the grip rule claims holds does hold, per profile
            (:class:`decide.SuccessCalibration`, fitted on validation banks); None (default):
            the claim as it is. With it, the cost of gripping now is that of the claim mapped
            by the belief's leading profile, and a plan's cost of ending that of the claims
            mapped by the profile leading after it (:func:`decide.success_calibration.leading_profile`).
            Before any grasp the prior's claim is used as it is.
        bounded: Whether a decision gives up plans by a bound on their net saving (default
            True; module docstring); False works every plan out in full, for checking and
            timing: the same choice, slower.
    """

    name = "active"

    def __init__(
        self,
        errors: ProfileErrorModel,
        correlation: ProfileCorrelation,
        prior: Belief | None,
        costs: CostConfig | None = None,
        grip: GripConfig | None = None,
        *,
        profiles: Sequence[str] | None = None,
        durations: Mapping[str, float] | None = None,
        max_probes: int = DEFAULT_MAX_PROBES,
        nodes: int = QUADRATURE_NODES,
        abstain: bool = True,
        max_shift: float | None = None,
        opening: str | None = None,
        reveal_shape: bool = True,
        horizon: int | None = None,
        success: SuccessCalibration | None = None,
        bounded: bool = True,
    ) -> None:
        if not isinstance(errors, ProfileErrorModel):
            raise TypeError(f"errors must be a ProfileErrorModel, got {type(errors).__name__}")
        if not isinstance(correlation, ProfileCorrelation):
            raise TypeError(f"correlation must be a ProfileCorrelation, got {type(correlation).__name__}")
        if prior is not None and not isinstance(prior, Belief):
            raise TypeError(f"prior must be a Belief or None, got {type(prior).__name__}")
        if not isinstance(abstain, bool):
            raise ValueError(f"abstain must be True or False, got {abstain!r}")
        if not isinstance(reveal_shape, bool):
            raise ValueError(f"reveal_shape must be True or False, got {reveal_shape!r}")
        if not isinstance(bounded, bool):
            raise ValueError(f"bounded must be True or False, got {bounded!r}")
        self.bounded = bounded
        if success is not None and not isinstance(success, SuccessCalibration):
            raise TypeError(f"success must be a SuccessCalibration or None, got {type(success).__name__}")
        self.reveal_shape = reveal_shape
        self.success = success
        self.errors, self.correlation, self.prior = errors, correlation, prior
        self.profiles = tuple(errors.profiles if profiles is None else profiles)
        if not self.profiles:
            raise ValueError("an active planner needs at least one profile to probe with")
        for p in self.profiles:
            errors.check_profile(p)
            correlation.index(p)
            if success is not None:
                success._row(p)
        if opening is not None and opening not in self.profiles:
            raise ValueError(f"opening profile {opening!r} is not one of the planner's profiles {list(self.profiles)}")
        self.opening = opening
        self.costs = costs if costs is not None else CostConfig()
        self.grip = grip if grip is not None else GripConfig()
        self.abstain = abstain
        self.max_shift = _check_max_shift(max_shift)
        self.max_probes = _check_count(max_probes, "max_probes")
        self.horizon = self.max_probes if horizon is None else _check_count(horizon, "horizon")
        if durations is None:
            self.probe_costs = {p: self.costs.c_probe for p in self.profiles}
        else:
            missing = [p for p in self.profiles if p not in durations]
            if missing:
                raise ValueError(f"durations lack profiles {missing} (given: {sorted(durations)})")
            self.probe_costs = {p: self.costs.probe_cost(durations[p]) for p in self.profiles}
        x, w = np.polynomial.hermite_e.hermegauss(_check_count(nodes, "nodes"))
        self._x = x
        self._nodes = tuple(float(v) for v in x)
        self._weights = tuple(float(v) for v in w / w.sum())
        self._w = w / w.sum()
        self._node_order = tuple(int(j) for j in np.argsort(-self._w, kind="stable"))
        self._one_end_order = tuple((0, j) for j in self._node_order)
        self._c = np.array(correlation.matrix)
        self._lam0 = 0.0 if prior is None else 1.0 / prior.stiffness_var
        self._before_any: dict[Belief, ActiveAction] = {}  # the first choice: one per prior, not per object
        if prior is not None and opening is None:
            # Worked out here, once, so the loop's first decision does not wait on the prior's
            # wide quadrature (about a millisecond: every profile's nodes).
            self._before_any[prior] = self._decide(prior, ())

    def reset(self) -> None:
        """Nothing per object to forget (the first choice depends on the prior only, and is kept)."""

    def clear_memo(self) -> None:
        """Forget the remembered first choices (benchmarks time the planner working one out)."""
        self._before_any.clear()

    def decide(self, belief: Belief, grasps: Grasps = ()) -> ActiveAction:
        """Probe with the profile of the largest net saving if it is > 0, else grip or abstain (the cheaper).

        Before any grasp the belief is the prior, the same for every object: that answer is
        worked out once, when the planner is built (for another belief with no grasps, at its
        first call), and remembered.
        """
        _check_belief(belief)
        grasps = _checked_grasps(grasps, self.correlation)
        n = len(grasps)
        if n == 0 and self.opening is not None:
            return Probe(self.opening)
        if n == 0:
            hit = self._before_any.get(belief)
            if hit is None:
                hit = self._before_any[belief] = self._decide(belief, grasps)
            return hit
        return self._decide(belief, grasps)

    def _decide(self, belief: Belief, grasps: tuple[tuple[str, Belief], ...]) -> ActiveAction:
        n = len(grasps)
        if n and _too_unfamiliar(belief, self.max_shift):
            return Abstain()
        choice = grip_rule(belief, self.grip)
        gains = profile_gains(grasps, self.prior) if self.success is not None else {}
        grip_cost = self.costs.c_fail * (1.0 - self._rate(choice.p_success, gains))
        stop_cost = min(grip_cost, self.costs.c_abstain) if self.abstain else grip_cost
        stop: Grip | Abstain = Abstain() if self.abstain and self.costs.c_abstain < grip_cost else Grip(choice.depth_m)
        if n >= self.max_probes or stop_cost <= min(self.probe_costs.values()):
            return stop
        if self.bounded:
            best = self._best_probe(belief, grasps, choice.p_success, gains)
        else:
            best, value = None, 0.0
            for p, net in self.net_savings(belief, grasps, choice.p_success).items():
                if net > value:
                    best, value = p, net
        return stop if best is None else Probe(best)

    def _best_probe(
        self, belief: Belief, grasps: tuple[tuple[str, Belief], ...], p_now: float, gains: Mapping[str, float]
    ) -> str | None:
        """The profile :meth:`net_savings` ranks first (the first named on a tie) if its net saving is > 0, else None.

        The same answer as the argmax of :meth:`net_savings`, without working out every plan's
        every node: each node's cost of ending is >= 0, so the net saving of a plan whose nodes
        are known in part is at most ``stop - (their weighted sum) - n cost``, and a plan whose
        bound falls below the best net saving so far cannot be chosen. Plans are taken in the
        order of their bound from the nodes of largest weight, and each plan's nodes in the
        order of their weight, so the best plan is usually met first and the others are
        given up after a node or two. Before any grasp a plan's expectation is over the shapes
        the grasp reveals (:meth:`_ends`), and its nodes are taken over every shape, by their
        weight times the shape's probability. A plan not given up is worked out in full, to
        the bits :meth:`net_savings` gives it.
        """
        c_fail = self.costs.c_fail
        c_abstain = self.costs.c_abstain if self.abstain else math.inf
        stop = min(c_fail * (1.0 - self._rate(p_now, gains)), c_abstain)
        slack = PRUNE_SLACK * c_fail  # the rounding of a node's cost of ending (a mapped claim a bit over 1)
        longest = max(1, min(self.horizon, self.max_probes - len(grasps)))
        ends = self._ends(belief, grasps)
        weights = [q for q, _ in ends]
        # (end, node) pairs in the order of their weight in the expectation
        if len(ends) == 1:
            order = self._one_end_order
        else:
            order = sorted(
                ((e, j) for e in range(len(ends)) for j in self._node_order),
                key=lambda ej: -weights[ej[0]] * self._weights[ej[1]],
            )

        rate = None if self.success is None else self.success.rate
        node_weights, fsum, single = self._weights, math.fsum, len(ends) == 1

        def expected(parts: list[list[float]]) -> float:
            if single:  # 0.0 + 1.0 * fsum: the same bits (inlined where it is hot)
                return fsum(parts[0])
            total = 0.0  # net_savings' sum over the ends, to the bit
            for q, part in zip(weights, parts, strict=True):
                total += q * fsum(part)
            return total

        plans: list[tuple[float, _Plan]] = []
        for i, p in enumerate(self.profiles):
            terms = self._plan_terms(belief, grasps, p)
            if terms is None:  # its net saving is -cost <= 0: never chosen
                continue
            for count in range(1, longest + 1):
                sd, var_post = self._after(belief, terms, count)
                if sd == 0.0:  # saving 0, net -count cost <= 0
                    continue
                lead = None
                if rate is not None:
                    lead = leading_profile({**gains, p: gains.get(p, 0.0) + count * terms[0]})
                values = [_node_values(end, sd, var_post, self.grip, self._nodes) for _, end in ends]
                plan = _Plan(i, p, count * self.probe_costs[p], values, lead, [[] for _ in ends])
                for e, j in order[:BOUND_NODES]:  # (the same term as in the loop below)
                    v = values[e][j]
                    term = node_weights[j] * min(c_fail * (1.0 - (v if lead is None else rate(lead, v))), c_abstain)
                    plan.known[e].append(term)
                plans.append(((stop - (fsum(plan.known[0]) if single else expected(plan.known))) - plan.cost, plan))
        plans.sort(key=lambda item: -item[0])  # stable: ties keep the profiles' order
        best, best_i, value = None, -1, 0.0
        for bound, plan in plans:
            if bound <= value - slack:
                break  # this plan and every later one (bounds in decreasing order) cannot win
            values, lead, known = plan.values, plan.lead, plan.known
            for e, j in order[BOUND_NODES:]:
                v = values[e][j]
                term = node_weights[j] * min(c_fail * (1.0 - (v if lead is None else rate(lead, v))), c_abstain)
                known[e].append(term)
                if (stop - (fsum(known[0]) if single else expected(known))) - plan.cost <= value - slack:
                    break
            else:  # every node summed (fsum is exactly rounded): net_savings' net saving, to the bit
                net = (stop - expected(known)) - plan.cost
                if net > value or (net == value and best is not None and plan.index < best_i):
                    best, best_i, value = plan.profile, plan.index, net
        return best

    def net_savings(self, belief: Belief, grasps: Grasps = (), p_now: float | None = None) -> dict[str, float]:
        """Per profile: the expected drop in the cost of ending from its best plan (``horizon``), less its cost."""
        if p_now is None:
            p_now = grip_rule(belief, self.grip).p_success
        gains = profile_gains(grasps, self.prior) if self.success is not None else {}
        c_fail = self.costs.c_fail
        c_abstain = self.costs.c_abstain if self.abstain else math.inf
        stop = min(c_fail * (1.0 - self._rate(p_now, gains)), c_abstain)
        ends = self._ends(belief, grasps)
        longest = max(1, min(self.horizon, self.max_probes - len(grasps)))
        out = {}
        for p in self.profiles:
            terms = self._plan_terms(belief, grasps, p)
            if terms is None:  # its grasps add nothing: no plan saves, the shortest costs least
                out[p] = -self.probe_costs[p]
                continue
            best = -math.inf
            for count in range(1, longest + 1):
                sd, var_post = self._after(belief, terms, count)
                saving = 0.0
                if sd > 0.0:
                    lead = None
                    if self.success is not None:
                        lead = leading_profile({**gains, p: gains.get(p, 0.0) + count * terms[0]})
                    expected = 0.0
                    for q, end in ends:
                        after = _node_success(end, sd, var_post, self.grip, self._nodes)
                        if lead is not None:
                            after = [self.success.rate(lead, v) for v in after]
                        expected += q * math.fsum(
                            w * min(c_fail * (1.0 - s), c_abstain) for s, w in zip(after, self._weights, strict=True)
                        )
                    saving = stop - expected
                best = max(best, saving - count * self.probe_costs[p])
            out[p] = best
        return out

    def _ends(self, belief: Belief, grasps: Grasps) -> list[tuple[float, Belief]]:
        """The beliefs a plan's cost of ending is averaged over, with their weights.

        Before any grasp, the next one reveals the shape (``reveal_shape``): each shape's
        probability, with the shape known; otherwise the belief itself.
        """
        if self.reveal_shape and not grasps:
            n_shapes = len(belief.shape_probs)
            return [
                (q, Belief(belief.stiffness_mean, belief.stiffness_var, tuple(float(j == s) for j in range(n_shapes))))
                for s, q in enumerate(belief.shape_probs)
                if q > 0.0
            ]
        return [(1.0, belief)]

    def _rate(self, claim: float, gains: Mapping[str, float]) -> float:
        """The claim mapped by the leading profile of ``gains`` (as it is without a calibration or a grasp)."""
        if self.success is None:
            return claim
        lead = leading_profile(gains)
        return claim if lead is None else self.success.rate(lead, claim)

    def preposterior(self, belief: Belief, grasps: Grasps, profile: str, count: int = 1) -> tuple[float, float]:
        """The model of ``count`` more ``profile`` grasps: spread of the next fused mean, and the next variance.

        Returns:
            ``(sd, var)`` as :meth:`decide.ExpectedCostPlanner.preposterior`: ``(0, current
            variance)`` for grasps expected to add nothing.
        """
        terms = self._plan_terms(belief, grasps, profile)
        if terms is None:
            return 0.0, belief.stiffness_var
        return self._after(belief, terms, _check_count(count, "count"))

    def _plan_terms(self, belief: Belief, grasps: Grasps, profile: str) -> tuple[float, float, float, float] | None:
        """What the fused precision's gain from more ``profile`` grasps depends on, or None if they add nothing.

        ``(g, t, s, rho)``: a grasp's likelihood precision g, ``t = r^T R^-1 a`` and ``s = r^T
        R^-1 r`` of the grasps kept (NaN: none kept), and the profile's own correlation. n more
        grasps, each correlated rho with the others, gain (Schur complement of R extended by
        them) ``(sqrt(g) - t)^2 n / ((1 - rho) + n (rho - s))``, the module docstring's at n = 1.
        """
        lam0 = self._lam0
        gain = self.expected_precision(profile, belief) - lam0
        if gain <= 0.0:
            return None
        q = self.correlation.index(profile)
        kept = [(p, 1.0 / b.stiffness_var - lam0) for p, b in grasps]
        kept = [(p, g) for p, g in kept if g > 0.0]
        if not kept:
            return gain, math.nan, math.nan, float(self._c[q, q])
        rows = [self.correlation.index(p) for p, _ in kept]
        if len(rows) == 1:  # R = [1]: the solve below, without its overhead (the same bits)
            c, a0 = float(self._c[rows[0], q]), math.sqrt(kept[0][1])
            return gain, c * a0, c * c, float(self._c[q, q])
        r_mat = self._c[np.ix_(rows, rows)]
        np.fill_diagonal(r_mat, 1.0)
        r = self._c[rows, q]
        a = np.sqrt([g for _, g in kept])
        solved = np.linalg.solve(r_mat, np.column_stack([a, r]))
        return gain, float(r @ solved[:, 0]), float(r @ solved[:, 1]), float(self._c[q, q])

    @staticmethod
    def _after(belief: Belief, terms: tuple[float, float, float, float], count: int) -> tuple[float, float]:
        gain, t, s, rho = terms
        var = belief.stiffness_var
        if math.isnan(t):  # no grasp kept: n grasps correlated rho
            den = 1.0 + (count - 1) * rho
            if den <= 0.0:  # a correlation no n grasps can have: count them as adding nothing
                return 0.0, var
            d_lambda = gain * count / den
        else:
            num = math.sqrt(gain) - t
            # One grasp: the module docstring's form as it stands (the same bits as ever).
            den = 1.0 - s if count == 1 else ((1.0 - rho) + count * (rho - s)) / count
            if den <= 0.0:  # the new grasps' error is (numerically) one the grasps made already carry
                return 0.0, var
            d_lambda = num * num / den
        var_post = 1.0 / (1.0 / var + d_lambda)
        return math.sqrt(var * d_lambda * var_post), var_post

    def expected_precision(self, profile: str, belief: Belief) -> float:
        """The precision (1 / mean squared error) of a next ``profile`` grasp, averaged over the belief's k.

        Gauss-Hermite nodes of the belief's stiffness; the error model holds its end knots beyond them.
        """
        k = belief.stiffness_mean + belief.std * self._x
        return self.errors.precision(profile, k, self._w, belief.shape_probs)

    def __repr__(self) -> str:
        return (
            f"ActivePlanner(profiles={list(self.profiles)}, costs={self.costs}, max_probes={self.max_probes}, "
            f"abstain={self.abstain}, max_shift={self.max_shift}, opening={self.opening!r},"
            f" reveal_shape={self.reveal_shape}, horizon={self.horizon})"
        )


class SingleProfile:
    """A single-profile planner (:class:`decide.Planner`) in the active loop: it probes with one profile.

    Before the first grasp it probes with ``profile``; after ``n`` grasps it answers the
    wrapped planner's ``decide(belief, n)``, a :class:`decide.Reprobe` becoming ``Probe(profile)``.
    """

    def __init__(self, planner: Planner, profile: str) -> None:
        if not callable(getattr(planner, "decide", None)) or not callable(getattr(planner, "reset", None)):
            raise TypeError(f"planner must have decide() and reset(), got {type(planner).__name__}")
        self.planner = planner
        self.profile = Probe(profile).profile
        self.name = f"{getattr(planner, 'name', type(planner).__name__)}@{profile}"

    def reset(self) -> None:
        """Reset the wrapped planner."""
        self.planner.reset()

    def decide(self, belief: Belief, grasps: Grasps = ()) -> ActiveAction:
        """``Probe(profile)`` before any grasp, else the wrapped planner's answer."""
        if not grasps:
            return Probe(self.profile)
        action = self.planner.decide(belief, len(grasps))
        return Probe(self.profile) if isinstance(action, Reprobe) else action

    def __repr__(self) -> str:
        return f"SingleProfile({self.planner!r}, {self.profile!r})"


@dataclass(frozen=True)
class ActiveResult(ObjectResult):
    """:class:`decide.ObjectResult` with the profile of each grasp made, in order."""

    profiles: tuple[str, ...] = ()


def run_active_object(
    planner: object,
    source: ProfileBanks,
    obj: int,
    *,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    max_probes: int = DEFAULT_MAX_PROBES,
) -> ActiveResult:
    """One object: ask before every grasp, grasp with the profile asked for, fuse, until a grip or hand-over.

    A probe asked for at the limit (``max_probes``, or the fewest grasps a bank holds) grips
    at the grip rule's depth instead, as :func:`decide.run_object` does. The cost is each
    grasp's :meth:`CostConfig.probe_cost` plus ``c_fail`` for a crush or a drop, ``c_abstain``
    for a hand-over.

    Raises:
        ValueError: For a probe of a profile the source holds no bank of.
        TypeError: For an answer that is none of Probe, Grip or Abstain.
    """
    grip = grip or GripConfig()
    costs = costs or CostConfig()
    limit = min(_check_count(max_probes, "max_probes"), source.max_probes)
    truth = source.truth(obj)
    planner.reset()
    grasps: list[tuple[str, Belief]] = []
    belief = source.prior
    if belief is None:
        raise ValueError("the active loop needs the sources' training prior: it is the belief before any grasp")
    end = None
    while end is None:
        action = planner.decide(belief, tuple(grasps))
        if isinstance(action, Probe):
            source.bank(action.profile)  # a clear error for a profile without a bank, at the limit too
            if len(grasps) < limit:
                grasps.append((action.profile, source.probe(obj, action.profile, len(grasps))))
                belief = fuse_profiles(grasps, source.prior, correlation=source.correlation)
                continue
            action = Reprobe()  # at the limit: the shared step grips at the grip rule's depth
        elif not isinstance(action, Grip | Abstain):
            raise TypeError(
                f"planner {planner!r} returned {action!r}; expected Probe(profile), Grip(depth_m) or Abstain()"
            )
        end = episode_step(action, belief, len(grasps), len(grasps), truth, grip, planner)
    depth, outcome = end
    profiles = tuple(p for p, _ in grasps)
    return ActiveResult(obj, len(grasps), depth, outcome, active_cost(outcome, profiles, source, costs), obj, profiles)


def run_active_policy(
    planner: object, source: ProfileBanks, objects: Sequence[int] | None = None, **kwargs: object
) -> list[ActiveResult]:
    """:func:`run_active_object` on every object (or on ``objects``)."""
    objects = range(source.n_objects) if objects is None else objects
    return [run_active_object(planner, source, i, **kwargs) for i in objects]


def active_cost(outcome: Outcome, profiles: Sequence[str], source: ProfileBanks, costs: CostConfig) -> float:
    """Each grasp's probe cost (by its profile's duration) plus the end's cost."""
    return math.fsum(source.probe_cost(p, costs) for p in profiles) + realised_cost(outcome, 0, costs)


def _checked_grasps(grasps: Grasps, correlation: ProfileCorrelation) -> tuple[tuple[str, Belief], ...]:
    out = tuple(grasps)
    for i, pair in enumerate(out):
        if not (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[1], Belief)):
            raise TypeError(f"grasps[{i}] must be a (profile name, Belief) pair, got {pair!r}")
        correlation.index(pair[0])
    return out


__all__ = [
    "ActivePlanner",
    "ActiveResult",
    "Probe",
    "ProfileErrorModel",
    "SingleProfile",
    "active_cost",
    "run_active_object",
    "run_active_policy",
]
