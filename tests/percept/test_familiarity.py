import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from percept.familiarity import (
    EpistemicMap,
    Familiarity,
    FamiliarityConfig,
    Prior,
    auroc,
    chunk_features,
    epistemic_belief,
    epistemic_belief_one,
    fit_epistemic_map,
)
from percept.size_variance import SizeVariance

PRIOR = Prior(100.0, 3000.0, (1 / 3, 1 / 3, 1 / 3))
CHUNK, STEPS = 10, 60


def _episodes(n, seed, bump=0.0, offset=0.0, noise=0.0):
    """Rest for 20 samples, then a ramp whose slope varies by episode and channel.

    Noise-free unless ``noise`` (white, on q and q_dot), as the simulated training data are.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS)[None, :, None]
    slope = rng.uniform(0.5, 1.5, (n, 1, 1)) * rng.uniform(0.5, 1.5, (n, 1, 22))
    obs = np.zeros((n, STEPS, 33), np.float32)
    obs[..., :22] = np.where(t >= 20, slope * (t - 20) * 0.01, 0.0) + rng.normal(0, 1, (n, STEPS, 22)) * noise
    obs[:, 30:, :22] += bump
    obs[..., :22] += offset
    obs[..., 22:] = t * 0.01
    return obs


@pytest.fixture(scope="module")
def fam():
    return Familiarity.fit(
        _episodes(60, 0),
        _episodes(30, 1),
        chunk=CHUNK,
        zero_rest=20,
        prior=PRIOR,
        config=FamiliarityConfig(neighbours=3, noise_rest=20),
    )


def test_familiar_episodes_score_about_one_and_shifted_ones_far_more(fam):
    familiar, shifted = fam.scores(_episodes(30, 2)), fam.scores(_episodes(30, 2, bump=0.3))
    assert familiar.shape == (30, STEPS // CHUNK)
    assert np.median(familiar[:, -1]) < 1.5
    np.testing.assert_array_equal(shifted[:, :3], familiar[:, :3])  # the bump starts at sample 30
    assert np.median(shifted[:, -1]) > 2.5 * np.median(familiar[:, -1])
    assert auroc(familiar[:, -1], shifted[:, -1]) == 1.0


def test_held_out_episodes_define_the_typical_distance(fam):
    held = fam.scores(_episodes(30, 1))
    from percept.familiarity import TYPICAL_FLOOR

    floor = TYPICAL_FLOOR * (np.arange(fam.n_chunks) + 1.0) * fam.scale.shape[1]
    above = fam.typical > floor  # where the held-out median, not the floor, sets it
    assert above.any() and np.all(np.median(held, axis=0) <= 1.0 + 1e-3)
    np.testing.assert_allclose(np.median(held, axis=0)[above], 1.0, rtol=1e-3)  # an even count: the middle pair


def test_white_sensor_noise_adds_nothing_to_the_score_on_average(fam):
    clean, noisy = fam.scores(_episodes(40, 2)), fam.scores(_episodes(40, 2, noise=0.01))
    shifted = fam.scores(_episodes(40, 3, bump=0.2, noise=0.01))
    assert abs(np.median(noisy[:, -1]) - np.median(clean[:, -1])) < 0.3
    assert auroc(noisy[:, -1], shifted[:, -1]) > 0.95
    from percept.familiarity import rest_noise_var

    est = rest_noise_var(_episodes(40, 2, noise=0.01), CHUNK, rest=20)
    np.testing.assert_allclose(est[:, -1].mean(), 1e-4, rtol=0.1)  # the variance at rest, read causally


def test_streaming_scores_equal_the_batch_scores_and_are_causal(fam):
    obs = _episodes(2, 4, bump=0.02)
    batch = fam.scores(obs)
    stream = fam.stream()
    for e in range(2):
        stream.reset()
        got = [s for y in obs[e] if (s := stream.push(y)) is not None]
        np.testing.assert_allclose(got, batch[e], rtol=1e-9)
    later = obs.copy()
    later[:, 35:] += 1.0
    np.testing.assert_array_equal(fam.scores(later)[:, :3], batch[:, :3])


@pytest.mark.parametrize("chunk", [1, 2, 3, 12])  # 1: no early push, no noise known at chunk 0
def test_streaming_equals_batch_for_any_chunk_length(chunk):
    # the stream takes a chunk's cross term one push early: a one- or two-sample chunk too
    cfg = FamiliarityConfig(neighbours=3, noise_rest=20)
    fam = Familiarity.fit(_episodes(40, 0), _episodes(20, 1), chunk=chunk, zero_rest=20, prior=PRIOR, config=cfg)
    obs = _episodes(2, 4, bump=0.02, noise=0.001)[:, : 4 * chunk + 24]
    batch = fam.scores(obs)
    stream = fam.stream()
    for e in range(2):
        stream.reset()
        got = [s for y in obs[e] if (s := stream.push(y)) is not None]
        np.testing.assert_allclose(got, batch[e], rtol=1e-9, atol=1e-6)  # sqrt of a rounding-level d2 at rest


def test_rest_zeroing_makes_a_sensor_offset_familiar_and_without_it_the_offset_is_flagged():
    train, held = _episodes(60, 0), _episodes(30, 1)
    offset = _episodes(30, 5, offset=0.03)
    cfg = FamiliarityConfig(neighbours=3, noise_rest=20)
    zeroing = Familiarity.fit(train, held, chunk=CHUNK, zero_rest=20, prior=PRIOR, config=cfg)
    plain = Familiarity.fit(train, held, chunk=CHUNK, zero_rest=0, prior=PRIOR, config=cfg)
    assert np.median(zeroing.scores(offset)[:, -1]) < 2.0
    assert np.median(plain.scores(offset)[:, -1]) > 5.0


def test_features_are_chunk_means_of_the_chosen_channels():
    obs = np.zeros((1, 20, 33))
    obs[0, :, 3] = np.arange(20)
    obs[0, :, 14] = 1.0
    np.testing.assert_allclose(chunk_features(obs, 10, 0, "q")[0, :, 3], [4.5, 14.5])
    assert chunk_features(obs, 10, 0, "q_dot").shape == (1, 2, 11)
    np.testing.assert_allclose(chunk_features(obs, 10, 0, "q_dot")[0, :, 3], [1.0, 1.0])
    assert chunk_features(obs, 10, 0, "sensors").shape == (1, 2, 22)
    with pytest.raises(ValueError, match="shorter than one chunk"):
        chunk_features(obs[:, :5], 10, 0, "q")


def test_the_map_turned_off_keeps_the_belief_and_a_far_input_returns_to_the_prior():
    mu, var, probs = np.array([10.0, 150.0]), np.array([4.0, 100.0]), np.array([[0.9, 0.05, 0.05]] * 2)
    same = epistemic_belief(mu, var, probs, np.array([50.0, 50.0]), PRIOR, EpistemicMap())
    for a, b in zip(same, (mu, var, probs), strict=True):
        np.testing.assert_array_equal(a, b)
    emap = EpistemicMap(a=4.0, s0=2.0, a_shape=4.0, s0_shape=2.0, keep_mean=False)
    m2, v2, p2 = epistemic_belief(mu, var, probs, np.array([1e6, 1e6]), PRIOR, emap)
    np.testing.assert_allclose(m2, PRIOR.k_mean, rtol=1e-6)
    np.testing.assert_allclose(v2, PRIOR.k_var, rtol=1e-4)
    np.testing.assert_allclose(p2, 1 / 3, rtol=1e-6)
    m1, v1, _ = epistemic_belief(mu, var, probs, np.array([2.0, 2.0]), PRIOR, emap)  # w = 1/2 at s0
    np.testing.assert_allclose(m1, (mu + PRIOR.k_mean) / 2)
    np.testing.assert_allclose(v1, (var + PRIOR.k_var) / 2 + (mu - PRIOR.k_mean) ** 2 / 4)


def test_the_kept_mean_form_widens_by_the_mixtures_squared_error_about_the_network_mean():
    mu, var, probs = np.array([10.0, 150.0]), np.array([4.0, 100.0]), np.array([[0.9, 0.05, 0.05]] * 2)
    emap = EpistemicMap(a=4.0, s0=2.0)
    assert emap.keep_mean
    m2, v2, _ = epistemic_belief(mu, var, probs, np.array([1e6, 1e6]), PRIOR, emap)
    np.testing.assert_array_equal(m2, mu)  # the estimate is the network's
    np.testing.assert_allclose(v2, PRIOR.k_var + (mu - PRIOR.k_mean) ** 2, rtol=1e-4)  # E[(k - mu)^2], k ~ prior
    m1, v1, _ = epistemic_belief(mu, var, probs, np.array([2.0, 2.0]), PRIOR, emap)
    np.testing.assert_allclose(v1, (var + PRIOR.k_var + (mu - PRIOR.k_mean) ** 2) / 2)
    # far readings are wider than central ones: sigma keeps ranking the distance from the prior
    assert v2[0] > v2[1]  # 10 N/m lies farther from the prior mean (100) than 150 does


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-50, 300),
    st.floats(1e-3, 1e4),
    st.floats(0.0, 1e3),
    st.floats(0.1, 8.0),
    st.floats(0.1, 10.0),
)
def test_the_mixture_lies_between_the_belief_and_the_prior_and_is_at_least_as_wide_as_the_narrower(
    mu, var, shift, a, s0
):
    args = (np.array([mu]), np.array([var]), np.array([[0.2, 0.3, 0.5]]), np.array([shift]), PRIOR)
    m2, v2, p2 = epistemic_belief(*args, EpistemicMap(a, s0, a, s0, keep_mean=False))
    lo, hi = sorted((mu, PRIOR.k_mean))
    assert lo - 1e-9 <= m2[0] <= hi + 1e-9
    assert v2[0] >= min(var, PRIOR.k_var) * (1 - 1e-12)
    m3, v3, _ = epistemic_belief(*args, EpistemicMap(a, s0, a, s0))
    assert m3[0] == mu and v3[0] >= min(var, PRIOR.k_var) * (1 - 1e-12)
    assert p2.sum() == pytest.approx(1.0)
    w = EpistemicMap.weight(np.array([shift]), a, s0)[0]
    assert 0.0 <= w <= 1.0


def _errors_growing_with_the_score(n=400, seed=0):
    rng = np.random.default_rng(seed)
    shift = np.exp(rng.uniform(-0.5, 3.0, n))
    k = rng.uniform(1, 197, n)
    var = np.full(n, 25.0)
    far = shift > 5.0
    mu = k + rng.normal(0, 5.0, n) + far * rng.normal(0, 60.0, n)  # unfamiliar inputs: large errors
    probs = np.tile([0.98, 0.01, 0.01], (n, 1))
    shape = np.where(far & (rng.uniform(size=n) < 0.6), 1, 0)  # and wrong shapes
    return mu, var, probs, k, shape, shift


def test_the_fitted_map_widens_unfamiliar_beliefs_and_lowers_their_nll():
    mu, var, probs, k, shape, shift = _errors_growing_with_the_score()
    emap, info = fit_epistemic_map(mu, var, probs, k, shape, shift, PRIOR)
    assert emap.a > 0 and 2.0 < emap.s0 < 15.0
    assert info["stiffness"]["nll_fitted"] < info["stiffness"]["nll_off"] - 1.0
    assert emap.a_shape > 0 and info["shape"]["nll_fitted"] < info["shape"]["nll_off"]
    m2, v2, _ = epistemic_belief(mu, var, probs, shift, PRIOR, emap)
    z2 = (k - m2) ** 2 / v2
    assert z2[shift > 5].mean() < 3.0 and v2[shift < 1].mean() < 40.0  # familiar ones stay sharp


def test_a_score_unrelated_to_the_errors_leaves_the_map_off():
    mu, var, probs, k, shape, shift = _errors_growing_with_the_score()
    rng = np.random.default_rng(1)
    calm = k + rng.normal(0, 5.0, len(k))
    emap, info = fit_epistemic_map(calm, var, probs, k, np.zeros(len(k), int), shift, PRIOR)
    assert emap.a == 0.0 and emap.a_shape == 0.0
    assert info["stiffness"]["nll_fitted"] == info["stiffness"]["nll_off"]


def test_save_and_load_round_trip_and_refusals(fam, tmp_path):
    emap = EpistemicMap(2.0, 3.0, 1.0, 4.0)
    fitted = fam.with_epistemic(emap, {"note": "x"})
    path = fitted.save(tmp_path)
    again = Familiarity.load(tmp_path)
    obs = _episodes(3, 9)
    np.testing.assert_allclose(again.scores(obs), fitted.scores(obs), rtol=1e-6)
    assert again.epistemic == emap and again.fitted["note"] == "x" and again.prior == PRIOR
    first = path.read_bytes()
    fitted.save(tmp_path)
    assert path.read_bytes() == first  # the same bytes on a rerun
    assert Familiarity.load(tmp_path / "nowhere") is None
    with pytest.raises(ValueError, match="zero_rest 20; the model has chunk 10, zero_rest 0"):
        again.check_model(10, 0, tmp_path)
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a familiarity file"):
        Familiarity.load(tmp_path)


def test_auroc_is_the_probability_a_shifted_episode_scores_higher():
    assert auroc([1, 2, 3], [4, 5]) == 1.0
    assert auroc([4, 5], [1, 2, 3]) == 0.0
    assert auroc([1, 1], [1, 1]) == 0.5
    with pytest.raises(ValueError, match="both kinds"):
        auroc([], [1.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"features": "torque"}, "unknown familiarity features 'torque'"),
        ({"neighbours": 0}, "neighbours=0"),
        ({"std_floor": 0.0}, "std_floor=0.0"),
        ({"std_floor": math.nan}, "std_floor=nan"),
        ({"max_reference": 1}, "max_reference=1"),
    ],
)
def test_bad_configs_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FamiliarityConfig(**kwargs)


def test_bad_maps_and_fit_inputs_are_refused():
    with pytest.raises(ValueError, match="EpistemicMap.s0=0"):
        EpistemicMap(a=1.0, s0=0.0)
    with pytest.raises(ValueError, match="EpistemicMap.a=-1"):
        EpistemicMap(a=-1.0)
    mu, var, probs, k, shape, shift = _errors_growing_with_the_score(8)
    with pytest.raises(ValueError, match="shift scores >= 0"):
        fit_epistemic_map(mu, var, probs, k, shape, -shift, PRIOR)
    with pytest.raises(ValueError, match="non-finite"):
        fit_epistemic_map(mu * np.nan, var, probs, k, shape, shift, PRIOR)


def test_an_ensemble_whose_members_hold_out_different_episodes_is_refused(tmp_path):
    import torch

    from percept.checkpoint import save_checkpoint
    from percept.ensemble import Ensemble
    from percept.epistemic import fit_familiarity
    from percept.model import Estimator, EstimatorConfig

    torch.manual_seed(0)
    ens = Ensemble.of([Estimator(EstimatorConfig(hidden=8)).eval(), Estimator(EstimatorConfig(hidden=8)).eval()])
    train = {"seed": 0, "split_seed": None, "val_fraction": 0.3}
    meta = {
        "data": {"split": "standard", "episodes": 10, "complete": False},
        "train": train,
        "prior": {"k_mean": 99.0, "k_var": 3000.0, "shape_probs": [1 / 3] * 3},
        "members": [{"train": train}, {"train": train | {"seed": 1}}],  # seeds 0 and 1, no shared split seed
    }
    save_checkpoint(tmp_path / "ens", ens, meta)
    with pytest.raises(ValueError, match=r"hold out different episodes \(split seeds \[0, 1\]\)"):
        fit_familiarity(tmp_path / "ens", ["val"], data_dir=tmp_path / "nodata")


def test_below_the_hinge_the_network_belief_is_kept_exactly():
    mu, var, probs = np.array([5.0, 5.0]), np.array([1.0, 1.0]), np.array([[0.8, 0.1, 0.1]] * 2)
    emap = EpistemicMap(a=2.0, s0=1.0, a_shape=2.0, s0_shape=1.0, s_min=1.5)
    m2, v2, p2 = epistemic_belief(mu, var, probs, np.array([1.4, 3.0]), PRIOR, emap)
    assert (m2[0], v2[0], tuple(p2[0])) == (5.0, 1.0, (0.8, 0.1, 0.1))  # at or below s_min: untouched
    assert v2[1] > 100.0 and p2[1, 0] < 0.8
    mu, var, probs, k, shape, shift = _errors_growing_with_the_score()
    fitted, _ = fit_epistemic_map(mu, var, probs, k, shape, shift, PRIOR, s_min=2.0)
    assert fitted.s_min == 2.0 and fitted.a > 0
    _, v3, _ = epistemic_belief(mu, var, probs, shift, PRIOR, fitted)
    np.testing.assert_array_equal(v3[shift <= 2.0], var[shift <= 2.0])


@settings(max_examples=80, deadline=None)
@given(
    mu=st.floats(-50, 400),
    var=st.floats(1e-3, 1e4),
    shift=st.floats(0, 50),
    a=st.floats(0, 5),
    s0=st.floats(0.05, 100),
    s_min=st.floats(0, 3),
    keep_mean=st.booleans(),
    read=st.one_of(st.none(), st.floats(0.5, 1.5)),
)
def test_the_one_belief_path_gives_the_arrays_numbers(mu, var, shift, a, s0, s_min, keep_mean, read):
    rng = np.random.default_rng(0)
    ref = (rng.uniform(0, 200, 30), rng.uniform(0.7, 1.3, 30), rng.uniform(0, 900, 30), 5)
    sv, floor = SizeVariance(*ref), SizeVariance(*ref, form="floor")
    emap = EpistemicMap(a, s0, a / 2, s0 * 2, keep_mean=keep_mean, s_min=s_min)
    probs = (0.2, 0.3, 0.5)
    for size_variance in (None, *((sv, floor) if keep_mean else ())):
        r = None if read is None else np.array([read])
        want = epistemic_belief(
            np.array([mu]), np.array([var]), np.array([probs]), np.array([shift]), PRIOR, emap, r, size_variance
        )
        got = epistemic_belief_one(mu, var, probs, shift, PRIOR, emap, read, size_variance)
        assert got[0] == pytest.approx(want[0][0], rel=1e-12, abs=1e-12)
        assert got[1] == pytest.approx(want[1][0], rel=1e-12)
        np.testing.assert_allclose(got[2], want[2][0], rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    neighbours=st.integers(1, 6),
    extra=st.integers(0, 40),
    bump=st.floats(0.0, 0.5),
    noise=st.floats(0.0, 0.05),
)
def test_streamed_scores_are_the_batch_scores_for_any_neighbours_candidates_and_input(
    seed, neighbours, extra, bump, noise
):
    # the running offset, the early cross term and the candidates' bound leave the nearest mean as batch's
    cfg = FamiliarityConfig(neighbours=neighbours, noise_rest=20)
    fam = Familiarity.fit(_episodes(30, 0), _episodes(10, 1), chunk=CHUNK, zero_rest=20, prior=PRIOR, config=cfg)
    obs = _episodes(2, seed, bump=bump, noise=noise)
    stream = fam.stream(candidates=neighbours + extra)
    for e in range(2):
        stream.reset()
        got = [s for y in obs[e] if (s := stream.push(y)) is not None]
        np.testing.assert_allclose(got, fam.scores(obs[e : e + 1])[0], rtol=1e-9, atol=1e-6)


def test_a_stream_fed_from_one_refilled_float64_buffer_scores_as_batch(fam):
    obs = _episodes(1, 12, noise=0.003).astype(np.float64)
    stream, buffer, got = fam.stream(), np.empty(33), []
    for y in obs[0]:
        buffer[:] = y  # a driver that reuses its sample buffer
        if (s := stream.push(buffer)) is not None:
            got.append(s)
    np.testing.assert_allclose(got, fam.scores(obs)[0], rtol=1e-9, atol=1e-6)


def test_the_stream_takes_both_paths_to_the_nearest_and_refuses_too_few_candidates(fam):
    obs = np.concatenate([_episodes(4, 9, noise=0.002), _episodes(4, 10, bump=0.2, noise=0.03)])
    batch = fam.scores(obs)
    stream = fam.stream(candidates=4)
    for e in range(len(obs)):
        stream.reset()
        got = [s for y in obs[e] if (s := stream.push(y)) is not None]
        np.testing.assert_allclose(got, batch[e], rtol=1e-9, atol=1e-6)
    assert stream.exact_by_candidates > 0 and stream.exact_by_all > 0  # summed over the last episode
    assert fam.stream(candidates=len(fam.reference) + 10).candidates == len(fam.reference)
    with pytest.raises(ValueError, match="candidates=2 must be an integer >= neighbours=3"):
        fam.stream(candidates=2)
