"""Data sets on disk: generation in resumable shards, atomic files, a validating reader.

File format: an ``.npz`` (zip of ``.npy``, read with ``allow_pickle=False``) holding

=================  ===============  ==================================================
array              shape, dtype     meaning
=================  ===============  ==================================================
``obs``            (N, T, 33) f4    observations, channels ``metadata["channels"]``
``stiffness``      (N,) f8          k (N/m)
``shape``          (N,) i1          index into ``metadata["shapes"]``
``scale``          (N,) f8          the object's linear size factor (``metadata["sizes"]``
                                    names the paper's three: small 0.92, normal 1, big 1.08)
``pose_dpos``      (N, 3) f8        object position offset (m)
``pose_rotvec``    (N, 3) f8        object rotation offset, rotation vector (rad)
``seed``           (N,) u8          the episode's 64-bit seed (pose and noise streams)
``index``          (N,) i4          the episode's index in its split
``metadata``       () unicode       JSON, see :func:`_metadata`
=================  ===============  ==================================================

Schema 1 files (before continuous sizes) stored ``size`` (N,) i1, an index into
``metadata["sizes"]``; they are still read, the index turned into its scale.

A file made with ``limit`` holds the first N episodes and says ``"complete": false``; it
is stored under another name and never returned for the whole split. Zip entries carry a
fixed timestamp, so the same split and seed always give the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import warnings
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from tqdm.auto import tqdm

from sim.constants import CHANNELS, EPISODE_STEPS, OBS_DELAY_STEPS, OBS_DIM, SHAPES, SIZE_SCALE, SIZES, TIMESTEP
from sim.episode import EpisodeSpec, UnstableEpisodeError, noisy_observation, run_episodes
from sim.files import DataFileError, archive_intact, read_npz, temp_path
from sim.objects import DEFAULT_OBJECT_MODEL, size_label
from sim.profiles import TABLE1, CommandProfile
from sim.progress import EPISODES_PER_S_PER_WORKER, RATE_STEPS, announce, simulation_seconds
from sim.splits import DEFAULT_SEED, SplitDef, get_split, split_episodes

if TYPE_CHECKING:  # sim.backends imports Ray only when a Ray backend is opened
    from sim.backends import ShardRunner

SCHEMA_VERSION = 2  # 2: a float ``scale`` label instead of the ``size`` index
READABLE_SCHEMAS = (1, 2)
DATA_ENV = "GRASP_BELIEF_DATA"
SHARD_EPISODES = 30
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_LABEL_ARRAYS = {
    "stiffness": ((), np.float64),
    "shape": ((), np.int8),
    "scale": ((), np.float64),
    "pose_dpos": ((3,), np.float64),
    "pose_rotvec": ((3,), np.float64),
    "seed": ((), np.uint64),
    "index": ((), np.int32),
}


def default_data_dir() -> Path:
    """``$GRASP_BELIEF_DATA``, else ``$XDG_CACHE_HOME/grasp-belief`` (``~/.cache/grasp-belief``)."""
    env = os.environ.get(DATA_ENV)
    if env:
        return Path(env)
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "grasp-belief"


@dataclass(frozen=True)
class Dataset:
    """Observations plus per-episode labels and the file's metadata."""

    obs: np.ndarray
    stiffness: np.ndarray
    shape: np.ndarray
    scale: np.ndarray
    pose_dpos: np.ndarray
    pose_rotvec: np.ndarray
    seed: np.ndarray
    index: np.ndarray
    metadata: dict

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @property
    def split(self) -> str:
        """Name of the split the episodes belong to."""
        return self.metadata["split"]["name"]

    def summary(self) -> str:
        """A few human-readable lines about the data set."""
        m = self.metadata
        shapes = ", ".join(f"{s} {int((self.shape == i).sum())}" for i, s in enumerate(SHAPES))
        lines = [
            f"split {self.split!r}: {len(self)} of {m['split_episodes']} episodes"
            f" ({'complete' if m['complete'] else 'partial'}),"
            f" {self.obs.shape[1]} steps x {self.obs.shape[2]} channels,"
            f" dt {m['dt'] * 1e3:g} ms",
            f"  shapes: {shapes}; scales: {_scales_text(self.scale)}",
            f"  stiffness: {self.stiffness.min():g} .. {self.stiffness.max():g} N/m,"
            f" {len(np.unique(self.stiffness))} values; noise {m['split']['noise']['kind']}"
            f" (var {m['split']['noise']['var']:g})",
            f"  object model {m['object_model']!r}, profile {m['profile']!r}, MuJoCo {m['mujoco_version']},"
            f" schema {m['schema_version']}, seed {m['base_seed']}",
        ]
        return "\n".join(lines)


def _metadata(
    split: SplitDef, n: int, base_seed: int, object_model: str, profile: CommandProfile, probe: int = 0
) -> dict:
    return {
        "schema_version": SCHEMA_VERSION,
        "mujoco_version": mujoco.__version__,
        "channels": list(CHANNELS),
        "shapes": list(SHAPES),
        "sizes": list(SIZES),
        "dt": TIMESTEP,
        "steps": profile.steps,
        "obs_delay_steps": OBS_DELAY_STEPS,
        "split": split.to_dict(),
        "split_episodes": split.n_episodes,
        "episodes": n,
        "complete": n == split.n_episodes,
        "base_seed": base_seed,
        "probe": probe,
        "object_model": object_model,
        "profile": profile.name,
    } | _profile_key(profile)


def _profile_key(profile: CommandProfile) -> dict:
    """What names a profile's definition in the metadata: nothing for Table 1's (it never changes)."""
    return {} if profile.name == TABLE1.name else {"profile_sha256": profile.fingerprint()}


def _same_definition(meta: dict, profile: CommandProfile) -> bool:
    """Whether stored metadata was made with this definition of the profile (unknown counts as the same)."""
    stored = meta.get("profile_sha256")
    return stored is None or stored == _profile_key(profile).get("profile_sha256")


def dataset_filename(split: str, limit: int | None = None, probe: int = 0, profile: str = TABLE1.name) -> str:
    """File name of a split's data set.

    ``{split}.npz`` for a whole split, ``{split}.first{N}.npz`` for its first N episodes;
    re-grasp ``j`` of the split's objects adds ``.probe{j}`` (``iid.probe2.npz``); a probe
    profile other than Table 1's adds ``@{profile}`` (``iid@squeeze.probe2.npz``).
    """
    stem = split if profile == TABLE1.name else f"{split}@{profile}"
    stem = stem if probe == 0 else f"{stem}.probe{probe}"
    return f"{stem}.npz" if limit is None else f"{stem}.first{limit}.npz"


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays as an uncompressed .npz, atomically and byte-reproducibly."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)  # also removes the temp files of killed writes in this folder
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name, arr in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
                with zf.open(info, "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _episode_arrays(specs: list[EpisodeSpec], indices: Iterable[int], obs: list[np.ndarray]) -> dict[str, np.ndarray]:
    return {
        "obs": np.stack(obs).astype(np.float32),
        "stiffness": np.array([s.stiffness for s in specs], dtype=np.float64),
        "shape": np.array([SHAPES.index(s.shape) for s in specs], dtype=np.int8),
        "scale": np.array([s.scale for s in specs], dtype=np.float64),
        "pose_dpos": np.array([s.pose.dpos for s in specs], dtype=np.float64).reshape(-1, 3),
        "pose_rotvec": np.array([s.pose.rotvec for s in specs], dtype=np.float64).reshape(-1, 3),
        "seed": np.array([s.seed for s in specs], dtype=np.uint64),
        "index": np.array(list(indices), dtype=np.int32),
    }


def _shard_dir(data_dir: Path, meta: dict) -> Path:
    # Shards are only reused by a run with the same split definition, seed, object model,
    # profile, schema and MuJoCo version.
    key = {k: meta[k] for k in ("schema_version", "mujoco_version", "split", "base_seed", "object_model", "profile")}
    if "profile_sha256" in meta:
        key["profile_sha256"] = meta["profile_sha256"]
    if meta.get("probe"):
        key["probe"] = meta["probe"]
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return data_dir / ".shards" / f"{meta['split']['name']}-{digest}"


def _read_shard(path: Path, start: int, stop: int) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return None  # a damaged shard is simply simulated again
    if arrays.get("index") is None or not np.array_equal(arrays["index"], np.arange(start, stop)):
        return None
    return arrays


def generate(
    split_name: str,
    out_path: Path | None = None,
    *,
    data_dir: Path | None = None,
    limit: int | None = None,
    base_seed: int = DEFAULT_SEED,
    workers: int | None = None,
    object_model: str = DEFAULT_OBJECT_MODEL,
    profile: CommandProfile = TABLE1,
    progress: bool = True,
    probe: int = 0,
    force: bool = False,
    backend: ShardRunner | None = None,
) -> Path:
    """Simulate a split (or its first ``limit`` episodes) and write it atomically.

    A file at the target path that already holds this data set (the same metadata: split,
    episodes, seed, object model, profile, probe, MuJoCo version) is kept as it is, unless
    ``force``, which also discards the saved shards and simulates every episode again.

    Work is saved in shards of ``SHARD_EPISODES`` episodes under ``data_dir/.shards``; an
    interrupted run resumes from the shards it finds. Unstable episodes raise
    :class:`UnstableEpisodeError` naming split, index and stiffness; they are never stored.
    Returns the path written (``out_path``, else ``data_dir / dataset_filename(...)``).

    ``backend`` simulates the missing shards' episodes elsewhere (a
    :class:`sim.backends.RayBackend`; this process still writes every file); None runs them
    on ``workers`` threads here. Either gives the same bytes.
    """
    split = get_split(split_name)
    specs = split_episodes(split, limit, base_seed, probe)
    n = len(specs)
    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    out_path = (
        Path(out_path)
        if out_path is not None
        else data_dir / dataset_filename(split.name, None if n == split.n_episodes else n, probe, profile.name)
    )
    meta = _metadata(split, n, base_seed, object_model, profile, probe)
    if out_path.exists() and not archive_intact(out_path):
        # A cut-short or damaged file (a killed copy, a full disk) is treated as absent.
        warnings.warn(f"{out_path} is damaged (not an intact .npz); simulating it again", stacklevel=2)
    elif not force and _holds(out_path, meta):
        if progress:
            print(f"{out_path} already holds this data set; kept (force regenerates it)")
        return out_path
    shard_dir = _shard_dir(data_dir, meta)
    if force:
        shutil.rmtree(shard_dir, ignore_errors=True)  # simulate every episode again

    ranges = [(a, min(a + SHARD_EPISODES, n)) for a in range(0, n, SHARD_EPISODES)]
    shards: dict[int, dict[str, np.ndarray]] = {}
    for a, b in ranges:
        arrays = _read_shard(shard_dir / f"{a:05d}-{b:05d}.npz", a, b)
        if arrays is not None:
            shards[a] = arrays
    todo = [(a, b) for a, b in ranges if a not in shards]
    unstable = []
    clean = _clean_family(split, data_dir, n, base_seed, object_model, profile, probe) if todo else None
    if clean is not None and not np.array_equal(clean.seed[:n], np.array([s.seed for s in specs], dtype=np.uint64)):
        clean = None  # not the same episodes after all: simulate
    inner = _contained_split(split, data_dir, base_seed, object_model, profile, probe) if todo else None
    inner_row = {} if inner is None else {int(seed): row for row, seed in enumerate(inner.seed)}
    if progress and clean is None:
        n_sim = sum(specs[i].seed not in inner_row for a, b in todo for i in range(a, b))
        _announce(split.name, probe, out_path, n_sim, n, workers, backend, profile)
    bar = tqdm(
        total=n,
        initial=n - sum(b - a for a, b in todo),
        unit="ep",
        desc=f"generate {split.name}" + (f" probe {probe}" if probe else ""),
        disable=not progress,
    )
    jobs = []  # (first, stop, episodes copied from disk, indices to simulate) of each shard to simulate
    for a, b in todo:
        if clean is not None:  # same physics as a stored noise-free split: add the noise only
            obs = [noisy_observation(clean.obs[i], specs[i]) for i in range(a, b)]
            arrays = _episode_arrays(specs[a:b], range(a, b), obs)
            write_npz(shard_dir / f"{a:05d}-{b:05d}.npz", arrays)
            shards[a] = arrays
            bar.update(b - a)
            continue
        # Episodes of a contained split already on disk are copied, the rest simulated.
        done = {i: inner.obs[inner_row[specs[i].seed]] for i in range(a, b) if specs[i].seed in inner_row}
        bar.update(len(done))
        jobs.append((a, b, done, [i for i in range(a, b) if i not in done]))

    def store(job: tuple, results: list) -> None:
        """Write one shard from its copied and simulated episodes, or report its unstable ones."""
        a, b, done, sim_idx = job
        bad = [(i, r) for i, r in zip(sim_idx, results, strict=True) if not r.stable]
        if bad:
            unstable.extend(bad)
            return
        done.update((i, r.obs) for i, r in zip(sim_idx, results, strict=True))
        arrays = _episode_arrays(specs[a:b], range(a, b), [done[i] for i in range(a, b)])
        write_npz(shard_dir / f"{a:05d}-{b:05d}.npz", arrays)
        shards[a] = arrays

    if backend is None:
        for job in jobs:
            sim_specs = [specs[i] for i in job[3]]
            store(job, list(run_episodes(sim_specs, profile, object_model, workers, on_done=lambda _r: bar.update(1))))
    else:  # shards finish in any order; each is written as it arrives, so an interrupted run resumes
        pieces = [[specs[i] for i in job[3]] for job in jobs]
        for k, results in backend.simulate_shards(pieces, profile, object_model, bar.update):
            store(jobs[k], results)
    unstable.sort(key=lambda item: item[0])  # reported in index order, whichever shard finished first
    bar.close()
    if unstable:
        lines = [
            f"  split {split.name!r} index {i} k={r.spec.stiffness:g} N/m shape {r.spec.shape}"
            f" scale {size_label(r.spec.scale)}: warnings {r.warnings or 'none'}, finite {r.finite}"
            for i, r in unstable
        ]
        raise UnstableEpisodeError(f"{len(unstable)} unstable episode(s), not stored:\n" + "\n".join(lines))

    merged = {k: np.concatenate([shards[a][k] for a, _ in ranges]) for k in shards[0]}
    merged["metadata"] = np.array(json.dumps(meta, sort_keys=True))
    write_npz(out_path, merged)
    if meta["complete"]:
        shutil.rmtree(shard_dir, ignore_errors=True)
    return out_path


def _announce(
    name: str,
    probe: int,
    out_path: Path,
    n_sim: int,
    n: int,
    workers: int | None,
    backend: ShardRunner | None = None,
    command: CommandProfile = TABLE1,
) -> None:
    """Say what is about to be simulated and for how long, if that is long: every command's one place."""
    w = min(workers or os.cpu_count() or 1, os.cpu_count() or 1) if backend is None else backend.cpus
    where = f"{w} worker threads" if backend is None else backend.describe()
    profile, steps = command.name, command.steps
    rate = EPISODES_PER_S_PER_WORKER * w * RATE_STEPS / steps
    announce(
        f"simulating {n_sim} episodes of split {name!r}"
        + (f" (re-grasp {probe})" if probe else "")
        + ("" if profile == TABLE1.name else f" with probe profile {profile!r}")
        + (f" ({n - n_sim} of its {n} already on disk)" if n_sim < n else "")
        + f" into {out_path}",
        simulation_seconds(n_sim, workers, steps) if backend is None else n_sim / rate,
        f"{rate:.1f} episodes/s of {steps} steps with {where}, the rate measured on 2 cores",
        "Interrupting keeps the finished shards and the next run resumes from them; `grasp-belief generate"
        f" --split {name}{'' if profile == TABLE1.name else f' --profile {profile}'}` makes it ahead of time,"
        " and --limit N, where a command has it, uses the first N only.",
    )


def _holds(path: Path, meta: dict) -> bool:
    """Whether ``path`` is a data set with exactly this metadata (read without the arrays)."""
    if not path.exists():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = json.loads(str(z["metadata"]))
    except (OSError, ValueError, KeyError):
        return False
    return stored == json.loads(json.dumps(meta, sort_keys=True))


def _clean_family(
    split: SplitDef, data_dir: Path, n: int, base_seed: int, object_model: str, profile: CommandProfile, probe: int
) -> Dataset | None:
    """The stored noise-free split a noise split shares its physics with, if it is on disk."""
    if split.noise.kind == "none" or split.family == split.name:
        return None
    try:
        family = get_split(split.family)
    except ValueError:
        return None
    if family.noise.kind != "none" or family.n_episodes != split.n_episodes:
        return None
    for limit in (None, n):
        path = data_dir / dataset_filename(
            family.name, None if limit == family.n_episodes else limit, probe, profile.name
        )
        if not path.exists():
            continue
        try:
            ds = read_dataset(path)
        except ValueError:
            continue
        m = ds.metadata
        if (
            len(ds) >= n
            and m["base_seed"] == base_seed
            and m["object_model"] == object_model
            and m["profile"] == profile.name
            and _same_definition(m, profile)
            and m.get("probe", 0) == probe
            and m["mujoco_version"] == mujoco.__version__
        ):
            return ds
    return None


def _matches(ds: Dataset, base_seed: int, object_model: str, profile: CommandProfile, probe: int) -> bool:
    m = ds.metadata
    return (
        m["base_seed"] == base_seed
        and m["object_model"] == object_model
        and m["profile"] == profile.name
        and _same_definition(m, profile)
        and m.get("probe", 0) == probe
        and m["mujoco_version"] == mujoco.__version__
    )


def _contained_split(
    split: SplitDef, data_dir: Path, base_seed: int, object_model: str, profile: CommandProfile, probe: int
) -> Dataset | None:
    """The stored split whose episodes ``split`` contains grasp for grasp (``full`` holds ``standard``)."""
    if split.contains is None:
        return None
    inner = get_split(split.contains)
    complete = data_dir / dataset_filename(inner.name, None, probe, profile.name)
    partial = sorted(
        data_dir.glob(dataset_filename(inner.name, 1, probe, profile.name).replace(".first1.", ".first*."))
    )
    best = None
    for path in [complete, *partial]:  # episodes are matched by seed, so a partial file helps too
        if not path.exists():
            continue
        try:
            ds = read_dataset(path)
        except ValueError:
            continue
        if _matches(ds, base_seed, object_model, profile, probe) and (best is None or len(ds) > len(best)):
            best = ds
    return best


def read_dataset(path: Path) -> Dataset:
    """Read and validate a data set file; refuse other schemas or malformed arrays.

    Every problem with the file (missing entries, a damaged archive, metadata that is not
    this format's) raises :class:`sim.files.DataFileError` naming the file; a missing
    file, FileNotFoundError.
    """
    path = Path(path)
    arrays = read_npz(path, what="a grasp-belief data set (.npz)")
    if "metadata" not in arrays:
        raise DataFileError(path, f"no 'metadata' entry (found {sorted(arrays)}); not a grasp-belief data set")
    meta = _metadata_of(path, arrays.pop("metadata"))
    if meta["schema_version"] == 1:
        arrays, meta = _from_schema1(path, arrays, meta)
    obs = arrays.get("obs")
    n = meta["episodes"]
    expected = (n, meta.get("steps", EPISODE_STEPS), OBS_DIM)
    if obs is None or obs.dtype != np.float32 or obs.shape != expected:
        got = None if obs is None else (obs.shape, str(obs.dtype))
        raise DataFileError(path, f"'obs' must be float32 of shape {expected}, got {got}")
    if meta.get("channels") != list(CHANNELS):
        raise DataFileError(path, f"channel names differ from this version's {len(CHANNELS)} channels")
    for name, (tail, dtype) in _LABEL_ARRAYS.items():
        arr = arrays.get(name)
        if arr is None or arr.dtype != dtype or arr.shape != (n, *tail):
            got = None if arr is None else (arr.shape, str(arr.dtype))
            raise DataFileError(path, f"{name!r} must be {np.dtype(dtype)} of shape {(n, *tail)}, got {got}")
    return Dataset(obs=obs, metadata=meta, **{k: arrays[k] for k in _LABEL_ARRAYS})


# Metadata entries the readers index directly, and the JSON types they must have.
_META_TYPES = {
    "episodes": int,
    "steps": int,
    "complete": bool,
    "split": dict,
    "split_episodes": int,
    "base_seed": int,
    "channels": list,
}


def _metadata_of(path: Path, entry: np.ndarray) -> dict:
    """The JSON object a data set's ``metadata`` entry holds, with the entries readers index checked."""
    if entry.shape != () or entry.dtype.kind != "U":
        raise DataFileError(
            path, f"'metadata' must be a JSON string, found a {entry.dtype} array of shape {entry.shape}"
        )
    try:
        meta = json.loads(str(entry))
    except (ValueError, RecursionError) as err:
        raise DataFileError(path, f"'metadata' must be JSON, found invalid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise DataFileError(path, f"'metadata' must be a JSON object, found {type(meta).__name__}")
    version = meta.get("schema_version")
    if version not in READABLE_SCHEMAS or isinstance(version, bool):
        raise DataFileError(path, f"schema version {version!r}, this reader reads {READABLE_SCHEMAS}; regenerate it")
    for key, kind in _META_TYPES.items():
        value = meta.get(key)
        ok = isinstance(value, kind) and (kind is bool or not isinstance(value, bool))
        if key == "steps" and value is None:
            continue  # older files leave it out (EPISODE_STEPS)
        if not ok or (kind is int and value < 0):
            raise DataFileError(
                path, f"metadata {key!r} must be a {kind.__name__}{' >= 0' if kind is int else ''}, found {value!r}"
            )
    if not isinstance(meta["split"].get("name"), str):
        raise DataFileError(path, f"metadata 'split' must name its split, found {meta['split']!r}")
    return meta


def _from_schema1(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> tuple[dict, dict]:
    """A schema-1 file's arrays with its ``size`` index turned into the ``scale`` label."""
    size = arrays.pop("size", None)
    names = meta.get("sizes", list(SIZES))
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataFileError(path, f"schema-1 metadata 'sizes' must be a list of size names, found {names!r}")
    if size is None or size.dtype != np.int8 or size.ndim != 1 or np.any((size < 0) | (size >= len(names))):
        raise DataFileError(path, f"schema-1 'size' must be int8 indices into {names}")
    if any(n not in SIZE_SCALE for n in names):
        raise DataFileError(path, f"schema-1 sizes {names} are not all named in {sorted(SIZE_SCALE)}")
    arrays["scale"] = np.array([SIZE_SCALE[names[i]] for i in size], dtype=np.float64)
    return arrays, meta


def _scales_text(scale: np.ndarray) -> str:
    values = np.unique(scale)
    if len(values) <= 3:
        return ", ".join(size_label(float(v)) for v in values)
    return f"{len(values)} values in {values.min():.4g} .. {values.max():.4g}"


def load_split(
    name: str,
    data_dir: Path | None = None,
    limit: int | None = None,
    base_seed: int = DEFAULT_SEED,
    *,
    generate_missing: bool = False,
    workers: int | None = None,
    probe: int = 0,
    backend: ShardRunner | None = None,
    profile: CommandProfile = TABLE1,
) -> Dataset:
    """Load a split (or its first ``limit`` episodes) from the cache, optionally generating it.

    A partial file is never returned for the whole split, and a file whose episode count,
    split, seed or probe profile disagrees with the request is refused. ``backend``: see
    :func:`generate`.
    """
    split = get_split(name)
    if limit is not None:
        split_episodes(split, limit)  # validates limit
        if limit == split.n_episodes:
            limit = None
    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    path = data_dir / dataset_filename(name, limit, probe, profile.name)
    whole = data_dir / dataset_filename(name, None, probe, profile.name)
    if limit is not None and not path.exists() and whole.exists():
        # The first episodes of a stored complete split are those a partial run would simulate.
        return first_episodes(load_split(name, data_dir, None, base_seed, probe=probe, profile=profile), limit)

    def simulate() -> None:
        generate(
            name,
            data_dir=data_dir,
            limit=limit,
            base_seed=base_seed,
            workers=workers,
            probe=probe,
            backend=backend,
            profile=profile,
        )

    if path.exists() and generate_missing and not archive_intact(path):
        warnings.warn(f"{path} is damaged (not an intact .npz); simulating it again", stacklevel=2)
        simulate()
    if not path.exists():
        if not generate_missing:
            raise FileNotFoundError(
                f"{path} does not exist; run `grasp-belief generate --split {name}"
                f"{'' if limit is None else f' --limit {limit}'}"
                f"{'' if profile.name == TABLE1.name else f' --profile {profile.name}'}`"
            )
        simulate()
    ds = read_dataset(path)
    want = split.n_episodes if limit is None else limit
    m = ds.metadata
    if m["split"]["name"] != name or m["episodes"] != want or m["complete"] != (want == split.n_episodes):
        raise DataFileError(
            path,
            f"holds {m['episodes']} episodes of {m['split']['name']!r}"
            f" (complete={m['complete']}), expected {want} of {name!r}",
        )
    if m["split"] != json.loads(json.dumps(split.to_dict())):
        raise DataFileError(path, f"its split definition differs from this version's {name!r}; regenerate it")
    if m.get("probe", 0) != probe:
        raise DataFileError(path, f"holds re-grasp {m.get('probe', 0)}, expected {probe}")
    if m["profile"] != profile.name:
        raise DataFileError(path, f"holds grasps with probe profile {m['profile']!r}, expected {profile.name!r}")
    if not _same_definition(m, profile):
        raise DataFileError(
            path,
            f"was made with another definition of probe profile {profile.name!r}; regenerate it (generate --force)",
        )
    if m["base_seed"] != base_seed:
        raise DataFileError(path, f"generated with seed {m['base_seed']}, expected {base_seed}")
    return ds


def first_episodes(ds: Dataset, n: int) -> Dataset:
    """The first ``n`` episodes of a data set, labelled as a partial split."""
    if not 0 < n <= len(ds):
        raise ValueError(f"n={n} must be in 1..{len(ds)}")
    arrays = {
        f: getattr(ds, f)[:n]
        for f in ("obs", "stiffness", "shape", "scale", "pose_dpos", "pose_rotvec", "seed", "index")
    }
    meta = ds.metadata | {"episodes": n, "complete": n == ds.metadata["split_episodes"]}
    return Dataset(**arrays, metadata=meta)
