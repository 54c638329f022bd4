"""The split registry: every data set of the paper as a named grid, and its episodes.

A split's objects are either a grid (every stiffness of ``stiffness`` at every named size of
``sizes``, for each shape: the paper's splits) or drawn at random (:class:`RandomObjects`:
``count`` objects, each a stiffness and a continuous scale from a Latin hypercube over their
ranges, each at every shape: objects between and beyond the paper's three sizes). The draw
depends on the split's family alone, so it is part of the split's definition.

Episode order is pose-major, then stiffness in a spread-out order (a grid) or the drawn
objects in their order, then size, then shape, so the first N episodes of any split cover
every shape and a spread of k. Each episode's randomness derives from (base seed, split
family, index, probe) only, so a rerun gives the same episodes and ``limit=N`` gives exactly
the first N. Noise splits share a clean split's family: the same objects, poses and physics,
episode for episode.
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import asdict, dataclass

import numpy as np

from sim.constants import POSE_JITTER_ANGLE_DEG, POSE_JITTER_POS, SCALE_RANGE, SHAPES, SIZE_SCALE, STIFFNESS_RANGE
from sim.episode import EpisodeSpec, Noise
from sim.objects import check_scale, check_size, check_stiffness
from sim.scene import Pose

# Stiffness grids (N/m), Sec. 2.4 and 3.1.
TRAIN_STIFFNESS = tuple(float(k) for k in range(1, 198, 4))  # 1, 5, ..., 197 (50 values)
TEST_STIFFNESS = tuple(float(k) for k in range(3, 196, 32))  # 3, 35, ..., 195 (7 values)
# Validation objects: training range, off the training grid (1 mod 4) and off the test grid,
# so nothing tuned on them has seen a test or training object: midway between the test
# points, plus one object just outside each end of the test range, so that what is tuned
# on val has seen objects as hard as the test's (grips fail at the soft end, where a
# given error in N/m is the largest relative error; an end object at k = 7 left val's cost
# curve flat where the test's k = 3 objects needed more probes).
VAL_STIFFNESS = (2.0, *(float(k) for k in range(19, 198, 32)), 196.0)  # 2, 19, 51, ..., 179, 196 (8 values)
# Validation objects for the decision layer, spaced evenly in log k (ratio about 1.9, 2 to 196
# N/m, none on the training or test grid): the grip window is a factor of stiffness (the grip
# model of docs/decisions.md, W = 2.25), so how hard a grip is depends on log k. On
# VAL_STIFFNESS's linear grid only the k = 2 objects fail, and no number of grasps saves them
# (read at 3 N/m on every grasp): a threshold tuned there sees a flat failure curve. Here 4 and
# 7.5 N/m sit between.
VAL_LOG_STIFFNESS = (2.0, 4.0, 7.5, 14.5, 27.5, 52.5, 102.0, 196.0)


def log_grid(count: int, at: float = 0.5) -> tuple[float, ...]:
    """``count`` stiffnesses even in log k over STIFFNESS_RANGE: point ``at`` (0-1) of each of ``count`` equal steps."""
    lo, hi = STIFFNESS_RANGE
    steps = (np.arange(count) + at) / count
    return tuple(round(float(k), 4) for k in np.exp(np.log(lo) + steps * np.log(hi / lo)))


# Test objects for the decision layer beyond the paper: iid-like (normal size, new poses,
# the training range) but one pose of each of 70 stiffnesses spaced evenly in log k (the
# midpoints of 70 equal steps of log k over STIFFNESS_RANGE, 1.04 to 190 N/m), so every
# object is its own class: iid's soft end is three classes whose ten poses share a bias
# (docs/experiments/2026-12-22-active-soft-classes.md). 21 values are at or below 5 N/m.
IID_LOG_COUNT = 70
IID_LOG_STIFFNESS = log_grid(IID_LOG_COUNT)
# A second draw of the same design, for confirming what is chosen on val_dense after iid_log
# was read: one pose of each of 70 stiffnesses at the quarter points of iid_log's steps (1.02
# to 186 N/m; 22 at or below 5), its own seed family, none on another grid.
IID_LOG_B_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.25)
# A third draw, held out for confirming the next choice made on validation banks (unread when
# defined): the three-quarter points of iid_log's steps (1.06 to 193 N/m; 21 at or below 5).
IID_LOG_C_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.75)
# A fourth draw, held out (unread when defined) for confirming a choice made after iid_log_c was
# read: the five-eighths points of iid_log's steps (1.05 to 192 N/m; 21 at or below 5).
IID_LOG_D_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.625)
# A fifth draw, held out (unread when defined) for confirming a choice made after iid_log_d was
# read: the three-eighths points of iid_log's steps (1.03 to 188 N/m; 21 at or below 5).
IID_LOG_E_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.375)
# A sixth draw, held out (unread when defined) for confirming a choice made after iid_log_e was
# read: the seven-eighths points of iid_log's steps (1.07 to 195 N/m; 21 at or below 5).
IID_LOG_F_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.875)
# A seventh draw, held out (unread when defined) for confirming a choice made after iid_log_f was
# read: the one-eighth points of iid_log's steps (1.01 to 184 N/m; 22 at or below 5).
IID_LOG_G_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.125)
# An eighth draw, held out (unread when defined) for confirming a choice made after iid_log_g was
# read: the 3/32 points of iid_log's steps (1.007 to 184 N/m; 22 at or below 5; the odd
# sixteenths fall on val_dense's grid).
IID_LOG_H_STIFFNESS = log_grid(IID_LOG_COUNT, at=0.09375)
# Their validation counterpart (never a test split): one pose of each of 80 stiffnesses, the
# midpoints of 80 equal steps of log k (1.03 to 191 N/m; 24 at or below 5), none on another grid.
VAL_DENSE_COUNT = 80
VAL_DENSE_STIFFNESS = log_grid(VAL_DENSE_COUNT)
POSES_PER_OBJECT = 10  # Sec. 2.4: 10 random positions/orientations

# Sensor-noise variances, eqs. 14-17 (variance, not standard deviation).
SMALL_NOISE_VAR = 2e-4
LARGE_NOISE_VAR = 8e-4
# Per-episode offsets beyond the paper: ``offset_noise`` uses the large-noise variance (std
# 0.028 rad); the shift checks use 1.5x (validation) and 2x (test) that standard deviation.
OFFSET_VAR = LARGE_NOISE_VAR
SHIFT_VAL_OFFSET_VAR = 1.5**2 * OFFSET_VAR
SHIFT_TEST_OFFSET_VAR = 2.0**2 * OFFSET_VAR

# Continuous object scales (beyond the paper's three sizes, SIZE_SCALE). The world splits
# train on a range wider than small..big; the "beyond" test lies at least 5 % outside it on
# both sides; the shift-validation split spans the whole simulated range (SCALE_RANGE).
WORLD_SCALE = (0.86, 1.14)
BEYOND_SCALE = ((0.75, 0.81), (1.20, 1.25))
# Everything of the simulated range outside the world's training scales: validation objects
# off its sizes that nothing is fitted on (docs/experiments/2026-12-21-far-off-validation.md).
OFF_WORLD_SCALE = ((SCALE_RANGE[0], WORLD_SCALE[0]), (WORLD_SCALE[1], SCALE_RANGE[1]))

DEFAULT_SEED = 0


@dataclass(frozen=True)
class RandomObjects:
    """Objects drawn at random: ``count`` (stiffness, scale) pairs, each at every shape.

    The pairs are a Latin hypercube over the stiffness range (uniform in k, or in log k with
    ``log_stiffness``) and the scale intervals (one or more; a union is filled in proportion
    to its lengths), so ``count`` objects cover both ranges evenly with no two sharing a
    stratum. They are drawn from the split's family name alone (:func:`draw_objects`).
    """

    count: int
    stiffness: tuple[float, float] = STIFFNESS_RANGE
    scale: tuple[tuple[float, float], ...] = (SCALE_RANGE,)
    log_stiffness: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 1:
            raise ValueError(f"RandomObjects.count={self.count!r} must be an integer >= 1")
        lo, hi = (check_stiffness(k) for k in self.stiffness)
        if not lo < hi:
            raise ValueError(f"RandomObjects.stiffness={self.stiffness} must be a range low < high (N/m)")
        object.__setattr__(self, "stiffness", (lo, hi))
        scale = tuple(self.scale)
        if scale and not isinstance(scale[0], (tuple, list)):
            scale = (scale,)  # one interval given as (low, high)
        intervals = tuple((check_scale(a), check_scale(b)) for a, b in scale)
        if not intervals or any(not a < b for a, b in intervals):
            raise ValueError(f"RandomObjects.scale={self.scale} must be intervals low < high inside {SCALE_RANGE}")
        object.__setattr__(self, "scale", intervals)


@dataclass(frozen=True)
class SplitDef:
    """One data set: its objects (a grid or a random draw), poses per object, and the sensor noise."""

    name: str
    family: str  # seed family: splits of one family share objects, poses and physics
    role: str  # "train", "val" or "test"
    sizes: tuple[str, ...] = ()
    stiffness: tuple[float, ...] = ()
    poses: int = POSES_PER_OBJECT
    noise: Noise = Noise()
    shapes: tuple[str, ...] = SHAPES
    # A split whose episodes this one contains, grasp for grasp (same seeds, so the same
    # poses and physics): ``full`` holds ``standard`` plus the bigger and smaller objects.
    contains: str | None = None
    # Objects drawn at random instead of the grid (then ``sizes`` and ``stiffness`` are empty).
    objects: RandomObjects | None = None

    def __post_init__(self) -> None:
        grid = bool(self.sizes) or bool(self.stiffness)
        if (self.objects is None) != grid or (grid and not (self.sizes and self.stiffness)):
            raise ValueError(
                f"split {self.name!r}: give either a grid (sizes and stiffness) or random objects, not both or neither"
            )
        for size in self.sizes:
            check_size(size)

    @property
    def n_objects(self) -> int:
        """Objects per shape: stiffnesses x sizes, or the random draw's count."""
        return self.objects.count if self.objects is not None else len(self.stiffness) * len(self.sizes)

    @property
    def n_episodes(self) -> int:
        """Episodes in the split: poses x objects x shapes."""
        return self.poses * self.n_objects * len(self.shapes)

    def to_dict(self) -> dict:
        """The definition as plain data (stored in every data-set file)."""
        d = asdict(self)
        # Defaults left out keep the stored definition of every grid split as it was.
        for key in ("contains", "objects"):
            if d[key] is None:
                del d[key]
        if self.objects is not None:
            del d["sizes"], d["stiffness"]
        return d


def draw_objects(family: str, objects: RandomObjects) -> tuple[tuple[float, float], ...]:
    """The (stiffness N/m, scale) pairs of a random split, in their episode order.

    A Latin hypercube: each of ``count`` equal strata of each axis holds one object, at a
    uniform position inside it, strata paired by independent permutations. Seeded by the
    family name (not the base seed): the objects are part of the split's definition.
    """
    n = objects.count
    rng = np.random.default_rng([zlib.crc32(family.encode()), 0x0B1EC75])
    u = (np.stack([rng.permutation(n), rng.permutation(n)], axis=1) + rng.uniform(size=(n, 2))) / n
    lo, hi = objects.stiffness
    if objects.log_stiffness:
        k = np.exp(np.log(lo) + u[:, 0] * (np.log(hi) - np.log(lo)))
    else:
        k = lo + u[:, 0] * (hi - lo)
    lengths = np.array([b - a for a, b in objects.scale])
    edges = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum()])
    which = np.clip(np.searchsorted(edges, u[:, 1], side="right") - 1, 0, len(lengths) - 1)
    starts = np.array([a for a, _ in objects.scale])
    scale = starts[which] + (u[:, 1] - edges[which]) * lengths.sum()
    # Rounded so that labels, file names and JSON print them exactly.
    return tuple((round(float(a), 6), round(float(b), 6)) for a, b in zip(k, scale, strict=True))


SPLITS: dict[str, SplitDef] = {
    s.name: s
    for s in (
        SplitDef("standard", "standard", "train", ("normal",), TRAIN_STIFFNESS),
        SplitDef("full", "full", "train", ("normal", "big", "small"), TRAIN_STIFFNESS, contains="standard"),
        SplitDef("val", "val", "val", ("normal",), VAL_STIFFNESS),
        SplitDef("val_log", "val_log", "val", ("normal",), VAL_LOG_STIFFNESS),
        SplitDef("val_dense", "val_dense", "val", ("normal",), VAL_DENSE_STIFFNESS, poses=1),
        SplitDef("iid", "iid", "test", ("normal",), TEST_STIFFNESS),
        SplitDef("bigger", "bigger", "test", ("big",), TEST_STIFFNESS),
        SplitDef("smaller", "smaller", "test", ("small",), TEST_STIFFNESS),
        SplitDef("small_noise", "iid", "test", ("normal",), TEST_STIFFNESS, noise=Noise("iid", SMALL_NOISE_VAR)),
        SplitDef("large_noise", "iid", "test", ("normal",), TEST_STIFFNESS, noise=Noise("iid", LARGE_NOISE_VAR)),
        # Beyond the paper: the authors' scripts drew one offset per episode; here one per
        # episode and DoF, with the large-noise variance.
        SplitDef("offset_noise", "iid", "test", ("normal",), TEST_STIFFNESS, noise=Noise("offset", OFFSET_VAR)),
        # Beyond the paper: iid-like objects with many soft classes, for the decision layer.
        SplitDef("iid_log", "iid_log", "test", ("normal",), IID_LOG_STIFFNESS, poses=1),
        SplitDef("iid_log_b", "iid_log_b", "test", ("normal",), IID_LOG_B_STIFFNESS, poses=1),
        SplitDef("iid_log_c", "iid_log_c", "test", ("normal",), IID_LOG_C_STIFFNESS, poses=1),
        SplitDef("iid_log_d", "iid_log_d", "test", ("normal",), IID_LOG_D_STIFFNESS, poses=1),
        SplitDef("iid_log_e", "iid_log_e", "test", ("normal",), IID_LOG_E_STIFFNESS, poses=1),
        SplitDef("iid_log_f", "iid_log_f", "test", ("normal",), IID_LOG_F_STIFFNESS, poses=1),
        SplitDef("iid_log_g", "iid_log_g", "test", ("normal",), IID_LOG_G_STIFFNESS, poses=1),
        SplitDef("iid_log_h", "iid_log_h", "test", ("normal",), IID_LOG_H_STIFFNESS, poses=1),
        # Beyond the paper: a world of objects between and beyond its sizes (docs/shift.md). Every
        # object is a random k in the paper's training range and a continuous scale.
        SplitDef("world", "world", "train", poses=5, objects=RandomObjects(300, scale=(WORLD_SCALE,))),
        SplitDef("world_val", "world_val", "val", poses=2, objects=RandomObjects(60, scale=(WORLD_SCALE,))),
        SplitDef("world_test", "world_test", "test", poses=1, objects=RandomObjects(70, scale=(WORLD_SCALE,))),
        SplitDef(
            "world_offset",
            "world_test",
            "test",
            poses=1,
            objects=RandomObjects(70, scale=(WORLD_SCALE,)),
            noise=Noise("offset", SHIFT_TEST_OFFSET_VAR),
        ),
        SplitDef("world_beyond", "world_beyond", "test", poses=1, objects=RandomObjects(70, scale=BEYOND_SCALE)),
        # Validation of the shift machinery (familiarity and its variance), never a test
        # split: scales over the whole simulated range, and the same episodes with offsets.
        SplitDef("shift_val", "shift_val", "val", poses=1, objects=RandomObjects(80, scale=(SCALE_RANGE,))),
        SplitDef(
            "shift_val_offset",
            "shift_val",
            "val",
            poses=1,
            objects=RandomObjects(80, scale=(SCALE_RANGE,)),
            noise=Noise("offset", SHIFT_VAL_OFFSET_VAR),
        ),
        # Validation of the decision layer off the world's sizes: objects outside its training
        # scales that neither the estimator nor its familiarity is fitted on.
        SplitDef("beyond_val", "beyond_val", "val", poses=1, objects=RandomObjects(70, scale=OFF_WORLD_SCALE)),
    )
}
TEST_SPLITS = tuple(n for n, s in SPLITS.items() if s.role == "test")
# The paper's grids (Sec. 3.1), plus the offsets on its iid objects.
PAPER_TEST_SPLITS = ("iid", "bigger", "smaller", "small_noise", "large_noise", "offset_noise")
WORLD_TEST_SPLITS = tuple(n for n in TEST_SPLITS if SPLITS[n].objects is not None)  # random objects
# The split that the decision layer's rho and planner thresholds are tuned on (docs/decisions.md, tuning).
TUNING_SPLIT = "val_log"


def get_split(name: str) -> SplitDef:
    """Look up a split by name."""
    try:
        return SPLITS[name]
    except KeyError:
        raise ValueError(f"unknown split {name!r}; expected one of {list(SPLITS)}") from None


def spread_order(n: int) -> list[int]:
    """Indices 0..n-1 in farthest-point order (0, n-1, middle, quarters, ...)."""
    if n <= 0:
        return []
    chosen = [0]
    dist = np.abs(np.arange(n) - 0)
    while len(chosen) < n:
        nxt = int(np.argmax(dist))  # ties go to the smallest index
        chosen.append(nxt)
        dist = np.minimum(dist, np.abs(np.arange(n) - nxt))
        dist[chosen] = -1
    return chosen


def episode_seed(family: str, index: int, probe: int = 0, base_seed: int = DEFAULT_SEED) -> int:
    """The 64-bit seed of one grasp: probe 0 is the split's episode, probes 1.. are re-grasps."""
    entropy = [int(base_seed), zlib.crc32(family.encode()), int(index), int(probe)]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0])


def sample_pose(rng: np.random.Generator) -> Pose:
    """Pose jitter (Sec. 2.4): +-5 mm per axis; random axis, angle uniform in [0, 5] deg."""
    dpos = rng.uniform(-POSE_JITTER_POS, POSE_JITTER_POS, size=3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(0.0, POSE_JITTER_ANGLE_DEG))
    return Pose(dpos=tuple(float(x) for x in dpos), rotvec=tuple(float(x) for x in axis * angle))


def pose_rng(seed: int) -> np.random.Generator:
    """The pose stream of a grasp (independent of its noise stream)."""
    return np.random.default_rng([seed, 0])


@dataclass(frozen=True)
class EpisodeLabel:
    """Where an episode sits in its split."""

    index: int
    shape: str
    scale: float  # linear size factor (SIZE_SCALE names the paper's three)
    stiffness: float
    pose: int = 0  # which of the object's random poses


def split_objects(split: SplitDef) -> tuple[tuple[float, float], ...]:
    """The (stiffness, scale) objects of a split (each at every shape), in episode order."""
    if split.objects is not None:
        return draw_objects(split.family, split.objects)
    return tuple(
        (split.stiffness[ki], SIZE_SCALE[size]) for ki in spread_order(len(split.stiffness)) for size in split.sizes
    )


def episode_labels(split: SplitDef) -> list[EpisodeLabel]:
    """Labels of every episode, in the split's order (pose-major, objects, shape)."""
    labels = []
    objects = split_objects(split)
    for pose in range(split.poses):
        for k, scale in objects:
            for shape in split.shapes:
                labels.append(EpisodeLabel(len(labels), shape, scale, k, pose))
    return labels


def seed_source(split: SplitDef, label: EpisodeLabel) -> tuple[str, int]:
    """(seed family, index) of an episode: a contained split's episode keeps its own seed."""
    if split.contains is not None:
        inner = get_split(split.contains)
        index = _index_by_object(inner.name).get((label.pose, label.stiffness, label.scale, label.shape))
        if index is not None:
            return inner.family, index
    return split.family, label.index


@functools.cache
def _index_by_object(name: str) -> dict[tuple[int, float, float, str], int]:
    return {(lab.pose, lab.stiffness, lab.scale, lab.shape): lab.index for lab in episode_labels(get_split(name))}


def grasp_spec(split: SplitDef, label: EpisodeLabel, probe: int = 0, base_seed: int = DEFAULT_SEED) -> EpisodeSpec:
    """The episode spec of one grasp of an object: its own pose and noise streams."""
    family, index = seed_source(split, label)
    seed = episode_seed(family, index, probe, base_seed)
    return EpisodeSpec(
        shape=label.shape,
        scale=label.scale,
        stiffness=label.stiffness,
        pose=sample_pose(pose_rng(seed)),
        seed=seed,
        noise=split.noise,
    )


def split_episodes(
    split: SplitDef, limit: int | None = None, base_seed: int = DEFAULT_SEED, probe: int = 0
) -> list[EpisodeSpec]:
    """The first ``limit`` (default all) episodes of a split.

    ``probe = j > 0`` gives the j-th re-grasp of the same objects: each at a fresh pose (and
    fresh sensor noise) drawn from that object's own seed stream.
    """
    if isinstance(probe, bool) or not isinstance(probe, (int, np.integer)) or probe < 0:
        raise ValueError(f"probe={probe!r} must be an integer >= 0")
    n = split.n_episodes
    if limit is None:
        limit = n
    if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or not 0 < limit <= n:
        raise ValueError(f"limit={limit!r} must be an integer in 1..{n} for split {split.name!r}")
    return [grasp_spec(split, lab, probe, base_seed) for lab in episode_labels(split)[:limit]]
