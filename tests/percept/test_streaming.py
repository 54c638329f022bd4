import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from percept.checkpoint import load_checkpoint, save_checkpoint
from percept.ensemble import Ensemble, mixture
from percept.model import Estimator, EstimatorConfig
from percept.streaming import StreamingEstimator, _interp_one, _mixture_moments, batch_beliefs, shape_entropy


@pytest.fixture(params=[1, 5], ids=["paper-input", "pooled-input"])
def model(request):
    torch.manual_seed(0)
    m = Estimator(EstimatorConfig(chunk=10, hidden=16, max_chunks=6, pool=request.param))
    m.set_normalisation(torch.randn(6, 330) * 0.1, torch.full((33,), 0.5))
    return m.eval()


def _episode(seed=0, steps=60):
    return np.random.default_rng(seed).normal(size=(steps, 33)).astype(np.float32)


def test_streaming_equals_the_batch_forward_pass(model):
    obs = _episode()
    stream = StreamingEstimator(model).run(obs)
    batch = batch_beliefs(model, obs[None])[0]
    assert len(stream) == len(batch) == 6
    for s, b in zip(stream, batch, strict=True):
        assert s.chunk == b.chunk and s.time == pytest.approx(b.time)
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-5)
        np.testing.assert_allclose(s.shape_probs, b.shape_probs, rtol=1e-5)
    assert [b.time for b in stream] == pytest.approx([0.01, 0.02, 0.03, 0.04, 0.05, 0.06])


def test_streaming_is_causal(model):
    obs = _episode()
    later = obs.copy()
    later[35:] += 5.0
    a, b = StreamingEstimator(model).run(obs), StreamingEstimator(model).run(later)
    assert a[:3] == b[:3]
    assert a[3] != b[3]


def test_push_emits_only_when_a_chunk_completes(model):
    est = StreamingEstimator(model)
    out = [est.push(y) for y in _episode(steps=25)]
    assert [i for i, b in enumerate(out) if b is not None] == [9, 19]


def test_bad_observations_are_refused(model):
    est = StreamingEstimator(model)
    with pytest.raises(ValueError, match=r"\(T, 33\)"):
        est.push(np.zeros(30))
    bad = _episode()
    bad[12, 4] = np.nan
    with pytest.raises(ValueError, match="step 12, channel 4"):
        est.run(bad)
    est.reset()
    with pytest.raises(ValueError, match=r"channel 30 is inf"):
        est.push(np.where(np.arange(33) == 30, np.inf, 0.0))
    large = np.full(33, 3e38, np.float32)  # finite, though its float32 sum overflows: taken, not refused
    with np.errstate(over="ignore", invalid="ignore"):  # the network's own products overflow on it
        assert est.push(large) is None and est._steps == 1
    with pytest.raises(ValueError, match="variance head"):
        StreamingEstimator(Estimator(EstimatorConfig(chunk=10, hidden=16, max_chunks=6, variance_head=False)))
    with pytest.raises(ValueError, match="past the 6 chunks"):
        est.run(_episode(steps=70))


def test_entropy_is_eq12_in_base_c():
    assert shape_entropy(np.full(3, 1 / 3)) == pytest.approx(1.0)
    assert shape_entropy(np.array([1.0, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-12)
    p = np.array([0.5, 0.3, 0.2])
    assert shape_entropy(p) == pytest.approx(-(p * np.log(p) / np.log(3)).sum())


def test_checkpoint_round_trip_and_mismatch_is_refused(model, tmp_path):
    save_checkpoint(tmp_path / "m", model, {"prior": {"k_mean": 99.0}})
    loaded, meta = load_checkpoint(tmp_path / "m")
    assert meta["prior"]["k_mean"] == 99.0
    obs = _episode()
    assert batch_beliefs(loaded, obs[None]) == batch_beliefs(model, obs[None])
    doc = json.loads((tmp_path / "m" / "config.json").read_text())
    doc["model"]["hidden"] = 32
    (tmp_path / "m" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="weights do not match config"):
        load_checkpoint(tmp_path / "m")
    with pytest.raises(FileNotFoundError, match="not a grasp-belief checkpoint"):
        load_checkpoint(tmp_path / "nothing")


@pytest.mark.parametrize(
    ("normalisation", "pool", "space"),
    [("time", 1, "linear"), ("channel", 1, "linear"), ("time", 2, "linear"), ("time", 2, "log")],
)
def test_numpy_and_torch_streaming_paths_agree(normalisation, pool, space):
    torch.manual_seed(2)
    cfg = EstimatorConfig(
        chunk=10, hidden=16, max_chunks=6, normalisation=normalisation, pool=pool, stiffness_space=space
    )
    m = Estimator(cfg).eval()
    mean = torch.randn(6, 330) if normalisation == "time" else torch.randn(33)
    m.set_normalisation(mean * 0.1, torch.rand(33) + 0.5)
    fast = StreamingEstimator(m)
    slow = StreamingEstimator(m)
    slow._numpy = None
    slow.reset()
    assert fast._numpy is not None
    obs = _episode(seed=5)
    for a, b in zip(fast.run(obs), slow.run(obs), strict=True):
        assert a.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert a.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)
        np.testing.assert_allclose(a.shape_probs, b.shape_probs, rtol=1e-5)


def test_accumulated_input_product_equals_the_one_shot_step(model):
    # the streaming path (W_ih x built sample by sample) and the one-shot step agree
    from percept.streaming import _NumpyStep

    step = _NumpyStep(model)
    x = _episode(steps=model.config.chunk)
    h = np.random.default_rng(1).normal(size=model.config.hidden).astype(np.float32) * 0.1
    c = np.random.default_rng(2).normal(size=model.config.hidden).astype(np.float32) * 0.1
    acc, group = np.zeros(4 * model.config.hidden, np.float32), np.zeros(model.config.obs_dim, np.float32)
    step.start(acc, h)  # the recurrent term first, at the chunk's first sample
    for slot, y in enumerate(x):
        step.accumulate(acc, group, y, slot, 2)
    streamed, whole = step.finish(acc, h, c, 2), step(x.reshape(-1), h, c, 2)
    for a, b in zip(streamed, whole, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_streaming_a_zeroing_model_equals_the_batch_pass_and_stays_causal():
    torch.manual_seed(0)
    m = Estimator(EstimatorConfig(chunk=10, hidden=16, max_chunks=6, pool=5, zero_rest=15))
    m.set_normalisation(torch.randn(6, 330) * 0.1, torch.full((33,), 0.5))
    obs = _episode()
    obs[:, :22] += 0.3  # a sensor offset
    stream, batch = StreamingEstimator(m.eval()).run(obs), batch_beliefs(m, obs[None])[0]
    for s, b in zip(stream, batch, strict=True):
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-5)
        np.testing.assert_allclose(s.shape_probs, b.shape_probs, rtol=1e-5)
    later = obs.copy()
    later[12:] += 1.0  # inside the rest window: moves the zeroing from sample 12 on, not before
    again = StreamingEstimator(m).run(later)
    assert again[0] == stream[0] and again[1] != stream[1]


def test_streaming_with_a_familiarity_equals_the_batch_pass_and_carries_the_shift_score(model):
    from percept.familiarity import EpistemicMap, Familiarity, FamiliarityConfig, Prior

    rng = np.random.default_rng(3)
    train = rng.normal(size=(30, 60, 33)).astype(np.float32) * 0.1
    fam = Familiarity.fit(
        train[:20], train[20:], chunk=10, zero_rest=0, prior=Prior(100.0, 3000.0, (1 / 3, 1 / 3, 1 / 3)),
        config=FamiliarityConfig(neighbours=3, noise_rest=0),  # these episodes never rest
    ).with_epistemic(EpistemicMap(3.0, 2.0, 3.0, 2.0))  # fmt: skip
    far = _episode() * 3.0  # ten times the training spread: unfamiliar
    stream = StreamingEstimator(model, familiarity=fam).run(far)
    batch = batch_beliefs(model, far[None], familiarity=fam)[0]
    plain = batch_beliefs(model, far[None])[0]
    np.testing.assert_allclose([b.shift for b in stream], fam.scores(far[None])[0], rtol=1e-9)
    for s, b, p in zip(stream, batch, plain, strict=True):
        assert s.shift == pytest.approx(b.shift) and s.shift > 2.0
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-5)
        assert s.stiffness_var > p.stiffness_var  # the epistemic term widens an unfamiliar belief
        assert s.entropy > p.entropy
    assert all(b.shift is None for b in plain)
    with pytest.raises(ValueError, match="familiarity built for chunk 10, zero_rest 0"):
        StreamingEstimator(Estimator(EstimatorConfig(chunk=10, hidden=16, max_chunks=6, zero_rest=5)), familiarity=fam)


@settings(max_examples=80, deadline=None)
@given(x=st.floats(-50, 300), seed=st.integers(0, 99), on_knot=st.booleans())
def test_one_float_interpolation_is_np_interp(x, seed, on_knot):
    rng = np.random.default_rng(seed)
    knots = np.array([0.0, 5.0, 10.0, 40.0, 200.0])
    values = rng.normal(size=len(knots))
    x = float(knots[seed % len(knots)]) if on_knot else x
    want = float(np.interp(x, knots, values))
    assert _interp_one(x, knots.tolist(), values.tolist()) == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_the_streamed_mixture_is_the_ensembles():
    rng = np.random.default_rng(3)
    mu, log_var, logits = rng.normal(50, 20, 3), rng.normal(3, 1, 3), rng.normal(0, 2, (3, 3))
    m, var, p = _mixture_moments(mu.tolist(), log_var.tolist(), logits.tolist())
    want = mixture(*(torch.from_numpy(a) for a in (mu, log_var, logits)), 0.25)
    assert m == pytest.approx(float(want[0])) and math.log(var) + 0.25 == pytest.approx(float(want[1]))
    np.testing.assert_allclose(p, np.exp(want[2].numpy()), rtol=1e-10)
    assert sum(p) == pytest.approx(1.0, abs=1e-12)


def test_stacked_members_with_their_own_calibrations_stream_as_the_batch_pass():
    members = []
    for seed in (1, 2, 3):
        torch.manual_seed(seed)
        cfg = EstimatorConfig(
            chunk=10, hidden=8, max_chunks=6, variance_knots=(0.0, 50.0, 200.0), mean_knots=(0.0, 200.0)
        )
        m = Estimator(cfg)
        m.set_normalisation(torch.randn(6, 330) * 0.1, torch.full((33,), 0.5))
        with torch.no_grad():  # each member its own calibration
            m.log_var_at_knots.copy_(torch.randn(3))
            m.mean_shift_at_knots.copy_(torch.randn(2) * 3)
            m.log_var_offset.copy_(torch.randn(6) * 0.3)
        members.append(m.eval())
    ens = Ensemble.of(members)
    stream = StreamingEstimator(ens)
    assert stream._stack is not None and stream._stack._heads is not None
    obs = _episode(seed=5)
    for s, b in zip(stream.run(obs), batch_beliefs(ens, obs[None])[0], strict=True):
        assert s.stiffness_mean == pytest.approx(b.stiffness_mean, rel=1e-5)
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-4)
        assert s.entropy == pytest.approx(b.entropy, rel=1e-5)


def test_a_shipped_model_loads_by_name_with_its_familiarity_and_an_unknown_name_is_refused(tmp_path):
    from percept.shipped import UnknownModelError, shipped_model

    by_name = StreamingEstimator.load("world")
    assert by_name.familiarity is not None and by_name.familiarity.size is not None
    by_folder = StreamingEstimator.load(shipped_model("standard"))
    obs = np.random.default_rng(0).normal(size=(100, 33)).astype(np.float32) * 0.01
    assert len(by_folder.run(obs)) == 2 and by_folder.run(obs)[-1].shift is not None
    with pytest.raises(UnknownModelError, match="'no-such-model' is neither"):
        StreamingEstimator.load("no-such-model")
