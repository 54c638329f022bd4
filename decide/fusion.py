r"""Bayesian fusion of the beliefs from several grasps of one object.

Each grasp's belief is a posterior: the estimator's training prior times that grasp's
likelihood. Fusing n grasps multiplies the n posteriors and divides the prior out n - 1
times, so that it is counted once. Written per grasp, that is the prior times n
*likelihoods* ``L_i = b_i / prior``; this module works in that form.

Stiffness (information form, for grasp i with mean m_i and variance v_i, prior m_0, v_0)::

    g_i   = max(1/v_i - 1/v_0, 0)             # precision gain of grasp i over the prior
    eta_i = m_i/v_i - m_0/v_0   if g_i > 0 else 0

A grasp whose variance is at or above the prior's adds no stiffness information (flat
likelihood) and is left out entirely. The remaining m grasps are pseudo-measurements
``z_i = eta_i / g_i`` with variance ``r_i = 1 / g_i``. With errors equicorrelated at
``rho`` (covariance ``Sigma_ij = sqrt(r_i r_j) (rho + (1 - rho) delta_ij)``), generalised
least squares over them gives, with ``a_i = sqrt(g_i)`` and ``c = rho / (1 + (m - 1) rho)``
(from ``R^-1 = [I - c 1 1^T] / (1 - rho)`` for the equicorrelation matrix R)::

    Lambda = (sum g_i - c (sum a_i)^2) / (1 - rho)                 # = 1^T Sigma^-1 1
    H      = (sum eta_i - c (sum a_i) (sum eta_i / a_i)) / (1 - rho)   # = 1^T Sigma^-1 z
    precision = 1/v_0 + Lambda,   mean = (m_0/v_0 + H) / precision

With rho = 0 this is ``precision = sum 1/v_i - (n - 1)/v_0`` and
``mean = (sum m_i/v_i - (n - 1) m_0/v_0) / precision`` (all grasps sharper than the prior).
Without a prior the grasps are the likelihoods themselves: ``g_i = 1/v_i``,
``eta_i = m_i/v_i`` and no prior term. GLS weights can be negative for a grasp much noisier
than the rest (``a_i < c sum a``); the fused mean may then leave the range of the grasp means.

Shape (categorical), with every probability floored at :data:`SHAPE_PROB_FLOOR`::

    log post_s = log prior_s + tau sum_i (log p_is - log prior_s),    tau = 1 / (1 + (m_s - 1) rho)

normalised, where m_s counts the grasps whose floored probabilities are not proportional to
the prior's (the informative ones). Without a prior, the uniform distribution takes the
prior's place. tau is the effective-sample-size argument: m equicorrelated measurements
carry the information of ``m / (1 + (m - 1) rho)`` independent ones, and it is exactly the
factor GLS applies to m equally precise Gaussian grasps. With rho = 0 this is the product of
the grasps divided by the prior ``n - 1`` times.

Shift score (familiarity), over the grasps that carry one::

    shift = fsum(s_i) / m        (None when no grasp carries a score)

The mean, not the maximum. A shift score measures the object and the sensing conditions,
which every grasp of one object shares; the grasps differ only by pose jitter and sensor
noise. Their mean estimates the object's own score with noise that shrinks as grasps are
added, so a bound on it (:class:`decide.ThresholdPlanner`'s ``max_shift``) means the same at
any number of grasps. The maximum of m noisy scores grows with m even on a familiar object
(P(max > b) = 1 - (1 - q)^m), so a bound on it would abstain more the more a planner
probes, and one pose glitch would decide for every later grasp. Grasps without a score are
left out (absent is not evidence of familiarity); the prior's score, if any, is ignored:
the prior is not a grasp.

All sums use :func:`math.fsum` (exactly rounded), so the result does not depend on the order
of the grasps, to the last bit.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

from decide.beliefs import N_SHAPES, Belief

SHAPE_PROB_FLOOR = 1e-6
"""Floor on every shape probability before the product, so that confident, conflicting
grasps (one says p = 0, another p = 1) give a defined posterior (the fusion of docs/decisions.md)."""

_UNIFORM_LOG = (-math.log(N_SHAPES),) * N_SHAPES


def fuse(beliefs: Iterable[Belief], prior: Belief | None = None, *, rho: float = 0.0) -> Belief:
    """Posterior over one object after several grasps (closed forms in the module docstring).

    Args:
        beliefs: One belief per grasp of the object, at least one, in any order.
        prior: The estimator's training prior, contained in every grasp's belief; it is
            divided out ``n - 1`` times. ``None``: the beliefs are independent likelihoods.
        rho: Correlation of the grasps' stiffness errors, in [0, 1); 0 is independent.

    Returns:
        The fused belief; its shift score is the mean of the grasps' scores (None if no grasp
        has one; the rule and why it is the mean are in the module docstring).

    Raises:
        TypeError: If ``beliefs`` is not an iterable of :class:`Belief`, or ``prior`` is
            neither ``None`` nor a :class:`Belief`.
        ValueError: If ``beliefs`` is empty or ``rho`` is not a number in [0, 1).
    """
    grasps = _check_beliefs(beliefs)
    if prior is not None and not isinstance(prior, Belief):
        raise TypeError(f"prior must be a Belief or None, got {type(prior).__name__}")
    rho = _check_rho(rho)
    lam0, eta0, ref = _prior_terms(prior)
    gains, infos = _stiffness_terms(grasps, lam0, eta0)
    mean, var = _stiffness_posterior(gains, infos, prior, lam0, eta0, rho)
    probs = _shape_posterior(_shape_ratios(grasps, ref), ref, rho)
    return Belief(mean, var, probs, _shift_mean([b.shift for b in grasps if b.shift is not None]))


class PrefixFusion:
    """:func:`fuse` of the first n grasps of one object, for every n, each grasp's terms worked out once.

    A closed-loop sweep asks for every prefix of an object's grasps; :func:`fuse` of prefix n
    works out the n grasps' gains and log-ratios again each time. This keeps each grasp's terms,
    in the order added, and ``fused(n)`` sums the first n of them with the same exactly rounded
    sums, so it is ``fuse(grasps[:n], prior, rho=rho)`` to the last bit (the fusion tests assert it).

    Args:
        prior: The prior, as given to :func:`fuse`.
        rho: The equicorrelation, as given to :func:`fuse`.
    """

    def __init__(self, prior: Belief | None = None, rho: float = 0.0) -> None:
        if prior is not None and not isinstance(prior, Belief):
            raise TypeError(f"prior must be a Belief or None, got {type(prior).__name__}")
        self.prior = prior
        self.rho = _check_rho(rho)
        self._lam0, self._eta0, self._ref = _prior_terms(prior)
        self._gains: list[float] = []
        self._infos: list[float] = []
        self._ratios: list[list[float]] = []
        self._scores: list[float] = []
        # per prefix length: how many of its grasps are in each list
        self._counts: list[tuple[int, int, int]] = [(0, 0, 0)]

    def __len__(self) -> int:
        """Grasps added."""
        return len(self._counts) - 1

    def add(self, belief: Belief) -> None:
        """Add the object's next grasp."""
        grasp = _check_beliefs((belief,))
        gains, infos = _stiffness_terms(grasp, self._lam0, self._eta0)
        self._gains += gains
        self._infos += infos
        self._ratios += _shape_ratios(grasp, self._ref)
        if belief.shift is not None:
            self._scores.append(belief.shift)
        self._counts.append((len(self._gains), len(self._ratios), len(self._scores)))

    def fused(self, n: int) -> Belief:
        """The fused belief of the first ``n`` grasps (1 <= n <= ``len(self)``)."""
        if not 1 <= n < len(self._counts):
            raise ValueError(f"n={n!r} must be a number of grasps added, 1..{len(self)}")
        m, k, j = self._counts[n]
        mean, var = _stiffness_posterior(self._gains[:m], self._infos[:m], self.prior, self._lam0, self._eta0, self.rho)
        probs = _shape_posterior(self._ratios[:k], self._ref, self.rho)
        return Belief(mean, var, probs, _shift_mean(self._scores[:j]))


def _shift_mean(scores: list[float]) -> float | None:
    if not scores:
        return None
    mean = math.fsum(scores) / len(scores)
    # The division rounds: three grasps scored 0.8 give 0.8000000000000002, above every score.
    return min(max(mean, min(scores)), max(scores))


def _prior_terms(prior: Belief | None) -> tuple[float, float, tuple[float, ...]]:
    """The prior's stiffness precision and information, and the floored log shape probabilities to compare with.

    Without a prior: no precision or information, and the uniform shape distribution.
    """
    if prior is None:
        return 0.0, 0.0, _UNIFORM_LOG
    lam0 = 1.0 / prior.stiffness_var
    floor = SHAPE_PROB_FLOOR
    ref = tuple(math.log(p if p > floor else floor) for p in prior.shape_probs)
    return lam0, prior.stiffness_mean * lam0, ref


def _stiffness_terms(grasps: tuple[Belief, ...], lam0: float, eta0: float) -> tuple[list[float], list[float]]:
    """Precision gains and information of the grasps that carry stiffness information, in order."""
    gains: list[float] = []
    infos: list[float] = []
    for b in grasps:
        lam = 1.0 / b.stiffness_var
        g = lam - lam0
        if g > 0.0:  # at or above the prior's variance: no information (clamped gain)
            gains.append(g)
            infos.append(b.stiffness_mean * lam - eta0)
    return gains, infos


def _stiffness_posterior(
    gains: list[float], infos: list[float], prior: Belief | None, lam0: float, eta0: float, rho: float
) -> tuple[float, float]:
    m = len(gains)
    if m == 0:  # only possible with a prior
        assert prior is not None
        return prior.stiffness_mean, prior.stiffness_var
    s2 = math.fsum(gains)
    t2 = math.fsum(infos)
    if rho == 0.0 or m == 1:
        lam_l, info_l = s2, t2
    else:
        roots = [math.sqrt(g) for g in gains]
        s1 = math.fsum(roots)
        t1 = math.fsum(e / a for e, a in zip(infos, roots, strict=True))
        c = rho / (1.0 + (m - 1) * rho)
        lam_l = (s2 - c * s1 * s1) / (1.0 - rho)
        info_l = (t2 - c * s1 * t1) / (1.0 - rho)
        # Cauchy-Schwarz bounds Lambda below by sum g / (1 + (m - 1) rho) (equal when all g
        # are equal); the bound only guards the subtraction against rounding.
        lam_l = max(lam_l, s2 / (1.0 + (m - 1) * rho))
    precision = lam0 + lam_l
    return (eta0 + info_l) / precision, 1.0 / precision


def _shape_ratios(grasps: tuple[Belief, ...], ref: tuple[float, ...]) -> list[list[float]]:
    """Floored log shape ratios to the reference of the informative grasps, in order."""
    floor = SHAPE_PROB_FLOOR
    log = math.log
    ratios: list[list[float]] = []
    for b in grasps:
        lr = [log(p if p > floor else floor) - r for p, r in zip(b.shape_probs, ref, strict=True)]
        if max(lr) != min(lr):  # proportional to the reference: carries no information
            ratios.append(lr)
    return ratios


def _shape_posterior(ratios: list[list[float]], ref: tuple[float, ...], rho: float) -> tuple[float, ...]:
    m = len(ratios)
    tau = 1.0 / (1.0 + (m - 1) * rho) if m > 1 else 1.0
    return _normalised([r + tau * math.fsum([lr[s] for lr in ratios]) for s, r in enumerate(ref)])


def _normalised(logs: list[float]) -> tuple[float, ...]:
    """Probabilities from unnormalised log probabilities (shifted by their maximum first)."""
    top = max(logs)
    weights = [math.exp(v - top) for v in logs]
    total = math.fsum(weights)
    return tuple([w / total for w in weights])


def _check_beliefs(beliefs: Iterable[Belief]) -> tuple[Belief, ...]:
    if isinstance(beliefs, Belief):
        raise TypeError("beliefs must be a sequence of Belief (one per grasp), got a single Belief; wrap it in a list")
    try:
        grasps = tuple(beliefs)
    except TypeError:
        raise TypeError(f"beliefs must be an iterable of Belief, got {type(beliefs).__name__}") from None
    if not grasps:
        raise ValueError("beliefs is empty: fuse needs at least one grasp's belief")
    for i, b in enumerate(grasps):
        if not isinstance(b, Belief):
            raise TypeError(f"beliefs[{i}] must be a Belief, got {type(b).__name__}: {b!r}")
    return grasps


def _check_rho(rho: float) -> float:
    if isinstance(rho, bool) or not isinstance(rho, numbers.Real):
        raise ValueError(f"rho must be a number in [0, 1), got {rho!r}")
    value = float(rho)
    if not 0.0 <= value < 1.0:  # also refuses NaN
        raise ValueError(f"rho must be in [0, 1) (equicorrelation of the grasps' stiffness errors), got {rho!r}")
    return value
