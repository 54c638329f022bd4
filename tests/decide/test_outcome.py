import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import (
    ABSTAIN_COST_SWEEP,
    C_ABSTAIN,
    C_FAIL,
    C_PROBE,
    SHAPES,
    WINDOW_SWEEP,
    CostConfig,
    GripConfig,
    Outcome,
    contact_force,
    grip_outcome,
    realised_cost,
    realised_reward,
)

shapes = st.sampled_from(SHAPES)
stiffness = st.floats(0.5, 500.0)
depths = st.floats(1e-6, 0.2)


def test_defaults_are_the_issues():
    cfg = GripConfig()
    assert {s: cfg.f_hold(s) for s in SHAPES} == {"cylinder": 0.030, "box": 0.040, "sphere": 0.025}
    assert cfg.window == 2.25
    assert WINDOW_SWEEP == (1.5, 2.25, 4.0)
    assert CostConfig() == CostConfig(c_probe=0.05, c_fail=1.0)
    assert (C_PROBE, C_FAIL) == (0.05, 1.0)


def test_hookes_law():
    assert contact_force(200.0, 0.001) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="stiffness"):
        contact_force(0.0, 0.001)
    with pytest.raises(ValueError, match="depth"):
        contact_force(10.0, -0.001)


@pytest.mark.parametrize("shape", SHAPES)
def test_outcome_at_the_window_edges(shape):
    cfg = GripConfig()
    f = cfg.f_hold(shape)
    d = 1.0  # k d == k exactly: the comparisons are at the force thresholds themselves
    assert grip_outcome(f, shape, d) is Outcome.SUCCESS  # k d >= F_hold holds
    assert grip_outcome(f * (1 - 1e-9), shape, d) is Outcome.DROP
    assert grip_outcome(cfg.window * f, shape, d) is Outcome.SUCCESS  # crush needs k d > W F_hold
    assert grip_outcome(cfg.window * f * (1 + 1e-9), shape, d) is Outcome.CRUSH
    assert grip_outcome(50.0, shape, 0.0) is Outcome.DROP  # no squeeze, no hold


@settings(max_examples=200, deadline=None)
@given(stiffness, shapes, depths, st.sampled_from(WINDOW_SWEEP))
def test_outcome_matches_the_stiffness_window(k, shape, d, w):
    cfg = GripConfig(window=w)
    lo, hi = cfg.stiffness_window(shape, d)
    assert hi == pytest.approx(w * lo)
    outcome = grip_outcome(k, shape, d, cfg)
    # Away from the edges (rounding of k d vs F / d), the window decides.
    if k < lo * (1 - 1e-12):
        assert outcome is Outcome.DROP
    elif k > hi * (1 + 1e-12):
        assert outcome is Outcome.CRUSH
    elif lo * (1 + 1e-12) < k < hi * (1 - 1e-12):
        assert outcome is Outcome.SUCCESS


@settings(max_examples=100, deadline=None)
@given(stiffness, shapes, st.sampled_from(WINDOW_SWEEP))
def test_centre_depth_sits_mid_window_in_log_space(k, shape, w):
    cfg = GripConfig(window=w)
    d = cfg.centre_depth(k, shape)
    lo, hi = cfg.stiffness_window(shape, d)
    assert k / lo == pytest.approx(hi / k, rel=1e-12)
    assert grip_outcome(k, shape, d, cfg) is Outcome.SUCCESS
    # A relative stiffness error just under sqrt(W) still succeeds; just over it fails.
    assert grip_outcome(k, shape, cfg.centre_depth(k * math.sqrt(w) * 0.999, shape), cfg) is Outcome.SUCCESS
    assert grip_outcome(k, shape, cfg.centre_depth(k * math.sqrt(w) * 1.001, shape), cfg) is Outcome.DROP


def test_bad_config_and_arguments_refused():
    with pytest.raises(ValueError, match="window"):
        GripConfig(window=1.0)
    with pytest.raises(ValueError, match="window"):
        GripConfig(window=math.nan)
    with pytest.raises(ValueError, match="one force per shape"):
        GripConfig(f_hold_n=(0.03, 0.04))
    with pytest.raises(ValueError, match=r"f_hold_n\['box'\]"):
        GripConfig(f_hold_n=(0.03, -0.04, 0.025))
    with pytest.raises(ValueError, match="unknown shape"):
        grip_outcome(10.0, "cone", 0.001)
    with pytest.raises(ValueError, match="stiffness"):
        grip_outcome(-1.0, "box", 0.001)
    with pytest.raises(ValueError, match="depth"):
        grip_outcome(1.0, "box", math.inf)
    with pytest.raises(ValueError, match="depth must be > 0"):
        GripConfig().stiffness_window("box", 0.0)
    with pytest.raises(ValueError, match="c_probe"):
        CostConfig(c_probe=-0.01)
    with pytest.raises(ValueError, match="c_fail"):
        CostConfig(c_fail=math.inf)


def test_reward_counts_every_probe():
    assert realised_reward(Outcome.SUCCESS, 1) == pytest.approx(1 - C_PROBE)
    assert realised_reward("success", 3) == pytest.approx(1 - 3 * C_PROBE)
    assert realised_reward(Outcome.CRUSH, 2) == pytest.approx(-2 * C_PROBE - C_FAIL)
    assert realised_reward("drop", 5, CostConfig(c_probe=0.1, c_fail=2.0)) == pytest.approx(-0.5 - 2.0)
    assert realised_cost(Outcome.DROP, 0) == C_FAIL
    with pytest.raises(ValueError):
        realised_reward("slip", 1)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="probes_used"):
            realised_cost(Outcome.SUCCESS, bad)


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(list(Outcome)), st.integers(0, 10), st.floats(0, 1), st.floats(1e-3, 5), st.floats(1e-3, 1))
def test_reward_is_success_minus_cost(outcome, n, c_probe, c_fail, abstain_share):
    costs = CostConfig(c_probe, c_fail, c_abstain=abstain_share * c_fail)
    success = 1.0 if outcome is Outcome.SUCCESS else 0.0
    assert realised_reward(outcome, n, costs) == pytest.approx(success - realised_cost(outcome, n, costs))
    assert realised_cost(outcome, n + 1, costs) - realised_cost(outcome, n, costs) == pytest.approx(c_probe)


def test_the_hand_over_costs_c_abstain_and_is_neither_success_nor_failure():
    assert (C_ABSTAIN, ABSTAIN_COST_SWEEP) == (0.3, (0.1, 0.3, 0.5))
    assert CostConfig().c_abstain == 0.3
    assert realised_cost(Outcome.ABSTAIN, 2) == pytest.approx(2 * C_PROBE + C_ABSTAIN)
    assert realised_cost("abstain", 1, CostConfig(c_abstain=0.1)) == pytest.approx(C_PROBE + 0.1)
    assert realised_reward(Outcome.ABSTAIN, 3) == pytest.approx(-(3 * C_PROBE + C_ABSTAIN))  # no success
    assert not Outcome.ABSTAIN.failed and not Outcome.SUCCESS.failed
    assert Outcome.CRUSH.failed and Outcome.DROP.failed


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"c_abstain": 0.0}, r"c_abstain must be a cost in \(0, c_fail\] = \(0, 1\], got 0.0"),
        ({"c_abstain": -0.1}, "c_abstain must be a finite cost >= 0"),
        ({"c_abstain": 1.5}, r"c_abstain must be a cost in \(0, c_fail\]"),
        ({"c_abstain": 0.3, "c_fail": 0.2}, r"\(0, 0.2\], got 0.3"),
        ({"c_abstain": math.nan}, "c_abstain must be a finite cost"),
        ({"c_abstain": math.inf}, "c_abstain must be a finite cost"),
        ({"c_abstain": True}, "c_abstain must be a real number"),
        ({"c_abstain": "0.3"}, "c_abstain must be a real number"),
        ({"c_probe": "0.05"}, "c_probe must be a real number"),
    ],
)
def test_bad_costs_are_refused(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        CostConfig(**kwargs)


def test_abstaining_at_most_a_failures_cost_is_allowed():
    assert CostConfig(c_abstain=1.0).c_abstain == 1.0
    assert CostConfig(c_fail=2.0, c_abstain=2.0).c_abstain == 2.0


def test_a_probe_costs_in_proportion_to_its_duration():
    from decide.outcome import PROBE_DURATION_S

    costs = CostConfig(c_probe=0.05)
    assert costs.probe_cost(PROBE_DURATION_S) == pytest.approx(0.05)
    assert costs.probe_cost(1.1) == pytest.approx(0.025) and costs.probe_cost(4.4) == pytest.approx(0.1)
    for bad in (0.0, -1.0, math.nan, math.inf, True, "2.2"):
        with pytest.raises(ValueError, match="duration"):
            costs.probe_cost(bad)
