import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from percept.familiarity import EpistemicMap, Familiarity, FamiliarityConfig, Prior, epistemic_belief
from percept.model import Estimator, EstimatorConfig
from percept.size_reading import SizeReading
from percept.size_variance import SizeVariance
from percept.streaming import StreamingEstimator, batch_beliefs

PRIOR = Prior(100.0, 3000.0, (1 / 3, 1 / 3, 1 / 3))
CHUNK, CHUNKS = 10, 6


def _reference(n=60, seed=0):
    """Validation beliefs whose error grows with the mean on the small side (as `standard`'s do)."""
    rng = np.random.default_rng(seed)
    read = rng.uniform(0.75, 1.25, n)
    k = rng.uniform(1.0, 200.0, n)
    mu = np.where(read < 1.0, 0.25 * k, 190.0 + 0.1 * k) + rng.normal(0, 2, n)
    return mu, read, k


def _brute_force(sv, mu, read):
    d2 = ((mu - sv.mu) / sv.mu.std()) ** 2 + ((read - sv.read) / sv.read.std()) ** 2
    return sv.err2[np.argsort(d2, kind="stable")[: sv.neighbours]].mean()


def test_fit_keeps_the_flagged_episodes_read_inside_the_validation_scales():
    mu, read, k = _reference()
    w = np.where(np.arange(len(mu)) % 3 == 0, 0.2, 0.9)  # every third episode barely flagged
    read_off = read.copy()
    read_off[1] = 400.0  # an offset's read: no object was that size
    sv = SizeVariance.fit(mu, read_off, k, w, (0.75, 1.25), neighbours=4)
    keep = (w > 0.5) & (read_off <= 1.25)
    assert len(sv.mu) == keep.sum() == (w > 0.5).sum() - 1
    np.testing.assert_allclose(sv.err2, (k[keep] - mu[keep]) ** 2)
    lo, hi = sv.read_range
    assert 0.75 <= lo < hi <= 1.25


@settings(max_examples=40, deadline=None)
@given(mu=st.floats(-20.0, 250.0), read=st.floats(0.7, 1.3), neighbours=st.integers(1, 12), seed=st.integers(0, 50))
def test_the_second_moment_is_the_mean_squared_error_of_the_nearest_references(mu, read, neighbours, seed):
    m, r, k = _reference(40, seed)
    sv = SizeVariance.fit(m, r, k, np.ones(40), (0.75, 1.25), neighbours)
    lo, hi = sv.read_range
    got = sv.second_moment(np.array([mu]), np.array([read]))[0]
    if lo <= read <= hi:
        assert got == pytest.approx(_brute_force(sv, mu, read), rel=1e-9)
        assert got == sv.second_moment_one(mu, read)
    else:
        assert np.isnan(got) and np.isnan(sv.second_moment_one(mu, read))


def test_the_local_variance_ranks_errors_where_the_prior_spread_ranks_them_backwards():
    mu, read, k = _reference(400, 1)
    sv = SizeVariance.fit(mu, read, k, np.ones(400), (0.75, 1.25))
    tm, tr, tk = _reference(300, 2)
    small = tr < 1.0
    err = np.abs(tk - tm)[small]
    local = np.sqrt(sv.second_moment(tm, tr))[small]
    prior_spread = np.sqrt(PRIOR.k_var + (tm - PRIOR.k_mean) ** 2)[small]
    assert np.corrcoef(local, err)[0, 1] > 0.8
    assert np.corrcoef(prior_spread, err)[0, 1] < 0.0  # soft readings are the far ones, their errors small


def test_the_epistemic_belief_uses_it_only_where_flagged_and_read_inside():
    mu, read, k = _reference()
    sv = SizeVariance.fit(mu, read, k, np.ones(len(mu)), (0.75, 1.25))
    emap = EpistemicMap(a=3.0, s0=1.0, a_shape=3.0, s0_shape=1.0, s_min=1.0)
    b_mu, b_var = np.array([40.0, 40.0, 40.0]), np.array([4.0, 4.0, 4.0])
    probs = np.full((3, 3), 1 / 3)
    shift = np.array([0.5, 1e6, 1e6])  # familiar, far, far
    b_read = np.array([0.9, 0.9, 7.0])  # the last reads no size the reference had
    m2, v2, _ = epistemic_belief(b_mu, b_var, probs, shift, PRIOR, emap, b_read, sv)
    _, v_prior, _ = epistemic_belief(b_mu, b_var, probs, shift, PRIOR, emap)
    assert (m2 == b_mu).all()
    assert v2[0] == b_var[0] == v_prior[0]
    assert v2[1] == pytest.approx(sv.second_moment_one(40.0, 0.9), rel=1e-6)
    assert v2[1] != pytest.approx(v_prior[1])
    assert v2[2] == v_prior[2]


def test_bad_references_are_refused():
    mu, read, k = _reference(30)
    w = np.ones(30)
    with pytest.raises(ValueError, match="at least 10"):
        SizeVariance.fit(mu, read, k, np.zeros(30), (0.75, 1.25))
    with pytest.raises(ValueError, match="matching"):
        SizeVariance.fit(mu[:-1], read, k, w, (0.75, 1.25))
    with pytest.raises(ValueError, match="0 < lowest < highest"):
        SizeVariance.fit(mu, read, k, w, (1.2, 0.8))
    with pytest.raises(ValueError, match="neighbours"):
        SizeVariance(mu, read, k, neighbours=0)
    with pytest.raises(ValueError, match="finite"):
        SizeVariance(mu, read, np.full(30, -1.0))
    with pytest.raises(ValueError, match="without spread"):
        SizeVariance(mu, np.ones(30), k)


def test_the_fit_refuses_a_size_aware_variance_without_a_size_reading(tmp_path):
    from percept.epistemic import fit_familiarity

    with pytest.raises(ValueError, match="give a size split"):
        fit_familiarity(tmp_path, ("val",), size_variance=5)
    with pytest.raises(ValueError, match="needs keep_mean"):
        fit_familiarity(tmp_path, ("val",), size_split="world", size_variance=5, keep_mean=False)


def _familiarity_with_size():
    rng = np.random.default_rng(3)
    train = rng.normal(size=(30, 60, 33)).astype(np.float32) * 0.1
    fam = Familiarity.fit(
        train[:20], train[20:], chunk=CHUNK, zero_rest=0, prior=PRIOR,
        config=FamiliarityConfig(neighbours=3, noise_rest=0),  # these episodes never rest
    ).with_epistemic(EpistemicMap(3.0, 2.0, 3.0, 2.0))  # fmt: skip
    # A read-out of the scale from the first joint's chunk means: 1 at rest, moving with the joint.
    weights = np.zeros((1, CHUNKS, CHUNKS, 11))
    for lam in range(CHUNKS):
        weights[0, lam, lam, 0] = 0.05
    ones = np.ones((1, CHUNKS))
    size = SizeReading("q", weights, ones.copy(), 0.01 * ones, np.zeros((1, CHUNKS, 2)), (1.0, 1.0), np.ones(1))
    mu, read, k = _reference(60, 4)
    return fam.with_size(size, 1.0).replace(size_variance=SizeVariance.fit(mu, read, k, np.ones(60), (0.75, 1.25)))


def test_streaming_with_a_size_aware_variance_equals_the_batch_pass_and_survives_storage(tmp_path):
    torch.manual_seed(0)
    model = Estimator(EstimatorConfig(chunk=CHUNK, hidden=16, max_chunks=CHUNKS))
    model.set_normalisation(torch.randn(6, 330) * 0.1, torch.full((33,), 0.5))
    model.eval()
    fam = _familiarity_with_size()
    far = np.random.default_rng(0).normal(size=(60, 33)).astype(np.float32) * 3.0
    _, read = fam.scores_and_reads(far[None])
    assert ((read >= 0.75) & (read <= 1.25)).any()  # some chunks read a size the reference had
    stream = StreamingEstimator(model, familiarity=fam).run(far)
    batch = batch_beliefs(model, far[None], familiarity=fam)[0]
    without = batch_beliefs(model, far[None], familiarity=fam.replace(size_variance=None))[0]
    assert any(b.stiffness_var != pytest.approx(w.stiffness_var) for b, w in zip(batch, without, strict=True))
    for s, b in zip(stream, batch, strict=True):
        assert s.stiffness_var == pytest.approx(b.stiffness_var, rel=1e-5)
    fam.save(tmp_path)
    back = Familiarity.load(tmp_path)
    assert back.size_variance is not None and back.size_variance.neighbours == fam.size_variance.neighbours
    again = batch_beliefs(model, far[None], familiarity=back)[0]
    assert [b.stiffness_var for b in again] == pytest.approx([b.stiffness_var for b in batch], rel=1e-6)
    with pytest.raises(ValueError, match="needs a size reading"):
        fam.replace(size=None)


def test_the_floor_form_raises_a_flagged_belief_to_its_local_error_and_nothing_else():
    mu, read, k = _reference()
    sv = SizeVariance.fit(mu, read, k, np.ones(len(mu)), (0.75, 1.25), form="floor")
    emap = EpistemicMap(a=0.4, s0=100.0, a_shape=0.4, s0_shape=100.0, s_min=1.0)  # a flat map, as world's
    b_mu, b_var = np.full(4, 40.0), np.array([4.0, 4.0, 4.0, 1e5])
    probs = np.full((4, 3), 1 / 3)
    shift = np.array([0.5, 3.0, 3.0, 3.0])  # familiar, then flagged
    b_read = np.array([0.9, 0.9, 7.0, 0.9])  # the third reads no size the reference had
    _, v2, _ = epistemic_belief(b_mu, b_var, probs, shift, PRIOR, emap, b_read, sv)
    _, v_map, _ = epistemic_belief(b_mu, b_var, probs, shift, PRIOR, emap)
    local = sv.second_moment_one(40.0, 0.9)
    assert v2[0] == b_var[0] == v_map[0]  # familiar: the network's
    assert v2[1] == pytest.approx(max(4.0, local)) and v2[1] != pytest.approx(v_map[1])
    assert v2[2] == v_map[2]  # outside the reference's reads: the map's
    assert v2[3] == 1e5  # a floor never narrows the network's own variance
    with pytest.raises(ValueError, match="form 'cap' unknown"):
        SizeVariance(mu, read, k, form="cap")


def test_the_floor_form_survives_storage_and_a_version_3_file_reads_as_the_mixture(tmp_path):
    fam = _familiarity_with_size()
    sv = fam.size_variance
    floor = fam.replace(size_variance=SizeVariance(sv.mu, sv.read, sv.err2, sv.neighbours, "floor"))
    floor.save(tmp_path)
    assert Familiarity.load(tmp_path).size_variance.form == "floor"
    path = fam.save(tmp_path)
    with np.load(path, allow_pickle=False) as z:  # as a version-3 file was written: no form
        arrays = dict(z)
    meta = json.loads(str(arrays["metadata"]))
    meta["version"] = 3
    del meta["size_variance"]["form"]
    arrays["metadata"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    assert Familiarity.load(tmp_path).size_variance.form == "mixture"
