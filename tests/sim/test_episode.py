import numpy as np
import pytest

from sim.constants import OBS_DIM, QCMD_SLICE, SENSED_SLICE
from sim.episode import EpisodeSpec, Noise, add_noise, observations, run_episode, run_episodes
from sim.profiles import TABLE1
from sim.scene import Pose
from sim.splits import get_split, split_episodes


def test_observation_carries_a_one_step_sensor_delay():
    sensed = np.arange(5 * 22, dtype=float).reshape(5, 22)
    cmd = np.arange(5 * 11, dtype=float).reshape(5, 11) + 1000
    obs = observations(sensed, cmd)
    assert obs.shape == (5, OBS_DIM)
    np.testing.assert_array_equal(obs[1:, SENSED_SLICE], sensed[:-1])
    np.testing.assert_array_equal(obs[0, SENSED_SLICE], sensed[0])
    np.testing.assert_array_equal(obs[:, QCMD_SLICE], cmd)


def test_episode_observation_is_float32_and_the_command_is_the_profile(iid_first18):
    r = iid_first18[0]
    assert r.obs.dtype == np.float32 and r.obs.shape == (2200, OBS_DIM)
    np.testing.assert_allclose(r.obs[:, QCMD_SLICE], TABLE1.commands(), atol=1e-7)


@pytest.mark.parametrize("kind", ["iid", "offset"])
def test_noise_touches_only_q_and_qdot_with_the_stated_variance(kind):
    obs = np.zeros((2000, OBS_DIM))
    noisy = add_noise(obs, Noise(kind, 8e-4), np.random.default_rng(0))
    assert np.all(noisy[:, QCMD_SLICE] == 0.0)
    eps = noisy[:, SENSED_SLICE]
    if kind == "iid":
        assert eps.var() == pytest.approx(8e-4, rel=0.03)
        assert abs(np.corrcoef(eps[:-1, 0], eps[1:, 0])[0, 1]) < 0.1  # independent per step
    else:
        assert np.all(eps == eps[0])  # one constant offset per episode and DoF
        assert len(np.unique(eps[0])) == eps.shape[1]


def test_bad_noise_is_refused():
    with pytest.raises(ValueError, match="kind"):
        Noise("pink", 1e-4)
    with pytest.raises(ValueError, match="variance"):
        Noise("iid", -1.0)
    with pytest.raises(ValueError, match="does not fit"):
        Noise("none", 1e-4)


def test_same_episode_twice_gives_identical_observations(iid_first18):
    spec = iid_first18[4].spec
    again = run_episode(spec)
    np.testing.assert_array_equal(again.obs, iid_first18[4].obs)


def test_noise_splits_share_the_iid_physics(iid_first18):
    clean = {r.spec.seed: r for r in iid_first18[:3]}
    noisy = list(run_episodes(split_episodes(get_split("small_noise"), 3)))
    for r in noisy:
        base = clean[r.spec.seed]
        assert r.spec.pose == base.spec.pose and r.spec.stiffness == base.spec.stiffness
        eps = r.obs.astype(float) - base.obs
        assert np.all(eps[:, QCMD_SLICE] == 0.0)
        assert eps[:, SENSED_SLICE].std() == pytest.approx(np.sqrt(2e-4), rel=0.05)


def test_unstable_episodes_are_detected_not_returned():
    result = run_episode(EpisodeSpec("box", "normal", 1e5, Pose(), seed=0))
    assert not result.stable
    assert result.obs is None
    assert "mjWARN_BADQACC" in result.warnings
