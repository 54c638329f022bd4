"""Probe banks: the beliefs of repeated grasps of many objects, stored for replay.

A bank holds, for ``n`` objects and ``p`` grasps each, every grasp's belief (stiffness mean
and variance, shape probabilities) and the truth. It is an ``.npz`` (read with
``allow_pickle=False``) with the arrays

=============  ==============  ============================================================
``stiffness``  (n,) f8         true k (N/m)
``shape``      (n,) i1         true shape, index into :data:`decide.SHAPES`
``mean``       (n, p) f8       grasp j's stiffness mean (N/m)
``var``        (n, p) f8       grasp j's stiffness variance ((N/m)^2)
``probs``      (n, p, 3) f8    grasp j's shape probabilities
``seed``       (n, p) u8       the seed of grasp j (pose and sensor noise)
``shift``      (n, p) f8       optional: grasp j's shift score (finite, >= 0; about 1 on
                               the estimator's training data, higher = less familiar)
``metadata``   () unicode      JSON: schema_version, split, model, model_fingerprint,
                               probes, prior {k_mean, k_var, shape_probs}, rho, ...
=============  ==============  ============================================================

Schema 2 added ``shift``; a bank without it (every schema-1 bank, and any bank whose
estimator gives no score) loads with ``shift = None`` and its beliefs carry no score, which
the planners take as familiar.

A bank saved with a ``.json`` suffix is one JSON object with the same names: the arrays as
nested lists (floats written exactly, seeds as integers), ``metadata`` as an object, for
planners outside Python. Whatever produced the beliefs (the simulator and the estimator) is
not needed to read one.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from decide.beliefs import N_SHAPES, SHAPES, Belief

BANK_SCHEMA = 2
"""The schema banks are written in; :data:`READABLE_SCHEMAS` are read."""

READABLE_SCHEMAS = (1, 2)
"""Schema 1: no shift scores (read as ``shift = None``)."""


@dataclass(frozen=True)
class ProbeBank:
    """Beliefs of ``probes`` grasps of each of ``len(stiffness)`` objects, plus the truth.

    ``shift`` (optional, (n, p)) holds each grasp's shift score; None: the bank has none.
    """

    stiffness: np.ndarray
    shape: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    probs: np.ndarray
    seed: np.ndarray
    metadata: dict = field(default_factory=dict)
    shift: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, p = np.shape(self.mean)
        for name, want in (
            ("stiffness", (n,)),
            ("shape", (n,)),
            ("var", (n, p)),
            ("probs", (n, p, N_SHAPES)),
            ("seed", (n, p)),
        ):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"bank array {name!r} must have shape {want}, got {got}")
        for name in ("stiffness", "mean", "var", "probs"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"bank array {name!r} holds non-finite values")
        if np.any(self.var <= 0):
            raise ValueError("bank variances must be > 0")
        if np.any((self.shape < 0) | (self.shape >= N_SHAPES)):
            raise ValueError(f"bank shapes must be indices into {SHAPES}")
        if self.shift is not None:
            shift = np.asarray(self.shift)
            if shift.shape != (n, p):
                raise ValueError(f"bank array 'shift' must have shape {(n, p)} (or be absent), got {shift.shape}")
            if shift.dtype.kind not in "iuf":
                raise ValueError(f"bank array 'shift' must hold shift scores (numbers), got dtype {shift.dtype}")
            shift = shift.astype(np.float64)
            bad = ~(np.isfinite(shift) & (shift >= 0.0))
            if bad.any():
                i, j = np.argwhere(bad)[0]
                raise ValueError(
                    f"bank shift scores must be finite and >= 0, got {float(shift[i, j])!r} at object {i}, grasp {j}"
                )
            object.__setattr__(self, "shift", shift)

    @property
    def n_objects(self) -> int:
        """Number of objects."""
        return int(self.mean.shape[0])

    @property
    def probes(self) -> int:
        """Grasps stored per object."""
        return int(self.mean.shape[1])

    @property
    def prior(self) -> Belief | None:
        """The estimator's training prior, if the bank records one."""
        p = self.metadata.get("prior")
        if p is None:
            return None
        return Belief(p["k_mean"], p["k_var"], tuple(p["shape_probs"]))

    @property
    def rho(self) -> float:
        """The stored equicorrelation of grasp errors (0 if none is stored)."""
        return float(self.metadata.get("rho") or 0.0)

    def belief(self, obj: int, probe: int) -> Belief:
        """The belief of grasp ``probe`` of object ``obj``."""
        if not 0 <= obj < self.n_objects:
            raise IndexError(f"object {obj} out of range 0..{self.n_objects - 1}")
        if not 0 <= probe < self.probes:
            raise IndexError(f"probe {probe} out of range: the bank holds {self.probes} grasps per object")
        return Belief(
            float(self.mean[obj, probe]),
            float(self.var[obj, probe]),
            tuple(float(x) for x in self.probs[obj, probe]),
            None if self.shift is None else float(self.shift[obj, probe]),
        )

    def with_metadata(self, **updates: object) -> ProbeBank:
        """A copy with metadata entries added or replaced."""
        return replace(self, metadata={**self.metadata, **updates})

    def save(self, path: Path) -> Path:
        """Write atomically: .npz (no pickle), or JSON when ``path`` ends in ``.json``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # A bank read from an older schema is written in the current one.
        meta = {**self.metadata, "schema_version": BANK_SCHEMA, "shapes": list(SHAPES)}
        if path.suffix == ".json":
            return self._save_json(path, meta)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}.npz")
        optional = {} if self.shift is None else {"shift": self.shift.astype(np.float64)}
        try:
            np.savez(
                tmp,
                stiffness=self.stiffness.astype(np.float64),
                shape=self.shape.astype(np.int8),
                mean=self.mean.astype(np.float64),
                var=self.var.astype(np.float64),
                probs=self.probs.astype(np.float64),
                seed=self.seed.astype(np.uint64),
                metadata=np.array(json.dumps(meta, sort_keys=True)),
                **optional,
            )
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path

    def _save_json(self, path: Path, meta: dict) -> Path:
        doc = {
            "metadata": meta,
            "stiffness": self.stiffness.astype(np.float64).tolist(),
            "shape": self.shape.astype(np.int64).tolist(),
            "mean": self.mean.astype(np.float64).tolist(),
            "var": self.var.astype(np.float64).tolist(),
            "probs": self.probs.astype(np.float64).tolist(),
            "seed": self.seed.astype(np.uint64).tolist(),
        }
        if self.shift is not None:
            doc["shift"] = self.shift.astype(np.float64).tolist()
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            tmp.write_text(json.dumps(doc, sort_keys=True, allow_nan=False) + "\n")
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path

    @classmethod
    def load(cls, path: Path) -> ProbeBank:
        """Read and validate a bank (.npz, or JSON by its suffix); refuse an unknown schema or another shape order.

        Schema-1 banks (no shift scores) load with ``shift = None``.
        """
        path = Path(path)
        if path.suffix == ".json":
            doc = json.loads(path.read_text())
            if not isinstance(doc, dict) or not isinstance(doc.get("metadata"), dict):
                raise ValueError(f"{path}: no 'metadata' object; not a probe bank")
            meta = doc.pop("metadata")
            dtypes = {"shape": np.int8, "seed": np.uint64}
            arrays = {k: np.asarray(v, dtype=dtypes.get(k, np.float64)) for k, v in doc.items()}
        else:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            if "metadata" not in arrays:
                raise ValueError(f"{path}: no 'metadata'; not a probe bank")
            meta = json.loads(str(arrays.pop("metadata")))
        schema = meta.get("schema_version")
        if schema not in READABLE_SCHEMAS or isinstance(schema, bool):
            raise ValueError(f"{path}: bank schema {schema!r}, expected one of {READABLE_SCHEMAS}")
        if schema == 1 and "shift" in arrays:
            raise ValueError(f"{path}: a schema-1 bank holds no 'shift' array; this one does (re-save it as schema 2)")
        if meta.get("shapes") != list(SHAPES):
            raise ValueError(f"{path}: shape order {meta.get('shapes')} differs from {list(SHAPES)}")
        missing = {"stiffness", "shape", "mean", "var", "probs", "seed"} - set(arrays)
        if missing:
            raise ValueError(f"{path}: missing bank arrays {sorted(missing)}")
        names = ("stiffness", "shape", "mean", "var", "probs", "seed")
        return cls(metadata=meta, shift=arrays.get("shift"), **{k: arrays[k] for k in names})


def estimate_rho(bank: ProbeBank) -> float:
    """Within-object correlation of the grasps' standardised stiffness errors.

    ``z_ij = (mean_ij - k_i) / sqrt(var_ij)``; the one-way ANOVA intraclass correlation
    ``(MSB - MSW) / (MSB + (p - 1) MSW)`` over objects, clipped to [0, 0.95]. This is the
    equicorrelation :func:`decide.fuse` assumes (``Sigma_ij = sqrt(v_i v_j) rho``): repeated
    grasps of one object share a bias, so their errors are not independent.
    """
    if bank.probes < 2 or bank.n_objects < 2:
        raise ValueError(f"estimating rho needs >= 2 objects with >= 2 grasps each, got {bank.mean.shape}")
    z = (bank.mean - bank.stiffness[:, None]) / np.sqrt(bank.var)
    n, p = z.shape
    obj_mean = z.mean(1)
    msb = p * ((obj_mean - z.mean()) ** 2).sum() / (n - 1)
    msw = ((z - obj_mean[:, None]) ** 2).sum() / (n * (p - 1))
    rho = (msb - msw) / (msb + (p - 1) * msw) if msb + (p - 1) * msw > 0 else 0.0
    return float(min(max(rho, 0.0), 0.95)) if math.isfinite(rho) else 0.0


def fused_coverage(bank: ProbeBank, n_grasps: int, rho: float, level: float = 0.9) -> float:
    """Coverage of the fused central ``level`` interval.

    The fraction of objects whose true k lies in it after fusing their first ``n_grasps``
    grasps with ``rho`` (and the bank's prior).
    """
    from decide.fusion import fuse

    if not 1 <= n_grasps <= bank.probes:
        raise ValueError(f"n_grasps={n_grasps} must be in 1..{bank.probes}")
    prior = bank.prior
    hits = 0
    for i in range(bank.n_objects):
        fused = fuse([bank.belief(i, j) for j in range(n_grasps)], prior, rho=rho)
        lo, hi = fused.interval(level)
        hits += int(lo <= bank.stiffness[i] <= hi)
    return hits / bank.n_objects
