import numpy as np
import pytest
import torch

from percept.calibration import ensemble_with_variance, fit_ensemble_variance
from percept.checkpoint import load_checkpoint, save_checkpoint
from percept.ensemble import Ensemble, EnsembleConfig, fit_variance_factor
from percept.evaluation import predict
from percept.model import Estimator, EstimatorConfig
from percept.streaming import StreamingEstimator, batch_beliefs


def _member(seed: int, pool: int = 1, hidden: int = 16) -> Estimator:
    torch.manual_seed(seed)
    m = Estimator(EstimatorConfig(chunk=10, hidden=hidden, max_chunks=6, pool=pool))
    m.set_normalisation(torch.randn(6, 330) * 0.1, torch.rand(33) + 0.5)
    with torch.no_grad():  # spread the members' means so that their disagreement is visible
        m.mu_head.bias.fill_(0.3 * seed - 0.2)
    return m.eval()


@pytest.fixture
def ensemble() -> Ensemble:
    ens = Ensemble.of([_member(1), _member(2, pool=5, hidden=8)])
    ens.log_var_scale.fill_(np.log(0.8))
    return ens


def _obs(n=3, steps=60, seed=0):
    return np.random.default_rng(seed).normal(size=(n, steps, 33)).astype(np.float32)


def test_the_ensemble_is_the_moment_matched_mixture_of_its_members(ensemble):
    obs = _obs()
    mu, var, probs, _ = predict(ensemble, obs)
    parts = [predict(m, obs) for m in ensemble.members]
    mus = np.stack([p[0] for p in parts])
    want_mu = mus.mean(0)
    want_var = 0.8 * (np.stack([p[1] for p in parts]).mean(0) + ((mus - want_mu) ** 2).mean(0))
    np.testing.assert_allclose(mu, want_mu, rtol=1e-5)
    np.testing.assert_allclose(var, want_var, rtol=1e-4)
    np.testing.assert_allclose(probs, np.stack([p[2] for p in parts]).mean(0), rtol=1e-5)
    assert np.all(var > 0.8 * np.stack([p[1] for p in parts]).mean(0))  # disagreement widens the belief


def test_an_ensemble_of_one_is_its_member():
    m = _member(3)
    a, b = predict(Ensemble.of([m]), _obs()), predict(m, _obs())
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5)


def test_streaming_the_ensemble_equals_its_batch_forward_pass_and_is_causal(ensemble):
    obs = _obs(n=1)[0]
    stream = StreamingEstimator(ensemble)
    assert stream._numpy is not None and len(stream._numpy) == 2
    streamed, batch = stream.run(obs), batch_beliefs(ensemble, obs[None])[0]
    assert len(streamed) == len(batch) == 6
    for s, b in zip(streamed, batch, strict=True):
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)
        np.testing.assert_allclose(s.shape_probs, b.shape_probs, rtol=1e-5)
    later = obs.copy()
    later[35:] += 5.0
    changed = stream.run(later)
    assert [b.stiffness_mean for b in changed[:3]] == [b.stiffness_mean for b in streamed[:3]]
    assert changed[4].stiffness_mean != streamed[4].stiffness_mean


def test_the_torch_streaming_path_agrees_for_an_ensemble(ensemble):
    slow = StreamingEstimator(ensemble)
    slow._numpy = None
    slow.reset()
    obs = _obs(n=1, seed=4)[0]
    for a, b in zip(StreamingEstimator(ensemble).run(obs), slow.run(obs), strict=True):
        assert a.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert a.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)


def test_an_ensemble_checkpoint_round_trips_and_a_mismatch_is_refused(ensemble, tmp_path):
    save_checkpoint(tmp_path / "e", ensemble, {"note": "x"})
    loaded, meta = load_checkpoint(tmp_path / "e")
    assert isinstance(loaded, Ensemble) and meta["note"] == "x" and len(loaded.members) == 2
    for x, y in zip(predict(loaded, _obs())[:3], predict(ensemble, _obs())[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    other = Ensemble.of([_member(1), _member(2, pool=5, hidden=12)])
    torch.save(other.state_dict(), tmp_path / "e" / "weights.pt")
    with pytest.raises(ValueError, match="weights do not match config"):
        load_checkpoint(tmp_path / "e")


def test_members_that_disagree_on_the_chunk_step_are_refused():
    with pytest.raises(ValueError, match="disagree on chunk"):
        EnsembleConfig((EstimatorConfig(chunk=10), EstimatorConfig(chunk=50)))
    with pytest.raises(ValueError, match="variance head"):
        EnsembleConfig((EstimatorConfig(variance_head=False),))
    with pytest.raises(ValueError, match="optionally 'variance_knots'"):
        EnsembleConfig.from_dict({"ensemble": [], "extra": 1})
    for bad in ((5.0,), (0.0, 5.0, 5.0), (0.0, float("nan"))):
        with pytest.raises(ValueError, match="increasing stiffnesses"):
            EnsembleConfig((EstimatorConfig(),), bad)


def test_the_scale_makes_mean_z2_one_and_refuses_bad_input():
    rng = np.random.default_rng(0)
    k = rng.uniform(1, 200, 500)
    var = np.full(500, 4.0)
    mu = k + rng.normal(0, 3.0, 500)  # errors 1.5x wider than var claims
    log_s = fit_variance_factor(mu, var, k)
    assert np.mean((k - mu) ** 2 / (var * np.exp(log_s))) == pytest.approx(1.0)
    assert np.exp(log_s) == pytest.approx(2.25, rel=0.15)
    with pytest.raises(ValueError, match="var > 0"):
        fit_variance_factor(mu, -var, k)
    with pytest.raises(ValueError, match="matching 1-D"):
        fit_variance_factor(mu[:3], var, k)


@pytest.mark.parametrize("shared", [False, True])
def test_members_of_one_size_stream_as_one_stack_equal_to_the_batch_pass(shared):
    members = [_member(1, pool=5), _member(2, pool=5), _member(3, pool=5)]
    if shared:  # one normalisation, as members trained on one data set: one product for all
        for m in members[1:]:
            m.set_normalisation(members[0].obs_mean, members[0].obs_std)
    ens = Ensemble.of(members)
    ens.log_var_scale.fill_(np.log(1.3))
    obs = _obs(n=1, seed=4)[0]
    stream = StreamingEstimator(ens)
    assert stream._stack is not None  # one batched product per step instead of one per member
    assert stream._stack.shared == shared
    streamed, batch = stream.run(obs), batch_beliefs(ens, obs[None])[0]
    for s, b in zip(streamed, batch, strict=True):
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)
        np.testing.assert_allclose(s.shape_probs, b.shape_probs, rtol=1e-5)
    assert StreamingEstimator(Ensemble.of([_member(1), _member(2, hidden=8)]))._stack is None  # mixed sizes


def _with_knots(ens: Ensemble) -> tuple[Ensemble, np.ndarray, np.ndarray]:
    """``ens`` with a term by mean whose knots bracket its means, and those knots and values."""
    mu = predict(ens, _obs())[0]
    knots = np.linspace(mu.min() - 1.0, mu.max() + 1.0, 4)
    values = np.array([0.7, -0.4, 0.2, -0.9])
    fit = {"log_var_scale": np.log(0.8), "variance_knots": knots.tolist(), "log_var_at_knots": values.tolist()}
    return ensemble_with_variance(ens, fit), knots, values


def test_the_term_by_mean_scales_the_mixture_and_streams_and_round_trips(ensemble, tmp_path):
    knotted, knots, values = _with_knots(ensemble)
    obs = _obs()
    mu, var, probs, _ = predict(knotted, obs)
    mu0, var0, probs0, _ = predict(ensemble, obs)  # the same members, scale 0.8, no term
    np.testing.assert_allclose(mu, mu0, rtol=1e-6)
    np.testing.assert_allclose(var, var0 * np.exp(np.interp(mu0, knots, values)), rtol=1e-4)
    assert not np.allclose(var, var0, rtol=1e-2)  # the term is not 1 anywhere it matters
    for stream in (StreamingEstimator(knotted), StreamingEstimator(Ensemble.of(list(knotted.members), knots))):
        if stream.model is not knotted:  # an ensemble with knots at h = 0 streams as one without
            stream.model.log_var_scale.fill_(np.log(0.8))
            stream = StreamingEstimator(stream.model)
            want = batch_beliefs(ensemble, obs[:1])[0]
        else:
            want = batch_beliefs(knotted, obs[:1])[0]
        for s, b in zip(stream.run(obs[0]), want, strict=True):
            assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)
    save_checkpoint(tmp_path / "k", knotted, {})
    loaded, _ = load_checkpoint(tmp_path / "k")
    assert loaded.config.variance_knots == tuple(knots)
    np.testing.assert_array_equal(predict(loaded, obs)[1], var)


def test_fitting_the_term_by_mean_recovers_an_error_that_follows_the_stiffness():
    rng = np.random.default_rng(1)
    k = rng.uniform(1, 200, 4000)
    var = np.full(k.shape, 16.0)
    knots = (0.0, 20.0, 40.0, 100.0, 200.0)
    true_sd = np.exp(np.interp(k, knots, np.log([2.0, 2.0, 3.0, 6.0, 6.0])))  # soft read better than the sd 4 says
    mu = k + rng.normal(0.0, true_sd)
    scalar = fit_ensemble_variance(mu, var, k, ())
    assert scalar["log_var_scale"] == pytest.approx(fit_variance_factor(mu, var, k)) and scalar["variance_knots"] == []
    fit = fit_ensemble_variance(mu, var, k, knots)
    scale = np.exp(fit["log_var_scale"] + np.interp([10.0, 150.0], fit["variance_knots"], fit["log_var_at_knots"]))
    np.testing.assert_allclose(np.sqrt(16.0 * scale), [2.0, 6.0], rtol=0.1)
    assert fit["nll_after"] < fit["nll_scalar"] - 0.1
    with pytest.raises(ValueError, match="var > 0"):
        fit_ensemble_variance(mu, -var, k)
