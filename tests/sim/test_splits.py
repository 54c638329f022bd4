import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.constants import SCALE_RANGE, SHAPES, SIZE_SCALE, STIFFNESS_RANGE
from sim.episode import Noise
from sim.splits import (
    BEYOND_SCALE,
    IID_LOG_B_STIFFNESS,
    IID_LOG_C_STIFFNESS,
    IID_LOG_STIFFNESS,
    PAPER_TEST_SPLITS,
    SPLITS,
    TEST_SPLITS,
    TEST_STIFFNESS,
    TRAIN_STIFFNESS,
    TUNING_SPLIT,
    VAL_DENSE_STIFFNESS,
    VAL_LOG_STIFFNESS,
    VAL_STIFFNESS,
    WORLD_SCALE,
    RandomObjects,
    SplitDef,
    draw_objects,
    episode_labels,
    episode_seed,
    get_split,
    split_episodes,
    split_objects,
    spread_order,
)


def test_registry_holds_every_split_of_the_paper_with_its_size():
    sizes = {name: s.n_episodes for name, s in SPLITS.items()}
    assert sizes["standard"] == 1500 and sizes["full"] == 4500
    for name in ("iid", "bigger", "smaller", "small_noise", "large_noise", "offset_noise"):
        assert sizes[name] == 210
    assert TRAIN_STIFFNESS[0] == 1 and TRAIN_STIFFNESS[-1] == 197 and len(TRAIN_STIFFNESS) == 50
    assert TEST_STIFFNESS == (3, 35, 67, 99, 131, 163, 195)


def test_paper_test_splits_are_the_papers_grids_at_its_sizes():
    for name in PAPER_TEST_SPLITS:
        split = get_split(name)
        assert split.role == "test" and split.objects is None and split.poses == 10
        assert split.stiffness == TEST_STIFFNESS
    assert set(PAPER_TEST_SPLITS) < set(TEST_SPLITS)
    log_grids = {"iid_log", "iid_log_b", "iid_log_c", "iid_log_d", "iid_log_e", "iid_log_f", "iid_log_g", "iid_log_h"}
    assert not log_grids & set(PAPER_TEST_SPLITS)


@pytest.mark.parametrize(
    ("name", "role", "count", "soft"),
    [
        ("iid_log", "test", 70, 21),
        ("iid_log_b", "test", 70, 22),
        ("iid_log_c", "test", 70, 21),
        ("iid_log_d", "test", 70, 21),
        ("iid_log_e", "test", 70, 21),
        ("iid_log_f", "test", 70, 21),
        ("iid_log_g", "test", 70, 22),
        ("iid_log_h", "test", 70, 22),
        ("val_dense", "val", 80, 24),
    ],
)
def test_log_grid_splits_are_one_pose_of_each_log_spaced_stiffness_on_no_other_grid(name, role, count, soft):
    split = get_split(name)
    assert split.role == role and split.sizes == ("normal",) and split.poses == 1
    assert split.n_episodes == 3 * count and len(set(split.stiffness)) == count
    lo, hi = STIFFNESS_RANGE
    assert lo < min(split.stiffness) and max(split.stiffness) < hi
    np.testing.assert_allclose(np.diff(np.log(split.stiffness)), np.log(hi / lo) / count, rtol=1e-3)  # even in log k
    assert sum(k <= 5.0 for k in split.stiffness) == soft
    others = {k for n, s in SPLITS.items() if n != name for k in s.stiffness}
    assert others.isdisjoint(split.stiffness)
    assert split.family not in {get_split(n).family for n in SPLITS if n != name}


def test_iid_log_b_and_c_sit_a_quarter_step_below_and_above_iid_log():
    step = np.log(STIFFNESS_RANGE[1] / STIFFNESS_RANGE[0]) / 70
    np.testing.assert_allclose(np.log(IID_LOG_STIFFNESS) - np.log(IID_LOG_B_STIFFNESS), step / 4, rtol=1e-2)
    np.testing.assert_allclose(np.log(IID_LOG_C_STIFFNESS) - np.log(IID_LOG_STIFFNESS), step / 4, rtol=1e-2)
    assert (
        get_split("iid_log").stiffness == IID_LOG_STIFFNESS and get_split("val_dense").stiffness == VAL_DENSE_STIFFNESS
    )


def test_val_objects_are_training_distribution_but_on_no_grid():
    assert set(VAL_STIFFNESS).isdisjoint(TEST_STIFFNESS)
    assert set(VAL_STIFFNESS).isdisjoint(TRAIN_STIFFNESS)
    assert min(TRAIN_STIFFNESS) < min(VAL_STIFFNESS) and max(VAL_STIFFNESS) < max(TRAIN_STIFFNESS)


def test_val_brackets_the_test_range():
    # thresholds tuned on val must have seen objects as soft (and as stiff) as the test's
    for grid in (VAL_STIFFNESS, VAL_LOG_STIFFNESS):
        assert min(grid) < min(TEST_STIFFNESS) and max(grid) > max(TEST_STIFFNESS)


def test_the_tuning_split_is_a_validation_split_spaced_evenly_in_log_stiffness():
    split = get_split(TUNING_SPLIT)
    assert split.role == "val" and split.stiffness == VAL_LOG_STIFFNESS and split.noise == Noise()
    assert set(VAL_LOG_STIFFNESS).isdisjoint(TEST_STIFFNESS) and set(VAL_LOG_STIFFNESS).isdisjoint(TRAIN_STIFFNESS)
    ratios = np.diff(np.log(VAL_LOG_STIFFNESS))
    assert np.all(ratios > 0) and ratios.max() / ratios.min() < 1.2  # a log grid, not a linear one
    assert np.diff(np.log(VAL_STIFFNESS)).max() / np.diff(np.log(VAL_STIFFNESS)).min() > 5
    # its own seed family: none of its grasps repeats a val (or test) grasp
    assert split.family not in {s.family for n, s in SPLITS.items() if n != TUNING_SPLIT}


def test_every_grid_point_appears_once_per_pose():
    for split in SPLITS.values():
        labels = episode_labels(split)
        keys = [(lab.shape, lab.scale, lab.stiffness) for lab in labels]
        assert len(labels) == split.n_episodes
        assert len(set(keys)) == split.n_episodes // split.poses
        assert all(keys.count(k) == split.poses for k in set(keys[:30]))


@pytest.mark.parametrize("name", [n for n, s in SPLITS.items() if s.objects is None])
def test_first_episodes_cover_every_shape_and_a_spread_of_k(name):
    split = get_split(name)
    first = episode_labels(split)[: 6 * len(split.sizes)]
    assert {lab.shape for lab in first} == set(SHAPES)
    ks = [lab.stiffness for lab in first]
    assert min(ks) == min(split.stiffness) and max(ks) == max(split.stiffness)


@given(st.integers(min_value=1, max_value=80))
def test_spread_order_is_a_permutation_starting_at_both_ends(n):
    order = spread_order(n)
    assert sorted(order) == list(range(n))
    assert order[: min(n, 2)] == [0, n - 1][: min(n, 2)]


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(["iid", "val", "bigger", "large_noise"]), st.integers(min_value=1, max_value=210))
def test_limit_gives_exactly_the_first_episodes(name, limit):
    split = get_split(name)
    limit = min(limit, split.n_episodes)
    assert split_episodes(split, limit) == split_episodes(split)[:limit]


@pytest.mark.parametrize("bad", [0, -1, 211, 2.5, True])
def test_bad_limits_are_refused_naming_the_allowed_range(bad):
    with pytest.raises(ValueError, match=r"1\.\.210"):
        split_episodes(get_split("iid"), bad)


def test_unknown_split_is_refused_with_the_allowed_names():
    with pytest.raises(ValueError, match=r"unknown split 'test'.*'iid'"):
        get_split("test")


def test_seeds_derive_from_family_index_and_probe_only():
    assert episode_seed("iid", 3) == episode_seed("iid", 3)
    seeds = {episode_seed(f, i, p) for f in ("iid", "val") for i in range(50) for p in range(3)}
    assert len(seeds) == 300
    iid, noisy = split_episodes(get_split("iid"), 20), split_episodes(get_split("offset_noise"), 20)
    assert [e.seed for e in iid] == [e.seed for e in noisy]
    assert [e.pose for e in iid] == [e.pose for e in noisy]


def test_pose_jitter_stays_within_the_paper_bounds():
    specs = split_episodes(get_split("standard"))
    dpos = np.array([s.pose.dpos for s in specs])
    angle = np.linalg.norm([s.pose.rotvec for s in specs], axis=1)
    assert np.abs(dpos).max() <= 0.005 and np.abs(dpos).max() > 0.0045
    assert angle.max() <= np.deg2rad(5.0) and angle.max() > np.deg2rad(4.5)


def test_regrasps_are_the_same_objects_at_fresh_poses_and_seeds():
    split = get_split("iid")
    first, again = split_episodes(split, 21), split_episodes(split, 21, probe=2)
    assert [(e.shape, e.stiffness) for e in first] == [(e.shape, e.stiffness) for e in again]
    assert all(a.pose != b.pose and a.seed != b.seed for a, b in zip(first, again, strict=True))
    assert split_episodes(split, 21, probe=2) == again
    with pytest.raises(ValueError, match="probe=-1"):
        split_episodes(split, 3, probe=-1)


def test_regrasp_files_are_named_apart():
    from sim.dataset import dataset_filename

    assert dataset_filename("iid", None, 2) == "iid.probe2.npz"
    assert dataset_filename("iid", 30, 2) == "iid.probe2.first30.npz"
    assert dataset_filename("iid") == "iid.npz"


def test_full_contains_every_standard_grasp_and_only_those():
    full, standard = get_split("full"), get_split("standard")
    for probe in (0, 2):
        inner = {s.seed: s for s in split_episodes(standard, probe=probe)}
        specs = split_episodes(full, probe=probe)
        shared = [s for s in specs if s.seed in inner]
        assert len(shared) == standard.n_episodes and all(inner[s.seed] == s for s in shared)
        assert {s.scale for s in specs if s.seed not in inner} == {1.08, 0.92}
        assert len({s.seed for s in specs}) == full.n_episodes
    # The stored definition of the other splits is unchanged by the new field.
    assert "contains" not in standard.to_dict() and full.to_dict()["contains"] == "standard"


# --- random objects: continuous sizes ---


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 60),
    st.floats(1.0, 100.0),
    st.floats(1.01, 3.0),
    st.booleans(),
    st.text(min_size=1, max_size=8),
)
def test_random_objects_fill_every_stratum_of_both_ranges_once(count, k_lo, k_ratio, log_k, family):
    objects = RandomObjects(count, (k_lo, k_lo * k_ratio), ((0.8, 0.9), (1.1, 1.2)), log_k)
    pairs = np.array(draw_objects(family, objects))
    assert pairs.shape == (count, 2)
    k, scale = pairs[:, 0], pairs[:, 1]
    u_k = (np.log(k / k_lo) / np.log(k_ratio)) if log_k else (k - k_lo) / (k_lo * k_ratio - k_lo)
    # Latin hypercube: one object per stratum on each axis (up to the 6-digit rounding of labels)
    strata = np.floor(np.clip(u_k, 0, 1 - 1e-12) * count + 1e-6 * count).astype(int)
    assert np.all((u_k > -1e-5) & (u_k < 1 + 1e-5))
    inside = ((scale >= 0.8) & (scale <= 0.9)) | ((scale >= 1.1) & (scale <= 1.2))
    assert inside.all()
    u_s = np.where(scale < 1.0, scale - 0.8, 0.1 + scale - 1.1) / 0.2
    assert len(set(np.floor(u_s * count - 1e-6).clip(0).astype(int))) >= count - 1  # rounding may merge one pair
    assert len(set(strata.clip(0, count - 1))) >= count - 1
    assert draw_objects(family, objects) == tuple(map(tuple, pairs))  # the same draw every time


def test_random_objects_depend_on_the_family_only():
    objects = RandomObjects(20)
    assert draw_objects("a", objects) == draw_objects("a", objects) != draw_objects("b", objects)
    split = get_split("world_test")
    first = split_episodes(split, 30)
    again = split_episodes(split, 30, base_seed=5)
    assert [(s.stiffness, s.scale) for s in first] == [(s.stiffness, s.scale) for s in again]
    assert [s.pose for s in first] != [s.pose for s in again]


def test_world_splits_cover_sizes_between_and_beyond_the_papers():
    world = get_split("world")
    assert world.role == "train" and world.n_episodes >= 4500 and world.noise == Noise()
    lo, hi = WORLD_SCALE
    assert lo < min(SIZE_SCALE.values()) and hi > max(SIZE_SCALE.values())  # wider than small..big
    scales = np.array([s for _, s in split_objects(world)])
    ks = np.array([k for k, _ in split_objects(world)])
    assert scales.min() < 0.87 and scales.max() > 1.13 and len(np.unique(scales)) == world.n_objects
    assert ks.min() < STIFFNESS_RANGE[0] + 1 and ks.max() > STIFFNESS_RANGE[1] - 1
    for name in ("world_val", "world_test"):
        s = np.array([sc for _, sc in split_objects(get_split(name))])
        assert s.min() >= lo and s.max() <= hi
    # beyond: at least 5 % outside the training range on both sides, inside the simulated range
    beyond = np.array([sc for _, sc in split_objects(get_split("world_beyond"))])
    assert np.all((beyond <= lo * 0.95) | (beyond >= hi * 1.05))
    assert (beyond < 1).any() and (beyond > 1).any()
    assert beyond.min() >= SCALE_RANGE[0] and beyond.max() <= SCALE_RANGE[1]
    assert all(a >= SCALE_RANGE[0] and b <= SCALE_RANGE[1] for a, b in BEYOND_SCALE)
    # the far-off validation objects: outside the training range, over the rest of the simulated one
    off = get_split("beyond_val")
    far = np.array([sc for _, sc in split_objects(off)])
    assert off.role == "val" and off.family not in {get_split(n).family for n in TEST_SPLITS}
    assert np.all((far <= lo) | (far >= hi)) and far.min() < 0.77 and far.max() > 1.23
    assert ((far > lo * 0.95) & (far < hi * 1.05)).any()  # nearer than world_beyond too


def test_offset_and_validation_splits_share_their_clean_familys_objects_and_poses():
    for noisy, clean in (("world_offset", "world_test"), ("shift_val_offset", "shift_val")):
        a, b = split_episodes(get_split(noisy)), split_episodes(get_split(clean))

        def key(specs):
            return [(s.seed, s.pose, s.scale, s.stiffness) for s in specs]

        assert key(a) == key(b)
        assert get_split(noisy).noise.kind == "offset" and b[0].noise.kind == "none"
    # validation offsets lie between the trained level (offset_noise) and the test's 2x
    v, t, o = (get_split(n).noise.var for n in ("shift_val_offset", "world_offset", "offset_noise"))
    assert o < v < t and t == pytest.approx(4 * o)
    # the shift checks never tune on a test split
    assert get_split("shift_val").role == "val" and get_split("shift_val_offset").role == "val"


def test_a_split_is_a_grid_or_random_objects_not_both():
    with pytest.raises(ValueError, match="either a grid"):
        SplitDef("x", "x", "test", ("normal",), (3.0,), objects=RandomObjects(3))
    with pytest.raises(ValueError, match="either a grid"):
        SplitDef("x", "x", "test")
    with pytest.raises(ValueError, match="unknown size 'huge'"):
        SplitDef("x", "x", "test", ("huge",), (3.0,))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"count": 0}, "count=0"),
        ({"count": 3, "stiffness": (5.0, 5.0)}, "low < high"),
        ({"count": 3, "stiffness": (-1.0, 5.0)}, "stiffness"),
        ({"count": 3, "scale": ((1.1, 1.0),)}, "low < high"),
        ({"count": 3, "scale": ((0.5, 1.0),)}, "outside the simulated range"),
        ({"count": 3, "scale": ((float("nan"), 1.0),)}, "finite"),
    ],
)
def test_bad_random_objects_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomObjects(**kwargs)


def test_random_split_definitions_are_stored_as_plain_data():
    d = get_split("world_beyond").to_dict()
    assert "sizes" not in d and "stiffness" not in d
    assert d["objects"]["scale"] == [list(x) for x in BEYOND_SCALE] or d["objects"]["scale"] == BEYOND_SCALE
    assert "objects" not in get_split("iid").to_dict()
