"""Where beliefs come from: the probe-source protocol, the bank source, replays and mixtures.

A probe source holds objects and, for object ``i``, the belief of its ``j``-th grasp
(``j = 0`` first). Re-grasps of an object come from that object's own seed stream, so the
same (i, j) always gives the same belief. The live source (simulator + estimator) lives in
``scenarios``; this package only sees beliefs. Beliefs carry the estimator's shift score
where the source has one (a bank that stores them), and none otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from decide.bank import ProbeBank
from decide.beliefs import SHAPES, Belief

MIX_WEIGHT_TOL = 1e-9
"""How far a mixture's weights may sum from 1."""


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
        if not 0.0 <= self._rho < 1.0:  # also NaN
            # Name the value used: the bank's own when none is given.
            whose = "the bank's stored rho" if rho is None else "rho"
            raise ValueError(f"{whose} must be in [0, 1), got {self._rho!r}")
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
        self._probes = int(probes)
        self._offsets = tuple(r * probes // orders for r in range(orders))
        self._n = source.n_objects * orders

    @property
    def n_objects(self) -> int:
        """Virtual objects: ``orders`` per object of the source."""
        return self._n

    @property
    def max_probes(self) -> int:
        """Grasps per object, as in the source."""
        return self._probes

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

    def group_of(self, obj: int) -> int:
        """The physical object behind virtual object ``obj``: the source's own group of it, if it names one."""
        inner = getattr(self.source, "group_of", None)
        return self.object_of(obj) if inner is None else int(inner(self.object_of(obj)))

    def truth(self, obj: int) -> ObjectTruth:
        """Ground truth of the object behind virtual object ``obj``."""
        return self.source.truth(self.object_of(obj))

    def probe(self, obj: int, probe: int) -> Belief:
        """Grasp ``probe`` of virtual object ``obj``: a rotation of the object's stored grasps."""
        if not 0 <= probe < self._probes:
            raise IndexError(f"probe {probe} out of range: the source holds {self._probes} grasps per object")
        offset = self._offsets[obj % self.orders]
        return self.source.probe(self.object_of(obj), (offset + probe) % self._probes)


class MixedSource:
    """A seeded stream of objects drawn from several finite sources: a mixed world.

    Object ``i`` of the stream comes from component ``k`` with probability ``weights[k]``
    (independently per object); within a component, objects are taken in a seeded random
    order, reshuffled after each full pass, so each component's objects appear about equally
    often and none twice before all have appeared once. Components may themselves be replays
    (:class:`ProbeOrders`): each draw is then one object in one order of its grasps.

    Every component must share the prior and rho (beliefs of one estimator, fused one way);
    the stream's ``max_probes`` is the smallest component's. :meth:`group_of` names the
    physical object behind each stream entry (distinct across components), which the closed
    loop records so that intervals resample objects, and :meth:`label_of` its component.

    Args:
        components: ``(label, source, weight)`` per component: a unique label, a source with
            finite ``n_objects`` and ``max_probes``, and a weight > 0; the weights sum to 1
            within :data:`MIX_WEIGHT_TOL`.
        n_objects: Length of the stream, >= 1.
        seed: Seed of the draw.
    """

    def __init__(self, components: Sequence[tuple[str, ProbeSource, float]], n_objects: int, seed: int = 0) -> None:
        parts = list(components)
        if not parts:
            raise ValueError("a mixed source needs at least one component (label, source, weight)")
        labels = [label for label, _, _ in parts]
        if len(set(labels)) != len(labels) or not all(isinstance(lab, str) and lab for lab in labels):
            raise ValueError(f"component labels must be distinct non-empty strings, got {labels}")
        weights = []
        for label, _, w in parts:
            if (
                isinstance(w, bool)
                or not isinstance(w, int | float | np.integer | np.floating)
                or not 0.0 < w < math.inf
            ):
                raise ValueError(f"the weight of {label!r} must be a number > 0, got {w!r}")
            weights.append(float(w))
        total = math.fsum(weights)
        if abs(total - 1.0) > MIX_WEIGHT_TOL:
            raise ValueError(
                f"mixture weights must sum to 1 (within {MIX_WEIGHT_TOL:g}), got {weights} (sum {total!r})"
            )
        sources = [src for _, src, _ in parts]
        for label, src in zip(labels, sources, strict=True):
            if src.max_probes is None or src.n_objects < 1:
                raise ValueError(f"component {label!r} must hold objects and a finite number of grasps each")
        first = sources[0]
        for label, src in zip(labels[1:], sources[1:], strict=True):
            if src.prior != first.prior:
                raise ValueError(
                    f"component {label!r} has another prior ({src.prior}) than {labels[0]!r} ({first.prior}):"
                    " mix the beliefs of one estimator"
                )
            if src.rho != first.rho:
                raise ValueError(
                    f"component {label!r} fuses with rho = {src.rho!r}, {labels[0]!r} with {first.rho!r}:"
                    " give the components one rho (BankSource(path, rho=...))"
                )
        if isinstance(n_objects, bool) or not isinstance(n_objects, int | np.integer) or n_objects < 1:
            raise ValueError(f"n_objects must be an integer >= 1 (the stream's length), got {n_objects!r}")
        self.labels = tuple(labels)
        self.weights = tuple(weights)
        self.sources = tuple(sources)
        self.seed = int(seed)
        rng = np.random.default_rng(self.seed)
        which = rng.choice(len(sources), size=int(n_objects), p=np.asarray(weights) / total)
        index = np.empty(int(n_objects), dtype=np.int64)
        for k, src in enumerate(sources):
            at = np.flatnonzero(which == k)
            passes = -(-len(at) // src.n_objects)  # ceil: enough shuffled passes to cover the draws
            order = np.concatenate([rng.permutation(src.n_objects) for _ in range(passes)]) if passes else []
            index[at] = order[: len(at)]
        self._component = tuple(int(k) for k in which)
        self._index = tuple(int(i) for i in index)
        # Each component's groups are offset past the previous components' objects.
        offsets = np.cumsum([0] + [src.n_objects for src in sources[:-1]])
        self._offset = tuple(int(o) for o in offsets)
        self._max_probes = min(int(src.max_probes) for src in sources)

    @property
    def n_objects(self) -> int:
        """Length of the stream."""
        return len(self._component)

    @property
    def max_probes(self) -> int:
        """Grasps per object: the fewest any component holds."""
        return self._max_probes

    @property
    def prior(self) -> Belief | None:
        """The components' shared prior."""
        return self.sources[0].prior

    @property
    def rho(self) -> float:
        """The components' shared equicorrelation."""
        return self.sources[0].rho

    def _entry(self, obj: int) -> tuple[int, int]:
        if not 0 <= obj < self.n_objects:
            raise IndexError(f"object {obj} out of range 0..{self.n_objects - 1}")
        return self._component[obj], self._index[obj]

    def label_of(self, obj: int) -> str:
        """The label of the component stream entry ``obj`` was drawn from."""
        return self.labels[self._entry(obj)[0]]

    def group_of(self, obj: int) -> int:
        """The physical object behind stream entry ``obj``, numbered across all components."""
        k, i = self._entry(obj)
        inner = getattr(self.sources[k], "group_of", None) or getattr(self.sources[k], "object_of", None)
        return self._offset[k] + (i if inner is None else int(inner(i)))

    def truth(self, obj: int) -> ObjectTruth:
        """Ground truth of stream entry ``obj``."""
        k, i = self._entry(obj)
        return self.sources[k].truth(i)

    def probe(self, obj: int, probe: int) -> Belief:
        """Grasp ``probe`` of stream entry ``obj``."""
        k, i = self._entry(obj)
        if not 0 <= probe < self._max_probes:
            raise IndexError(f"probe {probe} out of range: the mixed stream holds {self._max_probes} grasps per object")
        return self.sources[k].probe(i, probe)
