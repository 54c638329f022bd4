r"""Reading calibration: each profile's beliefs corrected for its bias given k, fitted on validation banks.

An estimator's stiffness belief can be biased and too narrow where its signal is weak (every
default profile but ``stair`` reads the softest objects too stiff, and re-grasps repeat it:
docs/experiments/2026-12-22-active-soft-classes.md). The correction is one of the likelihood,
so that corrected grasps still fuse as independent readings of one k:

1. Mean: in :data:`CALIBRATION_BINS` quantile bins of true ``log k`` over every grasp of the
   fitting bank, the bin's mean of ``log mean``: ``f(x) = x + b(x)`` at the bins' mean log k
   ``x``, made increasing (a running maximum, ties broken by :data:`_TIE`). A grasp's log mean
   ``y`` is mapped to ``f^-1(y)`` (the inverse interpolated linearly between the knots; beyond
   them the end knot's offset), its variance by the square of the mean's ratio (its relative
   spread is kept). Not ``E[log k | reading]``: that is a posterior correction, which carries
   the fitting objects' distribution of k into every grasp fused and moves readings that are
   unbiased given k.
2. Variance: on the mapped grasps, in quantile bins of their log mean, the bin's mean
   ``z^2 = (mean - k)^2 / var`` (the scale that minimises the bin's Gaussian NLL), interpolated
   linearly in the log mean between the bins' mean logs and held beyond; the variance is
   multiplied by it: a profile whose estimator reports a belief wider than its error (every
   default profile's, below 3 N/m) is narrowed to it. ``two_sided=False`` floors the scale at
   1, so that it only widens.

Shape probabilities and shift scores pass unchanged. A reading <= 0 (an estimator far off its
scale can report one) takes the lowest knot's factors; fitting uses the grasps of mean > 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from decide.bank import ProbeBank
from decide.beliefs import Belief
from decide.profile_fusion import checked_profile_names

CALIBRATION_BINS = 8
"""Quantile bins of log k and of the log of a grasp's mean (val_log's eight stiffnesses)."""
_TIE = 1e-6  # the smallest step of f between knots: it stays invertible


@dataclass(frozen=True)
class _Curve:
    knots: np.ndarray  # log of the mean, strictly increasing
    values: np.ndarray  # log of the factor at each knot

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self.knots, self.values)


@dataclass(frozen=True)
class ReadingCalibration:
    """Per profile: the mean log reading against true log k (inverted), and a variance scale against the reading.

    Attributes:
        profiles: Profile names, in the order of the rows.
        log_k, log_reading: Per profile, the knots (true log k, increasing) and ``f`` at them,
            the mean log of a grasp's mean (increasing).
        var_knots, var_log_scale: Per profile, the knots (log of the mapped mean) and the
            log of the variance scale at them (>= 0 unless ``two_sided``).
        two_sided: Whether the variance scale may narrow a grasp (below 1) as well as widen it.
    """

    profiles: tuple[str, ...]
    log_k: tuple[tuple[float, ...], ...]
    log_reading: tuple[tuple[float, ...], ...]
    var_knots: tuple[tuple[float, ...], ...]
    var_log_scale: tuple[tuple[float, ...], ...]
    two_sided: bool = True

    def __post_init__(self) -> None:
        names = checked_profile_names(self.profiles)
        if not isinstance(self.two_sided, bool):
            raise ValueError(f"two_sided must be a bool, got {self.two_sided!r}")
        curves: dict[tuple[str, str], _Curve] = {}
        for field_knots, field_values in (("log_k", "log_reading"), ("var_knots", "var_log_scale")):
            rows_k, rows_v = getattr(self, field_knots), getattr(self, field_values)
            if len(rows_k) != len(names) or len(rows_v) != len(names):
                raise ValueError(f"{field_knots} and {field_values} need one row per profile ({len(names)})")
            for name, k, v in zip(names, rows_k, rows_v, strict=True):
                k, v = np.asarray(k, dtype=float), np.asarray(v, dtype=float)
                if k.ndim != 1 or len(k) < 1 or k.shape != v.shape:
                    raise ValueError(f"{name!r}: {field_knots} and {field_values} must be equal-length rows, got {k!r}")
                if not (np.isfinite(k).all() and np.isfinite(v).all()) or np.any(np.diff(k) <= 0):
                    raise ValueError(f"{name!r}: knots must be finite and strictly increasing, values finite")
                if field_values == "log_reading" and np.any(np.diff(v) <= 0):
                    raise ValueError(f"{name!r}: log_reading must be strictly increasing (invertible): {v.tolist()}")
                if field_values == "var_log_scale" and not self.two_sided and np.any(v < 0):
                    raise ValueError(f"{name!r}: a one-sided variance scale must be >= 1 (log >= 0), got {v.tolist()}")
                curves[(field_values, name)] = _Curve(k, v)
        object.__setattr__(self, "profiles", names)
        # built once: the per-grasp calls only look them up
        inverses = {n: _Inverse(curves[("log_reading", n)].knots, curves[("log_reading", n)].values) for n in names}
        object.__setattr__(self, "_inverses", inverses)
        object.__setattr__(self, "_scales", {n: curves[("var_log_scale", n)] for n in names})

    @classmethod
    def fit(
        cls, banks: Mapping[str, ProbeBank], bins: int = CALIBRATION_BINS, *, two_sided: bool = True
    ) -> ReadingCalibration:
        """Fit on validation banks, one per profile (module docstring; ``two_sided``: the scale may narrow)."""
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise ValueError(f"bins={bins!r} must be an integer >= 1")
        if not banks:
            raise ValueError("fitting a reading calibration needs at least one bank")
        rows = {"log_k": [], "log_reading": [], "var_knots": [], "var_log_scale": []}
        for name, bank in banks.items():
            positive = (bank.mean > 0).ravel()  # a reading <= 0 has no log: held at the lowest knot when applied
            if positive.sum() < 2:
                raise ValueError(f"the bank of {name!r} has {int(positive.sum())} grasps of mean > 0; fitting needs 2")
            y = np.log(bank.mean.ravel()[positive])
            log_k = np.broadcast_to(np.log(bank.stiffness)[:, None], bank.mean.shape).ravel()[positive]
            knots, groups = _bins(log_k, bins)
            f = np.array([y[g].mean() for g in groups])
            for i in range(1, len(f)):
                f[i] = max(f[i], f[i - 1] + _TIE)
            mapped = _bank_map(bank, _Inverse(knots, f))
            xs = np.log(mapped.mean.ravel()[positive])
            z2 = ((mapped.mean - mapped.stiffness[:, None]) ** 2 / mapped.var).ravel()[positive]
            v_knots, v_groups = _bins(xs, bins)
            mean_z2 = np.array([z2[g].mean() for g in v_groups])
            scale = np.log(mean_z2 if two_sided else np.maximum(1.0, mean_z2))
            for key, row in zip(rows, (knots, f, v_knots, scale), strict=True):
                rows[key].append(tuple(float(v) for v in row))
        return cls(tuple(banks), **{k: tuple(v) for k, v in rows.items()}, two_sided=two_sided)

    def belief(self, profile: str, belief: Belief) -> Belief:
        """One grasp's belief of ``profile``, calibrated."""
        inverse, var_c = self._curves_of(profile)
        shift = math.exp(float(inverse.log_ratio(_log_reading(np.array(belief.stiffness_mean)))))
        mean = belief.stiffness_mean * shift
        var = belief.stiffness_var * shift * shift * math.exp(float(var_c(_log_reading(np.array(mean)))))
        return Belief(mean, var, belief.shape_probs, belief.shift)

    def bank(self, profile: str, bank: ProbeBank) -> ProbeBank:
        """Every grasp of ``bank`` (read by ``profile``'s estimator), calibrated; metadata records it."""
        inverse, var_c = self._curves_of(profile)
        shifted = _bank_map(bank, inverse)
        scaled = replace(shifted, var=shifted.var * np.exp(var_c(_log_reading(shifted.mean))))
        return scaled.with_metadata(reading_calibration=True)

    def _curves_of(self, profile: str) -> tuple[_Inverse, _Curve]:
        try:
            return self._inverses[profile], self._scales[profile]
        except KeyError:
            raise ValueError(
                f"the reading calibration has no profile {profile!r}; it was fitted on {list(self.profiles)}"
            ) from None

    def to_dict(self) -> dict:
        """Plain data (JSON)."""
        return {
            "profiles": list(self.profiles),
            **{k: [list(r) for r in getattr(self, k)] for k in _ROWS},
            "two_sided": self.two_sided,
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> ReadingCalibration:
        """The inverse of :meth:`to_dict` (every value checked; without ``two_sided``, one-sided)."""
        keys = {"profiles", *_ROWS}
        if not isinstance(data, Mapping) or not keys <= set(data) <= keys | {"two_sided"}:
            raise ValueError(
                f"expected a mapping with 'profiles', {list(_ROWS)} and optionally 'two_sided', got keys"
                f" {sorted(data) if isinstance(data, Mapping) else type(data).__name__!r}"
            )
        rows = {k: tuple(tuple(r) for r in data[k]) for k in _ROWS}
        return cls(tuple(data["profiles"]), **rows, two_sided=data.get("two_sided", False))


_ROWS = ("log_k", "log_reading", "var_knots", "var_log_scale")


def _log_reading(mean: np.ndarray) -> np.ndarray:
    """The log of a grasp's mean; a mean <= 0 (a reading off the scale) maps below every knot."""
    return np.log(np.maximum(mean, _TINY_READING))


_TINY_READING = 1e-12  # N/m: far below any knot, so a reading <= 0 takes the lowest knot's values


def _bins(x: np.ndarray, bins: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Quantile bins of ``x``: each non-empty bin's mean and its members.

    Equal values share a bin and every bin's values lie below the next bin's, so the means
    are strictly increasing (repeated stiffnesses, as on a grid, leave some bins empty).
    """
    edges = np.quantile(x, np.linspace(0.0, 1.0, bins + 1))
    index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    groups = [index == b for b in range(bins) if np.any(index == b)]
    return np.array([x[g].mean() for g in groups]), groups


@dataclass(frozen=True)
class _Inverse:
    """``f^-1`` of an increasing ``f`` given at ``knots``: log k of a log reading."""

    knots: np.ndarray  # true log k
    f: np.ndarray  # mean log reading at each knot, strictly increasing

    def log_ratio(self, y: np.ndarray) -> np.ndarray:
        """``f^-1(y) - y``: inside the knots by linear interpolation, beyond them the end knot's offset."""
        below, above = self.knots[0] - self.f[0], self.knots[-1] - self.f[-1]
        inside = np.interp(y, self.f, self.knots) - y
        return np.where(y < self.f[0], below, np.where(y > self.f[-1], above, inside))


def _bank_map(bank: ProbeBank, inverse: _Inverse) -> ProbeBank:
    """``bank`` with each grasp's mean mapped by ``inverse`` and its variance by the ratio's square."""
    ratio = np.exp(inverse.log_ratio(_log_reading(bank.mean)))
    return replace(bank, mean=bank.mean * ratio, var=bank.var * ratio**2)


__all__ = ["CALIBRATION_BINS", "ReadingCalibration"]
