import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.special import ndtr

from decide import (
    SHAPES,
    WINDOW_SWEEP,
    Belief,
    GripConfig,
    Outcome,
    grip_outcome,
    grip_rule,
    optimal_window_low,
    success_probability,
)

from .strategies import beliefs, probabilities

windows = st.sampled_from((*WINDOW_SWEEP, 1.2, 1.65, 8.0))


@st.composite
def moderate_beliefs(draw, rel=(3e-3, 2.0)):
    """Beliefs whose Gaussian keeps most of its mass at k > 0 (scipy's plain CDFs stay accurate)."""
    mu = draw(st.floats(1.0, 300.0))
    s = mu * math.exp(draw(st.floats(math.log(rel[0]), math.log(rel[1]))))
    return Belief.from_std(mu, s, draw(probabilities()))


def reference_probability(belief, depths, cfg):
    """P(success | d) straight from the definition: truncated-normal mass of each shape's window."""
    mu, s = belief.stiffness_mean, belief.std
    z = ndtr(mu / s)  # mass at k > 0
    total = np.zeros_like(depths)
    for p, f in zip(belief.shape_probs, cfg.f_hold_n, strict=True):
        lo = (f / depths - mu) / s
        hi = (cfg.window * f / depths - mu) / s
        total += p * np.where(lo > 0, ndtr(-lo) - ndtr(-hi), ndtr(hi) - ndtr(lo))
    return total / z


def brute_force_max(belief, cfg, n=100_001):
    """Largest reference probability over a wide log-spaced grid of depths."""
    scale = abs(belief.stiffness_mean) + 3 * belief.std
    k_lo = np.geomspace(1e-4 * scale, 3 * scale, n)
    best = -1.0
    for f in cfg.f_hold_n:  # a grid per shape's window edge, so each edge is resolved alike
        best = max(best, float(reference_probability(belief, f / k_lo, cfg).max()))
    return best


@settings(max_examples=60, deadline=None)
@given(moderate_beliefs(), windows)
def test_grip_rule_is_the_brute_force_maximum(belief, w):
    cfg = GripConfig(window=w)
    choice = grip_rule(belief, cfg)
    assert choice.depth_m > 0 and math.isfinite(choice.depth_m)
    assert choice.p_success == pytest.approx(
        float(reference_probability(belief, np.array([choice.depth_m]), cfg)[0]), abs=1e-12
    )
    assert choice.p_success >= brute_force_max(belief, cfg) - 1e-7


@settings(max_examples=40, deadline=None)
@given(st.floats(-300.0, -0.5), st.floats(0.5, 100.0), probabilities(), windows)
def test_grip_rule_for_mostly_negative_beliefs(mu, s, probs, w):
    # The Gaussian's k > 0 part is a far tail; the rule still gives a finite depth, at least
    # as good as any on a grid.
    cfg = GripConfig(window=w)
    belief = Belief.from_std(mu, s, probs)
    choice = grip_rule(belief, cfg)
    assert 0 < choice.depth_m < math.inf
    assert 0.0 <= choice.p_success <= 1.0
    k_opt = cfg.f_hold_n[0] / choice.depth_m
    depths = cfg.f_hold_n[0] / (k_opt * np.geomspace(1e-3, 1e3, 60_001))
    assert choice.p_success >= float(success_probability(belief, depths, cfg).max()) - 1e-9


@settings(max_examples=60, deadline=None)
@given(moderate_beliefs(rel=(0.02, 2.0)), windows, st.floats(1e-5, 1.0))
def test_success_probability_matches_the_definition(belief, w, d):
    cfg = GripConfig(window=w)
    depths = d * np.array([0.3, 1.0, 3.0])
    np.testing.assert_allclose(
        success_probability(belief, depths, cfg), reference_probability(belief, depths, cfg), rtol=1e-9, atol=1e-13
    )


def test_success_probability_matches_sampled_outcomes():
    # The grip rule's probability is the one outcome model's success rate under the belief.
    rng = np.random.default_rng(5)
    belief = Belief.from_std(20.0, 9.0, (0.5, 0.3, 0.2))
    choice = grip_rule(belief)
    n = 4000
    ks = stats.truncnorm.rvs(-20.0 / 9.0, np.inf, loc=20.0, scale=9.0, size=n, random_state=rng)
    shapes = rng.choice(len(SHAPES), size=n, p=belief.shape_probs)
    hits = sum(grip_outcome(k, SHAPES[s], choice.depth_m) is Outcome.SUCCESS for k, s in zip(ks, shapes, strict=True))
    sd = math.sqrt(choice.p_success * (1 - choice.p_success) / n)
    assert abs(hits / n - choice.p_success) < 4 * sd


def test_success_probability_shapes_and_edges():
    b = Belief(50.0, 25.0, (0.2, 0.3, 0.5))
    assert isinstance(success_probability(b, 0.0006), float)
    out = success_probability(b, np.full((2, 3), 0.0006))
    assert out.shape == (2, 3)
    assert success_probability(b, 0.0) == 0.0
    with pytest.raises(ValueError, match="depths"):
        success_probability(b, -0.001)
    with pytest.raises(ValueError, match="depths"):
        success_probability(b, [0.001, math.nan])


@settings(max_examples=60, deadline=None)
@given(st.floats(-50.0, 300.0), st.floats(0.05, 100.0), windows)
def test_closed_form_window_is_stationary_and_optimal(mu, s, w):
    k = optimal_window_low(mu, s, w)
    assert k > 0
    if mu > 0:
        alpha, beta = (k - mu) / s, (w * k - mu) / s
        # d/dk of Phi(beta) - Phi(alpha) vanishes: W phi(beta) = phi(alpha).
        # (rounding of alpha and beta, each ~mu / s, grows with their squares)
        assert beta**2 - alpha**2 == pytest.approx(2 * math.log(w), abs=1e-12 * (1 + alpha**2 + beta**2))
    grid = k * np.geomspace(0.9, 1.1, 2001)

    def mass(lo):
        return stats.norm.cdf(w * lo, mu, s) - stats.norm.cdf(lo, mu, s)

    assert mass(k) >= mass(grid).max() - 1e-12


@pytest.mark.parametrize("shape_index", range(3))
def test_one_possible_shape_uses_the_closed_form(shape_index):
    probs = [0.0, 0.0, 0.0]
    probs[shape_index] = 1.0
    b = Belief.from_std(80.0, 12.0, probs)
    choice = grip_rule(b)
    f = GripConfig().f_hold_n[shape_index]
    assert choice.depth_m == pytest.approx(f / optimal_window_low(80.0, 12.0, 2.25), rel=1e-12)


def test_sharp_belief_with_overlapping_windows_always_succeeds():
    # W = 2.25 exceeds the largest holding-force ratio (0.040 / 0.025 = 1.6): some depth holds
    # every shape at k = mu without crushing any.
    b = Belief.from_std(50.0, 0.05, (0.4, 0.35, 0.25))
    choice = grip_rule(b)
    assert choice.p_success == pytest.approx(1.0, abs=1e-9)
    assert all(grip_outcome(50.0, s, choice.depth_m) is Outcome.SUCCESS for s in SHAPES)


def test_sharp_belief_with_disjoint_windows_picks_the_best_overlap():
    # W = 1.5 < 1.6: no depth suits box and sphere at once. At k = mu the depth ranges
    # that succeed overlap for box+cylinder (mass 0.75) and cylinder+sphere (0.65); box+
    # cylinder wins, though neither per-shape optimum lies in it.
    cfg = GripConfig(window=1.5)
    b = Belief.from_std(50.0, 0.05, (0.4, 0.35, 0.25))
    choice = grip_rule(b, cfg)
    assert choice.p_success == pytest.approx(0.75, abs=1e-6)
    ok = {s: grip_outcome(50.0, s, choice.depth_m, cfg) is Outcome.SUCCESS for s in SHAPES}
    assert ok == {"cylinder": True, "box": True, "sphere": False}


def test_more_certain_belief_grips_more_surely():
    probs = (0.7, 0.2, 0.1)
    ps = [grip_rule(Belief.from_std(100.0, s, probs)).p_success for s in (40.0, 20.0, 10.0, 5.0)]
    assert ps == sorted(ps) and ps[0] < ps[-1]


def test_remembered_answers_are_keyed_by_belief_and_config():
    from decide.grip import best_log_inverse_depth, clear_grip_cache

    clear_grip_cache()
    b = Belief(40.0, 90.0, (0.2, 0.5, 0.3))
    for w in (1.5, 4.0, 1.5):  # the second 1.5 is a remembered answer; W = 4 must not be confused with it
        cfg = GripConfig(window=w)
        t, p = best_log_inverse_depth(b.stiffness_mean, b.std, b.shape_probs, cfg.f_hold_n, w)
        assert grip_rule(b, cfg) == (math.exp(-t), p)
    assert grip_rule(Belief(40.0, 91.0, (0.2, 0.5, 0.3))).p_success != grip_rule(b).p_success


@settings(max_examples=100, deadline=None)
@given(
    beliefs(mean=(-20.0, 300.0)),
    st.lists(st.floats(-50.0, 400.0), min_size=1, max_size=8),
    windows,  # the multimodal path (windows that cannot all overlap) too
)
def test_success_at_many_means_is_the_grip_rules_to_the_last_bit(belief, mus, window):
    from decide.grip import best_log_inverse_depth, best_success_at_means

    cfg = GripConfig(window=window)
    args = (belief.std, belief.shape_probs, cfg.f_hold_n, window)
    assert best_success_at_means(mus, *args) == tuple(best_log_inverse_depth(mu, *args)[1] for mu in mus)


@settings(max_examples=60, deadline=None)
@given(
    beliefs(mean=(-20.0, 300.0)),
    st.lists(st.floats(-50.0, 400.0), min_size=1, max_size=8),
    windows,
    st.randoms(use_true_random=False),
)
def test_success_at_means_asked_for_one_at_a_time_is_the_same_in_any_order(belief, mus, window, rnd):
    from decide.grip import BestSuccessAtMeans, best_log_inverse_depth

    cfg = GripConfig(window=window)
    args = (belief.std, belief.shape_probs, cfg.f_hold_n, window)
    lazy = BestSuccessAtMeans(mus, *args)
    order = list(range(len(mus)))
    rnd.shuffle(order)
    assert len(lazy) == len(mus)
    assert [lazy[i] for i in order] == [best_log_inverse_depth(mus[i], *args)[1] for i in order]
    assert lazy.all() == tuple(best_log_inverse_depth(mu, *args)[1] for mu in mus)
