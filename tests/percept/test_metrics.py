import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from percept.metrics import Predictions, ence, evaluate, gaussian_crps, point_metrics


def _calibrated(n=300, lam=10, seed=0):
    """A predictor whose errors really are N(0, sigma^2)."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(1, 197, n)
    sigma = rng.uniform(2, 30, (n, lam))
    mu = k[:, None] + rng.normal(0, sigma)
    shape = rng.integers(0, 3, n)
    probs = np.full((n, lam, 3), 0.1)
    probs[np.arange(n), :, shape] = 0.8
    return Predictions(mu, sigma**2, probs, k, shape, np.linspace(0.1, 2.2, lam))


def test_calibrated_predictor_scores_as_calibrated():
    m = point_metrics(_calibrated())
    assert m["mean_z2"] == pytest.approx(1.0, abs=0.2)
    assert m["coverage_90"] == pytest.approx(0.9, abs=0.05)
    assert m["coverage_50"] == pytest.approx(0.5, abs=0.07)
    assert m["r"] == pytest.approx(m["r_ref"], abs=0.08)
    assert m["shape_accuracy"] == 1.0 and m["shape_nll"] == pytest.approx(-np.log(0.8))
    assert m["ence"] < 0.2


def test_overconfident_predictor_is_caught():
    p = _calibrated()
    over = Predictions(p.mu, p.var / 4, p.probs, p.k, p.shape, p.times)
    m = point_metrics(over)
    assert m["mean_z2"] == pytest.approx(4.0, rel=0.25) and m["coverage_90"] < 0.7 and m["ence"] > 0.5


def test_mae_and_rmse_use_the_final_chunk():
    p = _calibrated(n=4, lam=3)
    mu = p.mu.copy()
    mu[:, -1] = p.k + np.array([1.0, -2.0, 3.0, -4.0])
    m = point_metrics(Predictions(mu, p.var, p.probs, p.k, p.shape, p.times))
    assert m["mae"] == pytest.approx(2.5) and m["rmse"] == pytest.approx(np.sqrt(7.5))
    assert m["rel_mae"] == pytest.approx(np.mean(np.array([1.0, 2.0, 3.0, 4.0]) / p.k))


def test_the_relative_error_weights_the_soft_objects():
    # The same 1 N/m error on a 2 N/m and on a 200 N/m object: equal MAE, 100x the relative error.
    p = _calibrated(n=2, lam=2)
    k = np.array([2.0, 200.0])
    for i, rel in ((0, 0.5), (1, 0.005)):
        mu = np.stack([k, k]).T.copy()
        mu[:, -1] = k
        mu[i, -1] += 1.0
        m = point_metrics(Predictions(mu, p.var, p.probs, k, p.shape, p.times))
        assert m["mae"] == pytest.approx(0.5) and m["rel_mae"] == pytest.approx(rel / 2)


def test_evaluate_gives_intervals_that_contain_the_value():
    res = evaluate(_calibrated(n=60), n_boot=200)
    for key in ("mae", "r", "coverage_90", "mean_z2"):
        assert res[key]["lo"] <= res[key]["value"] <= res[key]["hi"]
    assert res["episodes"] == 60 and len(res["by_stiffness"]) == 60


@settings(max_examples=40, deadline=None)
@given(st.floats(-50, 50), st.floats(0.5, 40))
def test_crps_matches_numerical_integration(mu, sigma):
    from scipy import integrate, stats

    k = 3.0
    # CRPS = int (F(x) - 1[x >= k])^2 dx, split at the step so each piece is smooth.
    below = integrate.quad(lambda x: stats.norm.cdf(x, mu, sigma) ** 2, -np.inf, k)[0]
    above = integrate.quad(lambda x: stats.norm.sf(x, mu, sigma) ** 2, k, np.inf)[0]
    assert gaussian_crps(np.array(k), mu, sigma) == pytest.approx(below + above, rel=1e-5, abs=1e-7)


def test_ence_is_zero_when_rmse_equals_rmv_in_every_bin():
    var = np.repeat(np.arange(1.0, 11.0), 4)
    err = np.sqrt(var) * np.tile([1.0, -1.0, 1.0, -1.0], 10)
    assert ence(err, var) == pytest.approx(0.0, abs=1e-12)


def test_bad_predictions_are_refused():
    p = _calibrated(n=5, lam=4)
    with pytest.raises(ValueError, match="var must be > 0"):
        Predictions(p.mu, -p.var, p.probs, p.k, p.shape, p.times)
    with pytest.raises(ValueError, match="k must have shape"):
        Predictions(p.mu, p.var, p.probs, p.k[:3], p.shape, p.times)
    with pytest.raises(ValueError, match="non-finite"):
        Predictions(p.mu * np.nan, p.var, p.probs, p.k, p.shape, p.times)
    with pytest.raises(ValueError, match="must be > 0 N/m"):
        Predictions(p.mu, p.var, p.probs, -p.k, p.shape, p.times)
