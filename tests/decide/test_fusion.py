import math
import random

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from decide import SHAPE_PROB_FLOOR, Belief, fuse
from decide.fusion import PrefixFusion

from .strategies import belief_lists, beliefs, probabilities, scored_beliefs

PRIOR = Belief(99.0, 57.0**2, (1 / 3, 1 / 3, 1 / 3))
"""A training-prior-like belief: uniform stiffness on [1, 197] N/m has mean 99 and sd ~57."""

# Grasps sharper than PRIOR (so every grasp carries stiffness information).
sharp_grasps = belief_lists(min_size=1, max_size=6, mean=(-20.0, 300.0), var=(1.0, 0.5 * PRIOR.stiffness_var))
rhos = st.sampled_from([0.0, 0.1, 0.35, 0.7, 0.9])


def _kalman(start_mean, start_var, measurements):
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[start_mean]])
    kf.P = np.array([[start_var]])
    kf.F = np.array([[1.0]])
    kf.H = np.array([[1.0]])
    kf.Q = np.array([[0.0]])
    for z, r in measurements:
        kf.predict()
        kf.update(np.array([[z]]), R=np.array([[r]]))
    return float(kf.x[0, 0]), float(kf.P[0, 0])


def _pseudo_measurements(grasps, prior):
    """Each grasp's likelihood (belief / prior) as a Gaussian measurement (z, r)."""
    out = []
    for b in grasps:
        g = 1 / b.stiffness_var - 1 / prior.stiffness_var
        eta = b.stiffness_mean / b.stiffness_var - prior.stiffness_mean / prior.stiffness_var
        out.append((eta / g, 1 / g))
    return out


@settings(max_examples=100, deadline=None)
@given(belief_lists(min_size=1, max_size=8, var=(1e-2, 1e4)))
def test_no_prior_matches_kalman_filter(grasps):
    first, rest = grasps[0], grasps[1:]
    mean, var = _kalman(first.stiffness_mean, first.stiffness_var, [(b.stiffness_mean, b.stiffness_var) for b in rest])
    fused = fuse(grasps)
    assert fused.stiffness_var == pytest.approx(var, rel=1e-9)
    assert fused.stiffness_mean == pytest.approx(mean, rel=1e-9, abs=1e-9 * math.sqrt(var))


@settings(max_examples=100, deadline=None)
@given(sharp_grasps)
def test_with_prior_matches_kalman_filter_on_the_likelihoods(grasps):
    # Start the filter at the prior and update with each grasp's likelihood: the prior is
    # then counted exactly once.
    mean, var = _kalman(PRIOR.stiffness_mean, PRIOR.stiffness_var, _pseudo_measurements(grasps, PRIOR))
    fused = fuse(grasps, PRIOR)
    assert fused.stiffness_var == pytest.approx(var, rel=1e-9)
    assert fused.stiffness_mean == pytest.approx(mean, rel=1e-9, abs=1e-9 * math.sqrt(var))


@settings(max_examples=100, deadline=None)
@given(sharp_grasps)
def test_with_prior_divides_the_prior_out_n_minus_1_times(grasps):
    n = len(grasps)
    lam = np.array([1 / b.stiffness_var for b in grasps])
    mu = np.array([b.stiffness_mean for b in grasps])
    lam0, mu0 = 1 / PRIOR.stiffness_var, PRIOR.stiffness_mean
    precision = lam.sum() - (n - 1) * lam0
    mean = ((lam * mu).sum() - (n - 1) * lam0 * mu0) / precision
    p = np.maximum(np.array([b.shape_probs for b in grasps]), SHAPE_PROB_FLOOR)
    p0 = np.maximum(np.array(PRIOR.shape_probs), SHAPE_PROB_FLOOR)
    shape = p.prod(axis=0) / p0 ** (n - 1)
    shape /= shape.sum()

    fused = fuse(grasps, PRIOR)
    assert fused.stiffness_var == pytest.approx(1 / precision, rel=1e-9)
    assert fused.stiffness_mean == pytest.approx(mean, rel=1e-9, abs=1e-9 * fused.std)
    np.testing.assert_allclose(fused.shape_probs, shape, rtol=1e-9, atol=1e-12)


def _gls(grasps, prior, rho):
    """Generalised least squares with the full equicorrelated covariance, by linear algebra."""
    if prior is None:
        z = np.array([b.stiffness_mean for b in grasps])
        r = np.array([b.stiffness_var for b in grasps])
        lam0 = eta0 = 0.0
    else:
        z, r = map(np.array, zip(*_pseudo_measurements(grasps, prior), strict=True))
        lam0, eta0 = 1 / prior.stiffness_var, prior.stiffness_mean / prior.stiffness_var
    n = len(grasps)
    corr = rho * np.ones((n, n)) + (1 - rho) * np.eye(n)
    cov = np.sqrt(np.outer(r, r)) * corr
    w = np.linalg.solve(cov, np.ones(n))
    precision = lam0 + w.sum()
    return (eta0 + w @ z) / precision, 1 / precision


@settings(max_examples=100, deadline=None)
@given(belief_lists(min_size=1, max_size=6, var=(1.0, 1e3)), rhos, st.booleans())
def test_rho_is_generalised_least_squares(grasps, rho, with_prior):
    prior = PRIOR if with_prior else None
    if with_prior:
        assume(all(b.stiffness_var < 0.5 * PRIOR.stiffness_var for b in grasps))
    mean, var = _gls(grasps, prior, rho)
    fused = fuse(grasps, prior, rho=rho)
    assert fused.stiffness_var == pytest.approx(var, rel=1e-8)
    assert fused.stiffness_mean == pytest.approx(mean, rel=1e-8, abs=1e-8 * math.sqrt(var))


@pytest.mark.parametrize("rho", [0.0, 0.2, 0.5, 0.9])
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_equal_grasps_count_as_an_effective_sample(n, rho):
    g = Belief(40.0, 25.0, (0.6, 0.3, 0.1))
    fused = fuse([g] * n, rho=rho)
    n_eff = n / (1 + (n - 1) * rho)
    assert fused.stiffness_var == pytest.approx(25.0 / n_eff, rel=1e-12)
    assert fused.stiffness_mean == pytest.approx(40.0, rel=1e-12)
    # The shape product is tempered to the same effective number of grasps.
    expected = np.array(g.shape_probs) ** n_eff
    np.testing.assert_allclose(fused.shape_probs, expected / expected.sum(), rtol=1e-12)


def test_correlated_grasps_are_less_informative():
    grasps = [Belief(40.0, 25.0, (0.6, 0.3, 0.1)), Belief(48.0, 16.0, (0.5, 0.4, 0.1))]
    independent = fuse(grasps, rho=0.0)
    correlated = fuse(grasps, rho=0.5)
    assert correlated.stiffness_var > independent.stiffness_var
    assert correlated.entropy > independent.entropy


@settings(max_examples=100, deadline=None)
@given(belief_lists(min_size=2, max_size=6), rhos, st.booleans(), st.randoms(use_true_random=False))
def test_order_never_matters(grasps, rho, with_prior, rnd):
    prior = PRIOR if with_prior else None
    shuffled = list(grasps)
    rnd.shuffle(shuffled)
    assert fuse(shuffled, prior, rho=rho) == fuse(grasps, prior, rho=rho)  # bit for bit


@settings(max_examples=100, deadline=None)
@given(belief_lists(min_size=1, max_size=5), rhos, st.integers(1, 3))
def test_fusing_the_prior_is_a_no_op(grasps, rho, copies):
    base = fuse(grasps, PRIOR, rho=rho)
    mixed = grasps + [PRIOR] * copies
    random.Random(len(grasps)).shuffle(mixed)
    assert fuse(mixed, PRIOR, rho=rho) == base


@settings(max_examples=50, deadline=None)
@given(beliefs(allow_zero=False), rhos)
def test_prior_alone_is_the_prior(prior, rho):
    fused = fuse([prior, prior], prior, rho=rho)
    assert fused.stiffness_mean == prior.stiffness_mean
    assert fused.stiffness_var == prior.stiffness_var
    np.testing.assert_allclose(fused.shape_probs, prior.shape_probs, rtol=1e-12, atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(sharp_grasps.map(lambda gs: gs[0]))
def test_one_grasp_with_a_prior_is_that_grasp(grasp):
    fused = fuse([grasp], PRIOR)
    assert fused.stiffness_var == pytest.approx(grasp.stiffness_var, rel=1e-12)
    assert fused.stiffness_mean == pytest.approx(grasp.stiffness_mean, rel=1e-10, abs=1e-10 * grasp.std)
    floored = np.maximum(grasp.shape_probs, SHAPE_PROB_FLOOR)
    np.testing.assert_allclose(fused.shape_probs, floored / floored.sum(), rtol=1e-10)


@settings(max_examples=100, deadline=None)
@given(belief_lists(min_size=1, max_size=5), beliefs(), st.booleans(), rhos)
def test_variance_never_grows_with_a_new_grasp(grasps, new, with_prior, rho):
    prior = PRIOR if with_prior else None
    before = fuse(grasps, prior, rho=rho).stiffness_var
    after = fuse(grasps + [new], prior, rho=rho).stiffness_var
    assert after <= before * (1 + 1e-12)


def test_grasp_no_sharper_than_the_prior_adds_no_stiffness_information():
    grasps = [Belief(40.0, 100.0, (0.6, 0.3, 0.1))]
    v0 = PRIOR.stiffness_var
    wides = [Belief(150.0, v0, (0.2, 0.4, 0.4)), Belief(-5.0, 4 * v0, (0.2, 0.4, 0.4))]
    for wide in wides:
        fused = fuse(grasps + [wide], PRIOR)
        alone = fuse(grasps, PRIOR)
        assert (fused.stiffness_mean, fused.stiffness_var) == (alone.stiffness_mean, alone.stiffness_var)
        # Its shape information still counts.
        assert fused.shape_probs != alone.shape_probs
    only_wide = fuse([Belief(150.0, 2 * PRIOR.stiffness_var, (0.2, 0.4, 0.4))], PRIOR)
    assert (only_wide.stiffness_mean, only_wide.stiffness_var) == (PRIOR.stiffness_mean, PRIOR.stiffness_var)


def test_confident_conflicting_grasps_give_a_defined_answer():
    a = Belief(50.0, 4.0, (1.0, 0.0, 0.0))
    b = Belief(52.0, 4.0, (0.0, 1.0, 0.0))
    fused = fuse([a, b])
    p = fused.shape_probs
    assert all(math.isfinite(v) for v in p) and math.fsum(p) == pytest.approx(1.0, abs=1e-15)
    assert p[0] == pytest.approx(p[1], rel=1e-12)  # symmetric conflict: a tie
    assert p[2] < 1e-5  # neither grasp allowed a sphere
    with_prior = fuse([a, b], PRIOR)
    assert with_prior.shape_probs[0] == pytest.approx(with_prior.shape_probs[1], rel=1e-12)


@settings(max_examples=50, deadline=None)
@given(belief_lists(min_size=1, max_size=5, allow_zero=False))
def test_no_prior_shape_is_the_normalised_product(grasps):
    p = np.prod([b.shape_probs for b in grasps], axis=0)
    np.testing.assert_allclose(fuse(grasps).shape_probs, p / p.sum(), rtol=1e-9, atol=1e-300)


def test_uniform_grasp_carries_no_shape_information_without_a_prior():
    g = Belief(40.0, 25.0, (0.7, 0.2, 0.1))
    uniform = Belief(45.0, 25.0, (1 / 3, 1 / 3, 1 / 3))
    assert fuse([g, uniform], rho=0.5).shape_probs == fuse([g], rho=0.5).shape_probs


def test_bad_input_refused():
    g = Belief(40.0, 25.0, (0.7, 0.2, 0.1))
    with pytest.raises(ValueError, match="empty"):
        fuse([])
    with pytest.raises(ValueError, match="empty"):
        fuse(iter(()))
    with pytest.raises(TypeError, match=r"beliefs\[1\] must be a Belief"):
        fuse([g, (40.0, 25.0, (1.0, 0.0, 0.0))])
    with pytest.raises(TypeError, match="single Belief"):
        fuse(g)
    with pytest.raises(TypeError, match="iterable"):
        fuse(3)
    with pytest.raises(TypeError, match="prior"):
        fuse([g], prior=(99.0, 1.0))
    for rho in (-0.1, 1.0, 1.5, math.nan, "0.2", True, None):
        with pytest.raises(ValueError, match="rho"):
            fuse([g], rho=rho)


@settings(max_examples=50, deadline=None)
@given(belief_lists(min_size=1, max_size=6), probabilities(), rhos)
def test_result_is_a_valid_belief(grasps, prior_probs, rho):
    prior = Belief(99.0, 57.0**2, prior_probs)
    fused = fuse(grasps, prior, rho=rho)
    assert isinstance(fused, Belief)  # construction validated it
    assert fused.stiffness_var <= PRIOR.stiffness_var * (1 + 1e-12)


def test_shift_scores_fuse_to_the_mean_of_those_present():
    g = [Belief(40.0, 25.0, (0.7, 0.2, 0.1), s) for s in (1.0, None, 3.0, 2.0)]
    assert fuse(g, PRIOR, rho=0.3).shift == 2.0  # absent scores are left out
    assert fuse(g[:2]).shift == 1.0
    assert fuse([g[1], g[1]], PRIOR).shift is None  # no score at all: none (familiar)
    scored_prior = Belief(PRIOR.stiffness_mean, PRIOR.stiffness_var, PRIOR.shape_probs, 9.0)
    assert fuse([g[0]], scored_prior).shift == 1.0  # the prior is not a grasp


@settings(max_examples=100, deadline=None)
@given(st.lists(scored_beliefs(), min_size=1, max_size=6), rhos, st.booleans(), st.randoms(use_true_random=False))
def test_shift_fusion_is_order_free_and_leaves_stiffness_and_shape_alone(grasps, rho, with_prior, rnd):
    prior = PRIOR if with_prior else None
    fused = fuse(grasps, prior, rho=rho)
    shuffled = list(grasps)
    rnd.shuffle(shuffled)
    assert fuse(shuffled, prior, rho=rho) == fused  # bit for bit, the shift score included
    present = [b.shift for b in grasps if b.shift is not None]
    if present:
        assert min(present) <= fused.shift <= max(present)
        assert fused.shift == pytest.approx(sum(present) / len(present), rel=1e-12, abs=1e-300)
    else:
        assert fused.shift is None
    plain = fuse([Belief(b.stiffness_mean, b.stiffness_var, b.shape_probs) for b in grasps], prior, rho=rho)
    assert (plain.stiffness_mean, plain.stiffness_var, plain.shape_probs) == (
        fused.stiffness_mean,
        fused.stiffness_var,
        fused.shape_probs,
    )


def test_repeating_the_same_scored_grasp_keeps_its_score():
    g = Belief(40.0, 25.0, (0.7, 0.2, 0.1), 1.7)
    for n in (1, 2, 3, 7):
        assert fuse([g] * n, rho=0.4).shift == pytest.approx(1.7, rel=1e-15)


def test_the_fused_score_never_leaves_the_range_of_the_grasps_scores():
    # fsum(3 x 0.8) / 3 rounds to 0.8000000000000002, above every score (found by hypothesis).
    g = Belief(0.0, 1.0, (0.0, 0.0, 1.0), 0.8)
    for n in range(1, 12):
        assert fuse([g] * n, rho=0.0).shift == 0.8


@settings(max_examples=150, deadline=None)
@given(
    st.lists(scored_beliefs(var=(1e-2, 1e5)), min_size=1, max_size=8),
    rhos,
    st.sampled_from([None, PRIOR, Belief(50.0, 30.0**2, (0.5, 0.3, 0.2))]),
)
def test_prefix_fusion_is_fuse_of_every_prefix_to_the_last_bit(grasps, rho, prior):
    prefixes = PrefixFusion(prior, rho)
    for b in grasps:
        prefixes.add(b)
    assert len(prefixes) == len(grasps)
    # asked for in any order, each prefix is fuse's belief exactly (Belief equality compares every float)
    for n in reversed(range(1, len(grasps) + 1)):
        assert prefixes.fused(n) == fuse(grasps[:n], prior, rho=rho)


def test_prefix_fusion_refuses_what_fuse_refuses():
    with pytest.raises(ValueError, match="rho"):
        PrefixFusion(PRIOR, 1.0)
    with pytest.raises(TypeError, match="prior"):
        PrefixFusion("prior")
    prefixes = PrefixFusion(PRIOR)
    with pytest.raises(TypeError, match="Belief"):
        prefixes.add((1.0, 2.0))
    with pytest.raises(ValueError, match="grasps added"):
        prefixes.fused(1)
