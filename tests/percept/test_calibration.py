import numpy as np
import pytest
import torch

from percept.calibration import apply_variance_scale, fit_variance_scale
from percept.evaluation import predict
from percept.model import Estimator, EstimatorConfig
from percept.streaming import StreamingEstimator


def test_per_chunk_scale_makes_mean_z2_one_on_the_fitting_set_and_streams():
    torch.manual_seed(0)
    model = Estimator(EstimatorConfig(chunk=10, hidden=8, max_chunks=5)).eval()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(40, 50, 33)).astype(np.float32)
    k = rng.uniform(1, 197, 40)
    fit = fit_variance_scale(model, obs, k)
    apply_variance_scale(model, fit["scale"])
    mu, var, _, _ = predict(model, obs)
    np.testing.assert_allclose(((k[:, None] - mu) ** 2 / var).mean(0), 1.0, rtol=1e-4)
    beliefs = StreamingEstimator(model).run(obs[3])
    assert [b.stiffness_var for b in beliefs] == pytest.approx(list(var[3]), rel=1e-4)
    # Fitting again on a calibrated model fits the same scales (it starts from the raw variance).
    assert fit_variance_scale(model, obs, k)["scale"] == pytest.approx(fit["scale"], rel=1e-6)


def test_bad_scales_are_refused():
    model = Estimator(EstimatorConfig(chunk=10, hidden=8, max_chunks=5))
    with pytest.raises(ValueError, match="finite values > 0"):
        apply_variance_scale(model, [1.0, 1.0, 0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"\(5,\)"):
        apply_variance_scale(model, [1.0])
