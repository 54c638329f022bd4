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
        return ObjectTruth(float(self.bank.stiffness[obj]), SHAPES[int(self.bank.shape[obj])])

    def probe(self, obj: int, probe: int) -> Belief:
        """The stored belief of grasp ``probe`` of object ``obj``."""
        return self.bank.belief(obj, probe)
