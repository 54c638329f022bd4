"""The belief over one object: a Gaussian over stiffness, a categorical over shape, and familiarity.

A :class:`Belief` is what the estimator outputs after one grasp and what :func:`decide.fuse`
outputs after several. It is a plain frozen value (hashable, comparable); everything that
acts on it (fusion, the grip rule, planners) lives in the other modules of :mod:`decide`.
Besides stiffness and shape it may carry the estimator's shift score (how unlike its training
data the grasp looked); a belief without one is taken as familiar.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

SHAPES: tuple[str, ...] = ("cylinder", "box", "sphere")
"""The one shape order of the project: the paper's three object categories (Sec. 2.4), the same
tuple as ``sim.constants.SHAPES``."""

N_SHAPES = len(SHAPES)

PROB_SUM_TOL = 1e-6
"""How far the shape probabilities of a :class:`Belief` may sum from 1."""

TYPICAL_SHIFT = 1.0
"""The shift score typical of the estimator's training data (``percept.familiarity`` scales its
nearest-neighbour distance so that familiar inputs score about 1)."""

_LOG_N_SHAPES = math.log(N_SHAPES)
_INF = math.inf
_STD_NORMAL = NormalDist()


@dataclass(frozen=True, slots=True)
class Belief:
    """Belief over one object's stiffness and shape.

    Attributes:
        stiffness_mean: Mean of the Gaussian over stiffness (N/m). Any finite value: the
            Gaussian may put mass at k <= 0; the grip rule conditions it on k > 0.
        stiffness_var: Variance of that Gaussian ((N/m)^2), finite and > 0.
        shape_probs: Probabilities of the shapes, in :data:`SHAPES` order, stored as a tuple
            of floats; each finite and >= 0, summing to 1 within :data:`PROB_SUM_TOL`.
        shift: The estimator's shift score, a finite float >= 0: higher is less familiar,
            about :data:`TYPICAL_SHIFT` on the estimator's training data. ``None`` (the
            default): no score, taken as familiar.

    Raises:
        ValueError: On construction, for any value outside the ranges above.
    """

    stiffness_mean: float
    stiffness_var: float
    shape_probs: tuple[float, ...]
    shift: float | None = None

    def __post_init__(self) -> None:
        # Plain floats and a tuple of floats (what fuse and the estimator pass) skip the
        # conversions; every value is still checked. fuse's time budget is ~20 us.
        mean = self.stiffness_mean
        var = self.stiffness_var
        probs = self.shape_probs
        shift = self.shift
        if shift is not None and not (type(shift) is float and 0.0 <= shift < _INF):
            object.__setattr__(self, "shift", _as_shift(shift))
        if type(mean) is not float:
            mean = _as_float(mean, "stiffness_mean")
            object.__setattr__(self, "stiffness_mean", mean)
        if type(var) is not float:
            var = _as_float(var, "stiffness_var")
            object.__setattr__(self, "stiffness_var", var)
        if not -_INF < mean < _INF:  # also refuses NaN
            raise ValueError(f"stiffness_mean must be a finite number (N/m), got {self.stiffness_mean!r}")
        if not 0.0 < var < _INF:
            raise ValueError(f"stiffness_var must be a finite number > 0 ((N/m)^2), got {self.stiffness_var!r}")
        if type(probs) is tuple and len(probs) == N_SHAPES:
            for p in probs:
                if type(p) is not float or not 0.0 <= p < _INF:
                    break
            else:
                if abs(math.fsum(probs) - 1.0) <= PROB_SUM_TOL:
                    return
        # Anything else: convert, and say exactly what is wrong.
        object.__setattr__(self, "shape_probs", _as_probs(probs))

    @classmethod
    def from_std(
        cls, stiffness_mean: float, stiffness_std: float, shape_probs: Sequence[float], shift: float | None = None
    ) -> Belief:
        """Build a belief from a standard deviation (N/m) instead of a variance.

        Args:
            stiffness_mean: Mean stiffness (N/m).
            stiffness_std: Standard deviation (N/m), finite and > 0.
            shape_probs: Shape probabilities in :data:`SHAPES` order.
            shift: The estimator's shift score (finite, >= 0), or None for none.

        Returns:
            The belief.
        """
        std = _as_float(stiffness_std, "stiffness_std")
        if not (math.isfinite(std) and std > 0.0):
            raise ValueError(f"stiffness_std must be a finite number > 0 (N/m), got {stiffness_std!r}")
        return cls(stiffness_mean, std * std, tuple(shape_probs), shift)

    @property
    def std(self) -> float:
        """Standard deviation of the stiffness Gaussian (N/m)."""
        return math.sqrt(self.stiffness_var)

    @property
    def precision(self) -> float:
        """Inverse variance of the stiffness Gaussian ((N/m)^-2)."""
        return 1.0 / self.stiffness_var

    @property
    def entropy(self) -> float:
        """Normalised shape entropy, H = -sum_c p_c log_C p_c with C = 3 (paper eq. 12), in [0, 1]."""
        h = 0.0
        for p in self.shape_probs:
            if p > 0.0:  # 0 log 0 = 0
                h -= p * math.log(p)
        return h / _LOG_N_SHAPES

    @property
    def most_likely_shape(self) -> str:
        """The shape of highest probability (the first in :data:`SHAPES` order on a tie)."""
        probs = self.shape_probs
        return SHAPES[max(range(N_SHAPES), key=probs.__getitem__)]

    def shape_prob(self, shape: str) -> float:
        """Probability of one shape, by name.

        Raises:
            ValueError: If ``shape`` is not one of :data:`SHAPES`.
        """
        return self.shape_probs[shape_index(shape)]

    def quantile(self, q: float) -> float:
        """Quantile of the stiffness Gaussian (N/m).

        Args:
            q: Probability level, strictly between 0 and 1.

        Returns:
            The stiffness below which the Gaussian puts mass ``q`` (not truncated at k > 0).
        """
        return self.stiffness_mean + self.std * _STD_NORMAL.inv_cdf(_level(q, "quantile level"))

    def interval(self, level: float = 0.9) -> tuple[float, float]:
        """Central interval of the stiffness Gaussian (N/m).

        Args:
            level: Mass inside the interval, strictly between 0 and 1 (default 0.9).

        Returns:
            ``(low, high)``, the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles.
        """
        half = self.std * _STD_NORMAL.inv_cdf(0.5 + 0.5 * _level(level, "interval level"))
        return (self.stiffness_mean - half, self.stiffness_mean + half)


def shape_index(shape: str) -> int:
    """Index of a shape name in :data:`SHAPES`.

    Raises:
        ValueError: If ``shape`` is not one of :data:`SHAPES`.
    """
    try:
        return SHAPES.index(shape)
    except ValueError:
        raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}") from None


def _as_float(value: object, name: str) -> float:
    if isinstance(value, bool | str | bytes):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None


def _as_shift(value: object) -> float:
    if isinstance(value, bool | str | bytes):
        raise ValueError(f"shift must be a shift score (a finite number >= 0) or None, got {value!r}")
    try:
        score = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"shift must be a shift score (a finite number >= 0) or None, got {value!r}") from None
    if not 0.0 <= score < _INF:  # also refuses NaN
        raise ValueError(f"shift must be a finite shift score >= 0 (higher: less familiar), got {value!r}")
    return score


def _level(value: object, name: str) -> float:
    q = _as_float(value, name)
    if not 0.0 < q < 1.0:
        raise ValueError(f"{name} must be strictly between 0 and 1, got {value!r}")
    return q


def _as_probs(value: object) -> tuple[float, ...]:
    if isinstance(value, str | bytes):
        raise ValueError(f"shape_probs must be {N_SHAPES} numbers in SHAPES order {SHAPES}, got {value!r}")
    try:
        probs = tuple(float(p) for p in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"shape_probs must be {N_SHAPES} numbers in SHAPES order {SHAPES}, got {value!r}") from None
    _check_probs(probs)
    return probs


def _check_probs(probs: tuple[float, ...]) -> None:
    if len(probs) != N_SHAPES:
        raise ValueError(f"shape_probs must have {N_SHAPES} entries (one per shape in {SHAPES}), got {len(probs)}")
    for name, p in zip(SHAPES, probs, strict=True):
        if not 0.0 <= p < math.inf:  # also refuses NaN
            raise ValueError(f"shape_probs[{name!r}] must be a finite probability >= 0, got {p!r}")
    total = math.fsum(probs)
    if not abs(total - 1.0) <= PROB_SUM_TOL:
        raise ValueError(f"shape_probs must sum to 1 within {PROB_SUM_TOL:g}, got sum {total!r} for {probs}")
