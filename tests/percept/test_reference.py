import numpy as np
import pytest

from percept.reference import ReferenceEstimator, features


def _episodes(n, seed):
    """Closing-phase q that bends less for stiffer k (log-linear), shape as an offset pattern."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(1, 197, n)
    shape = rng.integers(0, 3, n)
    obs = np.zeros((n, 2200, 33))
    t = np.arange(2200) * 1e-3
    pattern = np.eye(3)[shape] @ np.random.default_rng(99).normal(0, 0.05, (3, 11))  # same for every set
    obs[:, :, :11] = (0.8 - 0.05 * np.log(k))[:, None, None] * np.sin(t)[None, :, None] + pattern[:, None]
    obs += rng.normal(0, 0.002, obs.shape)
    return obs, k, shape


def test_features_are_window_means_of_the_closing_phase():
    obs = np.zeros((1, 2200, 33))
    obs[0, 400:500, 0] = 1.0
    f = features(obs)
    assert f.shape == (1, 14 * 22)
    assert f[0, 0] == 1.0 and np.count_nonzero(f) == 1


def test_reference_recovers_a_learnable_signal():
    obs, k, shape = _episodes(150, 0)
    est = ReferenceEstimator.tuned(obs, k, shape)
    test_obs, test_k, test_shape = _episodes(40, 1)
    k_hat, s_hat = est.predict(test_obs)
    assert np.abs(k_hat - test_k).mean() < 0.5 * np.abs(k.mean() - test_k).mean()
    assert (s_hat == test_shape).mean() > 0.9


def test_short_episodes_are_refused():
    with pytest.raises(ValueError, match="T >= 1800"):
        features(np.zeros((1, 100, 33)))
