import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from percept.familiarity import Familiarity, FamiliarityConfig, Prior, chunk_features, noise_keep, rest_noise_var
from percept.size_reading import SizeReading, chunk_noise_cov

PRIOR = Prior(100.0, 3000.0, (1 / 3, 1 / 3, 1 / 3))
CHUNK, STEPS, REST = 10, 80, 20


def _grasps(n, seed, scale_range=(0.85, 1.15), noise=0.0, offset=0.0):
    """Rest, then fingers that close freely until they touch and then slow by the stiffness.

    A smaller object is touched later (the free closing lasts longer), a stiffer one slows the
    fingers more: at the end a small stiff object and a big soft one end at about the same
    angle, as in the simulated grasps. The thumb (channels 9, 10 of q and q_dot) stops where
    it touches, so a linear read-out can find the size.
    """
    rng = np.random.default_rng(seed)
    scale = rng.uniform(*scale_range, n)
    k = rng.uniform(0.2, 1.0, n)
    t = np.arange(STEPS)[None, :, None] - REST
    touch = (20.0 + 60.0 * (1.0 - scale))[:, None, None]
    gain = np.random.default_rng(99).uniform(0.9, 1.1, (1, 1, 22))  # the same hand in every call
    free = np.clip(t, 0, None) * 0.01
    slowing = np.repeat(k[:, None, None], 22, axis=2)
    slowing[..., [9, 10, 20, 21]] = 1.0
    pressed = np.clip(t - touch, 0, None) * 0.01 * slowing
    obs = np.zeros((n, STEPS, 33), np.float32)
    obs[..., :22] = gain * (free - pressed) + offset + rng.normal(0, 1, (n, STEPS, 22)) * noise
    obs[..., 22:] = np.arange(STEPS)[None, :, None] * 0.01
    objects = np.arange(n) + 1000 * seed
    return obs, scale, objects


def _fit(obs, scale, objects, features="q", trained=(1.0, 1.0), zero_rest=0):
    feats = chunk_features(obs, CHUNK, zero_rest, "sensors")
    cov = chunk_noise_cov(CHUNK, feats.shape[1], zero_rest)
    return SizeReading.fit(feats, scale, objects, features=features, trained=trained, noise_cov=cov)


@pytest.fixture(scope="module")
def reading():
    obs, scale, objects = _grasps(300, 0)
    return _fit(obs, scale, objects)


def test_the_read_scale_follows_the_object_and_its_score_is_zero_inside_the_trained_sizes(reading):
    sr, report = reading
    obs, scale, _ = _grasps(100, 1)
    feats = chunk_features(obs, CHUNK, 0, "sensors")
    z, read = sr.z(feats, np.zeros(feats.shape[:2] + (2,)))
    err = read[:, -1] - scale
    assert np.sqrt((err**2).mean()) < 0.02 < scale.std()  # it reads the size, not the stiffness
    assert min(report["final_heldout_rmse"]) < 0.02
    lo, hi = sr.trained
    inside = (read >= lo) & (read <= hi)
    assert (z[inside] == 0).all() and (z[~inside] > 0).all()
    far = np.abs(scale - 1.0) > 0.1
    assert np.median(z[far, -1]) > 5.0  # 10 % off the trained size is many spreads away


def test_every_read_out_is_causal(reading):
    sr, _ = reading
    for lo in range(sr.n_chunks):
        assert not sr.weights[:, lo, lo + 1 :].any()
    obs, _, _ = _grasps(5, 2)
    later = obs.copy()
    later[:, 50:, :22] += 0.3
    a = chunk_features(obs, CHUNK, 0, "sensors")
    b = chunk_features(later, CHUNK, 0, "sensors")
    np.testing.assert_array_equal(sr.read(a)[:, :, :5], sr.read(b)[:, :, :5])


@pytest.mark.parametrize("zero_rest", [0, REST])
def test_the_noise_gain_is_the_read_outs_variance_under_white_noise(zero_rest):
    obs, scale, objects = _grasps(200, 3)
    sr, _ = _fit(obs, scale, objects, features="sensors", zero_rest=zero_rest)
    clean = chunk_features(obs[:1], CHUNK, zero_rest, "sensors")
    sigma_q, sigma_qd, trials = 0.02, 0.05, 4000
    rng = np.random.default_rng(5)
    noisy = np.repeat(obs[:1].astype(np.float64), trials, axis=0)
    noisy[..., :11] += sigma_q * rng.standard_normal(noisy[..., :11].shape)
    noisy[..., 11:22] += sigma_qd * rng.standard_normal(noisy[..., 11:22].shape)
    reads = sr.read(chunk_features(noisy, CHUNK, zero_rest, "sensors"))[:, :, -1]  # (R, trials)
    expected = sr.gain[:, -1] @ np.array([sigma_q**2, sigma_qd**2])
    np.testing.assert_allclose(reads.var(1), expected, rtol=0.1)
    np.testing.assert_allclose(reads.mean(1), sr.read(clean)[:, 0, -1], atol=4 * np.sqrt(expected / trials).max())


def test_the_chunk_noise_covariance_is_that_of_the_chunk_features_of_white_noise():
    rng = np.random.default_rng(3)
    noise = np.zeros((6000, STEPS, 33))
    noise[..., :22] = rng.standard_normal((6000, STEPS, 22))
    for zero_rest in (0, REST):
        cov = chunk_noise_cov(CHUNK, STEPS // CHUNK, zero_rest)
        feats = chunk_features(noise, CHUNK, zero_rest, "sensors")  # (N, L, 22): 22 independent channels
        empirical = np.mean([np.cov(feats[..., c].T) for c in range(22)], axis=0)
        np.testing.assert_allclose(empirical, cov, atol=4e-3)
        np.testing.assert_allclose(np.diag(cov), noise_keep(CHUNK, STEPS // CHUNK, zero_rest))
    assert not (chunk_noise_cov(CHUNK, 4, 0) - np.eye(4) / CHUNK).any()


def test_a_noisy_episode_is_read_by_a_blunter_read_out_and_keeps_its_false_alarms_low(reading):
    sr, _ = reading
    obs, _, _ = _grasps(200, 4, scale_range=(1.0, 1.0))
    noisy, _, _ = _grasps(200, 4, scale_range=(1.0, 1.0), noise=0.02)
    zc, _ = sr.z(chunk_features(obs, CHUNK, 0, "sensors"), rest_noise_var(obs, CHUNK, REST))
    nv = rest_noise_var(noisy, CHUNK, REST)
    zn, _ = sr.z(chunk_features(noisy, CHUNK, 0, "sensors"), nv)
    r_clean, _ = sr.choose(np.zeros((1, sr.n_chunks, 2)))
    r_noisy, _ = sr.choose(nv[:1])
    assert sr.ridges[r_noisy[0, -1]] > sr.ridges[r_clean[0, -1]]
    assert (zn[:, -1] > 1.96).mean() < 0.12  # about 5 % of a standard normal's two tails, and z is one-sided


def test_the_familiarity_takes_the_larger_part_streams_it_and_stores_it(reading, tmp_path):
    sr, _ = reading
    train, _, _ = _grasps(80, 6, scale_range=(1.0, 1.0))
    held, _, _ = _grasps(40, 7, scale_range=(1.0, 1.0))
    config = FamiliarityConfig(neighbours=3, noise_rest=REST)
    knn_only = Familiarity.fit(train, held, chunk=CHUNK, zero_rest=0, prior=PRIOR, config=config)
    fam = knn_only.with_size(sr, 0.5)
    test, _, _ = _grasps(20, 8, scale_range=(0.85, 1.15), noise=0.005)
    knn, z = fam.score_parts(test)
    np.testing.assert_allclose(knn, knn_only.scores(test))
    np.testing.assert_allclose(fam.scores(test), np.maximum(knn, z / 0.5))
    stream = fam.stream()
    for i in (0, 7):
        stream.reset()
        got, reads = [], []
        for y in test[i]:
            if (s := stream.push(y)) is not None:
                got.append(s)
                reads.append(stream.read)
        want, want_read = fam.scores_and_reads(test[i : i + 1])
        np.testing.assert_allclose(got, want[0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(reads, want_read[0], rtol=1e-9)  # the read scale as batch's, chunk by chunk
    fam.save(tmp_path)
    back = Familiarity.load(tmp_path)
    assert back.size is not None and back.size_unit == 0.5 and back.size.trained == sr.trained
    np.testing.assert_allclose(back.scores(test), fam.scores(test), rtol=1e-6, atol=1e-9)
    knn_only.save(tmp_path)
    assert Familiarity.load(tmp_path).size is None


def test_bad_inputs_are_refused(reading):
    sr, _ = reading
    obs, scale, objects = _grasps(40, 9)
    feats = chunk_features(obs, CHUNK, 0, "sensors")
    cov = chunk_noise_cov(CHUNK, feats.shape[1], 0)
    kw = dict(features="q", trained=(1.0, 1.0), noise_cov=cov)
    with pytest.raises(ValueError, match="several sizes"):
        SizeReading.fit(feats, np.ones(40), objects, **kw)
    with pytest.raises(ValueError, match="at least 4"):
        SizeReading.fit(feats, scale, objects % 3, **kw)
    with pytest.raises(ValueError, match="features 'angles'"):
        SizeReading.fit(feats, scale, objects, **(kw | {"features": "angles"}))
    with pytest.raises(ValueError, match=r"\(N, L, 22\)"):
        SizeReading.fit(feats[..., :11], scale, objects, **kw)
    bad = feats.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        SizeReading.fit(bad, scale, objects, **kw)
    with pytest.raises(ValueError, match="noise_cov"):
        SizeReading.fit(feats, scale, objects, **(kw | {"noise_cov": cov[:-1, :-1]}))
    with pytest.raises(ValueError, match="trained scales"):
        SizeReading(sr.features, sr.weights, sr.bias, sr.sd, sr.gain, (1.1, 1.0), sr.ridges)
    with pytest.raises(ValueError, match="sd must be"):
        SizeReading(sr.features, sr.weights, sr.bias, sr.sd[:, :-1], sr.gain, sr.trained, sr.ridges)


@settings(max_examples=60, deadline=None)
@given(read=st.floats(0.5, 1.5), lo=st.floats(0.8, 1.0), width=st.floats(0.0, 0.3))
def test_the_excess_is_the_distance_to_the_trained_interval(reading, read, lo, width):
    sr, _ = reading
    hi = lo + width
    other = SizeReading(sr.features, sr.weights, sr.bias, sr.sd, sr.gain, (lo, hi), sr.ridges)
    e = float(other.excess(np.array(read)))
    assert e >= 0.0
    assert (e == 0.0) == (lo <= read <= hi)
    assert e == pytest.approx(min(abs(read - lo), abs(read - hi)) if e > 0 else 0.0)


def test_the_size_unit_makes_a_deviation_at_the_normal_98th_percentile_count_like_the_familiar_one():
    from scipy.stats import norm

    from percept.epistemic import _size_unit

    rng = np.random.default_rng(0)
    knn = rng.uniform(0.2, 1.5, (500, 3))
    inside = np.zeros((500, 3))  # a model trained on a range of sizes reads familiar objects inside it
    knn98 = np.percentile(knn[:, -1], 98)
    assert _size_unit((knn, inside)) == pytest.approx(norm.ppf(0.98) / knn98)
    spread = np.abs(rng.normal(0, 3.0, (500, 3)))  # one size: familiar objects read about it
    z98 = np.percentile(spread[:, -1], 98)
    assert z98 > norm.ppf(0.98) and _size_unit((knn, spread)) == pytest.approx(z98 / knn98)


@pytest.mark.parametrize("features", ["sensors", "q_dot"])  # the read-out's channels (q) within the score's, or not
def test_a_stream_whose_noise_jumps_at_a_chunks_last_sample_switches_read_out_as_batch(reading, features):
    # The read-out is chosen by the rest noise read so far: a jump in a chunk's last sample
    # inside the noise window moves the choice after the stream predicted the reading with the
    # one before.
    sr, _ = reading
    train, _, _ = _grasps(80, 6, scale_range=(1.0, 1.0))
    held, _, _ = _grasps(40, 7, scale_range=(1.0, 1.0))
    window = 4 * CHUNK  # the noise is read over the first four chunks
    config = FamiliarityConfig(features=features, neighbours=3, noise_rest=window)
    fam = Familiarity.fit(train, held, chunk=CHUNK, zero_rest=0, prior=PRIOR, config=config).with_size(sr, 0.5)
    episode, _, _ = _grasps(1, 9)
    episode[0, window - 1, :22] += 0.3  # the last sample of chunk 3
    noise = rest_noise_var(episode, CHUNK, window)[0]
    before, after = sr.choice_per_chunk(noise[2])[0][3], sr.choice_per_chunk(noise[3])[0][3]
    assert before != after  # chunk 3's read-out, at the noise read one push early and at its end
    stream = fam.stream()
    assert (stream._size_cols is None) == (features == "q_dot")  # q_dot's stream reads the size at the end
    got, reads = [], []
    for y in episode[0]:
        if (s := stream.push(y)) is not None:
            got.append(s)
            reads.append(stream.read)
    want, want_read = fam.scores_and_reads(episode)
    np.testing.assert_allclose(reads, want_read[0], rtol=1e-9)
    np.testing.assert_allclose(got, want[0], rtol=1e-9, atol=1e-9)
