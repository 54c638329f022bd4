"""The grip rule: the squeeze depth that maximises the success probability under a belief.

A grip at depth ``d`` succeeds on shape ``s`` exactly when the stiffness lies in
``[F_s / d, W F_s / d]`` (:mod:`decide.outcome`). Under a belief with stiffness Gaussian
``N(mu, sigma^2)`` and shape probabilities ``p_s``::

    P(success | d) = sum_s p_s [Phi((W F_s / d - mu) / sigma) - Phi((F_s / d - mu) / sigma)] / Phi(mu / sigma)

Treatment of k <= 0: stiffness is positive, so the Gaussian is *conditioned on k > 0*
(truncated at 0 and renormalised by ``Phi(mu / sigma)``). Every success window lies in
k > 0, so the truncation rescales all depths alike: it changes the reported probability,
never the chosen depth. A belief whose mean is negative still gets a finite, positive depth
(the window then sits in the exponential tail just above 0), however deep that is.

The maximiser is found in ``t = ln(1 / d)``. For one shape the optimum is closed form
(:func:`optimal_window_low`). The mixture's optimum lies between the per-shape optima
(outside that bracket every term moves the same way). When the shapes' windows can all
overlap (``max F / min F <= W`` over the shapes with p > 0, true for the default W = 2.25
and for W = 4), the success probability is unimodal in ``t`` and a safeguarded Newton
iteration on the log balance of its slope (:func:`_balance`) finds the maximum. (It is the
zero-noise success indicator, a unimodal step function of ``ln k - t`` in that case,
smoothed by the density of ``ln k``;
Ibragimov's theorem makes that unimodal wherever the density is log-concave, which holds for
k > mu / 2. Below that the argument is not a proof; a dense-grid search over thousands of
random beliefs, and the property test against a brute-force grid, found no exception.)

Otherwise (e.g. W = 1.5 with box and sphere both possible) the slope's sign is evaluated on
a set of points (a grid finer than the belief's relative spread and the window, the
per-shape optima, and the zero-noise window edges and their middles), every sign change from
rising to falling is climbed to its maximum, and the best maximum is kept.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.special import erfcx, log_ndtr, ndtr

from decide.beliefs import Belief
from decide.outcome import GripConfig

_INV_SQRT2 = 1.0 / math.sqrt(2.0)

KAPPA_TAIL = 30.0
"""Beyond mu / sigma < -KAPPA_TAIL, Phi(mu / sigma) nears underflow (erfc(21) ~ 1e-194), so
window probabilities are computed as ratios of scaled complementary error functions."""

T_TOL = 1e-9
"""Convergence of the maximiser in ln(1 / d): a relative depth change of 1e-9."""

SHARP_REL = 0.1
"""Relative spread sigma / mu below which a belief's success probability has near-flat tops."""

NEWTON_ACCEPT = 1e-6
"""A Newton step shorter than this (in ln(1 / d)) is taken as converged without another evaluation."""

MAX_ITERATIONS = 80
"""Newton/bisection steps per bracket; bisection alone needs ~30 to reach T_TOL."""


class GripChoice(NamedTuple):
    """The grip rule's answer.

    Attributes:
        depth_m: Squeeze depth beyond contact (m).
        p_success: Success probability of that depth under the belief.
    """

    depth_m: float
    p_success: float


def optimal_window_low(mu: float, sigma: float, window: float) -> float:
    """Lower window edge ``k_lo = F / d`` (N/m) that maximises ``P(k_lo <= k <= W k_lo)`` for one Gaussian.

    Setting the derivative to zero, ``W phi(beta) = phi(alpha)`` with ``alpha = (k_lo - mu) / sigma``
    and ``beta = (W k_lo - mu) / sigma``, gives ``beta^2 - alpha^2 = 2 ln W``, a quadratic in k_lo
    whose positive root is::

        k_lo = [mu + sqrt(mu^2 + 2 sigma^2 (W + 1) ln W / (W - 1))] / (W + 1)

    Args:
        mu: Mean stiffness (N/m), any finite value.
        sigma: Standard deviation (N/m), > 0.
        window: W > 1.

    Returns:
        The optimal lower edge, > 0; the shape-``s`` depth is ``F_s / k_lo``.
    """
    c = 2.0 * sigma * sigma * (window + 1.0) * math.log(window) / (window - 1.0)
    root = math.sqrt(mu * mu + c)
    if mu >= 0.0:
        return (mu + root) / (window + 1.0)
    # Same root without the cancellation of mu + root when mu < 0.
    return c / ((root - mu) * (window + 1.0))


def success_probability(
    belief: Belief, depth_m: float | Sequence[float] | np.ndarray, config: GripConfig | None = None
) -> float | np.ndarray:
    """Success probability of grips at ``depth_m`` under ``belief`` (vectorised over depths).

    Args:
        belief: The belief; its stiffness Gaussian is conditioned on k > 0.
        depth_m: One depth or an array of depths (m), each finite and >= 0 (0 never holds).
        config: Outcome parameters (default :class:`GripConfig()`).

    Returns:
        A float for a scalar depth, else an array of the depths' shape.
    """
    cfg = config if config is not None else _DEFAULT_GRIP
    depth = np.asarray(depth_m, dtype=float)
    if not np.all(np.isfinite(depth) & (depth >= 0.0)):
        raise ValueError(f"depths must be finite and >= 0 (m), got {depth_m!r}")
    mu, sigma = belief.stiffness_mean, belief.std
    kappa = -mu / sigma
    log_z = float(log_ndtr(mu / sigma))
    with np.errstate(divide="ignore"):
        inv = 1.0 / depth  # inf at depth 0: a window at infinite stiffness, never met
    total = np.zeros_like(depth)
    for p, force in zip(belief.shape_probs, cfg.f_hold_n, strict=True):
        if p == 0.0:
            continue
        a_norm = force * inv / sigma
        alpha = a_norm + kappa
        beta = cfg.window * a_norm + kappa
        with np.errstate(invalid="ignore", over="ignore"):
            # Above the mean, difference upper tails (accurate far out, and under any Z).
            upper = np.exp(log_ndtr(-alpha) - log_z) - np.exp(log_ndtr(-beta) - log_z)
            central = (ndtr(beta) - ndtr(alpha)) / math.exp(log_z)
        term = np.where(alpha >= 0.0, upper, central)
        total += p * np.where(np.isinf(inv), 0.0, term)
    out = np.clip(total, 0.0, 1.0)
    return float(out) if out.ndim == 0 else out


def grip_rule(belief: Belief, config: GripConfig | None = None) -> GripChoice:
    """The depth that maximises the success probability under ``belief``, and that probability.

    Args:
        belief: The (fused) belief over the object.
        config: Outcome parameters (default :class:`GripConfig()`).

    Returns:
        ``GripChoice(depth_m, p_success)``.
    """
    return _grip_choice(belief, config if config is not None else _DEFAULT_GRIP)


GRIP_CACHE_SIZE = 1 << 16
"""Grip-rule answers remembered (beliefs and configs are frozen values): a closed-loop sweep
asks the same fused belief once per planner setting, about 70 times."""


@functools.lru_cache(maxsize=GRIP_CACHE_SIZE)
def _grip_choice(belief: Belief, cfg: GripConfig) -> GripChoice:
    t, p = best_log_inverse_depth(belief.stiffness_mean, belief.std, belief.shape_probs, cfg.f_hold_n, cfg.window)
    return GripChoice(math.exp(-t), p)


def clear_grip_cache() -> None:
    """Forget the grip rule's remembered answers (benchmarks time it uncached)."""
    _grip_choice.cache_clear()


def best_log_inverse_depth(
    mu: float, sigma: float, probs: Sequence[float], forces: Sequence[float], window: float
) -> tuple[float, float]:
    """Core of :func:`grip_rule` on plain numbers (no validation), for planners' inner loops.

    Args:
        mu: Mean stiffness (N/m).
        sigma: Standard deviation (N/m), > 0.
        probs: Shape probabilities, aligned with ``forces``.
        forces: Holding forces (N), > 0.
        window: W > 1.

    Returns:
        ``(t, p)``: the maximiser ``t = ln(1 / depth)`` and the success probability there.
    """
    return _best(mu, sigma, window, _shape_terms(sigma, probs, forces, window))


def best_success_at_means(
    mus: Sequence[float], sigma: float, probs: Sequence[float], forces: Sequence[float], window: float
) -> tuple[float, ...]:
    """``best_log_inverse_depth(mu, sigma, ...)[1]`` for every mean in ``mus``, to the last bit.

    What depends only on sigma and the shapes is worked out once (the preposterior asks for
    one sigma at many means).
    """
    return BestSuccessAtMeans(mus, sigma, probs, forces, window).all()


class BestSuccessAtMeans:
    """:func:`best_success_at_means`, each mean's value worked out when first asked for and kept.

    A planner that can settle a choice from a few of the means (a bound on the rest) asks
    for those only; every value is :func:`best_log_inverse_depth`'s to the last bit.
    """

    __slots__ = ("_means", "_sigma", "_window", "_terms", "_values")

    def __init__(
        self, mus: Sequence[float], sigma: float, probs: Sequence[float], forces: Sequence[float], window: float
    ) -> None:
        self._means = tuple(mus)
        self._sigma, self._window = sigma, window
        self._terms = _shape_terms(sigma, probs, forces, window)
        self._values: list[float | None] = [None] * len(self._means)

    def __len__(self) -> int:
        return len(self._means)

    def __getitem__(self, i: int) -> float:
        value = self._values[i]
        if value is None:
            value = self._values[i] = _best(self._means[i], self._sigma, self._window, self._terms)[1]
        return value

    def all(self) -> tuple[float, ...]:
        """Every mean's value, in order."""
        return tuple([self[i] for i in range(len(self._means))])


def _shape_terms(sigma: float, probs: Sequence[float], forces: Sequence[float], window: float) -> tuple:
    """The parts of :func:`best_log_inverse_depth` that do not depend on the mean."""
    active = [(p, f) for p, f in zip(probs, forces, strict=True) if p > 0.0]
    log_f = [math.log(f) for _, f in active]
    if len(active) == 1:
        return active, log_f, 0.0, 0.0, 0.0, None, 0.0
    log_w = math.log(window)
    log_sigma = math.log(sigma)
    terms = [(math.log(p) + lf - log_sigma, f / sigma) for (p, f), lf in zip(active, log_f, strict=True)]
    weighted = sum(p * lf for (p, _), lf in zip(active, log_f, strict=True))
    return active, log_f, max(log_f), min(log_f), log_w, terms, weighted


def _best(mu: float, sigma: float, window: float, shape_terms: tuple) -> tuple[float, float]:
    active, log_f, hi_f, lo_f, log_w, terms, weighted = shape_terms
    k_lo = optimal_window_low(mu, sigma, window)
    log_k = math.log(k_lo)
    if len(active) == 1:
        t = log_k - log_f[0]
        return t, _value(t, mu, sigma, active, window)
    t_min = log_k - hi_f
    t_max = log_k - lo_f
    kappa = -mu / sigma
    if hi_f - lo_f <= log_w:
        # Every pair of windows overlaps: unimodal. Start a sharp belief in the middle of the
        # zero-noise overlap of all windows, a broad one at the probability-weighted per-shape
        # optimum, and climb.
        if mu > 0.0 and sigma < SHARP_REL * mu:
            t0 = math.log(mu) - 0.5 * (hi_f + lo_f + log_w)
        else:
            t0 = log_k - weighted
        t0 = min(max(t0, t_min), t_max)
        r0, dr0 = _balance(t0, kappa, terms, window, log_w)
        if r0 == 0.0:
            return t0, _value(t0, mu, sigma, active, window)
        lo, hi = (t0, t_max) if r0 > 0.0 else (t_min, t0)
        t = _climb(t0, r0, dr0, lo, hi, kappa, terms, window, log_w)
        return t, _value(t, mu, sigma, active, window)
    return _multimodal(mu, sigma, active, window, kappa, terms, log_f, log_w, log_k, t_min, t_max)


GRID_POINTS_MAX = 257
"""Most uniform grid points over the bracket when the windows cannot all overlap."""


def _multimodal(
    mu: float,
    sigma: float,
    active: list[tuple[float, float]],
    window: float,
    kappa: float,
    terms: list[tuple[float, float]],
    log_f: list[float],
    log_w: float,
    log_k: float,
    t_min: float,
    t_max: float,
) -> tuple[float, float]:
    """Every local maximum, bracketed by sign changes of the slope on a set of points, then climbed."""
    spread = t_max - t_min
    # The success probability's features are as wide as the windows (ln W) or the belief's
    # relative spread (sigma / mu); sample each with ~4 points, within GRID_POINTS_MAX.
    rel = sigma / mu if mu > 0.0 else 1.0
    n_steps = max(1, min(GRID_POINTS_MAX - 1, math.ceil(spread / (0.25 * min(log_w, rel)))))
    step = spread / n_steps
    points = {t_min + i * step for i in range(n_steps)}
    points.add(t_max)
    points.update(log_k - lf for lf in log_f)
    if mu > 0.0:
        # Zero-noise limit: piecewise constant between window edges, so one sign change of the
        # slope at most between adjacent edges; edges and their middles bracket each maximum.
        log_mu = math.log(mu)
        edges = sorted(min(max(e, t_min), t_max) for lf in log_f for e in (log_mu - lf - log_w, log_mu - lf))
        points.update(edges)
        points.update(0.5 * (a + b) for a, b in zip(edges, edges[1:], strict=False))
    grid = sorted(points)
    sign = _balance_sign(np.array(grid), kappa, terms, window, log_w).tolist()
    tops = [t for t, sg in zip(grid, sign, strict=True) if sg == 0.0]
    if sign[0] < 0.0:
        tops.append(grid[0])
    if sign[-1] > 0.0:
        tops.append(grid[-1])
    for i in range(len(grid) - 1):
        if not (sign[i] > 0.0 and sign[i + 1] < 0.0):
            continue
        lo, hi = grid[i], grid[i + 1]
        r_lo, dr_lo = _balance(lo, kappa, terms, window, log_w)
        r_hi, dr_hi = _balance(hi, kappa, terms, window, log_w)
        if -r_hi < r_lo:  # start from the end nearer to the balance point
            tops.append(_climb(hi, r_hi, dr_hi, lo, hi, kappa, terms, window, log_w))
        else:
            tops.append(_climb(lo, r_lo, dr_lo, lo, hi, kappa, terms, window, log_w))
    best_t, best_p = t_min, -1.0
    for top in tops:
        p = _value(top, mu, sigma, active, window)
        if p > best_p:
            best_t, best_p = top, p
    return best_t, best_p


def _climb(
    t: float,
    r: float,
    dr: float,
    lo: float,
    hi: float,
    kappa: float,
    terms: list[tuple[float, float]],
    window: float,
    log_w: float,
) -> float:
    """Safeguarded Newton on the balance ``r`` inside ``[lo, hi]``, where r(lo) >= 0 >= r(hi)."""
    for _ in range(MAX_ITERATIONS):
        if dr < 0.0:
            t_new = t - r / dr
            if lo < t_new < hi:
                if abs(t_new - t) < NEWTON_ACCEPT:
                    # Quadratic convergence: the error after this step is far below T_TOL.
                    return t_new
            else:  # Newton left the bracket: bisect
                t_new = 0.5 * (lo + hi)
        else:  # r increasing here: Newton would head away from the maximum
            t_new = 0.5 * (lo + hi)
        if abs(t_new - t) < T_TOL:
            return t_new
        t = t_new
        r, dr = _balance(t, kappa, terms, window, log_w)
        if r > 0.0:
            lo = t
        elif r < 0.0:
            hi = t
        else:
            return t
        if hi - lo < T_TOL:
            break
    return t


def _balance(
    t: float, kappa: float, terms: list[tuple[float, float]], window: float, log_w: float
) -> tuple[float, float]:
    """Log balance of the slope in t of the success probability, and its derivative.

    With ``A = F e^t / sigma``, ``alpha = A + kappa`` and ``beta = W A + kappa``, the slope is
    ``P - N`` with ``P = sum_s p_s W A_s phi(beta_s)`` (upper edges entering) and
    ``N = sum_s p_s A_s phi(alpha_s)`` (lower edges leaving), up to a positive factor. The
    balance ``r = ln P - ln N`` has the slope's sign and, unlike the slope, is nearly linear
    around the maximiser even for sharp beliefs (Gaussian tails), so Newton converges in a few
    steps. Each side is an online log-sum-exp, exact where every density underflows.
    """
    exp = math.exp
    x = exp(t)
    ref_p = ref_n = -math.inf
    sp = mp = sn = mn = 0.0
    k2 = 2.0 * kappa
    shifted = kappa >= 0.0
    for lpc, c in terms:
        a_n = c * x
        wa = window * a_n
        alpha = a_n + kappa
        beta = wa + kappa
        base = lpc + t
        if shifted:  # drop the common exp(-kappa^2 / 2): alpha^2 - kappa^2 = A (A + 2 kappa)
            vn = base - 0.5 * a_n * (a_n + k2)
            vp = base + log_w - 0.5 * wa * (wa + k2)
        else:
            vn = base - 0.5 * alpha * alpha
            vp = base + log_w - 0.5 * beta * beta
        # 1 - A alpha and 1 - W A beta are d/dt of ln(A phi(alpha)) and ln(W A phi(beta)).
        if vn > ref_n:  # a new largest term: rescale the running sums to it
            scale = exp(ref_n - vn)
            sn = sn * scale + 1.0
            mn = mn * scale + 1.0 - a_n * alpha
            ref_n = vn
        else:
            w = exp(vn - ref_n)
            sn += w
            mn += w * (1.0 - a_n * alpha)
        if vp > ref_p:
            scale = exp(ref_p - vp)
            sp = sp * scale + 1.0
            mp = mp * scale + 1.0 - wa * beta
            ref_p = vp
        else:
            w = exp(vp - ref_p)
            sp += w
            mp += w * (1.0 - wa * beta)
    return (ref_p + math.log(sp)) - (ref_n + math.log(sn)), mp / sp - mn / sn


def _balance_sign(
    ts: np.ndarray, kappa: float, terms: list[tuple[float, float]], window: float, log_w: float
) -> np.ndarray:
    """Sign of the slope (of :func:`_balance`) at many points at once."""
    lpc = np.array([v for v, _ in terms])[:, None]
    c = np.array([v for _, v in terms])[:, None]
    a_n = c * np.exp(ts)[None, :]
    wa = window * a_n
    if kappa >= 0.0:
        la = -0.5 * a_n * (a_n + 2.0 * kappa)
        lb = -0.5 * wa * (wa + 2.0 * kappa)
    else:
        la = -0.5 * (a_n + kappa) ** 2
        lb = -0.5 * (wa + kappa) ** 2
    ln = lpc + ts + la
    lp = lpc + ts + log_w + lb
    top = np.maximum(ln.max(axis=0), lp.max(axis=0))
    return np.sign(np.exp(lp - top).sum(axis=0) - np.exp(ln - top).sum(axis=0))


def _value(t: float, mu: float, sigma: float, active: list[tuple[float, float]], window: float) -> float:
    """Success probability at ``t = ln(1 / d)``: sum of window masses over Phi(mu / sigma)."""
    x = math.exp(t)
    kappa = -mu / sigma
    total = 0.0
    if kappa > KAPPA_TAIL:
        # erfc(z) = erfcx(z) exp(-z^2); the exp(-kappa^2 / 2) common to all terms cancels.
        ek = float(erfcx(kappa * _INV_SQRT2))
        for p, f in active:
            a_n = f * x / sigma
            wa = window * a_n
            lo = float(erfcx((a_n + kappa) * _INV_SQRT2)) * math.exp(-0.5 * a_n * (a_n + 2.0 * kappa))
            hi = float(erfcx((wa + kappa) * _INV_SQRT2)) * math.exp(-0.5 * wa * (wa + 2.0 * kappa))
            total += p * (lo - hi)
        return min(max(total / ek, 0.0), 1.0)
    for p, f in active:
        a_n = f * x / sigma
        alpha = a_n + kappa
        beta = window * a_n + kappa
        if alpha >= 0.0:  # both edges above the mean: difference of upper tails
            diff = math.erfc(alpha * _INV_SQRT2) - math.erfc(beta * _INV_SQRT2)
        else:
            diff = math.erfc(-beta * _INV_SQRT2) - math.erfc(-alpha * _INV_SQRT2)
        total += p * diff
    return min(max(total / math.erfc(kappa * _INV_SQRT2), 0.0), 1.0)


_DEFAULT_GRIP = GripConfig()
