import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from percept.calibration import (
    calibrated,
    fit_log_variance,
    fit_mean_shift,
    fit_rescale,
    fit_variance_calibration,
    rescaled,
)
from percept.checkpoint import load_checkpoint, save_checkpoint
from percept.evaluation import predict
from percept.model import Estimator, EstimatorConfig
from percept.streaming import StreamingEstimator


def _model_and_data(n=40):
    torch.manual_seed(0)
    model = Estimator(EstimatorConfig(chunk=10, hidden=8, max_chunks=5)).eval()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, 50, 33)).astype(np.float32)
    return model, obs, rng.uniform(1, 197, n)


def test_without_knots_it_is_per_chunk_sigma_scaling():
    model, obs, k = _model_and_data()
    fit = fit_variance_calibration(model, obs, k, knots=())
    cal = calibrated(model, fit)
    mu, var, _, _ = predict(cal, obs)
    np.testing.assert_allclose(((k[:, None] - mu) ** 2 / var).mean(0), 1.0, rtol=1e-4)


def test_mean_correction_fixes_a_variance_that_ignores_stiffness():
    # A network whose sigma is 5 for everyone, while its real error grows from 0.5 to 10 with k.
    rng = np.random.default_rng(1)
    n, lam = 400, 4
    k = rng.uniform(1, 200, n)
    spread = 0.5 + 9.5 * (k - 1) / 199
    mu = k[:, None] + rng.normal(0, spread[:, None], (n, lam))
    log_var = np.full((n, lam), np.log(25.0))
    fit = fit_log_variance(mu, log_var, k, (0.0, 50.0, 100.0, 150.0, 200.0), max_chunks=6)
    assert fit["nll_after"] < fit["nll_before"] - 0.2
    h = np.array(fit["log_var_at_knots"])
    assert np.all(np.diff(h) > 0)  # sigma grows with mu
    sigma = np.exp(0.5 * (np.log(25.0) + fit["log_var_offset"][0] + np.interp([1.0, 200.0], [0, 50, 100, 150, 200], h)))
    assert 0.3 < sigma[0] < 1.5 and 7 < sigma[1] < 14
    assert fit["log_var_offset"][4:] == [fit["log_var_offset"][3]] * 2  # chunks past the data take the last
    assert abs(fit["mean_z2_final_after"] - 1.0) < 0.15


def test_calibrated_variances_stream_like_the_batch_pass():
    model, obs, k = _model_and_data()
    cal = calibrated(model, fit_variance_calibration(model, obs, k, knots=(0.0, 99.0, 100.0, 101.0, 200.0)))
    _, var, _, _ = predict(cal, obs)
    beliefs = StreamingEstimator(cal).run(obs[3])
    assert [b.stiffness_var for b in beliefs] == pytest.approx(list(var[3]), rel=1e-4)


def test_calibrated_model_round_trips_through_a_checkpoint_and_refits_from_the_raw_variance(tmp_path):
    model, obs, k = _model_and_data()
    fit = fit_variance_calibration(model, obs, k, knots=(0.0, 100.0, 200.0))
    cal = calibrated(model, fit)
    save_checkpoint(tmp_path, cal, {"calibration": fit})
    loaded, meta = load_checkpoint(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["model"]["variance_knots"] == [0.0, 100.0, 200.0]
    np.testing.assert_allclose(predict(loaded, obs)[1], predict(cal, obs)[1], rtol=1e-6)
    again = fit_variance_calibration(loaded, obs, k, knots=(0.0, 100.0, 200.0))
    assert again["log_var_offset"] == pytest.approx(fit["log_var_offset"], abs=1e-4)


def test_bad_calibrations_are_refused():
    model, _, _ = _model_and_data()
    fit = {"log_var_offset": [0.0] * 5, "variance_knots": [0.0, 1.0], "log_var_at_knots": [0.0]}
    with pytest.raises(ValueError, match="one value per knot"):
        calibrated(model, fit)
    with pytest.raises(ValueError, match="finite"):
        calibrated(model, fit | {"log_var_at_knots": [0.0, float("nan")]})
    with pytest.raises(ValueError, match="strictly increasing"):
        EstimatorConfig(variance_knots=(1.0, 0.0))


def test_the_mean_shift_removes_a_bias_that_depends_on_the_prediction():
    # Soft objects read 2 N/m too stiff, stiff ones 10 N/m too soft; the shift learns both.
    rng = np.random.default_rng(3)
    k = rng.uniform(1, 200, 3000)
    mu = k + np.interp(k, [0, 20, 150, 200], [2.0, 2.0, 0.0, -10.0]) + rng.normal(0, 0.5, k.size)
    knots = (0.0, 5.0, 10.0, 20.0, 40.0, 70.0, 100.0, 140.0, 200.0)
    b = fit_mean_shift(mu, k, knots)
    corrected = mu + np.interp(mu, knots, b)
    assert np.abs(corrected - k).mean() < 0.25 * np.abs(mu - k).mean()
    assert b[1] == pytest.approx(-2.0, abs=0.3) and b[-1] == pytest.approx(10.0, abs=1.5)
    assert not fit_mean_shift(mu, k, ()).size


def test_a_shifted_model_streams_like_the_batch_pass_and_round_trips(tmp_path):
    model, obs, k = _model_and_data()
    fit = fit_variance_calibration(model, obs, k, knots=(0.0, 100.0, 200.0), mean_knots=(0.0, 50.0, 100.0, 200.0))
    assert fit["mae_final_after"] < fit["mae_final_before"]  # least squares on the final chunk
    cal = calibrated(model, fit)
    raw_mu = predict(model, obs)[0]
    mu, var, _, _ = predict(cal, obs)
    np.testing.assert_allclose(mu, raw_mu + np.interp(raw_mu, (0, 50, 100, 200), fit["mean_shift_at_knots"]), rtol=1e-5)
    beliefs = StreamingEstimator(cal).run(obs[3])
    assert [b.stiffness_mean for b in beliefs] == pytest.approx(list(mu[3]), rel=1e-5)
    assert [b.stiffness_var for b in beliefs] == pytest.approx(list(var[3]), rel=1e-4)
    save_checkpoint(tmp_path, cal, {"calibration": fit})
    loaded, _ = load_checkpoint(tmp_path)
    np.testing.assert_allclose(predict(loaded, obs)[0], mu, rtol=1e-6)
    again = fit_variance_calibration(loaded, obs, k, knots=(0.0, 100.0, 200.0), mean_knots=(0.0, 50.0, 100.0, 200.0))
    assert again["mean_shift_at_knots"] == pytest.approx(fit["mean_shift_at_knots"], abs=1e-4)  # refits from raw
    with pytest.raises(ValueError, match="one finite value per knot"):
        calibrated(model, fit | {"mean_shift_at_knots": [0.0]})


def test_rescaling_multiplies_every_variance_by_the_fitted_factor_and_keeps_the_rest(tmp_path):
    model, obs, k = _model_and_data()
    cal = calibrated(model, fit_variance_calibration(model, obs[:20], k[:20], knots=(0.0, 100.0, 200.0)))
    mu0, var0, p0, _ = predict(cal, obs)
    fit = fit_rescale(cal, obs[20:], k[20:])
    out = rescaled(cal, fit)
    mu1, var1, p1, _ = predict(out, obs)
    np.testing.assert_array_equal(mu1, mu0)
    np.testing.assert_array_equal(p1, p0)
    np.testing.assert_allclose(var1 / var0, fit["variance_factor"], rtol=1e-5)
    z2 = ((k[20:] - mu1[20:, -1]) ** 2 / var1[20:, -1]).mean()
    assert z2 == pytest.approx(1.0, rel=1e-5)
    assert fit["variance_factor"] == pytest.approx(((k[20:] - mu0[20:, -1]) ** 2 / var0[20:, -1]).mean(), rel=1e-6)
    # streaming sees the factor too, and it survives a checkpoint
    beliefs = StreamingEstimator(out).run(obs[25])
    assert [b.stiffness_var for b in beliefs] == pytest.approx(list(var1[25]), rel=1e-4)
    save_checkpoint(tmp_path, out, {"calibration": fit})
    np.testing.assert_allclose(predict(load_checkpoint(tmp_path)[0], obs)[1], var1, rtol=1e-6)


def test_bad_rescales_are_refused():
    model, obs, k = _model_and_data()
    with pytest.raises(ValueError, match="finite offsets"):
        rescaled(model, {"log_var_offset": [0.0] * 4})
    with pytest.raises(ValueError, match="finite offsets"):
        rescaled(model, {"log_var_offset": [0.0] * 4 + [float("inf")]})
    with pytest.raises(ValueError, match="N >= 2 stiffnesses"):
        fit_rescale(model, obs, k[:3])


class _Set(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.stiffness)


def test_calibration_episodes_are_read_with_the_checkpoints_probe_profile(monkeypatch):
    import numpy as np

    import sim.dataset
    from percept.calibration import calibration_episodes

    asked = []

    def load_split(name, data_dir=None, limit=None, base_seed=0, *, generate_missing=False, workers=None, probe=0,
                   profile=None):  # fmt: skip
        asked.append((name, profile.name))
        return _Set(obs=np.zeros((10, 4, 33)), stiffness=np.arange(1.0, 11.0), metadata={})

    monkeypatch.setattr(sim.dataset, "load_split", load_split)
    meta = {
        "data": {"split": "standard", "complete": True, "profile": "stair"},
        "train": {"val_fraction": 0.3, "seed": 0},
    }
    calibration_episodes(meta, "held-out")
    calibration_episodes(meta, "val_log", probes=2)
    calibration_episodes({**meta, "data": {"split": "standard", "complete": True}}, "val_log")
    assert asked == [("standard", "stair"), ("val_log", "stair"), ("val_log", "stair"), ("val_log", "table1")]
