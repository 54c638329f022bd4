import numpy as np
import pytest

from percept.reference import ReferenceEstimator, features, noisy_features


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


def test_noisy_replicas_carry_the_window_mean_of_white_noise():
    # Window means of N(0, sigma^2) samples over 100 ms (100 samples) have sd sigma / 10.
    x = np.zeros((4000, 3))
    rep = noisy_features(x, (-2.0, -2.0), copies=2, rng=np.random.default_rng(0))
    assert rep.shape == (8000, 3)
    assert rep.std() == pytest.approx(1e-2 / 10, rel=0.03)
    rep = noisy_features(x, (-3.0, -1.0), copies=1, rng=np.random.default_rng(0))
    per_episode = rep.std(1)
    assert per_episode.max() / per_episode.min() > 20  # each replica draws its own sigma
    with pytest.raises(ValueError, match="low <= high"):
        noisy_features(x, (-1.0, -3.0), copies=1, rng=np.random.default_rng(0))


def test_a_reference_fitted_on_noisy_replicas_holds_up_under_noise():
    obs, k, shape = _episodes(150, 0)
    test_obs, test_k, _ = _episodes(40, 1)
    noisy_obs = test_obs + np.random.default_rng(2).normal(0, 0.05, test_obs.shape)
    clean = ReferenceEstimator.tuned(obs, k, shape)
    robust = ReferenceEstimator.tuned(obs, k, shape, train_noise=(-2.0, -1.0))
    assert robust.train_noise == (-2.0, -1.0) and len(robust._x) == 4 * 150
    err = [np.abs(est.predict(noisy_obs)[0] - test_k).mean() for est in (clean, robust)]
    assert err[1] < 0.3 * err[0]  # measured: 49 N/m clean-fitted, 1.3 N/m fitted on replicas


def test_a_pressing_window_holds_a_whole_number_of_feature_windows():
    from percept.reference import n_windows

    assert n_windows((0.4, 1.8)) == 14 and n_windows((0.4, 2.2)) == 18
    for bad in ((0.4, 0.45), (0.5, 0.4), (-0.1, 0.4)):
        with pytest.raises(ValueError, match="whole number"):
            n_windows(bad)
