"""Objects probed with several probe profiles: one bank per profile, of the same objects.

Grasp ``j`` of an object is the object's ``j``-th grasp (its ``j``-th pose and sensor noise,
from the object's own seed stream), whatever profile makes it: a loop that grasps with
``table1`` first and ``stair`` second reads ``table1``'s grasp 0 and ``stair``'s grasp 1. So
every profile's bank holds the same objects in the same order, and policies compared on one
:class:`ProfileBanks` are paired on the same objects and poses.

A bank names its profile in its metadata (``"profile"``); a bank of the paper's Table 1
grasps records none, and is :data:`DEFAULT_PROFILE`'s.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from decide.bank import ProbeBank
from decide.beliefs import SHAPES, Belief
from decide.outcome import CostConfig
from decide.profile_fusion import ProfileCorrelation
from decide.sources import ObjectTruth

DEFAULT_PROFILE = "table1"
"""The profile of a bank that records none: the paper's Table 1 probe (``sim.profiles.TABLE1``)."""

PRIOR_RTOL = 1e-9
"""How far the banks' training priors may differ: estimators of one training grid share its prior."""


def bank_profile(bank: ProbeBank) -> str:
    """The probe profile whose grasps ``bank`` holds (its metadata's, else :data:`DEFAULT_PROFILE`)."""
    name = bank.metadata.get("profile", DEFAULT_PROFILE)
    if not isinstance(name, str) or not name:
        raise ValueError(f"bank metadata 'profile' must be a profile name, got {name!r}")
    return name


class ProfileBanks:
    """A probe source over several profiles: ``probe(obj, profile, grasp)`` from that profile's bank.

    Args:
        banks: One bank per profile (banks or their paths), of the same objects in the same
            order; each bank's profile is read from its metadata (:func:`bank_profile`).
        correlation: The within-object error correlations between and within the profiles
            (:class:`decide.ProfileCorrelation`, estimated on validation banks:
            :func:`decide.estimate_profile_correlation`). Needed with two or more profiles; with
            one, the default is that bank's own rho.
        durations: Seconds per probe of each profile (a probe costs
            :meth:`decide.CostConfig.probe_cost` of it); None: every probe lasts as long as
            Table 1's and costs ``c_probe``.

    Raises:
        ValueError: For no banks, two banks of one profile, banks of different objects or
            priors, a correlation that lacks a profile, or a missing or non-positive duration.
    """

    def __init__(
        self,
        banks: Sequence[ProbeBank | Path | str],
        *,
        correlation: ProfileCorrelation | None = None,
        durations: Mapping[str, float] | None = None,
    ) -> None:
        loaded = [b if isinstance(b, ProbeBank) else ProbeBank.load(Path(b)) for b in banks]
        if not loaded:
            raise ValueError("ProfileBanks needs at least one bank")
        self._banks: dict[str, ProbeBank] = {}
        for bank in loaded:
            name = bank_profile(bank)
            if name in self._banks:
                raise ValueError(f"two banks of profile {name!r}; give one bank per profile")
            self._banks[name] = bank
        self.profiles: tuple[str, ...] = tuple(self._banks)
        first_name, first = self.profiles[0], loaded[0]
        for name, bank in self._banks.items():
            same = bank.n_objects == first.n_objects and np.array_equal(bank.stiffness, first.stiffness)
            if not same or not np.array_equal(bank.shape, first.shape):
                raise ValueError(
                    f"the banks of {first_name!r} and {name!r} hold different objects: every profile's bank must"
                    " hold one split's objects in the same order"
                )
            _check_same_prior(first_name, first.prior, name, bank.prior)
        self._prior = first.prior
        if correlation is None:
            if len(self.profiles) > 1:
                raise ValueError(
                    f"banks of {list(self.profiles)} need a correlation between the profiles' errors"
                    " (decide.estimate_profile_correlation on validation banks)"
                )
            correlation = ProfileCorrelation.single(first_name, first.rho)
        for name in self.profiles:
            correlation.index(name)  # a clear error for a profile the correlation lacks
        self.correlation = correlation.subset(self.profiles)
        self._durations = _checked_durations(durations, self.profiles)
        self._truth = tuple(
            ObjectTruth(float(k), SHAPES[int(c)]) for k, c in zip(first.stiffness, first.shape, strict=True)
        )

    @property
    def n_objects(self) -> int:
        """Number of objects (the same in every bank)."""
        return len(self._truth)

    @property
    def max_probes(self) -> int:
        """Grasps per object a loop may make: the fewest any profile's bank holds."""
        return min(b.probes for b in self._banks.values())

    @property
    def prior(self) -> Belief | None:
        """The estimators' common training prior."""
        return self._prior

    def bank(self, profile: str) -> ProbeBank:
        """The bank of ``profile``."""
        try:
            return self._banks[profile]
        except KeyError:
            raise ValueError(f"no bank of profile {profile!r}: these banks hold {list(self.profiles)}") from None

    def duration(self, profile: str) -> float | None:
        """Seconds per ``profile`` probe (None: as long as Table 1's)."""
        self.bank(profile)
        return None if self._durations is None else self._durations[profile]

    def probe_cost(self, profile: str, costs: CostConfig) -> float:
        """What one ``profile`` probe costs: :meth:`CostConfig.probe_cost` of its duration (``c_probe`` without one)."""
        duration = self.duration(profile)
        return costs.c_probe if duration is None else costs.probe_cost(duration)

    def truth(self, obj: int) -> ObjectTruth:
        """True stiffness and shape of object ``obj``."""
        if not 0 <= obj < self.n_objects:
            raise IndexError(f"object {obj} out of range 0..{self.n_objects - 1}")
        return self._truth[obj]

    def probe(self, obj: int, profile: str, grasp: int) -> Belief:
        """The belief of object ``obj``'s grasp ``grasp`` (0-based) made with ``profile``."""
        return self.bank(profile).belief(obj, grasp)

    def select(self, profiles: Sequence[str]) -> ProfileBanks:
        """The same objects with only ``profiles``' banks (and their block of the correlation)."""
        names = list(profiles)
        return ProfileBanks(
            [self.bank(p) for p in names],
            correlation=self.correlation.subset(names),
            durations=None if self._durations is None else {p: self._durations[p] for p in names},
        )

    def __repr__(self) -> str:
        return f"ProfileBanks(profiles={list(self.profiles)}, objects={self.n_objects}, grasps={self.max_probes})"


def _check_same_prior(name_a: str, a: Belief | None, name_b: str, b: Belief | None) -> None:
    if (a is None) != (b is None):
        raise ValueError(f"the banks of {name_a!r} and {name_b!r} differ: one records a training prior, one not")
    if a is None or b is None:
        return
    same = math.isclose(a.stiffness_mean, b.stiffness_mean, rel_tol=PRIOR_RTOL) and math.isclose(
        a.stiffness_var, b.stiffness_var, rel_tol=PRIOR_RTOL
    )
    if not same or not np.allclose(a.shape_probs, b.shape_probs, rtol=PRIOR_RTOL, atol=0.0):
        raise ValueError(
            f"the banks of {name_a!r} and {name_b!r} were made by estimators of different training priors"
            f" ({a} and {b}); fusion across profiles divides out one prior"
        )


def _checked_durations(durations: Mapping[str, float] | None, profiles: tuple[str, ...]) -> dict[str, float] | None:
    if durations is None:
        return None
    out = {}
    for name in profiles:
        if name not in durations:
            raise ValueError(f"durations lack profile {name!r} (given: {sorted(durations)})")
        value = durations[name]
        real = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
        if not real or not 0.0 < float(value) < math.inf:
            raise ValueError(f"duration of profile {name!r} must be a finite number of seconds > 0, got {value!r}")
        out[name] = float(value)
    return out


__all__ = ["DEFAULT_PROFILE", "ProfileBanks", "bank_profile"]
