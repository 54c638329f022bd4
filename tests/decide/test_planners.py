import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from decide import (
    PLANNERS,
    SHAPES,
    Belief,
    CostConfig,
    ExpectedCostPlanner,
    FixedProbesPlanner,
    Grip,
    GripConfig,
    OraclePlanner,
    Outcome,
    Planner,
    Reprobe,
    ThresholdPlanner,
    fuse,
    grip_outcome,
    grip_rule,
    make_planner,
)

from .strategies import beliefs, probabilities

PRIOR = Belief(99.0, 57.0**2, (1 / 3, 1 / 3, 1 / 3))
UNCERTAIN = Belief.from_std(60.0, 20.0, (1.0, 0.0, 0.0))


class CountingPlanner:
    """A user's planner, for the module:Class hook: probes ``n`` times, then grips 1 mm deep."""

    def __init__(self, n=2):
        self.n = n
        self.resets = 0

    def reset(self):
        self.resets += 1

    def decide(self, belief, probes_used):
        return Reprobe() if probes_used < self.n else Grip(0.001)


class NoDecide:
    def reset(self):
        pass


class NoReset:
    def decide(self, belief, probes_used):
        return Grip(0.001)


def test_actions():
    assert Reprobe() == Reprobe()
    assert Grip(0.002).depth_m == 0.002
    for bad in (0.0, -0.001, math.inf, math.nan):
        with pytest.raises(ValueError, match="grip depth"):
            Grip(bad)


@pytest.mark.parametrize(("name", "n"), [("single-shot", 1), ("fixed-2", 2), ("fixed-3", 3), ("fixed-5", 5)])
def test_fixed_planners_probe_exactly_n_times(name, n):
    planner = make_planner(name)
    planner.reset()
    assert planner.name == name
    for used in range(1, n):
        assert planner.decide(UNCERTAIN, used) == Reprobe()
    assert planner.decide(UNCERTAIN, n) == Grip(grip_rule(UNCERTAIN).depth_m)
    assert isinstance(planner.decide(UNCERTAIN, n + 3), Grip)


@settings(max_examples=50, deadline=None)
@given(beliefs(), st.integers(1, 8))
def test_threshold_planner_stops_at_the_maximum(belief, max_probes):
    # Thresholds nothing can meet: re-probe until the maximum, then grip by the grip rule.
    planner = ThresholdPlanner(max_std=1e-12, max_entropy=0.0, min_success=1.0, max_probes=max_probes)
    for used in range(1, max_probes):
        assert planner.decide(belief, used) == Reprobe()
    assert planner.decide(belief, max_probes) == Grip(grip_rule(belief).depth_m)
    assert planner.decide(belief, max_probes + 1) == Grip(grip_rule(belief).depth_m)


def test_threshold_planner_checks_each_threshold():
    b = Belief.from_std(60.0, 10.0, (0.9, 0.05, 0.05))
    p = grip_rule(b).p_success
    grip = Grip(grip_rule(b).depth_m)
    assert ThresholdPlanner(max_std=11.0, min_success=0.0).decide(b, 1) == grip
    assert ThresholdPlanner(max_std=9.0, min_success=0.0).decide(b, 1) == Reprobe()
    assert ThresholdPlanner(max_entropy=b.entropy + 1e-9, min_success=0.0).decide(b, 1) == grip
    assert ThresholdPlanner(max_entropy=b.entropy - 1e-9, min_success=0.0).decide(b, 1) == Reprobe()
    assert ThresholdPlanner(min_success=p - 1e-9).decide(b, 1) == grip
    assert ThresholdPlanner(min_success=p + 1e-9).decide(b, 1) == Reprobe()


def test_threshold_planner_refuses_bad_thresholds():
    for kwargs in ({"max_std": 0.0}, {"max_entropy": 1.5}, {"min_success": -0.1}, {"max_probes": 0}):
        with pytest.raises(ValueError):
            ThresholdPlanner(**kwargs)


@st.composite
def certain_beliefs(draw):
    """Sharp, shape-certain beliefs: the grip rule's success probability is ~1 at W = 2.25."""
    mu = draw(st.floats(2.0, 300.0))
    probs = [0.0] * len(SHAPES)
    probs[draw(st.integers(0, len(SHAPES) - 1))] = 1.0
    return Belief.from_std(mu, mu * draw(st.floats(1e-3, 0.08)), probs)


@settings(max_examples=60, deadline=None)
@given(certain_beliefs(), st.integers(1, 4), st.sampled_from([0.0, 0.5]), st.booleans())
def test_expected_cost_never_reprobes_a_near_certain_grip(belief, used, rho, with_prior):
    p_now = grip_rule(belief).p_success
    assume(p_now > 0.999)
    planner = ExpectedCostPlanner(rho=rho, prior=PRIOR if with_prior else None)
    assert planner.decide(belief, used) == Grip(grip_rule(belief).depth_m)
    # Even the cheapest probe cannot buy back more than the whole failure probability.
    assert planner.expected_drop(belief, used) <= 1.0 - p_now + 1e-9


def test_expected_cost_reprobes_only_when_worth_it():
    assert ExpectedCostPlanner().decide(UNCERTAIN, 1) == Reprobe()
    drop = ExpectedCostPlanner().expected_drop(UNCERTAIN, 1)
    assert 0.0 < drop < 1.0 - grip_rule(UNCERTAIN).p_success
    # A probe dearer than the predicted saving is not made.
    assert ExpectedCostPlanner(CostConfig(c_probe=drop * 1.01)).decide(UNCERTAIN, 1) == Grip(
        grip_rule(UNCERTAIN).depth_m
    )
    assert ExpectedCostPlanner(CostConfig(c_probe=drop * 0.99)).decide(UNCERTAIN, 1) == Reprobe()
    # Correlated probes tell less, so they are worth less.
    assert ExpectedCostPlanner(rho=0.8).expected_drop(UNCERTAIN, 1) < drop
    # At the maximum it grips whatever the belief.
    assert ExpectedCostPlanner(max_probes=3).decide(UNCERTAIN, 3) == Grip(grip_rule(UNCERTAIN).depth_m)


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.7])
@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("known_var", [True, False])
def test_preposterior_variance_is_the_fusion_layers(n, rho, known_var):
    grasp = Belief(60.0, 15.0**2, (0.6, 0.3, 0.1))
    planner = ExpectedCostPlanner(rho=rho, prior=PRIOR, probe_var=grasp.stiffness_var if known_var else None)
    now = fuse([grasp] * n, PRIOR, rho=rho)
    after = fuse([grasp] * (n + 1), PRIOR, rho=rho)
    sd, var = planner.preposterior(now, n)
    assert var == pytest.approx(after.stiffness_var, rel=1e-12)
    # Law of total variance: the next mean spreads by what the variance shrinks.
    assert sd**2 == pytest.approx(now.stiffness_var - after.stiffness_var, rel=1e-9)


def test_preposterior_of_an_uninformative_probe():
    planner = ExpectedCostPlanner(prior=PRIOR, probe_var=PRIOR.stiffness_var)
    assert planner.preposterior(UNCERTAIN, 1) == (0.0, UNCERTAIN.stiffness_var)
    assert planner.expected_drop(UNCERTAIN, 1) == 0.0
    assert planner.decide(UNCERTAIN, 1) == Grip(grip_rule(UNCERTAIN).depth_m)


def test_expected_drop_matches_simulated_probes_through_fuse():
    # Monte Carlo of the model the planner integrates by quadrature: the next grasp's mean z
    # is drawn from the predictive N(mu, s^2 + r), fused with decide.fuse (no prior, rho = 0;
    # uniform shape, so shape stays put), and gripped by the grip rule.
    rng = np.random.default_rng(3)
    now = Belief.from_std(60.0, 15.0, (0.7, 0.2, 0.1))
    r = 15.0**2
    planner = ExpectedCostPlanner(probe_var=r)
    p_now = grip_rule(now).p_success
    zs = rng.normal(now.stiffness_mean, math.sqrt(now.stiffness_var + r), size=2000)
    after = np.array([grip_rule(fuse([now, Belief(z, r, (1 / 3, 1 / 3, 1 / 3))])).p_success for z in zs])
    simulated = after.mean() - p_now
    se = after.std() / math.sqrt(len(after))
    assert abs(planner.expected_drop(now, 1) - simulated) < 4 * se


def test_quadrature_has_converged():
    coarse = ExpectedCostPlanner().expected_drop(UNCERTAIN, 1)
    fine = ExpectedCostPlanner(nodes=80).expected_drop(UNCERTAIN, 1)
    assert coarse == pytest.approx(fine, abs=1e-4)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("window", [1.5, 2.25, 4.0])
def test_oracle_always_succeeds(shape, window):
    cfg = GripConfig(window=window)
    planner = OraclePlanner(grip=cfg)
    for k in (1.0, 37.0, 197.0, 400.0):
        planner.reset()
        planner.observe_truth(k, shape)
        action = planner.decide(UNCERTAIN, 1)  # the belief is ignored
        assert grip_outcome(k, shape, action.depth_m, cfg) is Outcome.SUCCESS
        lo, hi = cfg.stiffness_window(shape, action.depth_m)
        assert math.log(k) == pytest.approx(0.5 * (math.log(lo) + math.log(hi)), rel=1e-12)


def test_oracle_truth_lifecycle():
    planner = OraclePlanner()
    with pytest.raises(RuntimeError, match="observe_truth"):
        planner.decide(UNCERTAIN, 1)
    planner.observe_truth(50.0, "box")
    assert isinstance(planner.decide(UNCERTAIN, 1), Grip)
    planner.reset()
    with pytest.raises(RuntimeError):
        planner.decide(UNCERTAIN, 1)
    fixed = make_planner("oracle", stiffness=50.0, shape="box")
    fixed.reset()
    assert fixed.decide(UNCERTAIN, 1) == Grip(GripConfig().centre_depth(50.0, "box"))
    with pytest.raises(ValueError, match="unknown shape"):
        planner.observe_truth(50.0, "cone")
    with pytest.raises(ValueError, match="stiffness"):
        planner.observe_truth(-1.0, "box")
    with pytest.raises(ValueError, match="both"):
        OraclePlanner(stiffness=50.0)


def test_registry_builds_every_planner():
    assert set(PLANNERS) == {"single-shot", "fixed-2", "fixed-3", "fixed-5", "threshold", "expected-cost", "oracle"}
    for name in PLANNERS:
        planner = make_planner(name)
        assert isinstance(planner, Planner)
        planner.reset()
        if name != "oracle":
            assert isinstance(planner.decide(UNCERTAIN, 1), Reprobe | Grip)


def test_registry_passes_keyword_arguments():
    planner = make_planner("threshold", min_success=0.25, max_probes=2)
    assert (planner.min_success, planner.max_probes) == (0.25, 2)
    assert make_planner("fixed-2", grip=GripConfig(window=4.0)).grip.window == 4.0
    assert isinstance(make_planner("expected-cost", rho=0.3), ExpectedCostPlanner)
    assert isinstance(make_planner("single-shot"), FixedProbesPlanner)


def test_user_planner_by_module_and_class():
    planner = make_planner(f"{__name__}:CountingPlanner", n=3)
    assert isinstance(planner, CountingPlanner) and planner.n == 3
    planner.reset()
    assert planner.decide(UNCERTAIN, 2) == Reprobe()
    assert planner.decide(UNCERTAIN, 3) == Grip(0.001)


@pytest.mark.parametrize(
    ("spec", "error", "fragment"),
    [
        ("nonexistent-planner", ValueError, "unknown planner"),
        ("no_such_module_xyz:Planner", ValueError, "cannot import module"),
        (f"{__name__}:Missing", ValueError, "no attribute"),
        (f"{__name__}:NoDecide", TypeError, r"without a decide\(\)"),
        (f"{__name__}:NoReset", TypeError, r"without a reset\(\)"),
        (f"{__name__}:PRIOR", TypeError, "not a class or factory"),
        (":Planner", ValueError, "unknown planner"),
    ],
)
def test_bad_planner_specs_refused(spec, error, fragment):
    with pytest.raises(error, match=fragment):
        make_planner(spec)


def test_decide_validates_its_arguments():
    for planner in (make_planner("single-shot"), make_planner("threshold"), make_planner("expected-cost")):
        for bad in (0, -1, 1.5, True):
            with pytest.raises(ValueError, match="probes_used"):
                planner.decide(UNCERTAIN, bad)
        with pytest.raises(TypeError, match="Belief"):
            planner.decide((60.0, 400.0, (1.0, 0.0, 0.0)), 1)
    with pytest.raises(TypeError):
        make_planner(3)


@settings(max_examples=40, deadline=None)
@given(beliefs(mean=(1.0, 300.0)), probabilities(), st.integers(1, 5))
def test_every_planner_answers_with_an_action(belief, probs, used):
    b = Belief(belief.stiffness_mean, belief.stiffness_var, probs)
    for name in ("single-shot", "fixed-3", "threshold", "expected-cost"):
        action = make_planner(name).decide(b, used)
        assert isinstance(action, Reprobe | Grip)
        if isinstance(action, Grip):
            assert 0 < action.depth_m < math.inf


def test_remembered_preposterior_expectations_are_keyed_by_the_planners_model():
    from decide.planners import clear_preposterior_cache

    b = Belief(5.0, 4.0, (0.1, 0.8, 0.1))
    clear_preposterior_cache()
    first = ExpectedCostPlanner(rho=0.3, nodes=4).expected_drop(b, 1)
    other = ExpectedCostPlanner(rho=0.3, nodes=16).expected_drop(b, 1)
    again = ExpectedCostPlanner(rho=0.3, nodes=4).expected_drop(b, 1)  # a remembered expectation
    clear_preposterior_cache()
    fresh = ExpectedCostPlanner(rho=0.3, nodes=4).expected_drop(b, 1)
    assert first == again == fresh and other != first
    assert ExpectedCostPlanner(rho=0.6, nodes=4).expected_drop(b, 1) != fresh  # another next-probe model
