import math

import numpy as np
import pytest
import torch

from percept.model import Estimator, EstimatorConfig


def _tiny(**kw):
    return EstimatorConfig(**({"chunk": 5, "hidden": 8, "max_chunks": 7} | kw))


def test_forward_shapes_and_eq11_scaling():
    torch.manual_seed(0)
    model = Estimator(_tiny()).eval()
    mu, log_var, logits, _ = model(torch.randn(2, 7, 5 * 33))
    assert mu.shape == (2, 7) and log_var.shape == (2, 7) and logits.shape == (2, 7, 3)
    with torch.no_grad():
        model.mu_head.weight.zero_()
        model.mu_head.bias.fill_(0.0)
    mu, *_ = model(torch.randn(1, 3, 5 * 33))
    torch.testing.assert_close(mu, torch.full((1, 3), 100.0))
    with pytest.raises(ValueError, match="past the 7 chunks"):
        model(torch.randn(1, 8, 5 * 33))  # mu_tilde = 0 -> 200 (0 + 1) / 2


def test_state_carries_across_calls_like_one_long_sequence():
    torch.manual_seed(1)
    model = Estimator(_tiny()).eval()
    x = torch.randn(1, 6, 5 * 33)
    full = model(x)
    model.set_normalisation(torch.randn(7, 165), torch.rand(33) + 0.5)
    full = model(x)
    first = model(x[:, :2])
    rest = model(x[:, 2:], first[3], start=2)
    torch.testing.assert_close(torch.cat([first[0], rest[0]], 1), full[0])
    torch.testing.assert_close(torch.cat([first[2], rest[2]], 1), full[2])


def test_channel_normalisation_is_applied_per_channel():
    model = Estimator(_tiny(normalisation="channel"))
    model.set_normalisation(torch.arange(33.0), torch.full((33,), 2.0))
    x = torch.arange(33.0).repeat(5)[None, None]
    assert torch.all(model.normalise(x) == 0.0)
    assert torch.all(model.normalise(x + 2.0) == 1.0)
    with pytest.raises(ValueError, match=r"shapes \(33,\) and \(33,\)"):
        model.set_normalisation(torch.zeros(30), torch.ones(30))


def test_time_normalisation_subtracts_the_mean_trajectory_at_the_right_chunk():
    model = Estimator(_tiny())
    mean = torch.randn(7, 165)
    model.set_normalisation(mean, torch.full((33,), 0.5))
    assert torch.allclose(model.normalise(mean[None]), torch.zeros(1, 7, 165))
    assert torch.allclose(model.normalise(mean[None, 3:5] + 1.0, start=3), torch.full((1, 2, 165), 2.0))
    with pytest.raises(ValueError, match=r"\(7, 165\)"):
        model.set_normalisation(torch.zeros(33), torch.ones(33))
    with pytest.raises(ValueError, match="unknown normalisation"):
        EstimatorConfig(normalisation="batch")


def test_baseline_has_no_variance_head():
    mu, log_var, logits, _ = Estimator(EstimatorConfig(chunk=5, hidden=8, variance_head=False))(torch.randn(1, 2, 165))
    assert log_var is None and mu.shape == (1, 2)


def test_bad_input_and_config_are_refused():
    with pytest.raises(ValueError, match=r"\(batch, chunks, 165\)"):
        Estimator(_tiny())(torch.randn(1, 2, 160))
    with pytest.raises(ValueError, match="hidden"):
        EstimatorConfig(hidden=0)
    with pytest.raises(ValueError, match="dropout"):
        EstimatorConfig(dropout=1.0)
    with pytest.raises(ValueError, match="unknown EstimatorConfig keys"):
        EstimatorConfig.from_dict({"hiden": 3})


def test_pooled_input_averages_samples_and_equals_its_expanded_weight():
    m = Estimator(_tiny(pool=5)).eval()
    assert m.lstm.input_size == 33  # a chunk of 5 samples enters as their mean
    x = torch.randn(3, 2, 165)
    pooled = m.pooled(x)
    assert torch.allclose(pooled, x.reshape(3, 2, 5, 33).mean(2))
    w = m.input_weight()
    assert w.shape == (4 * 8, 165)
    assert torch.allclose(x @ w.T, pooled @ m.lstm.weight_ih_l0.T, atol=1e-6)
    with pytest.raises(ValueError, match="pool=3 must divide the chunk length 5"):
        _tiny(pool=3)


def test_a_log_space_head_returns_the_moments_of_its_lognormal():
    from percept.model import log_space_moments, stiffness_moments

    cfg = EstimatorConfig(chunk=10, hidden=8, max_chunks=4, stiffness_space="log")
    mu_tilde = torch.tensor([-1.0, 0.0, 1.0])
    raw = torch.log(torch.tensor([0.01, 0.25, 1.0]))
    mu, log_var = stiffness_moments(mu_tilde, raw, cfg, torch)
    # mu_tilde = -1, 0, 1 put the median of k at 1, sqrt(200) and 200 N/m (eq. 11 in log k)
    median = torch.exp(torch.log(mu) - 0.5 * torch.log1p(torch.exp(log_var) / mu**2))
    torch.testing.assert_close(median, torch.tensor([1.0, 200**0.5, 200.0]))
    m, s2 = log_space_moments(mu, log_var, torch)
    torch.testing.assert_close(s2, torch.exp(raw))
    torch.testing.assert_close(m, math.log(200.0) * (mu_tilde + 1) / 2)
    # the same numbers from NumPy (the streaming step)
    mu_np, lv_np = stiffness_moments(mu_tilde.numpy(), raw.numpy(), cfg, np)
    np.testing.assert_allclose(mu_np, mu.numpy(), rtol=1e-6)
    np.testing.assert_allclose(lv_np, log_var.numpy(), rtol=1e-5)
    with pytest.raises(ValueError, match="unknown stiffness_space 'cubic'"):
        EstimatorConfig(stiffness_space="cubic")
    with pytest.raises(ValueError, match="needs the variance head"):
        EstimatorConfig(stiffness_space="log", variance_head=False)


# --- causal sensor zeroing at rest ---


def test_zeroing_at_rest_removes_a_constant_offset_exactly_after_the_rest_window():
    from percept.model import SENSED_DIM, zero_at_rest

    rng = np.random.default_rng(0)
    clean = torch.from_numpy(rng.normal(size=(2, 30, 33)).astype(np.float32))
    clean[:, :8, :SENSED_DIM] = 0.25  # the hand at rest for the first 8 samples
    offset = torch.from_numpy(rng.normal(size=(2, 1, 33)).astype(np.float32))
    offset[..., SENSED_DIM:] = 0.0  # commands carry no sensor error
    a, b = zero_at_rest(clean, 8), zero_at_rest(clean + offset, 8)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=0)  # the offset is gone at every sample
    torch.testing.assert_close(a[..., SENSED_DIM:], clean[..., SENSED_DIM:])  # commands untouched
    assert torch.all(a[:, :8, :SENSED_DIM].abs() < 1e-6)  # the rest itself reads as zero
    assert zero_at_rest(clean, 0) is clean


def test_zeroing_at_rest_is_causal():
    from percept.model import zero_at_rest

    x = torch.randn(1, 40, 33)
    later = x.clone()
    later[:, 17:] += 3.0
    a, b = zero_at_rest(x, 25), zero_at_rest(later, 25)
    torch.testing.assert_close(a[:, :17], b[:, :17])
    assert not torch.allclose(a[:, 17:], b[:, 17:])


def test_a_zeroing_model_refuses_a_later_chunk_without_its_rest_and_ignores_an_offset():
    torch.manual_seed(0)
    m = Estimator(EstimatorConfig(chunk=10, hidden=16, max_chunks=4, zero_rest=10)).eval()
    x = torch.randn(2, 4, 330)
    x[:, 0, :] = x[:, 0, :1].repeat(1, 330)  # constant first chunk: the hand at rest
    shifted = x.clone().reshape(2, 40, 33)
    shifted[..., :22] += 0.7
    with torch.no_grad():
        a, b = m(x), m(shifted.reshape(2, 4, 330))
        torch.testing.assert_close(a[0], b[0], atol=1e-4, rtol=1e-4)
        with pytest.raises(ValueError, match="from chunk 0"):
            m(x[:, 1:], start=1)
    with pytest.raises(ValueError, match="zero_rest=-1"):
        EstimatorConfig(zero_rest=-1)
