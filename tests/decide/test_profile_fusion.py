"""Fusion across probe profiles: the correlation matrix, its checks, its estimate from banks."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import Belief, ProbeBank, fuse
from decide.profile_fusion import ProfileCorrelation, estimate_profile_correlation, fuse_profiles

from .strategies import belief_lists, scored_beliefs

PRIOR = Belief(99.0, 57.0**2, (1 / 3, 1 / 3, 1 / 3))
sharp = belief_lists(min_size=1, max_size=6, mean=(-20.0, 300.0), var=(1.0, 0.5 * PRIOR.stiffness_var))
rhos = st.sampled_from([0.0, 0.1, 0.35, 0.7, 0.9])


def _close(a: Belief, b: Belief, rel: float = 1e-7) -> None:
    assert a.stiffness_var == pytest.approx(b.stiffness_var, rel=rel)
    assert a.stiffness_mean == pytest.approx(b.stiffness_mean, rel=rel, abs=rel * math.sqrt(b.stiffness_var))
    assert a.shape_probs == pytest.approx(b.shape_probs, rel=1e-6, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(scored_beliefs(), min_size=1, max_size=6), rhos, st.booleans())
def test_one_profile_is_fuse_to_the_last_bit(grasps, rho, with_prior):
    corr = ProfileCorrelation(("table1", "stair"), ((rho, 0.0), (0.0, 0.5)))
    prior = PRIOR if with_prior else None
    assert fuse_profiles([("table1", b) for b in grasps], prior, correlation=corr) == fuse(grasps, prior, rho=rho)


@settings(max_examples=60, deadline=None)
@given(sharp, sharp, rhos, st.booleans())
def test_a_matrix_with_one_value_everywhere_is_equicorrelation(a, b, rho, with_prior):
    # Two profiles whose grasps correlate as much across as within: fuse's model, on another path.
    corr = ProfileCorrelation(("table1", "stair"), ((rho, rho), (rho, rho)))
    prior = PRIOR if with_prior else None
    grasps = [("table1", g) for g in a] + [("stair", g) for g in b]
    _close(fuse_profiles(grasps, prior, correlation=corr), fuse(a + b, prior, rho=rho))


@settings(max_examples=40, deadline=None)
@given(sharp, sharp, st.randoms(use_true_random=False))
def test_the_order_of_the_grasps_does_not_matter(a, b, rnd):
    corr = ProfileCorrelation(("table1", "stair"), ((0.3, 0.1), (0.1, 0.45)))
    grasps = [("table1", g) for g in a] + [("stair", g) for g in b]
    shuffled = list(grasps)
    rnd.shuffle(shuffled)
    _close(fuse_profiles(shuffled, PRIOR, correlation=corr), fuse_profiles(grasps, PRIOR, correlation=corr))


def test_a_less_correlated_second_profile_is_worth_more_than_a_regrasp():
    g = Belief(50.0, 100.0, (0.8, 0.1, 0.1))
    corr = ProfileCorrelation(("table1", "stair"), ((0.6, 0.1), (0.1, 0.6)))
    same = fuse_profiles([("table1", g), ("table1", g)], correlation=corr)
    mixed = fuse_profiles([("table1", g), ("stair", g)], correlation=corr)
    # GLS of two equal measurements: variance v (1 + rho) / 2.
    assert same.stiffness_var == pytest.approx(100.0 * 1.6 / 2)
    assert mixed.stiffness_var == pytest.approx(100.0 * 1.1 / 2)
    assert mixed.shape_probs[0] > same.shape_probs[0] > g.shape_probs[0]


def test_uninformative_grasps_are_left_out_as_fuse_leaves_them():
    corr = ProfileCorrelation(("table1", "stair"), ((0.3, 0.2), (0.2, 0.3)))
    flat = Belief(10.0, 2 * PRIOR.stiffness_var, PRIOR.shape_probs, shift=2.0)
    sharp_one = Belief(40.0, 25.0, (0.2, 0.7, 0.1), shift=1.0)
    got = fuse_profiles([("table1", flat), ("stair", sharp_one)], PRIOR, correlation=corr)
    _close(got, fuse([sharp_one], PRIOR))
    assert got.shift == pytest.approx(1.5)  # the shift score still averages every grasp's
    only_flat = fuse_profiles([("table1", flat), ("stair", flat)], PRIOR, correlation=corr)
    assert (only_flat.stiffness_mean, only_flat.stiffness_var) == (PRIOR.stiffness_mean, PRIOR.stiffness_var)


@pytest.mark.parametrize(
    ("profiles", "matrix", "match"),
    [
        (("a", "a"), ((0.1, 0.0), (0.0, 0.1)), "distinct"),
        (("a", "b"), ((0.1, 0.0),), "2 x 2"),
        (("a", "b"), ((1.0, 0.0), (0.0, 0.1)), r"\[a\]\[a\].*\[0, 1\)"),
        (("a", "b"), ((0.1, 0.2), (0.3, 0.1)), "symmetric"),
        (("a", "b"), ((0.1, math.nan), (math.nan, 0.1)), "finite"),
        (("a", "b"), ((0.1, 0.5), (0.5, 0.1)), "semidefinite"),
        (("a", "b"), ((0.1, True), (True, 0.1)), "finite number"),
    ],
)
def test_bad_correlations_are_refused(profiles, matrix, match):
    with pytest.raises(ValueError, match=match):
        ProfileCorrelation(profiles, matrix)


def test_bad_grasps_and_unknown_profiles_are_refused():
    corr = ProfileCorrelation.single("table1", 0.3)
    b = Belief(10.0, 4.0, (1 / 3, 1 / 3, 1 / 3))
    with pytest.raises(ValueError, match="unknown profile 'stair'"):
        fuse_profiles([("table1", b), ("stair", b)], correlation=corr)
    with pytest.raises(TypeError, match="one pair"):
        fuse_profiles(("table1", b), correlation=corr)
    with pytest.raises(TypeError, match=r"grasps\[0\]"):
        fuse_profiles([b], correlation=corr)
    with pytest.raises(ValueError, match="empty"):
        fuse_profiles([], correlation=corr)
    assert ProfileCorrelation.from_dict(corr.to_dict()) == corr
    with pytest.raises(ValueError, match="'profiles' and 'matrix'"):
        ProfileCorrelation.from_dict({"profiles": ["a"]})


def _banks(n_obj: int, grasps: int, c: np.ndarray, seed: int = 0) -> dict[str, ProbeBank]:
    """Banks of one set of objects whose standardised errors share per-object biases correlated by c."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(2.0, 190.0, n_obj)
    shape = rng.integers(0, 3, n_obj)
    bias = rng.multivariate_normal(np.zeros(len(c)), c, size=n_obj)  # (n, profiles), Var = c[p, p]
    banks = {}
    for p, name in enumerate(("table1", "stair")):
        noise = rng.normal(0.0, math.sqrt(1.0 - c[p, p]), (n_obj, grasps))
        var = np.full((n_obj, grasps), 25.0)
        mean = k[:, None] + 5.0 * (bias[:, [p]] + noise)
        probs = np.full((n_obj, grasps, 3), 1 / 3)
        banks[name] = ProbeBank(k, shape, mean, var, probs, np.zeros((n_obj, grasps), dtype=np.uint64))
    return banks


def test_the_matrix_is_estimated_from_banks_of_the_same_objects():
    truth = np.array([[0.4, 0.15], [0.15, 0.3]])
    est = estimate_profile_correlation(_banks(3000, 6, truth))
    assert est.profiles == ("table1", "stair")
    np.testing.assert_allclose(np.array(est.matrix), truth, atol=0.04)
    other = _banks(50, 3, truth, seed=1)
    with pytest.raises(ValueError, match="different objects"):
        estimate_profile_correlation({"table1": _banks(50, 3, truth)["table1"], "stair": other["stair"]})


def test_an_estimate_that_is_not_semidefinite_is_shrunk_until_it_is():
    from decide.profile_fusion import shrunk_to_semidefinite

    raw = np.array([[0.05, 0.5, 0.0], [0.5, 0.05, 0.0], [0.0, 0.0, 0.3]])
    assert np.linalg.eigvalsh(raw).min() < 0
    fixed = shrunk_to_semidefinite(raw)
    assert np.linalg.eigvalsh(fixed).min() >= -1e-12
    np.testing.assert_array_equal(np.diag(fixed), np.diag(raw))
    assert 0.0 <= fixed[0, 1] <= 0.05 + 1e-12 and fixed[0, 1] == fixed[1, 0]  # |c01| <= sqrt(c00 c11)
    ok = np.array([[0.4, 0.1], [0.1, 0.3]])
    np.testing.assert_array_equal(shrunk_to_semidefinite(ok), ok)
    ProfileCorrelation(("a", "b", "c"), tuple(map(tuple, fixed)))  # accepted as a correlation
