"""Where beliefs come from: the probe-source protocol, and the bank source.

A probe source holds objects and, for object ``i``, the belief of its ``j``-th grasp
(``j = 0`` first). Re-grasps of an object come from that object's own seed stream, so the
same (i, j) always gives the same belief. The live source (simulator + estimator) lives in
``scenarios``; this package only sees beliefs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from decide.bank import ProbeBank
from decide.beliefs import SHAPES, Belief


@dataclass(frozen=True)
class ObjectTruth:
    """Ground truth of one object (never shown to a planner, except the oracle)."""

    stiffness: float
    shape: str


@runtime_checkable
class ProbeSource(Protocol):
    """Objects and their grasps' beliefs."""

    @property
    def n_objects(self) -> int:
        """Number of objects."""

    @property
    def max_probes(self) -> int | None:
        """Most grasps per object it can give (None: unlimited)."""

    @property
    def prior(self) -> Belief | None:
        """The prior every belief contains (given to :func:`decide.fuse`)."""

    @property
    def rho(self) -> float:
        """Equicorrelation of grasp errors to fuse with."""

    def truth(self, obj: int) -> ObjectTruth:
        """True stiffness and shape of object ``obj``."""

    def probe(self, obj: int, probe: int) -> Belief:
        """Belief after grasp ``probe`` (0-based) of object ``obj``."""


class BankSource:
    """A probe source replaying a :class:`ProbeBank` (``rho`` overrides the bank's value)."""

    def __init__(self, bank: ProbeBank | Path | str, rho: float | None = None) -> None:
        self.bank = bank if isinstance(bank, ProbeBank) else ProbeBank.load(Path(bank))
        self._rho = self.bank.rho if rho is None else float(rho)
        if not 0.0 <= self._rho < 1.0:
            raise ValueError(f"rho must be in [0, 1), got {rho!r}")
        self._truth = tuple(
            ObjectTruth(float(k), SHAPES[int(c)]) for k, c in zip(self.bank.stiffness, self.bank.shape, strict=True)
        )

    @property
    def n_objects(self) -> int:
        """Number of objects in the bank."""
        return self.bank.n_objects

    @property
    def max_probes(self) -> int:
        """Grasps stored per object."""
        return self.bank.probes

    @property
    def prior(self) -> Belief | None:
        """The bank's training prior."""
        return self.bank.prior

    @property
    def rho(self) -> float:
        """The equicorrelation used for fusion."""
        return self._rho

    def truth(self, obj: int) -> ObjectTruth:
        """True stiffness and shape of object ``obj``."""
        if not 0 <= obj < self.n_objects:
            raise IndexError(f"object {obj} out of range 0..{self.n_objects - 1}")
        return self._truth[obj]

    def probe(self, obj: int, probe: int) -> Belief:
        """The stored belief of grasp ``probe`` of object ``obj``."""
        return self.bank.belief(obj, probe)


class ProbeOrders:
    """Every object of a finite source, replayed in ``orders`` cyclic orders of its grasps.

    Virtual object ``obj * orders + r`` is object ``obj`` whose ``j``-th grasp is the
    source's grasp ``(r * P // orders + j) mod P`` (P grasps per object). The grasps of one
    object are exchangeable (each at its own pose draw from the object's seed stream), so
    every rotation is a sequence the object could have given; with ``orders = P`` every
    stored grasp is a first grasp once. Rates over all virtual objects then resolve in steps
    of ``1 / (orders n_objects)`` instead of ``1 / n_objects``, from the same objects: one
    object's episodes share its grasps, so intervals resample objects (:meth:`object_of`,
    which the closed loop records as each result's ``group``).

    Args:
        source: A probe source with a finite ``max_probes``.
        orders: Orders per object, in 1..``source.max_probes`` (1: the source itself).
    """

    def __init__(self, source: ProbeSource, orders: int) -> None:
        probes = source.max_probes
        if probes is None:
            raise ValueError("ProbeOrders needs a source with a finite number of grasps per object")
        if isinstance(orders, bool) or not isinstance(orders, int) or not 1 <= orders <= probes:
            raise ValueError(f"orders must be an integer in 1..{probes} (grasps per object), got {orders!r}")
        self.source = source
        self.orders = orders
        self._offsets = tuple(r * probes // orders for r in range(orders))
        self._n = source.n_objects * orders

    @property
    def n_objects(self) -> int:
        """Virtual objects: ``orders`` per object of the source."""
        return self._n

    @property
    def max_probes(self) -> int:
        """Grasps per object, as in the source."""
        return int(self.source.max_probes)

    @property
    def prior(self) -> Belief | None:
        """The source's prior."""
        return self.source.prior

    @property
    def rho(self) -> float:
        """The source's equicorrelation."""
        return self.source.rho

    def object_of(self, obj: int) -> int:
        """The source's object behind virtual object ``obj``."""
        if not 0 <= obj < self._n:
            raise IndexError(f"object {obj} out of range 0..{self._n - 1}")
        return obj // self.orders

    def truth(self, obj: int) -> ObjectTruth:
        """Ground truth of the object behind virtual object ``obj``."""
        return self.source.truth(self.object_of(obj))

    def probe(self, obj: int, probe: int) -> Belief:
        """Grasp ``probe`` of virtual object ``obj``: a rotation of the object's stored grasps."""
        if not 0 <= probe < self.max_probes:
            raise IndexError(f"probe {probe} out of range: the source holds {self.max_probes} grasps per object")
        offset = self._offsets[obj % self.orders]
        return self.source.probe(self.object_of(obj), (offset + probe) % self.max_probes)
