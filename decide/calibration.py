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
2. Variance: on the mapped grasps, in quantile bins of their log mean, the variance becomes
   ``s mean^(2 (1 - b)) var^b``: ``b`` says how much of the estimator's own variance is kept
   (1: all of it, scaled; 0: none, a relative variance set by the reading alone), ``s`` is the
   bin's mean z^2 of that form (the scale that minimises its Gaussian NLL), and ``b`` is the
   one of :data:`VAR_EXPONENTS` of lowest NLL over the bin's grasps (the first, on a tie). Both
   are interpolated linearly in the log mean between the bins' mean logs and held beyond.
   Below 3 N/m the estimators' reported spread says little about a grasp's error (too narrow
   where it is small, too wide where it is large), and their beliefs are wider than their
   errors: there the reading sets more of the variance, and the scale narrows it.
   ``exponents=(1.0,)`` keeps the reported variance, scaled by the bin's mean z^2;
   ``two_sided=False`` also floors that scale at 1, so that it only widens.

Shape probabilities and shift scores pass unchanged. A reading <= 0 (an estimator far off its
scale can report one) takes the lowest knot's factors and keeps its reported variance (b = 1);
fitting uses the grasps of mean > 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from decide.bank import ProbeBank
from decide.beliefs import SHAPES, Belief
from decide.profile_fusion import checked_profile_names

CALIBRATION_BINS = 8
"""Quantile bins of log k and of the log of a grasp's mean (val_log's eight stiffnesses)."""
VAR_EXPONENTS = (0.0, 0.25, 0.5, 0.75, 1.0)
"""The shares ``b`` of the reported variance a variance bin may keep (the ninth rule of
docs/experiments/2026-12-22-active-soft-classes.md)."""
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
            log of the variance scale ``s`` at them (>= 0 unless ``two_sided``).
        two_sided: Whether the variance scale may narrow a grasp (below 1) as well as widen it.
        var_exponent: Per profile, the share ``b`` of the reported variance kept at each
            variance knot, in [0, 1]; None: 1 at every knot (the reported variance, scaled).
            Below 1 only if ``two_sided``.
    """

    profiles: tuple[str, ...]
    log_k: tuple[tuple[float, ...], ...]
    log_reading: tuple[tuple[float, ...], ...]
    var_knots: tuple[tuple[float, ...], ...]
    var_log_scale: tuple[tuple[float, ...], ...]
    two_sided: bool = True
    var_exponent: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        names = checked_profile_names(self.profiles)
        if not isinstance(self.two_sided, bool):
            raise ValueError(f"two_sided must be a bool, got {self.two_sided!r}")
        exponents = self.var_exponent
        if exponents is None:
            exponents = tuple((1.0,) * len(k) for k in self.var_knots)
        if len(exponents) != len(names):
            raise ValueError(f"var_exponent needs one row per profile ({len(names)}), got {len(exponents)}")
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
        expo: dict[str, _Curve] = {}
        for name, row in zip(names, exponents, strict=True):
            b = np.asarray(row, dtype=float)
            knots = curves[("var_log_scale", name)].knots
            if b.shape != knots.shape or not np.all((b >= 0.0) & (b <= 1.0)):
                raise ValueError(f"{name!r}: var_exponent must be one share in [0, 1] per variance knot, got {row!r}")
            if not self.two_sided and np.any(b != 1.0):
                raise ValueError(f"{name!r}: a one-sided calibration keeps the reported variance (b = 1), got {row!r}")
            expo[name] = _Curve(knots, b)
        if self.var_exponent is not None:
            object.__setattr__(self, "var_exponent", tuple(tuple(float(v) for v in r) for r in exponents))
        object.__setattr__(self, "profiles", names)
        object.__setattr__(self, "_exponents", expo)
        # built once: the per-grasp calls only look them up
        inverses = {n: _Inverse(curves[("log_reading", n)].knots, curves[("log_reading", n)].values) for n in names}
        object.__setattr__(self, "_inverses", inverses)
        object.__setattr__(self, "_scales", {n: curves[("var_log_scale", n)] for n in names})

    @classmethod
    def fit(
        cls,
        banks: Mapping[str, ProbeBank],
        bins: int = CALIBRATION_BINS,
        *,
        two_sided: bool = True,
        exponents: tuple[float, ...] | None = None,
    ) -> ReadingCalibration:
        """Fit on validation banks, one per profile (module docstring).

        ``two_sided``: the scale may narrow; ``exponents``: the shares of the reported variance
        a bin may keep (None: :data:`VAR_EXPONENTS` if ``two_sided``, else ``(1.0,)``).
        """
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise ValueError(f"bins={bins!r} must be an integer >= 1")
        if exponents is None:
            exponents = VAR_EXPONENTS if two_sided else (1.0,)
        exponents = tuple(float(b) for b in exponents)
        if not exponents or not all(0.0 <= b <= 1.0 for b in exponents):
            raise ValueError(f"exponents must be shares in [0, 1], at least one, got {exponents!r}")
        if not two_sided and exponents != (1.0,):
            raise ValueError(
                f"a one-sided calibration keeps the reported variance: exponents (1.0,), got {exponents!r}"
            )
        if not banks:
            raise ValueError("fitting a reading calibration needs at least one bank")
        rows = {"log_k": [], "log_reading": [], "var_knots": [], "var_log_scale": [], "var_exponent": []}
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
            m = mapped.mean.ravel()[positive]
            v = mapped.var.ravel()[positive]
            k = np.broadcast_to(mapped.stiffness[:, None], mapped.mean.shape).ravel()[positive]
            v_knots, v_groups = _bins(np.log(m), bins)
            scale, share = [], []
            for g in v_groups:
                best = None
                for b in exponents:
                    base = v[g] if b == 1.0 else m[g] ** (2.0 * (1.0 - b)) * v[g] ** b
                    z2 = (m[g] - k[g]) ** 2 / base
                    s = float(z2.mean())
                    nll = float(np.mean(0.5 * np.log(2.0 * math.pi * s * base) + 0.5 * z2 / s))
                    if best is None or nll < best[0]:
                        best = (nll, b, s)
                share.append(best[1])
                scale.append(math.log(best[2] if two_sided else max(1.0, best[2])))
            for key, row in zip(rows, (knots, f, v_knots, scale, share), strict=True):
                rows[key].append(tuple(float(x) for x in row))
        return cls(tuple(banks), **{k: tuple(v) for k, v in rows.items()}, two_sided=two_sided)

    def belief(self, profile: str, belief: Belief) -> Belief:
        """One grasp's belief of ``profile``, calibrated."""
        inverse, var_c, share = self._curves_of(profile)
        shift = math.exp(float(inverse.log_ratio(_log_reading(np.array(belief.stiffness_mean)))))
        mean = belief.stiffness_mean * shift
        var = belief.stiffness_var * shift * shift
        x = _log_reading(np.array(mean))
        var = _varied_one(mean, var, float(share(x)), math.exp(float(var_c(x))))
        return Belief(mean, var, belief.shape_probs, belief.shift)

    def bank(self, profile: str, bank: ProbeBank) -> ProbeBank:
        """Every grasp of ``bank`` (read by ``profile``'s estimator), calibrated; metadata records it."""
        inverse, var_c, share = self._curves_of(profile)
        shifted = _bank_map(bank, inverse)
        x = _log_reading(shifted.mean)
        var = _varied(shifted.mean, shifted.var, share(x), np.exp(var_c(x)))
        return replace(shifted, var=var).with_metadata(reading_calibration=True)

    def _curves_of(self, profile: str) -> tuple[_Inverse, _Curve, _Curve]:
        try:
            return self._inverses[profile], self._scales[profile], self._exponents[profile]
        except KeyError:
            raise ValueError(
                f"the reading calibration has no profile {profile!r}; it was fitted on {list(self.profiles)}"
            ) from None

    def to_dict(self) -> dict:
        """Plain data (JSON)."""
        out = {"profiles": list(self.profiles), **{k: [list(r) for r in getattr(self, k)] for k in _ROWS}}
        out["two_sided"] = self.two_sided
        if self.var_exponent is not None:
            out["var_exponent"] = [list(r) for r in self.var_exponent]
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> ReadingCalibration:
        """The inverse of :meth:`to_dict` (every value checked).

        Without ``two_sided``, one-sided; without ``var_exponent``, the reported variance kept (as
        written before either existed).
        """
        keys = {"profiles", *_ROWS}
        optional = {"two_sided", "var_exponent"}
        if not isinstance(data, Mapping) or not keys <= set(data) <= keys | optional:
            raise ValueError(
                f"expected a mapping with 'profiles', {list(_ROWS)} and optionally {sorted(optional)}, got keys"
                f" {sorted(data) if isinstance(data, Mapping) else type(data).__name__!r}"
            )
        rows = {k: tuple(tuple(r) for r in data[k]) for k in _ROWS}
        exponent = data.get("var_exponent")
        exponent = None if exponent is None else tuple(tuple(r) for r in exponent)
        return cls(tuple(data["profiles"]), **rows, two_sided=data.get("two_sided", False), var_exponent=exponent)


_ROWS = ("log_k", "log_reading", "var_knots", "var_log_scale")


_SPREAD_FLOOR = 0.01  # N/m: far below every knot; a lower reading's relative spread is taken there (no underflow)


def _varied(mean: np.ndarray, var: np.ndarray, share: np.ndarray | float, scale: np.ndarray | float) -> np.ndarray:
    """``scale mean^(2 (1 - b)) var^b`` with ``b = share``; a mean <= 0 keeps its variance (b = 1).

    Where the product would not be a finite variance > 0 (readings far off any scale), the
    reported variance is kept, scaled.
    """
    b = np.where(mean > 0, share, 1.0)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        mixed = scale * np.maximum(mean, _SPREAD_FLOOR) ** (2.0 * (1.0 - b)) * var**b
    keep = (b == 1.0) | ~np.isfinite(mixed) | (mixed <= 0.0)
    return np.where(keep, scale * var, mixed)


def _varied_one(mean: float, var: float, b: float, scale: float) -> float:
    """:func:`_varied` for one grasp, in plain floats (a grasp's calibration is on the loop's path)."""
    kept = scale * var
    if b == 1.0 or mean <= 0.0:
        return kept
    try:
        mixed = scale * max(mean, _SPREAD_FLOOR) ** (2.0 * (1.0 - b)) * var**b
    except OverflowError:
        return kept
    return mixed if math.isfinite(mixed) and mixed > 0.0 else kept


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


SHAPE_KEY = "{profile}|{shape}"
"""How :class:`ShapeReadingCalibration` names its rows in the per-profile calibration it holds."""


@dataclass(frozen=True)
class ShapeReadingCalibration:
    """A reading calibration per profile and shape: a grasp is corrected by the curves of the shape it reads.

    An estimator's bias at the soft end differs by shape (on the validation banks, after
    :class:`ReadingCalibration`, Table 1's cylinders still read +0.40 in log k at k <= 5 N/m and
    its spheres -0.58), and a per-profile curve averages the shapes. Here each (profile, shape)
    has its own :class:`ReadingCalibration` rows, fitted on the objects of that true shape, and
    a grasp takes the rows of the shape its belief names most probable (the first on a tie;
    every shipped estimator names nearly every grasp's shape). The same interface as
    :class:`ReadingCalibration`: :meth:`belief`, :meth:`bank`, :meth:`fit`.

    Attributes:
        rows: The per-row calibration, its profiles named ``"profile|shape"`` (:data:`SHAPE_KEY`)
            for every shape of :data:`decide.SHAPES` and every profile.
    """

    rows: ReadingCalibration

    def __post_init__(self) -> None:
        if not isinstance(self.rows, ReadingCalibration):
            raise TypeError(f"rows must be a ReadingCalibration, got {type(self.rows).__name__}")
        names: list[str] = []
        for key in self.rows.profiles:
            profile, sep, shape = key.rpartition("|")
            if not sep or not profile or shape not in SHAPES:
                raise ValueError(f"row {key!r} is not named 'profile|shape' with a shape of {list(SHAPES)}")
            if profile not in names:
                names.append(profile)
        missing = [SHAPE_KEY.format(profile=p, shape=s) for p in names for s in SHAPES]
        missing = [k for k in missing if k not in self.rows.profiles]
        if missing:
            raise ValueError(f"every profile needs a row per shape; missing {missing}")
        object.__setattr__(self, "_profiles", tuple(names))

    @property
    def profiles(self) -> tuple[str, ...]:
        """The profiles, in the order of their first row."""
        return self._profiles

    @classmethod
    def fit(
        cls,
        banks: Mapping[str, ProbeBank],
        bins: int = CALIBRATION_BINS,
        *,
        two_sided: bool = True,
        exponents: tuple[float, ...] | None = None,
    ) -> ShapeReadingCalibration:
        """Fit on validation banks, one per profile: :meth:`ReadingCalibration.fit` on each shape's objects."""
        if not banks:
            raise ValueError("fitting a reading calibration needs at least one bank")
        split: dict[str, ProbeBank] = {}
        for name, bank in banks.items():
            for s, shape in enumerate(SHAPES):
                index = np.flatnonzero(bank.shape == s)
                if len(index) == 0:
                    raise ValueError(f"the bank of {name!r} holds no {shape} objects; a row per shape needs some")
                split[SHAPE_KEY.format(profile=name, shape=shape)] = bank.objects(index)
        return cls(ReadingCalibration.fit(split, bins, two_sided=two_sided, exponents=exponents))

    def belief(self, profile: str, belief: Belief) -> Belief:
        """One grasp's belief of ``profile``, calibrated by the rows of the shape it names most probable."""
        self._check(profile)
        shape = SHAPES[int(np.argmax(belief.shape_probs))]
        return self.rows.belief(SHAPE_KEY.format(profile=profile, shape=shape), belief)

    def bank(self, profile: str, bank: ProbeBank) -> ProbeBank:
        """Every grasp of ``bank`` (read by ``profile``'s estimator), calibrated by its own most probable shape."""
        self._check(profile)
        read = np.argmax(bank.probs, axis=-1)
        mean, var = bank.mean.copy(), bank.var.copy()
        for s, shape in enumerate(SHAPES):
            where = read == s
            if where.any():
                done = self.rows.bank(SHAPE_KEY.format(profile=profile, shape=shape), bank)
                mean[where], var[where] = done.mean[where], done.var[where]
        return replace(bank, mean=mean, var=var).with_metadata(
            reading_calibration=True, reading_calibration_by_shape=True
        )

    def _check(self, profile: str) -> None:
        if profile not in self._profiles:
            raise ValueError(
                f"the reading calibration has no profile {profile!r}; it was fitted on {list(self._profiles)}"
            )

    def to_dict(self) -> dict:
        """Plain data (JSON): the rows' :meth:`ReadingCalibration.to_dict`, marked per shape."""
        return {"by_shape": True, **self.rows.to_dict()}

    @classmethod
    def from_dict(cls, data: Mapping) -> ShapeReadingCalibration:
        """The inverse of :meth:`to_dict` (every value checked)."""
        if not isinstance(data, Mapping) or data.get("by_shape") is not True:
            raise ValueError("expected a mapping with 'by_shape': true and a ReadingCalibration's rows")
        return cls(ReadingCalibration.from_dict({k: v for k, v in data.items() if k != "by_shape"}))


__all__ = ["CALIBRATION_BINS", "SHAPE_KEY", "ReadingCalibration", "ShapeReadingCalibration"]
