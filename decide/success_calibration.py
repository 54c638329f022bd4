r"""How often a grip the grip rule claims to hold with probability p does hold: a map per probe profile.

:func:`decide.grip_rule`'s success probability is exact for a Gaussian belief that is right.
Beliefs are right on average (calibrated z^2) but not in the shape the grip window sees, and
not in the same way for every profile: on validation objects a ``quickstair`` or ``stair``
belief claiming 0.55-0.75 is gripped 81-96 % of the time, a Table 1 or ``tap`` belief
claiming 0.6-0.8 only 24-48 % (docs/experiments/2026-12-22-active-soft-classes.md). A planner
that hands over below a claim of 0.7 acts on that number.

:class:`SuccessCalibration` holds, per profile, an increasing map from the claim to the
success rate: fitted (:meth:`SuccessCalibration.fit`) on validation banks, from every object
and every prefix of one to ``max_grasps`` grasps of that profile fused alone (as the loop
fuses; or of every sequence of two profiles, each prefix counted for the profile that leads
it), gripped at the grip rule's depth, by isotonic regression of success on the claim
(``scipy.optimize.isotonic_regression``). The map is linear between its blocks' mean claims and
held beyond them. A belief fused from grasps of several profiles takes the map of its leading
profile (:func:`leading_profile`): the one whose grasps carry the largest summed likelihood
precision. The grip depth is not changed, only what its success is believed to be.
"""

from __future__ import annotations

import bisect
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import isotonic_regression

from decide.beliefs import Belief
from decide.grip import grip_rule
from decide.outcome import GripConfig, Outcome, grip_outcome
from decide.profile_fusion import checked_profile_names, fuse_profiles
from decide.profile_sources import ProfileBanks

FIT_GRASPS = 5
"""Prefixes of one to this many grasps per object are fitted on (the banks' five probes)."""
FIT_SEQUENCES = ("pairs", "alone")
"""The grasp sequences :meth:`SuccessCalibration.fit` may fit on (the eleventh and tenth rules of
docs/experiments/2026-12-22-active-soft-classes.md)."""


@dataclass(frozen=True)
class SuccessCalibration:
    """Per profile: the success rate of grips at the grip rule's depth, against the rule's claim.

    Attributes:
        profiles: Profile names, in the order of the rows.
        claims: Per profile, the knots: the claimed success probabilities (strictly increasing, in [0, 1]).
        rates: Per profile, the realised success rate at each knot (non-decreasing, in [0, 1]).

    Raises:
        ValueError: On construction, for rows that are not that (the profile and the values named).
    """

    profiles: tuple[str, ...]
    claims: tuple[tuple[float, ...], ...]
    rates: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        names = checked_profile_names(self.profiles)
        if len(self.claims) != len(names) or len(self.rates) != len(names):
            raise ValueError(
                f"claims and rates need one row per profile ({len(names)}),"
                f" got {len(self.claims)} and {len(self.rates)}"
            )
        claims, rates = [], []
        for p, xs, ys in zip(names, self.claims, self.rates, strict=True):
            x, y = _finite_row(xs, f"claims[{p}]"), _finite_row(ys, f"rates[{p}]")
            if not x or len(x) != len(y):
                raise ValueError(
                    f"profile {p!r}: claims and rates must be non-empty and of one length, got {xs!r}, {ys!r}"
                )
            if any(not 0.0 <= v <= 1.0 for v in (*x, *y)):
                raise ValueError(f"profile {p!r}: claims and rates are probabilities in [0, 1], got {xs!r}, {ys!r}")
            if any(b <= a for a, b in zip(x, x[1:], strict=False)):
                raise ValueError(f"profile {p!r}: claims must be strictly increasing, got {xs!r}")
            if any(b < a for a, b in zip(y, y[1:], strict=False)):
                raise ValueError(f"profile {p!r}: rates must not decrease with the claim, got {ys!r}")
            claims.append(x)
            rates.append(y)
        object.__setattr__(self, "profiles", names)
        object.__setattr__(self, "claims", tuple(claims))
        object.__setattr__(self, "rates", tuple(rates))
        object.__setattr__(self, "_rows", {p: (x, y) for p, x, y in zip(names, claims, rates, strict=True)})

    @classmethod
    def fit(
        cls,
        banks: ProfileBanks,
        grip: GripConfig | None = None,
        *,
        max_grasps: int = FIT_GRASPS,
        sequences: str = "alone",
    ) -> SuccessCalibration:
        """Fit on validation banks (never a test split's): every object, every prefix of 1 to ``max_grasps`` grasps.

        Args:
            banks: The validation banks, one per profile, of the same objects.
            grip: Outcome parameters (default :class:`GripConfig()`).
            max_grasps: The longest prefix (at most the banks' grasps per object).
            sequences: Which grasp sequences the prefixes are of. ``"alone"`` (default): each
                profile's own grasps (the tenth rule's map, P). ``"pairs"``: for every ordered
                pair of profiles (p, q), the same included, grasps p, q, q, ... (grasp j at pose
                j), each prefix counted for its leading profile, so that a profile's map is
                fitted on the mixed beliefs it leads as well as on its own (the eleventh rule's
                P2; on validation it served ``active`` no better).

        Each prefix is fused with ``banks``' prior and correlation, gripped at the grip rule's
        depth and scored by the outcome model; each profile's (claim, success) pairs are
        fitted by isotonic regression, and each block of pooled pairs becomes one knot at its
        mean claim.
        """
        if not isinstance(banks, ProfileBanks):
            raise TypeError(f"banks must be ProfileBanks, got {type(banks).__name__}")
        if isinstance(max_grasps, bool) or not isinstance(max_grasps, int) or max_grasps < 1:
            raise ValueError(f"max_grasps must be an int >= 1, got {max_grasps!r}")
        if sequences not in FIT_SEQUENCES:
            raise ValueError(f"sequences must be one of {FIT_SEQUENCES}, got {sequences!r}")
        grip = grip if grip is not None else GripConfig()
        depth = min(max_grasps, banks.max_probes)
        names = banks.profiles
        if sequences == "alone":
            orders = [(p,) * depth for p in names]
        else:
            orders = [(p, *(q,) * (depth - 1)) for p in names for q in names]
        pairs: dict[str, tuple[list[float], list[float]]] = {p: ([], []) for p in names}
        for order in orders:
            for obj in range(banks.n_objects):
                truth = banks.truth(obj)
                grasps: list[tuple[str, Belief]] = []
                for j, p in enumerate(order):
                    grasps.append((p, banks.probe(obj, p, j)))
                    fused = fuse_profiles(grasps, banks.prior, correlation=banks.correlation)
                    choice = grip_rule(fused, grip)
                    outcome = grip_outcome(truth.stiffness, truth.shape, choice.depth_m, grip)
                    lead = p if sequences == "alone" else leading_profile(profile_gains(grasps, banks.prior)) or p
                    pairs[lead][0].append(choice.p_success)
                    pairs[lead][1].append(float(outcome == Outcome.SUCCESS))
        claims_rows, rates_rows = [], []
        for p in names:  # every profile leads at least its own first grasp (a grasp adding nothing counts for its own)
            x, y = _isotonic_knots(np.array(pairs[p][0]), np.array(pairs[p][1]))
            claims_rows.append(x)
            rates_rows.append(y)
        return cls(names, tuple(claims_rows), tuple(rates_rows))

    def rate(self, profile: str, claim: float) -> float:
        """The success rate of a grip whose ``profile``-led belief claims ``claim`` (linear between knots)."""
        x, y = self._row(profile)
        if claim <= x[0]:
            return y[0]
        if claim >= x[-1]:
            return y[-1]
        i = bisect.bisect_right(x, claim)
        t = (claim - x[i - 1]) / (x[i] - x[i - 1])
        return y[i - 1] + t * (y[i] - y[i - 1])

    def _row(self, profile: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        try:
            return self._rows[profile]
        except KeyError:
            raise ValueError(
                f"the success calibration has no profile {profile!r}; it was fitted on {list(self.profiles)}"
            ) from None

    def to_dict(self) -> dict:
        """Plain data (JSON)."""
        return {
            "profiles": list(self.profiles),
            "claims": [list(r) for r in self.claims],
            "rates": [list(r) for r in self.rates],
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> SuccessCalibration:
        """The inverse of :meth:`to_dict` (every value checked)."""
        if not isinstance(data, Mapping) or set(data) != {"profiles", "claims", "rates"}:
            raise ValueError(f"expected a mapping with 'profiles', 'claims' and 'rates', got {data!r}")
        return cls(
            tuple(data["profiles"]), tuple(tuple(r) for r in data["claims"]), tuple(tuple(r) for r in data["rates"])
        )


def leading_profile(gains: Mapping[str, float]) -> str | None:
    """The profile of the largest summed likelihood precision (the first named, on a tie); None if none is > 0."""
    best, value = None, 0.0
    for p, g in gains.items():
        if g > value:
            best, value = p, g
    return best


def profile_gains(grasps: Sequence[tuple[str, Belief]], prior: Belief | None) -> dict[str, float]:
    """Per profile: the summed likelihood precision ``1 / var - 1 / prior var`` of its grasps (those > 0)."""
    lam0 = 0.0 if prior is None else 1.0 / prior.stiffness_var
    out: dict[str, float] = {}
    for p, b in grasps:
        g = 1.0 / b.stiffness_var - lam0
        if g > 0.0:
            out[p] = out.get(p, 0.0) + g
    return out


def _finite_row(values: Sequence[float], name: str) -> tuple[float, ...]:
    row = tuple(values)
    for v in row:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ValueError(f"{name} must hold finite numbers, got {v!r}")
    return tuple(float(v) for v in row)


def _isotonic_knots(claims: np.ndarray, success: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Isotonic regression of success on the claim (equal claims pooled first); a knot per block, at its mean claim."""
    x, index, counts = np.unique(claims, return_inverse=True, return_counts=True)
    y = np.bincount(index, weights=success) / counts
    fitted = isotonic_regression(y, weights=counts.astype(float), increasing=True)
    knots_x, knots_y = [], []
    for a, b in zip(fitted.blocks[:-1], fitted.blocks[1:], strict=True):
        knots_x.append(float(np.average(x[a:b], weights=counts[a:b])))
        knots_y.append(float(fitted.x[a]))
    return tuple(knots_x), tuple(knots_y)


__all__ = ["SuccessCalibration", "leading_profile", "profile_gains"]
