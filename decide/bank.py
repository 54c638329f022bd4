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

Whatever is wrong with a bank file (cut short, empty, invalid JSON, arrays of the wrong
shape or type, a seed outside 0 .. 2^64 - 1, a stored rho outside [0, 1)) raises
:class:`BankError` naming the file; a missing file, FileNotFoundError.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from decide.beliefs import N_SHAPES, SHAPES, Belief
from decide.files import check_file, describe_head, file_head, read_npz, temp_path

BANK_SCHEMA = 2
"""The schema banks are written in; :data:`READABLE_SCHEMAS` are read."""

READABLE_SCHEMAS = (1, 2)
"""Schema 1: no shift scores (read as ``shift = None``)."""

_ARRAYS = ("stiffness", "shape", "mean", "var", "probs", "seed")


class BankError(ValueError):
    """A probe-bank file that cannot be used: names the file, what was expected and what was found."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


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
        if np.ndim(self.mean) != 2:
            raise ValueError(f"bank array 'mean' must have shape (objects, grasps), got {np.shape(self.mean)}")
        for name in _ARRAYS:
            kind = np.asarray(getattr(self, name)).dtype.kind
            if kind not in ("iu" if name in ("shape", "seed") else "iuf"):
                want = "integers" if name in ("shape", "seed") else "numbers"
                raise ValueError(
                    f"bank array {name!r} must hold {want}, got dtype {np.asarray(getattr(self, name)).dtype}"
                )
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

    def objects(self, index: np.ndarray | list[int]) -> ProbeBank:
        """A bank of the objects ``index`` (every grasp of each), in that order; the same metadata."""
        idx = np.asarray(index, dtype=np.int64)
        if idx.ndim != 1 or np.any((idx < 0) | (idx >= self.n_objects)):
            raise IndexError(f"object indices must be a 1-d array in 0..{self.n_objects - 1}, got {index!r}")
        return replace(
            self,
            stiffness=self.stiffness[idx],
            shape=self.shape[idx],
            mean=self.mean[idx],
            var=self.var[idx],
            probs=self.probs[idx],
            seed=self.seed[idx],
            shift=None if self.shift is None else self.shift[idx],
        )

    @classmethod
    def concatenate(cls, banks: list[ProbeBank]) -> ProbeBank:
        """The objects of every bank, in order: banks of one estimator (its profile and prior), as many grasps each.

        The metadata is the first bank's (its stored ``rho`` too), with ``split`` joining every
        bank's and ``objects`` counting them all. Shift scores are kept only if every bank has them.

        Raises:
            ValueError: For no banks, or banks of different grasps per object, profile or prior.
        """
        banks = list(banks)
        if not banks:
            raise ValueError("concatenating banks needs at least one bank")
        first = banks[0]
        for i, b in enumerate(banks[1:], 1):
            if b.probes != first.probes:
                raise ValueError(f"bank {i} holds {b.probes} grasps per object, bank 0 holds {first.probes}")
            for key in ("profile", "prior"):
                if b.metadata.get(key) != first.metadata.get(key):
                    raise ValueError(
                        f"bank {i}'s {key} {b.metadata.get(key)!r} differs from bank 0's {first.metadata.get(key)!r}:"
                        " only banks of one estimator are concatenated"
                    )
        arrays = {n: np.concatenate([getattr(b, n) for b in banks]) for n in _ARRAYS}
        shifts = [b.shift for b in banks]
        shift = None if any(s is None for s in shifts) else np.concatenate(shifts)
        splits = "+".join(str(b.metadata.get("split", "?")) for b in banks)
        meta = {**first.metadata, "split": splits, "objects": int(len(arrays["stiffness"]))}
        return cls(**arrays, metadata=meta, shift=shift)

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
        tmp = temp_path(path, ".npz")  # np.savez appends .npz to other names; removes killed writes' temps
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
        tmp = temp_path(path)  # also removes the temp files of killed writes in this folder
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

        Schema-1 banks (no shift scores) load with ``shift = None``. Anything wrong with the
        file raises :class:`BankError` naming it; a missing file, FileNotFoundError.
        """
        path = check_file(Path(path), BankError, "a probe bank file")
        if path.suffix == ".json":
            meta, arrays = _read_json_bank(path)
        else:
            arrays = read_npz(path, BankError, "a probe bank (.npz)")
            if "metadata" not in arrays:
                raise BankError(path, f"no 'metadata' (found {sorted(arrays)}); not a probe bank")
            meta = _metadata_of(path, arrays.pop("metadata"))
        schema = meta.get("schema_version")
        if schema not in READABLE_SCHEMAS or isinstance(schema, bool):
            raise BankError(path, f"bank schema {schema!r}, expected one of {READABLE_SCHEMAS}")
        if schema == 1 and "shift" in arrays:
            raise BankError(path, "a schema-1 bank holds no 'shift' array; this one does (re-save it as schema 2)")
        if meta.get("shapes") != list(SHAPES):
            raise BankError(path, f"shape order {meta.get('shapes')} differs from {list(SHAPES)}")
        missing = set(_ARRAYS) - set(arrays)
        if missing:
            raise BankError(path, f"missing bank arrays {sorted(missing)}")
        _check_stored_values(path, meta)
        try:
            return cls(metadata=meta, shift=arrays.get("shift"), **{k: arrays[k] for k in _ARRAYS})
        except ValueError as err:  # the in-memory checks, here about this file
            raise BankError(path, str(err)) from None


def _metadata_of(path: Path, entry: np.ndarray) -> dict:
    """The JSON object an .npz bank's ``metadata`` entry holds."""
    if entry.shape != () or entry.dtype.kind != "U":
        raise BankError(path, f"'metadata' must be a JSON string, found a {entry.dtype} array of shape {entry.shape}")
    try:
        meta = json.loads(str(entry))
    except (ValueError, RecursionError) as err:
        raise BankError(path, f"'metadata' must be JSON, found invalid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise BankError(path, f"'metadata' must be a JSON object, found a JSON {type(meta).__name__}")
    return meta


def _read_json_bank(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A JSON bank's metadata and arrays, every value checked before numpy converts it."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise BankError(path, f"expected a JSON probe bank, found {describe_head(file_head(path))}") from None
    if not text.strip():
        raise BankError(path, "expected a JSON probe bank (one object), found an empty file")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as err:  # JSONDecodeError, a number too long to convert, deep nesting
        raise BankError(path, f"expected a JSON probe bank, found invalid JSON ({err})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("metadata"), dict):
        found = f"a JSON {type(doc).__name__}" if not isinstance(doc, dict) else "no 'metadata' object"
        raise BankError(path, f"expected a JSON object with a 'metadata' object, found {found}; not a probe bank")
    meta = doc.pop("metadata")
    arrays = {}
    for name, value in doc.items():
        integers = name in ("shape", "seed")
        flat = _leaves(value)
        wanted = int if integers else (int, float)
        if flat is None or any(isinstance(x, bool) or not isinstance(x, wanted) for x in flat):
            raise BankError(
                path,
                f"{name!r} must be a (nested) list of {'integers' if integers else 'numbers'}, found {_short(value)}",
            )
        if name == "seed" and any(not 0 <= x < 2**64 for x in flat):
            bad = next(x for x in flat if not 0 <= x < 2**64)
            raise BankError(path, f"'seed' values must be integers in 0 .. 2^64 - 1, found {bad}")
        if name == "shape" and any(not 0 <= x < N_SHAPES for x in flat):
            bad = next(x for x in flat if not 0 <= x < N_SHAPES)
            raise BankError(path, f"'shape' values must be indices into {SHAPES}, found {bad}")
        try:
            arrays[name] = np.asarray(value, dtype={"shape": np.int8, "seed": np.uint64}.get(name, np.float64))
        except (ValueError, OverflowError) as err:  # ragged lists
            raise BankError(path, f"{name!r} must be a rectangular array, found {_short(value)} ({err})") from None
    return meta, arrays


def _leaves(value: object) -> list | None:
    """The scalars of a nested list (None if something else than lists and scalars is in it)."""
    if not isinstance(value, list):
        return [value] if isinstance(value, (int, float)) else None
    out: list = []
    for item in value:
        leaves = _leaves(item)
        if leaves is None:
            return None
        out.extend(leaves)
    return out


def _short(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_stored_values(path: Path, meta: dict) -> None:
    """The metadata values the bank's readers use: its rho and its prior."""
    rho = meta.get("rho")
    if rho is not None and (
        isinstance(rho, bool) or not isinstance(rho, (int, float)) or not (math.isfinite(rho) and 0.0 <= rho < 1.0)
    ):
        raise BankError(path, f"stored rho must be a number in [0, 1) (or absent), found {rho!r}")
    prior = meta.get("prior")
    if prior is not None:
        try:
            Belief(prior["k_mean"], prior["k_var"], tuple(prior["shape_probs"]))
        except (KeyError, TypeError, ValueError) as err:
            raise BankError(
                path,
                f"stored prior must be {{k_mean, k_var, shape_probs}} of a valid belief, found {_short(prior)} ({err})",
            ) from None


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


COVERAGE_GRASPS = (1, 2, 3, 5)
"""Grasps after which :func:`coverage_table` reads the fused interval's coverage."""


def coverage_table(bank: ProbeBank, level: float = 0.9) -> list[dict]:
    """Fused interval coverage after each of :data:`COVERAGE_GRASPS` grasps the bank holds, for rho = 0 and its rho."""
    rows = []
    for n in COVERAGE_GRASPS:
        if n <= bank.probes:
            rows.append(
                {
                    "grasps": n,
                    "rho_0": fused_coverage(bank, n, 0.0, level),
                    "rho_est": fused_coverage(bank, n, bank.rho, level),
                }
            )
    return rows
