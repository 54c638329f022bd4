import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from decide import (
    C_ABSTAIN,
    C_FAIL,
    DEFAULT_ABSTAIN_BELOW,
    PLANNERS,
    SHAPES,
    Abstain,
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
from decide.grip import best_success_at_means
from decide.planners import QUADRATURE_NODES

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
    # Thresholds nothing can meet: re-probe until the maximum, then grip by the grip rule
    # (without the hand-over's floor: test_threshold_floor_turns_grips_into_abstentions).
    planner = ThresholdPlanner(
        max_std=1e-12, max_entropy=0.0, min_success=1.0, max_probes=max_probes, abstain_below=0.0
    )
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
    # The two-way rule (no hand-over): re-probe iff the predicted drop in failure cost > c_probe.
    assert ExpectedCostPlanner(abstain=False).decide(UNCERTAIN, 1) == Reprobe()
    drop = ExpectedCostPlanner(abstain=False).expected_drop(UNCERTAIN, 1)
    assert 0.0 < drop < 1.0 - grip_rule(UNCERTAIN).p_success
    # A probe dearer than the predicted saving is not made.
    assert ExpectedCostPlanner(CostConfig(c_probe=drop * 1.01), abstain=False).decide(UNCERTAIN, 1) == Grip(
        grip_rule(UNCERTAIN).depth_m
    )
    assert ExpectedCostPlanner(CostConfig(c_probe=drop * 0.99), abstain=False).decide(UNCERTAIN, 1) == Reprobe()
    # Correlated probes tell less, so they are worth less.
    assert ExpectedCostPlanner(rho=0.8).expected_drop(UNCERTAIN, 1) < drop
    # At the maximum it grips whatever the belief.
    assert ExpectedCostPlanner(max_probes=3, abstain=False).decide(UNCERTAIN, 3) == Grip(grip_rule(UNCERTAIN).depth_m)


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
    assert set(PLANNERS) == {
        "single-shot",
        "fixed-2",
        "fixed-3",
        "fixed-5",
        "threshold",
        "threshold-no-abstain",
        "expected-cost",
        "expected-cost-no-abstain",
        "oracle",
    }
    for name in PLANNERS:
        planner = make_planner(name)
        assert isinstance(planner, Planner)
        planner.reset()
        if name != "oracle":
            assert isinstance(planner.decide(UNCERTAIN, 1), Reprobe | Grip | Abstain)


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
    for name in PLANNERS:
        if name == "oracle":
            continue
        action = make_planner(name).decide(b, used)
        assert isinstance(action, Reprobe | Grip | Abstain)
        if isinstance(action, Grip):
            assert 0 < action.depth_m < math.inf
        if name.endswith("-no-abstain") or name.startswith(("single-shot", "fixed-")):
            assert not isinstance(action, Abstain)  # the baselines never hand over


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


class HandOver:
    """A user's planner that hands every object over after ``n`` probes (the module:Class hook)."""

    def __init__(self, n=1):
        self.n = n

    def reset(self):
        pass

    def decide(self, belief, probes_used):
        return Reprobe() if probes_used < self.n else Abstain()


def _scored(belief, shift):
    return Belief(belief.stiffness_mean, belief.stiffness_var, belief.shape_probs, shift)


def test_abstain_is_a_plain_value():
    assert Abstain() == Abstain() and hash(Abstain()) == hash(Abstain()) and Abstain() != Reprobe()


def test_the_threshold_planners_default_floor_is_the_default_costs_break_even():
    assert DEFAULT_ABSTAIN_BELOW == pytest.approx(1 - C_ABSTAIN / C_FAIL) and DEFAULT_ABSTAIN_BELOW == 0.7
    assert ThresholdPlanner().abstain_below == DEFAULT_ABSTAIN_BELOW and ThresholdPlanner().max_shift is None
    assert make_planner("threshold-no-abstain").abstain_below == 0.0
    assert make_planner("threshold").name == "threshold"
    assert make_planner("threshold-no-abstain").name == "threshold-no-abstain"
    assert make_planner("expected-cost").abstain and not make_planner("expected-cost-no-abstain").abstain
    assert make_planner("expected-cost-no-abstain").name == "expected-cost-no-abstain"


def test_threshold_floor_turns_grips_into_abstentions():
    p = grip_rule(UNCERTAIN).p_success  # ~0.78
    grip = Grip(grip_rule(UNCERTAIN).depth_m)
    at_max = {"min_success": 1.0, "max_probes": 2}
    assert ThresholdPlanner(abstain_below=p + 1e-9, **at_max).decide(UNCERTAIN, 2) == Abstain()
    assert ThresholdPlanner(abstain_below=p - 1e-9, **at_max).decide(UNCERTAIN, 2) == grip
    assert ThresholdPlanner(abstain_below=p + 1e-9, **at_max).decide(UNCERTAIN, 1) == Reprobe()  # not yet at max
    # Where every threshold is met early, the floor still holds: no grip below it.
    assert ThresholdPlanner(min_success=0.5, abstain_below=p + 1e-9).decide(UNCERTAIN, 1) == Abstain()
    assert ThresholdPlanner(min_success=0.5, abstain_below=0.0).decide(UNCERTAIN, 1) == grip


@settings(max_examples=80, deadline=None)
@given(beliefs(), st.integers(1, 6), st.floats(0.0, 1.0), st.sampled_from([0.3, 0.9, 0.999]))
def test_the_floor_never_changes_when_the_threshold_planner_reprobes(belief, used, floor, min_success):
    base = ThresholdPlanner(min_success=min_success, max_probes=4, abstain_below=0.0).decide(belief, used)
    action = ThresholdPlanner(min_success=min_success, max_probes=4, abstain_below=floor).decide(belief, used)
    if isinstance(base, Reprobe):
        assert action == base
    else:
        assert action == (Abstain() if grip_rule(belief).p_success < floor else base)


def test_threshold_hands_an_unfamiliar_object_over_at_once():
    planner = ThresholdPlanner(min_success=0.0, max_shift=2.0, abstain_below=0.0)
    assert planner.decide(_scored(UNCERTAIN, 2.5), 1) == Abstain()  # above the bound: before any other check
    assert isinstance(planner.decide(_scored(UNCERTAIN, 2.0), 1), Grip)  # at the bound: familiar enough
    assert isinstance(planner.decide(UNCERTAIN, 1), Grip)  # no score: never refused by the bound
    assert isinstance(ThresholdPlanner(min_success=0.0, abstain_below=0.0).decide(_scored(UNCERTAIN, 99.0), 1), Grip)


def test_expected_cost_hands_an_unfamiliar_object_over_at_once():
    sharp = Belief.from_std(60.0, 1.0, (1.0, 0.0, 0.0), shift=4.0)
    assert isinstance(ExpectedCostPlanner().decide(sharp, 1), Grip)  # the shift score alone is no reason
    assert ExpectedCostPlanner(max_shift=3.0).decide(sharp, 1) == Abstain()
    assert ExpectedCostPlanner(max_shift=3.0, abstain=False).decide(sharp, 1) == Abstain()  # the bound is a hand-over
    assert isinstance(ExpectedCostPlanner(max_shift=3.0).decide(_scored(sharp, None), 1), Grip)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"abstain_below": -0.1}, "abstain_below must be a probability"),
        ({"abstain_below": 1.5}, "abstain_below must be a probability"),
        ({"abstain_below": math.nan}, "abstain_below must be a probability"),
        ({"abstain_below": "0.5"}, "abstain_below must be a probability"),
        ({"max_shift": -1.0}, "max_shift must be a finite shift score"),
        ({"max_shift": math.inf}, "max_shift must be a finite shift score"),
        ({"max_shift": True}, "max_shift must be a finite shift score"),
    ],
)
def test_bad_hand_over_settings_are_refused(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        ThresholdPlanner(**kwargs)
    if "max_shift" in kwargs:
        with pytest.raises(ValueError, match=fragment):
            ExpectedCostPlanner(**kwargs)
    with pytest.raises(ValueError, match="abstain must be True or False"):
        ExpectedCostPlanner(abstain=1)


@settings(max_examples=60, deadline=None)
@given(beliefs(mean=(0.5, 250.0)), st.floats(0.02, 1.0))
def test_at_its_maximum_expected_cost_ends_by_the_cheaper_of_grip_and_hand_over(belief, c_abstain):
    costs = CostConfig(c_abstain=c_abstain)
    choice = grip_rule(belief)
    action = ExpectedCostPlanner(costs, max_probes=2).decide(belief, 2)
    if c_abstain < costs.c_fail * (1.0 - choice.p_success):
        assert action == Abstain()
    else:
        assert action == Grip(choice.depth_m)
    # without the hand-over it grips there, at the same depth
    assert ExpectedCostPlanner(costs, max_probes=2, abstain=False).decide(belief, 2) == Grip(choice.depth_m)


@settings(max_examples=60, deadline=None)
@given(beliefs(mean=(0.5, 250.0)), st.integers(1, 3), st.sampled_from([0.0, 0.3]), st.floats(0.02, 1.0))
def test_the_three_way_choice_is_the_cheapest_by_its_own_expectations(belief, used, rho, c_abstain):
    costs = CostConfig(c_abstain=c_abstain)
    planner = ExpectedCostPlanner(costs, rho=rho, prior=PRIOR)
    grip_cost = costs.c_fail * (1.0 - grip_rule(belief).p_success)
    stop = min(grip_cost, c_abstain)
    saving = planner.expected_saving(belief, used)
    action = planner.decide(belief, used)
    assert saving >= -1e-9 and saving <= stop + 1e-9  # a probe cannot cost more than nothing, nor save more than all
    if isinstance(action, Reprobe):
        assert saving > costs.c_probe
    else:
        assert (saving <= costs.c_probe) or stop <= costs.c_probe
        assert isinstance(action, Abstain) == (c_abstain < grip_cost)


@settings(max_examples=60, deadline=None)
@given(beliefs(mean=(0.5, 250.0)), st.integers(1, 3), st.sampled_from([0.0, 0.3]))
def test_a_hand_over_as_dear_as_a_failure_is_never_chosen_and_leaves_the_two_way_rule(belief, used, rho):
    costs = CostConfig(c_abstain=1.0)  # = c_fail: abstaining never saves anything
    three = ExpectedCostPlanner(costs, rho=rho, prior=PRIOR)
    two = ExpectedCostPlanner(costs, rho=rho, prior=PRIOR, abstain=False)
    saving, drop = three.expected_saving(belief, used), two.expected_drop(belief, used)
    assert saving == pytest.approx(drop, abs=1e-12)
    assume(abs(drop - costs.c_probe) > 1e-9)  # rounding may split an exact tie
    assert three.decide(belief, used) == two.decide(belief, used)


def test_expected_saving_matches_simulated_probes_through_fuse():
    # Monte Carlo of the three-way model: the next grasp's mean from the predictive, fused by
    # decide.fuse, then the cheaper end; against the planner's quadrature.
    rng = np.random.default_rng(4)
    now = Belief.from_std(60.0, 18.0, (0.7, 0.2, 0.1))
    r = 18.0**2
    costs = CostConfig(c_abstain=0.2)
    planner = ExpectedCostPlanner(costs, probe_var=r)
    stop = min(1.0 - grip_rule(now).p_success, 0.2)
    zs = rng.normal(now.stiffness_mean, math.sqrt(now.stiffness_var + r), size=2000)
    after = np.array(
        [min(1.0 - grip_rule(fuse([now, Belief(z, r, (1 / 3, 1 / 3, 1 / 3))])).p_success, 0.2) for z in zs]
    )
    simulated = stop - after.mean()
    se = after.std() / math.sqrt(len(after))
    saving = planner.expected_saving(now, 1)
    assert abs(saving - simulated) < 4 * se
    # and it is not the two-way drop in failure cost: the hand-over caps what a grip can lose
    assert abs(saving - planner.expected_drop(now, 1)) > 8 * se


def test_a_user_planner_may_hand_over():
    planner = make_planner(f"{__name__}:HandOver", n=2)
    assert planner.decide(UNCERTAIN, 1) == Reprobe() and planner.decide(UNCERTAIN, 2) == Abstain()


@settings(max_examples=30, deadline=None)
@given(beliefs(), st.floats(0.0, 100.0), st.integers(1, 5))
def test_the_oracle_never_hands_over(belief, shift, used):
    planner = OraclePlanner(50.0, "box")
    assert isinstance(planner.decide(_scored(belief, shift), used), Grip)


@settings(max_examples=60, deadline=None)
@given(beliefs(mean=(0.5, 250.0)), st.floats(0.0, 1.0), st.integers(1, 3))
def test_expected_costs_floor_ends_by_handing_over_only_below_it(belief, floor, used):
    choice = grip_rule(belief)
    assume(abs(choice.p_success - floor) > 1e-9)
    planner = ExpectedCostPlanner(max_probes=3, prior=PRIOR, rho=0.3, abstain_below=floor)
    at_max = planner.decide(belief, 3)
    assert at_max == (Abstain() if choice.p_success < floor else Grip(choice.depth_m))
    action = planner.decide(belief, used)
    if not isinstance(action, Reprobe):  # ending early ends the same way
        assert action == at_max
    # a probe saves what the floor's end costs now less what it is expected to cost after it
    end = lambda p: 0.3 if p < floor else 1.0 - p  # noqa: E731  (the default costs)
    sd, var = planner.preposterior(belief, used)
    if sd > 0.0:
        nodes, weights = np.polynomial.hermite_e.hermegauss(QUADRATURE_NODES)
        cfg = GripConfig()
        means = [belief.stiffness_mean + sd * x for x in nodes]
        after = best_success_at_means(means, math.sqrt(var), belief.shape_probs, cfg.f_hold_n, cfg.window)
        want = end(choice.p_success) - sum(w * end(p) for p, w in zip(after, weights / weights.sum(), strict=True))
        assert planner.expected_saving(belief, used) == pytest.approx(want, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(beliefs(mean=(0.5, 250.0)), st.integers(1, 3))
def test_a_floor_at_the_break_even_is_the_planner_without_one(belief, used):
    free = ExpectedCostPlanner(prior=PRIOR, rho=0.3)
    even = ExpectedCostPlanner(prior=PRIOR, rho=0.3, abstain_below=0.7)  # 1 - c_abstain / c_fail
    assume(abs(grip_rule(belief).p_success - 0.7) > 1e-9)
    assert even.decide(belief, used) == free.decide(belief, used)
    assert even.expected_saving(belief, used) == pytest.approx(free.expected_saving(belief, used), abs=1e-12)


def test_expected_costs_floor_needs_the_hand_over_and_a_probability():
    with pytest.raises(ValueError, match="abstain_below is a floor of the hand-over: it needs abstain=True"):
        ExpectedCostPlanner(abstain=False, abstain_below=0.5)
    for bad in (-0.1, 1.5, float("nan"), "0.5"):
        with pytest.raises(ValueError, match="abstain_below must be a probability"):
            ExpectedCostPlanner(abstain_below=bad)


def _decide_by_the_whole_quadrature(planner: ExpectedCostPlanner, belief: Belief, used: int):
    """The expected-cost rule as its docstring states it, every node of the quadrature summed."""
    costs, choice = planner.costs, grip_rule(belief, planner.grip)
    grip_cost = costs.c_fail * (1.0 - choice.p_success)
    if not planner.abstain:
        if used >= planner.max_probes or grip_cost <= costs.c_probe:
            return Grip(choice.depth_m)
        return Reprobe() if planner.expected_drop(belief, used) > costs.c_probe else Grip(choice.depth_m)
    hand_over = planner._hands_over(choice.p_success)
    stop = Abstain() if hand_over else Grip(choice.depth_m)
    if used >= planner.max_probes or (costs.c_abstain if hand_over else grip_cost) <= costs.c_probe:
        return stop
    return Reprobe() if planner.expected_saving(belief, used) > costs.c_probe else stop


@settings(max_examples=200, deadline=None)
@given(
    beliefs(mean=(0.5, 250.0), var=(1.0, 1e4)),
    st.integers(1, 4),
    st.floats(1e-4, 0.3),
    st.floats(0.0, 0.8),
    st.sampled_from(["two-way", "three-way", "floor"]),
)
def test_a_decision_settled_from_a_few_nodes_is_the_whole_quadratures(belief, used, c_probe, rho, ends):
    # The planner stops working nodes out once the bounds from those it has settle the answer.
    planner = ExpectedCostPlanner(
        CostConfig(c_probe=c_probe),
        rho=rho,
        prior=PRIOR,
        abstain=ends != "two-way",
        abstain_below=0.8 if ends == "floor" else None,
    )
    action = planner.decide(belief, used)
    assert action == _decide_by_the_whole_quadrature(planner, belief, used)
    planner.bounded = False
    assert planner.decide(belief, used) == action
    with pytest.raises(ValueError, match="bounded must be True or False"):
        ExpectedCostPlanner(bounded=None)
