import numpy as np
import pytest

from sim.constants import FLEXION_JOINTS, Q_SLICE, SCALE_RANGE, SHAPES, SIZE_SCALE, SIZES
from tests.sim.conftest import SWEEP_K

J1 = FLEXION_JOINTS.index("ffj1")
TH2 = FLEXION_JOINTS.index("thj2")
CLOSING_END = 1800  # step at which the release phase starts


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("joint", [J1, TH2], ids=["index_j1", "thumb_j2"])
def test_max_flexion_decreases_with_stiffness(sweep, shape, joint):
    peaks = [sweep[(shape, 1.0, k)].obs[:, Q_SLICE][:, joint].max() for k in SWEEP_K]
    assert np.all(np.diff(peaks) < 0), f"{shape} {FLEXION_JOINTS[joint]} peaks {peaks} over k {SWEEP_K}"


def test_no_warnings_over_a_stiffness_sweep_of_every_shape_and_size(sweep):
    assert len(sweep) == len(SHAPES) * len(SIZES) * len(SWEEP_K)
    bad = {key: (r.warnings, r.finite) for key, r in sweep.items() if not r.stable}
    assert not bad


def test_bigger_objects_stop_the_fingers_earlier(sweep):
    for shape in SHAPES:
        scales = [SIZE_SCALE[size] for size in ("small", "normal", "big")]
        peaks = [sweep[(shape, scale, 50.0)].obs[:, Q_SLICE][:, J1].max() for scale in scales]
        assert peaks[0] > peaks[1] > peaks[2], (shape, peaks)


def test_nearest_centroid_on_final_joint_angles_tells_the_shapes_apart(sweep, iid_first18):
    # Centroids: one per (shape, k) of the nominal-pose sweep. Test set: jittered iid episodes
    # at stiffnesses the centroids never saw. Shape and stiffness both bend the fingers, so
    # one centroid per shape alone would not do; per (shape, k) the shapes separate.
    keys = [(shape, k) for shape in SHAPES for k in SWEEP_K]
    centroids = np.array([sweep[(shape, 1.0, k)].obs[CLOSING_END - 1, Q_SLICE] for shape, k in keys])
    x = np.array([r.obs[CLOSING_END - 1, Q_SLICE] for r in iid_first18])
    truth = [r.spec.shape for r in iid_first18]
    assert set(truth) == set(SHAPES)
    assert not {r.spec.stiffness for r in iid_first18} & set(SWEEP_K)
    nearest = np.argmin(np.linalg.norm(x[:, None] - centroids[None], axis=2), axis=1)
    assert [keys[i][0] for i in nearest] == truth


@pytest.fixture(scope="module")
def range_ends():
    """Every shape at both ends of SCALE_RANGE, softest and stiffest k, nominal and a corner pose."""
    from sim.episode import EpisodeSpec, run_episodes
    from sim.scene import Pose

    corner = Pose((0.005, 0.005, 0.005), (0.0, 0.0, 0.087))
    specs = [
        EpisodeSpec(shape, scale, k, pose, seed=0)
        for shape in SHAPES
        for scale in SCALE_RANGE
        for k in (1.0, 197.0)
        for pose in (Pose(), corner)
    ]
    return list(run_episodes(specs))


def test_the_whole_scale_range_simulates_without_warnings(range_ends):
    bad = [(r.spec.shape, r.spec.scale, r.spec.stiffness, r.warnings) for r in range_ends if not r.stable]
    assert not bad


def test_stiffness_still_bends_the_fingers_less_at_both_ends_of_the_scale_range(range_ends):
    peak = {
        (r.spec.shape, r.spec.scale, r.spec.stiffness, r.spec.pose.dpos[0]): r.obs[:, Q_SLICE][:, J1].max()
        for r in range_ends
    }
    for shape in SHAPES:
        for scale in SCALE_RANGE:
            for x in (0.0, 0.005):
                assert peak[(shape, scale, 197.0, x)] < peak[(shape, scale, 1.0, x)], (shape, scale, x)
        # and a larger object stops the fingers earlier at either stiffness
        for k in (1.0, 197.0):
            assert peak[(shape, SCALE_RANGE[1], k, 0.0)] < peak[(shape, SCALE_RANGE[0], k, 0.0)]
