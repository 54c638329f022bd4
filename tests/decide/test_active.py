"""Active probing: the planner that picks a probe profile, its error model, the loop and the environment."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import example, given, settings
from hypothesis import strategies as st

import decide
from decide import (
    SHAPES,
    Abstain,
    BankSource,
    Belief,
    CostConfig,
    ExpectedCostPlanner,
    FixedProbesPlanner,
    Grip,
    GripConfig,
    Outcome,
    ProbeBank,
    ProfileBanks,
    ProfileCorrelation,
    ThresholdPlanner,
    fuse,
    fuse_profiles,
    grip_outcome,
    grip_rule,
    run_policy,
)
from decide.active import (
    MAX_KNOTS,
    MSE_FLOOR,
    ActivePlanner,
    ActiveResult,
    Probe,
    ProfileErrorModel,
    SingleProfile,
    active_cost,
    run_active_object,
    run_active_policy,
)
from decide.env import ActiveRegraspEnv
from decide.planners import DEFAULT_MAX_PROBES

from .strategies import beliefs

PRIOR_META = {"k_mean": 99.0, "k_var": 3332.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}
PRIOR = Belief(99.0, 3332.0, (1 / 3, 1 / 3, 1 / 3))


def objects(n=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(5.0, 195.0, n), rng.integers(0, len(SHAPES), n)


def profile_bank(k, shape, profile=None, *, probes=5, rho=0.3, rel_sd=0.25, seed=0) -> ProbeBank:
    """Random grasps of the objects (k, shape), errors equicorrelated at rho; ``profile`` None: Table 1's."""
    rng = np.random.default_rng(seed)
    n = len(k)
    sd = rel_sd * k[:, None] * np.exp(0.1 * rng.normal(size=(n, probes)))
    z = np.sqrt(rho) * rng.normal(size=(n, 1)) + np.sqrt(1 - rho) * rng.normal(size=(n, probes))
    probs = np.full((n, probes, len(SHAPES)), 0.1)
    probs[np.arange(n), :, shape] = 0.8
    meta = {"prior": PRIOR_META, "rho": rho, "probes": probes}
    if profile is not None:
        meta["profile"] = profile
    seeds = np.arange(n * probes, dtype=np.uint64).reshape(n, probes)
    return ProbeBank(k, shape.astype(np.int8), k[:, None] + sd * z, sd**2, probs, seeds, meta)


K, SHAPE = objects()
TABLE1 = profile_bank(K, SHAPE, None, rho=0.3, seed=1)
SLOW = profile_bank(K, SHAPE, "slow", rho=0.2, rel_sd=0.1, seed=2)
CORR = ProfileCorrelation(("table1", "slow"), ((0.3, 0.1), (0.1, 0.2)))
DURATIONS = {"table1": 2.2, "slow": 4.4}


@pytest.fixture(scope="module")
def two():
    return ProfileBanks([TABLE1, SLOW], correlation=CORR, durations=DURATIONS)


@pytest.fixture(scope="module")
def errors(two):
    return ProfileErrorModel.fit(two)


def flat_model(variances: dict[str, float]) -> ProfileErrorModel:
    """Each profile's grasps err by the same mean squared error at every stiffness."""
    names = tuple(variances)
    return ProfileErrorModel(names, (0.0, math.log(200.0)), tuple((math.log(variances[p]),) * 2 for p in names))


RULE = object()
"""In a :class:`Script`: grip at the grip rule's depth for the belief asked about (what the env's grip does)."""


class Script:
    """A planner that answers the given actions in turn, then the last one for ever."""

    def __init__(self, *actions):
        self.actions = actions
        self.asked = 0

    def reset(self):
        self.asked = 0

    def decide(self, belief, grasps=()):
        action = self.actions[min(self.asked, len(self.actions) - 1)]
        self.asked += 1
        return Grip(grip_rule(belief).depth_m) if action is RULE else action


# --- SingleProfile: any single-profile planner, in the active loop --------------------------------------


@pytest.mark.parametrize(
    "make",
    [
        lambda: ThresholdPlanner(min_success=0.9),
        lambda: ThresholdPlanner(max_std=8.0, min_success=0.8, abstain_below=0.0),
        lambda: ExpectedCostPlanner(rho=0.3, prior=PRIOR),
        lambda: ExpectedCostPlanner(rho=0.3, prior=PRIOR, abstain=False),
        lambda: FixedProbesPlanner(2),
    ],
    ids=["threshold", "threshold-std", "expected-cost", "expected-cost-no-abstain", "fixed-2"],
)
def test_single_profile_in_the_active_loop_is_the_closed_loop(make, two):
    want = run_policy(make(), BankSource(TABLE1))
    one = ProfileBanks([TABLE1])
    for source in (one, two):  # a second profile's bank, never probed, changes nothing
        got = run_active_policy(SingleProfile(make(), "table1"), source)
        assert [(r.obj, r.probes, r.outcome, r.cost, r.depth_m) for r in got] == [
            (r.obj, r.probes, r.outcome, r.cost, r.depth_m) for r in want
        ]
        assert all(isinstance(r, ActiveResult) and r.profiles == ("table1",) * r.probes for r in got)
    assert len({r.probes for r in want}) > 1 or make().__class__ is FixedProbesPlanner  # the planners do differ


def test_single_profile_probes_first_and_names_itself():
    wrapped = SingleProfile(FixedProbesPlanner(3), "slow")
    assert wrapped.decide(PRIOR, ()) == Probe("slow")
    b = Belief(50.0, 25.0, (0.8, 0.1, 0.1))
    assert wrapped.decide(b, [("slow", b)]) == Probe("slow")
    assert isinstance(wrapped.decide(b, [("slow", b)] * 3), Grip)
    assert wrapped.name == "fixed-3@slow" and "slow" in repr(wrapped)
    with pytest.raises(TypeError, match="decide\\(\\) and reset\\(\\)"):
        SingleProfile(object(), "slow")
    with pytest.raises(ValueError, match="names its profile"):
        SingleProfile(FixedProbesPlanner(3), "")


# --- ActivePlanner's preposterior -----------------------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(1, 4),
    rho=st.sampled_from([0.0, 0.1, 0.3, 0.6, 0.9]) | st.floats(0.0, 0.9),
    log_v=st.floats(math.log(1.0), math.log(0.9 * PRIOR.stiffness_var)),
    means=st.lists(st.floats(-10.0, 250.0), min_size=4, max_size=4),
    with_prior=st.booleans(),
)
def test_one_profile_preposterior_is_the_expected_cost_planners(n, rho, log_v, means, with_prior):
    v = math.exp(log_v)
    prior = PRIOR if with_prior else None
    corr = ProfileCorrelation.single("table1", rho)
    grasps = [("table1", Belief(m, v, (0.6, 0.3, 0.1))) for m in means[:n]]
    fused = fuse_profiles(grasps, prior, correlation=corr)
    planner = ActivePlanner(flat_model({"table1": v}), corr, prior)  # the next grasp errs as the grasps report
    got = planner.preposterior(fused, grasps, "table1")
    want = ExpectedCostPlanner(rho=rho, prior=prior, probe_var=v).preposterior(fused, n)
    assert got == pytest.approx(want, rel=1e-12)


@st.composite
def correlations(draw, names):
    """A random valid correlation over ``names``: C = A A^T, scaled so its largest diagonal entry is below 1."""
    n, m = len(names), draw(st.integers(1, 3))
    a = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=n * m, max_size=n * m))).reshape(n, m)
    c = a @ a.T
    c = 0.5 * (c + c.T)
    top = float(np.diag(c).max())
    if top > 1e-6:  # a tinier (subnormal) diagonal would overflow the scaling: take it as no correlation
        c = c * (draw(st.floats(0.05, 0.9)) / top)
    else:
        c = np.zeros_like(c)
    return ProfileCorrelation(names, tuple(tuple(float(v) for v in row) for row in c))


NAMES = ("a", "b", "c")


@settings(max_examples=80, deadline=None)
@given(
    corr=correlations(NAMES),
    made=st.lists(st.tuples(st.sampled_from(NAMES), st.floats(math.log(1.0), math.log(1e4))), max_size=4),
    mse=st.tuples(*[st.floats(math.log(1.0), math.log(1e4))] * 3),
    profile=st.sampled_from(NAMES),
    count=st.integers(1, 4),
    with_prior=st.booleans(),
)
def test_the_preposterior_of_n_grasps_is_the_fused_variance_after_them(corr, made, mse, profile, count, with_prior):
    # Mixed profiles, any correlation, grasps of any precision (some no sharper than the prior):
    # the variance the planner expects after n more grasps of one profile (the Schur complement
    # of the correlation extended by them; n = 1, the next grasp) is what fuse_profiles gives
    # once n grasps reporting the model's error have been made.
    prior = PRIOR if with_prior else None
    if prior is None and not made:
        made = [("a", 0.0)]
    grasps = [(p, Belief(40.0 + 10 * i, math.exp(lv), (0.5, 0.3, 0.2))) for i, (p, lv) in enumerate(made)]
    model = flat_model({p: math.exp(v) for p, v in zip(NAMES, mse, strict=True)})
    now = fuse_profiles(grasps, prior, correlation=corr) if grasps else prior
    planner = ActivePlanner(model, corr, prior, horizon=4)
    sd, var_post = planner.preposterior(now, grasps, profile, count)
    more = [(profile, Belief(70.0 + i, model.variance(profile, 70.0), (0.5, 0.3, 0.2))) for i in range(count)]
    after = fuse_profiles([*grasps, *more], prior, correlation=corr)
    assert var_post == pytest.approx(after.stiffness_var, rel=1e-7)
    assert sd == pytest.approx(math.sqrt(max(now.stiffness_var - var_post, 0.0)), rel=1e-6, abs=1e-9)
    if count == 1:
        assert (sd, var_post) == planner.preposterior(now, grasps, profile)


def test_a_grasp_no_sharper_than_the_prior_adds_nothing():
    corr = ProfileCorrelation.single("table1", 0.3)
    planner = ActivePlanner(flat_model({"table1": 2 * PRIOR.stiffness_var}), corr, PRIOR)
    assert planner.preposterior(PRIOR, (), "table1") == (0.0, PRIOR.stiffness_var)
    assert planner.net_savings(PRIOR, ())["table1"] == -CostConfig().c_probe


def _after_one_a_grasp(cross: float):
    corr = ProfileCorrelation(("A", "B"), ((0.6, cross), (cross, 0.6)))
    planner = ActivePlanner(flat_model({"A": 100.0, "B": 100.0}), corr, PRIOR)
    grasp = Belief(40.0, 100.0, (0.8, 0.1, 0.1))  # A grasp that reports its error as the model has it
    grasps = [("A", grasp)]
    return planner, fuse_profiles(grasps, PRIOR, correlation=corr), grasps


def test_a_profile_with_an_independent_error_is_worth_more_than_a_regrasp():
    planner, fused, grasps = _after_one_a_grasp(0.0)
    (_, var_a), (_, var_b) = planner.preposterior(fused, grasps, "A"), planner.preposterior(fused, grasps, "B")
    g = 1.0 / 100.0 - 1.0 / PRIOR.stiffness_var
    assert 1.0 / var_a - 1.0 / fused.stiffness_var == pytest.approx(g * 0.4 / 1.6)  # (1 - rho) / (1 + rho)
    assert 1.0 / var_b - 1.0 / fused.stiffness_var == pytest.approx(g)
    net = planner.net_savings(fused, grasps)
    assert net["B"] > net["A"] + 1e-3
    assert planner.decide(fused, grasps) == Probe("B")


def test_a_profile_as_correlated_across_as_within_is_worth_a_regrasp():
    planner, fused, grasps = _after_one_a_grasp(0.6)
    a, b = planner.preposterior(fused, grasps, "A"), planner.preposterior(fused, grasps, "B")
    assert a == pytest.approx(b, rel=1e-9)
    net = planner.net_savings(fused, grasps)
    assert net["A"] == pytest.approx(net["B"], rel=1e-9, abs=1e-12)


# --- ActivePlanner's decisions --------------------------------------------------------------------------

GRASPED = st.lists(
    st.tuples(st.sampled_from(["coarse", "fine"]), beliefs(mean=(1.0, 250.0), var=(1.0, 1e4))), max_size=4
)
PRECISION = ProfileErrorModel(
    ("coarse", "fine"),
    (math.log(5.0), math.log(50.0), math.log(200.0)),
    (
        (math.log(400.0), math.log(900.0), math.log(1600.0)),
        (math.log(25.0), math.log(100.0), math.log(400.0)),
    ),
)


def _planner(correlation=None, **kwargs) -> ActivePlanner:
    corr = correlation or ProfileCorrelation(("coarse", "fine"), ((0.3, 0.1), (0.1, 0.3)))
    return ActivePlanner(PRECISION, corr, PRIOR, **kwargs)


def test_it_probes_before_the_first_grasp_under_a_wide_prior():
    for abstain in (True, False):
        assert isinstance(_planner(abstain=abstain).decide(PRIOR, ()), Probe)


def test_a_certain_prior_is_gripped_blind():
    sure = Belief(100.0, 1e-4, (1.0, 0.0, 0.0))
    assert _planner().decide(sure, ()) == Grip(grip_rule(sure).depth_m)


@settings(max_examples=40, deadline=None)
@given(belief=beliefs(mean=(1.0, 250.0), var=(1.0, 1e4)), grasps=GRASPED, max_probes=st.integers(1, 3))
def test_it_ends_at_max_probes(belief, grasps, max_probes):
    grasps = (grasps * 4)[:max_probes] if grasps else [("coarse", PRIOR)] * max_probes
    action = _planner(max_probes=max_probes).decide(belief, grasps)
    assert isinstance(action, Grip | Abstain)


@settings(max_examples=40, deadline=None)
@given(belief=beliefs(mean=(-20.0, 300.0), var=(1e-2, 1e4)), grasps=GRASPED)
def test_without_the_hand_over_it_never_abstains(belief, grasps):
    assert not isinstance(_planner(abstain=False).decide(belief, grasps), Abstain)


@pytest.mark.parametrize("order", [("coarse", "fine"), ("fine", "coarse")])
@pytest.mark.parametrize("matrix", [((0.3, 0.3), (0.3, 0.3)), ((0.2, 0.0), (0.0, 0.2))], ids=["all-0.3", "diag-0.2"])
def test_equally_correlated_it_picks_the_more_precise_profile_first(order, matrix):
    corr = ProfileCorrelation(("coarse", "fine"), matrix)
    planner = ActivePlanner(PRECISION, corr, PRIOR, profiles=order)
    for prior in (PRIOR, Belief(60.0, 900.0, (0.2, 0.5, 0.3)), Belief(150.0, 2000.0, (1 / 3, 1 / 3, 1 / 3))):
        net = planner.net_savings(prior, ())
        assert net["fine"] > net["coarse"]
        assert planner.decide(prior, ()) == Probe("fine")


def test_durations_price_each_profile():
    planner = _planner(durations={"coarse": 1.1, "fine": 4.4}, horizon=1)  # one grasp: its price is the plan's
    assert planner.probe_costs == pytest.approx({"coarse": 0.025, "fine": 0.1})
    slow = planner.net_savings(PRIOR, ())
    plain = _planner(horizon=1).net_savings(PRIOR, ())
    assert slow["fine"] == pytest.approx(plain["fine"] - 0.05) and slow["coarse"] == pytest.approx(
        plain["coarse"] + 0.025
    )
    with pytest.raises(ValueError, match=r"durations lack profiles \['fine'\]"):
        _planner(durations={"coarse": 2.2})


@settings(max_examples=40, deadline=None)
@given(belief=beliefs(mean=(1.0, 250.0), var=(1.0, 1e4)), grasps=GRASPED, horizon=st.integers(2, 5))
def test_a_longer_horizon_values_every_profile_at_least_as_much_and_one_is_the_one_step(belief, grasps, horizon):
    one, far = _planner(horizon=1).net_savings(belief, grasps), _planner(horizon=horizon).net_savings(belief, grasps)
    assert _planner(horizon=DEFAULT_MAX_PROBES).net_savings(belief, grasps) == _planner().net_savings(belief, grasps)
    for p in one:
        assert far[p] >= one[p]
    if len(grasps) >= DEFAULT_MAX_PROBES - 1:  # the budget leaves one grasp: nothing further to plan
        assert far == one


def test_where_one_grasp_is_not_worth_its_price_but_a_few_are_the_horizon_probes():
    corr = ProfileCorrelation.single("x", 0.0)
    model = flat_model({"x": 800.0})
    belief = Belief(30.0, 800.0, (1.0, 0.0, 0.0))  # one grasp of its own precision made
    costs = CostConfig(c_probe=0.015)
    one = ActivePlanner(model, corr, None, costs, horizon=1)
    far = ActivePlanner(model, corr, None, costs, horizon=3)
    grasps = [("x", belief)]
    assert one.net_savings(belief, grasps)["x"] < 0.0 < far.net_savings(belief, grasps)["x"]
    assert one.decide(belief, grasps) == Abstain() and far.decide(belief, grasps) == Probe("x")
    # A budget of two grasps leaves one: the horizon cannot see past it.
    assert ActivePlanner(model, corr, None, costs, horizon=3, max_probes=2).decide(belief, grasps) == Abstain()


THREE = ProfileErrorModel(
    ("coarse", "fine", "twin"),
    PRECISION.log_k,
    (*PRECISION.log_var, PRECISION.log_var[1]),  # twin errs as fine does
)
THREE_CORR = ProfileCorrelation(("coarse", "fine", "twin"), ((0.3, 0.1, 0.1), (0.1, 0.3, 0.2), (0.1, 0.2, 0.3)))
MAPPED = decide.SuccessCalibration(
    ("coarse", "fine", "twin"),
    ((0.0, 0.5, 0.9, 1.0),) * 3,
    ((0.0, 0.4, 0.8, 1.0), (0.0, 0.5, 0.85, 0.97), (0.1, 0.5, 0.85, 0.97)),
)


def _first_best(nets: dict[str, float]) -> str | None:
    """The profile of the largest net saving if it is > 0, the first named on a tie (the planner's rule)."""
    best, value = None, 0.0
    for p, net in nets.items():
        if net > value:
            best, value = p, net
    return best


NEAR_TIE = {
    "belief": Belief(228.2, 1254.9, (0.8, 0.1, 0.1)),
    "grasps": [("twin", Belief(39.5, 9262.7, (0.8, 0.1, 0.1)))],
    "c_probe": 0.03,
    "slower": 0.092,
}
"""A choice where the best net saving is small (fine's, about 0.005): a bound used loosely would drop it."""


@settings(max_examples=150, deadline=None)
@example(**NEAR_TIE, abstain=True, horizon=None, mapped=False, order=["coarse", "fine", "twin"])
@given(
    belief=beliefs(mean=(1.0, 250.0), var=(1.0, 1e4)),
    grasps=st.lists(
        st.tuples(st.sampled_from(["coarse", "fine", "twin"]), beliefs(mean=(1.0, 250.0), var=(1.0, 1e4))),
        min_size=0,  # none: the first choice, over the shapes the grasp reveals
        max_size=3,
    ),
    c_probe=st.floats(1e-3, 0.2),
    slower=st.floats(0.0, 0.1),
    abstain=st.booleans(),
    horizon=st.sampled_from([1, 2, None]),
    mapped=st.booleans(),
    order=st.permutations(["coarse", "fine", "twin"]),
)
def test_it_probes_with_the_first_best_net_saving(belief, grasps, c_probe, slower, abstain, horizon, mapped, order):
    # It settles the choice from a few quadrature nodes of most plans: the same choice as
    # working every plan out in full (net_savings), ties included.
    planner = ActivePlanner(
        THREE,
        THREE_CORR,
        PRIOR,
        CostConfig(c_probe=c_probe),
        profiles=order,
        durations={"coarse": 2.2 * (1 + slower), "fine": 2.2, "twin": 2.2 * (1 + slower / 2)},  # near ties
        abstain=abstain,
        horizon=horizon,
        success=MAPPED if mapped else None,
    )
    best = _first_best(planner.net_savings(belief, grasps))
    action = planner.decide(belief, grasps)
    assert action == Probe(best) if best is not None else isinstance(action, Grip | Abstain)
    planner.bounded = False
    planner.clear_memo()  # before any grasp the choice is remembered: work it out again, in full
    assert planner.decide(belief, grasps) == action


def test_between_two_profiles_of_equal_worth_it_probes_with_the_first_named():
    # twin errs as fine does and correlates with coarse as fine does: after a coarse grasp
    # their plans are worth the same to the last bit.
    corr = ProfileCorrelation(("coarse", "fine", "twin"), ((0.3, 0.1, 0.1), (0.1, 0.3, 0.1), (0.1, 0.1, 0.3)))
    belief = Belief(40.0, 300.0, (0.8, 0.1, 0.1))
    grasps = [("coarse", belief)]
    for order in (("fine", "twin"), ("twin", "fine")):
        planner = ActivePlanner(THREE, corr, PRIOR, profiles=order)
        nets = planner.net_savings(belief, grasps)
        assert nets["fine"] == nets["twin"] > 0.0
        assert planner.decide(belief, grasps) == Probe(order[0])


def test_planner_arguments_are_checked():
    corr = ProfileCorrelation(("coarse", "fine"), ((0.3, 0.1), (0.1, 0.3)))
    with pytest.raises(TypeError, match="ProfileErrorModel"):
        ActivePlanner({"coarse": 1.0}, corr, PRIOR)
    with pytest.raises(TypeError, match="ProfileCorrelation"):
        ActivePlanner(PRECISION, 0.3, PRIOR)
    with pytest.raises(ValueError, match="no profile 'slide'"):
        ActivePlanner(PRECISION, corr, PRIOR, profiles=["slide"])
    with pytest.raises(ValueError, match="unknown profile 'fine'"):
        ActivePlanner(PRECISION, ProfileCorrelation.single("coarse", 0.3), PRIOR)
    with pytest.raises(ValueError, match="abstain"):
        ActivePlanner(PRECISION, corr, PRIOR, abstain=1)
    with pytest.raises(ValueError, match="horizon"):
        ActivePlanner(PRECISION, corr, PRIOR, horizon=0)
    with pytest.raises(ValueError, match="count"):
        _planner().preposterior(PRIOR, (), "fine", 0)
    with pytest.raises(TypeError, match=r"grasps\[0\]"):
        _planner().decide(PRIOR, [PRIOR])


# --- ProfileErrorModel ----------------------------------------------------------------------------------


def test_fit_on_few_stiffnesses_has_those_knots():
    k = np.repeat([10.0, 50.0, 150.0], 4)
    shape = np.zeros(len(k), dtype=np.int64)
    a, b = profile_bank(k, shape, "a", probes=3, seed=5), profile_bank(k, shape, "b", probes=3, seed=6)
    model = ProfileErrorModel.fit({"a": a, "b": b})
    assert model.profiles == ("a", "b")
    np.testing.assert_allclose(model.log_k, np.log([10.0, 50.0, 150.0]), rtol=0, atol=1e-15)
    for row, bank in zip(model.log_var, (a, b), strict=True):
        # The mean squared error of the grasps' means against the truth, not the variance they report.
        want = [np.log(((bank.mean[k == v] - v) ** 2).mean()) for v in (10.0, 50.0, 150.0)]
        np.testing.assert_allclose(row, want, rtol=1e-12)
        assert not np.allclose(row, [np.log(bank.var[k == v]).mean() for v in (10.0, 50.0, 150.0)], rtol=1e-3)
    assert model.variance("a", 50.0) == pytest.approx(math.exp(model.log_var[0][1]), rel=1e-12)


def test_fit_counts_a_confident_bias_as_error_and_floors_exact_readings():
    k = np.repeat([20.0, 80.0], 3)
    shape = np.zeros(len(k), dtype=np.int64)
    bank = profile_bank(k, shape, "biased", probes=2, rel_sd=0.01, seed=1)
    biased = ProbeBank(bank.stiffness, bank.shape, 1.5 * k[:, None] + 0 * bank.mean, bank.var, bank.probs, bank.seed)
    exact = ProbeBank(bank.stiffness, bank.shape, k[:, None] + 0 * bank.mean, bank.var, bank.probs, bank.seed)
    model = ProfileErrorModel.fit({"biased": biased, "exact": exact})
    np.testing.assert_allclose(model.variance("biased", np.array([20.0, 80.0])), (0.5 * np.array([20.0, 80.0])) ** 2)
    np.testing.assert_allclose(model.variance("exact", np.array([20.0, 80.0])), MSE_FLOOR * np.array([20.0, 80.0]) ** 2)


def test_fit_on_a_continuum_bins_into_at_most_max_knots():
    k, shape = objects(n=300, seed=7)
    model = ProfileErrorModel.fit({"table1": profile_bank(k, shape, probes=2, seed=8)})
    knots = np.array(model.log_k)
    assert 2 <= len(knots) <= MAX_KNOTS and np.all(np.diff(knots) > 0)
    assert np.log(k).min() <= knots[0] and knots[-1] <= np.log(k).max()
    assert len(ProfileErrorModel.fit({"table1": profile_bank(k, shape, probes=2)}, max_knots=5).log_k) <= 5


def test_fit_on_profile_banks_is_fit_on_their_banks(two, errors):
    assert errors == ProfileErrorModel.fit({"table1": TABLE1, "slow": SLOW})
    assert errors.profiles == ("table1", "slow")
    with pytest.raises(ValueError, match="at least one bank"):
        ProfileErrorModel.fit({})
    other = profile_bank(*objects(seed=9), "slow")
    with pytest.raises(ValueError, match="different objects"):
        ProfileErrorModel.fit({"table1": TABLE1, "slow": other})


def test_variance_interpolates_in_log_k_and_holds_the_ends():
    model = ProfileErrorModel(("p",), (math.log(10.0), math.log(100.0)), ((math.log(4.0), math.log(400.0)),))
    assert model.variance("p", math.sqrt(10.0 * 100.0)) == pytest.approx(40.0, rel=1e-12)  # geometric middle
    assert model.variance("p", 10.0) == pytest.approx(4.0, rel=1e-12)
    assert model.variance("p", 10.0**1.25) == pytest.approx(4.0 * 100.0**0.25, rel=1e-12)
    for low in (9.0, 1.0, 1e-6, 0.0, -50.0):
        assert model.variance("p", low) == pytest.approx(4.0, rel=1e-12)
    for high in (100.0, 101.0, 1e6):
        assert model.variance("p", high) == pytest.approx(400.0, rel=1e-12)
    many = model.variance("p", np.array([[-1.0, 10.0], [31.6227766016838, 1e9]]))
    assert isinstance(many, np.ndarray) and many.shape == (2, 2)
    np.testing.assert_allclose(many, [[4.0, 4.0], [40.0, 400.0]], rtol=1e-9)
    assert isinstance(model.variance("p", np.float64(20.0)), float)


def test_the_error_model_round_trips_as_plain_data(errors):
    data = errors.to_dict()
    assert set(data) == {"profiles", "log_k", "log_var"}
    again = ProfileErrorModel.from_dict(json.loads(json.dumps(data)))
    assert again == errors
    k = np.array([1.0, 20.0, 80.0, 300.0])
    np.testing.assert_array_equal(again.variance("slow", k), errors.variance("slow", k))
    with pytest.raises(ValueError, match="'profiles', 'log_k', 'log_var'"):
        ProfileErrorModel.from_dict({"profiles": ["a"], "log_k": [0.0]})


def _shaped_errors(sd_by_shape: dict[str, tuple[float, float, float]], seed: int = 0):
    """Banks of two profiles of the same objects whose relative error depends on the shape."""
    rng = np.random.default_rng(seed)
    k = np.repeat(np.exp(np.linspace(np.log(2.0), np.log(150.0), 10)), 3)
    shape = np.tile(np.arange(3), 10).astype(np.int8)
    banks = {}
    for name, sds in sd_by_shape.items():
        sd = np.array(sds)[shape][:, None] * k[:, None]
        mean = k[:, None] + sd * rng.standard_normal((len(k), 6))
        probs = np.full((len(k), 6, 3), 0.05)
        probs[np.arange(len(k)), :, shape] = 0.9
        meta = {"prior": PRIOR_META, "rho": 0.0, "probes": 6, "profile": name}
        seeds = np.zeros((len(k), 6), dtype=np.uint64)
        banks[name] = ProbeBank(k, shape, mean, sd**2 * np.ones((1, 6)), probs, seeds, meta)
    return banks


def test_a_per_shape_error_model_holds_each_shapes_error_and_the_planner_probes_by_the_shape_read():
    banks = _shaped_errors({"boxy": (0.5, 0.05, 0.5), "round": (0.5, 0.5, 0.05)})
    model = ProfileErrorModel.fit(banks, by_shape=True)
    pooled = ProfileErrorModel.fit(banks)
    assert model.by_shape and len(model.log_var) == 6 and not pooled.by_shape
    k = 40.0
    assert model.variance("boxy", k, "box") < 0.05 * model.variance("boxy", k, "sphere")
    assert model.variance("round", k, "sphere") < 0.05 * model.variance("round", k, "box")
    # the pooled model's error lies between the shapes'
    assert model.variance("boxy", k, "box") < pooled.variance("boxy", k) < model.variance("boxy", k, "sphere")
    w = np.array([1.0])
    mixed = model.precision("boxy", np.array([k]), w, (0.0, 0.5, 0.5))
    assert mixed == pytest.approx(0.5 / model.variance("boxy", k, "box") + 0.5 / model.variance("boxy", k, "sphere"))
    corr = ProfileCorrelation(("boxy", "round"), ((0.2, 0.0), (0.0, 0.2)))
    planner = ActivePlanner(model, corr, PRIOR)
    for shape, want in ((1, "boxy"), (2, "round")):
        probs = tuple(0.98 if s == shape else 0.01 for s in range(3))
        seen = Belief(40.0, 300.0, probs)
        grasps = [("boxy" if want == "round" else "round", seen)]
        assert planner.decide(seen, grasps) == Probe(want)
    again = ProfileErrorModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert again == model and model.to_dict()["by_shape"] is True
    with pytest.raises(ValueError, match="needs a shape of"):
        model.variance("boxy", k)
    with pytest.raises(ValueError, match="not per shape"):
        pooled.variance("boxy", k, "box")
    with pytest.raises(ValueError, match=r"3 per profile \(6 rows\)"):
        ProfileErrorModel(model.profiles, model.log_k, model.log_var[:2], by_shape=True)
    with pytest.raises(ValueError, match="by_shape must be True or False"):
        ProfileErrorModel(pooled.profiles, pooled.log_k, pooled.log_var, by_shape=1)


@pytest.mark.parametrize(
    ("profiles", "log_k", "log_var", "match"),
    [
        (("a",), (1.0, 1.0), ((0.0, 0.0),), "strictly increasing"),
        (("a",), (2.0, 1.0), ((0.0, 0.0),), "strictly increasing"),
        (("a",), (), ((),), "strictly increasing"),
        (("a",), (1.0, math.nan), ((0.0, 0.0),), "finite"),
        (("a",), (1.0, math.inf), ((0.0, 0.0),), "finite"),
        (("a",), (1.0, 2.0), ((0.0,),), r"one row of 2 per profile .* got shape \(1, 1\)"),
        (("a", "b"), (1.0, 2.0), ((0.0, 0.0),), r"\(2 rows\), got shape \(1, 2\)"),
        (("a",), (1.0, 2.0), ((0.0, 0.0), (0.0, 0.0)), r"got shape \(2, 2\)"),
        (("a",), (1.0, 2.0), ((0.0, math.nan),), "must be finite"),
        (("a", "a"), (1.0, 2.0), ((0.0, 0.0), (0.0, 0.0)), "distinct"),
        ((), (1.0, 2.0), (), "distinct non-empty"),
        (("",), (1.0, 2.0), ((0.0, 0.0),), "distinct non-empty"),
    ],
)
def test_bad_error_models_are_refused(profiles, log_k, log_var, match):
    with pytest.raises(ValueError, match=match):
        ProfileErrorModel(profiles, log_k, log_var)


def test_variance_of_an_unknown_profile_is_refused(errors):
    with pytest.raises(ValueError, match=r"no profile 'tap'; it was fitted on \['table1', 'slow'\]"):
        errors.variance("tap", 50.0)


# --- run_active_object ----------------------------------------------------------------------------------


def test_a_probe_of_a_profile_without_a_bank_is_refused(two):
    with pytest.raises(ValueError, match=r"no bank of profile 'tap': these banks hold \['table1', 'slow'\]"):
        run_active_object(Script(Probe("table1"), Probe("tap")), two, 0)
    errors = flat_model({"table1": 100.0, "slow": 50.0, "tap": 10.0})
    corr = ProfileCorrelation(("table1", "slow", "tap"), ((0.3, 0.1, 0.0), (0.1, 0.2, 0.0), (0.0, 0.0, 0.2)))
    planner = ActivePlanner(errors, corr, PRIOR)  # the model's most precise profile, which the source lacks
    assert planner.decide(PRIOR, ()) == Probe("tap")
    with pytest.raises(ValueError, match="no bank of profile 'tap'"):
        run_active_object(planner, two, 0)


def test_a_probe_of_a_profile_without_a_bank_is_refused_at_the_limit_too(two):
    with pytest.raises(ValueError, match="no bank of profile 'tap'"):
        run_active_object(Script(Probe("table1"), Probe("tap")), two, 0, max_probes=1)


@pytest.mark.parametrize("bad", ["grip", None, decide.Reprobe(), 0])
def test_an_answer_that_is_no_action_is_refused(two, bad):
    with pytest.raises(TypeError, match=r"expected Probe\(profile\), Grip\(depth_m\) or Abstain\(\)"):
        run_active_object(Script(Probe("slow"), bad), two, 0)


@pytest.mark.parametrize("max_probes", [1, 3, 5, 9])
def test_a_probe_at_the_limit_grips_at_the_grip_rules_depth(two, max_probes):
    grip = GripConfig(window=2.5)
    r = run_active_object(Script(Probe("slow"), Probe("table1")), two, 7, grip=grip, max_probes=max_probes)
    n = min(max_probes, two.max_probes)
    assert r.probes == n and r.profiles == ("slow",) + ("table1",) * (n - 1)
    grasps = [(p, two.probe(7, p, j)) for j, p in enumerate(r.profiles)]
    fused = fuse_profiles(grasps, two.prior, correlation=two.correlation)
    assert r.depth_m == grip_rule(fused, grip).depth_m
    truth = two.truth(7)
    assert r.outcome is grip_outcome(truth.stiffness, truth.shape, r.depth_m, grip)
    assert r.obj == r.group == 7


def test_a_grasp_costs_its_profiles_duration(two):
    costs = CostConfig(c_probe=0.04, c_fail=1.0, c_abstain=0.3)
    assert costs.probe_cost(4.4) == pytest.approx(2 * costs.c_probe)
    r = run_active_object(Script(Probe("slow"), Probe("table1"), Probe("slow"), Abstain()), two, 3, costs=costs)
    assert r.profiles == ("slow", "table1", "slow") and r.outcome is Outcome.ABSTAIN and r.depth_m is None
    assert r.cost == pytest.approx(2 * 0.08 + 0.04 + 0.3, abs=1e-12)
    assert active_cost(Outcome.CRUSH, ("slow",), two, costs) == pytest.approx(0.08 + 1.0)
    assert active_cost(Outcome.SUCCESS, ("table1", "slow"), two, costs) == pytest.approx(0.12)
    # Without durations every grasp costs c_probe.
    plain = ProfileBanks([TABLE1, SLOW], correlation=CORR)
    assert run_active_object(Script(Probe("slow"), Abstain()), plain, 3, costs=costs).cost == pytest.approx(0.34)


@pytest.mark.parametrize("obj", [0, 5, 11])
def test_an_end_before_any_grasp_costs_no_probe(two, obj):
    truth = two.truth(obj)
    r = run_active_object(Script(Grip(0.002)), two, obj)
    assert r.probes == 0 and r.profiles == () and r.depth_m == 0.002
    assert r.outcome is grip_outcome(truth.stiffness, truth.shape, 0.002, GripConfig())
    assert r.cost == (0.0 if r.outcome is Outcome.SUCCESS else CostConfig().c_fail)
    handed = run_active_object(Script(Abstain()), two, obj)
    assert (handed.probes, handed.outcome, handed.cost) == (0, Outcome.ABSTAIN, CostConfig().c_abstain)


def test_the_loop_asks_with_the_fused_belief_and_the_grasps_so_far(two):
    seen = []

    class Recorder(Script):
        def decide(self, belief, grasps=()):
            seen.append((belief, tuple(grasps)))
            return super().decide(belief, grasps)

    run_active_object(Recorder(Probe("table1"), Probe("slow"), Grip(0.001)), two, 2)
    assert [len(g) for _, g in seen] == [0, 1, 2]
    assert seen[0][0] == two.prior
    grasps = [("table1", two.probe(2, "table1", 0)), ("slow", two.probe(2, "slow", 1))]
    assert seen[2][1] == tuple(grasps)  # grasp j is the object's j-th grasp, whichever profile makes it
    assert seen[2][0] == fuse_profiles(grasps, two.prior, correlation=two.correlation)


def test_the_active_planner_runs_the_loop(two, errors):
    planner = ActivePlanner(errors, two.correlation, two.prior, durations=DURATIONS)
    results = run_active_policy(planner, two, objects=range(15))
    assert [r.obj for r in results] == list(range(15))
    assert all(1 <= r.probes <= two.max_probes and len(r.profiles) == r.probes for r in results)
    for r in results:
        assert r.cost == pytest.approx(active_cost(r.outcome, r.profiles, two, CostConfig()))


def test_the_loop_needs_a_prior():
    k, shape = objects(n=4)
    bare = profile_bank(k, shape)
    bare = ProbeBank(bare.stiffness, bare.shape, bare.mean, bare.var, bare.probs, bare.seed, {"rho": 0.3})
    with pytest.raises(ValueError, match="prior"):
        run_active_object(Script(Grip(0.001)), ProfileBanks([bare]), 0)


# --- ActiveRegraspEnv -----------------------------------------------------------------------------------


def _action(env: ActiveRegraspEnv, action) -> int:
    if isinstance(action, Probe):
        return 2 + env.unwrapped.profiles.index(action.profile)
    return 0 if isinstance(action, Grip) else 1


def _episode(env, planner, source, obj):
    """Drive ``env`` on ``obj`` with ``planner``'s answers, the beliefs rebuilt from the source."""
    obs, info = env.reset(options={"object": obj})
    planner.reset()
    grasps, belief, total, steps = [], source.prior, 0.0, 0
    while True:
        assert env.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = env.step(_action(env, planner.decide(belief, tuple(grasps))))
        total += reward
        steps += 1
        assert not truncated and env.observation_space.contains(obs)
        if terminated:
            return total, info
        grasps = [(p, source.probe(obj, p, j)) for j, p in enumerate(info["profiles"])]
        belief = fuse_profiles(grasps, source.prior, correlation=source.correlation)
        assert steps < 20


def test_made_by_id_its_reset_grasps_nothing(two):
    made = gym.make(decide.ENV_ID_ACTIVE, source=two)
    assert decide.ENV_ID_ACTIVE == "grasp_belief/ActiveRegrasp-v0"
    assert made.action_space == gym.spaces.Discrete(4) and made.observation_space.shape == (9,)
    obs, info = made.reset(seed=0, options={"object": 6})
    assert obs.dtype == np.float32 and made.observation_space.contains(obs)
    prior = two.prior
    want = [prior.stiffness_mean, prior.std, *prior.shape_probs, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(obs, np.array(want, dtype=np.float32))
    assert info["object"] == 6 and info["probes_used"] == 0 and info["profiles"] == ()
    obs, reward, terminated, _, info = made.step(3)  # probe with "slow"
    assert not terminated and reward == pytest.approx(-2 * CostConfig().c_probe)
    assert obs[5] == 1 and list(obs[7:]) == [0, 1] and made.observation_space.contains(obs)
    b = two.probe(6, "slow", 0)
    fused = fuse_profiles([("slow", b)], prior, correlation=two.correlation)
    assert obs[0] == np.float32(fused.stiffness_mean) and obs[1] == np.float32(fused.std)
    obs, reward, *_ = made.step(2)
    assert list(obs[5:]) == [2, 0, 1, 1] and reward == pytest.approx(-CostConfig().c_probe)


@pytest.mark.parametrize("max_probes", [2, 5])
def test_an_episodes_return_is_minus_the_loops_cost(max_probes):
    # Noisier grasps than `two`'s: the planner mixes profiles, and grips and hands over.
    hard = ProfileBanks(
        [profile_bank(K, SHAPE, rel_sd=0.45, seed=3), profile_bank(K, SHAPE, "slow", rel_sd=0.35, seed=4)],
        correlation=CORR,
        durations=DURATIONS,
    )
    costs = CostConfig(c_probe=0.01, c_fail=1.0, c_abstain=0.25)
    planner = ActivePlanner(
        ProfileErrorModel.fit(hard),
        hard.correlation,
        hard.prior,
        costs=costs,
        durations=DURATIONS,
        max_probes=max_probes,
    )
    env = gym.make(decide.ENV_ID_ACTIVE, source=hard, costs=costs, max_probes=max_probes)
    seen = []
    for obj in range(12):
        total, info = _episode(env, planner, hard, obj)
        r = run_active_object(planner, hard, obj, costs=costs, max_probes=max_probes)
        assert total == pytest.approx(-r.cost, abs=1e-12)
        assert (info["outcome"], info["depth_m"], info["profiles"]) == (r.outcome.value, r.depth_m, r.profiles)
        seen.append((r.outcome, r.profiles))
    assert len({o for o, _ in seen}) >= 2 and len({p for _, p in seen}) >= 3  # the comparison covers several paths


@pytest.mark.parametrize(
    "script",
    [
        (RULE,),
        (Abstain(),),
        (Probe("slow"), Abstain()),
        (Probe("table1"), Probe("slow"), Probe("slow"), RULE),
        (Probe("slow"),),  # probes to the limit, then grips there
    ],
    ids=["blind-grip", "blind-abstain", "slow-abstain", "mixed-grip", "to-the-limit"],
)
def test_scripted_episodes_cost_what_the_loop_counts(two, script):
    env = ActiveRegraspEnv(two)
    for obj in (1, 4):
        total, info = _episode(env, Script(*script), two, obj)
        want = run_active_object(Script(*script), two, obj)
        assert total == pytest.approx(-want.cost, abs=1e-12)
        assert (info["outcome"], info["depth_m"], info["profiles"]) == (want.outcome.value, want.depth_m, want.profiles)
        assert info["probes_used"] == want.probes


def test_invalid_actions_and_steps_after_the_end_are_refused(two):
    env = ActiveRegraspEnv(two)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=1)
    for bad in (4, -1, 2.0, "0"):
        with pytest.raises(ValueError, match=r"must be 0 \(grip\), 1 \(abstain\) or a probe: 2 \(table1\), 3"):
            env.step(bad)
    assert env.step(1)[2] is True
    with pytest.raises(RuntimeError, match="terminated"):
        env.step(2)
    env.reset(seed=2)
    assert env.step(2)[2] is False


def test_a_source_that_is_not_profile_banks_is_refused():
    with pytest.raises(TypeError, match="ProfileBanks"):
        gym.make(decide.ENV_ID_ACTIVE, source=BankSource(TABLE1))
    with pytest.raises(TypeError, match="ProfileBanks"):
        ActiveRegraspEnv(TABLE1)


def test_passes_the_gymnasium_checker(two):
    env = gym.make(decide.ENV_ID_ACTIVE, source=two)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(ActiveRegraspEnv(ProfileBanks([TABLE1])), skip_render_check=True)


def test_fuse_of_one_profile_is_what_the_env_observes():
    env = ActiveRegraspEnv(ProfileBanks([TABLE1]))
    env.reset(options={"object": 9})
    obs, *_ = env.step(2)
    obs, *_ = env.step(2)
    fused = fuse([TABLE1.belief(9, 0), TABLE1.belief(9, 1)], TABLE1.prior, rho=TABLE1.rho)
    assert obs[0] == np.float32(fused.stiffness_mean) and obs[1] == np.float32(fused.std)


def test_an_opening_profile_makes_the_first_grasp_and_only_that():
    errors = flat_model({"table1": 100.0, "slow": 10.0})
    corr = ProfileCorrelation(("table1", "slow"), ((0.3, 0.1), (0.1, 0.2)))
    free = ActivePlanner(errors, corr, PRIOR)
    assert free.decide(PRIOR, ()) == Probe("slow")  # the sharper profile, by its own choice
    forced = ActivePlanner(errors, corr, PRIOR, opening="table1")
    assert forced.decide(PRIOR, ()) == Probe("table1")
    after = (("table1", Belief(50.0, 400.0, (0.98, 0.01, 0.01))),)
    assert forced.decide(Belief(50.0, 400.0, (0.98, 0.01, 0.01)), after) == free.decide(
        Belief(50.0, 400.0, (0.98, 0.01, 0.01)), after
    )
    with pytest.raises(ValueError, match="opening profile 'tap'"):
        ActivePlanner(errors, corr, PRIOR, opening="tap")


def test_the_first_choice_is_worked_out_once_per_prior_when_the_planner_is_built():
    errors = flat_model({"table1": 100.0, "slow": 10.0})
    corr = ProfileCorrelation(("table1", "slow"), ((0.3, 0.1), (0.1, 0.2)))
    planner = ActivePlanner(errors, corr, PRIOR)
    assert list(planner._before_any) == [PRIOR]  # worked out at construction
    calls = []
    real = planner._decide
    planner._decide = lambda b, g: calls.append(1) or real(b, g)
    first = planner.decide(PRIOR, ())
    planner.reset()
    assert planner.decide(PRIOR, ()) == first and calls == []  # remembered across objects
    planner.clear_memo()
    assert planner.decide(PRIOR, ()) == first and len(calls) == 1
    other = Belief(80.0, 2500.0, PRIOR.shape_probs)  # another belief before any grasp: at its first call
    planner.decide(other, ())
    planner.decide(other, ())
    assert len(calls) == 2
    assert ActivePlanner(errors, corr, PRIOR, opening="slow")._before_any == {}  # nothing to work out


def test_before_any_grasp_the_preposterior_counts_the_shape_a_grasp_reveals():
    # At W = 1.5 the shapes' holding forces lie too far apart for one depth to hold every shape:
    # scored with the prior's shape probabilities even an exact grasp looks worthless, and the
    # planner would hand over untouched; a grasp names the shape, and then it pays.
    errors = flat_model({"table1": 4.0})
    corr = ProfileCorrelation(("table1",), ((0.2,),))
    grip, costs = GripConfig(window=1.5), CostConfig()
    blind = ActivePlanner(errors, corr, PRIOR, costs, grip, reveal_shape=False)
    seeing = ActivePlanner(errors, corr, PRIOR, costs, grip)
    assert blind.decide(PRIOR) == Abstain() and seeing.decide(PRIOR) == Probe("table1")
    # the saving is the shape probabilities' average of the savings with each shape known
    lean = Belief(99.0, 3332.0, (0.5, 0.3, 0.2))
    stop = min(costs.c_fail * (1.0 - grip_rule(lean, grip).p_success), costs.c_abstain)
    ends = 0.0
    for s, p in enumerate(lean.shape_probs):
        known = Belief(lean.stiffness_mean, lean.stiffness_var, tuple(float(j == s) for j in range(3)))
        stop_s = min(costs.c_fail * (1.0 - grip_rule(known, grip).p_success), costs.c_abstain)
        ends += p * (stop_s - (seeing.net_savings(known)["table1"] + costs.c_probe))
    assert seeing.net_savings(lean)["table1"] == pytest.approx(stop - ends - costs.c_probe, rel=1e-12)
    # after a grasp the belief's own shape probabilities are used, with or without the flag
    after = Belief(60.0, 300.0, (0.6, 0.3, 0.1))
    grasps = (("table1", Belief(60.0, 320.0, (0.6, 0.3, 0.1))),)
    assert seeing.net_savings(after, grasps) == blind.net_savings(after, grasps)
    with pytest.raises(ValueError, match="reveal_shape must be True or False"):
        ActivePlanner(errors, corr, PRIOR, reveal_shape=1)
    with pytest.raises(ValueError, match="bounded must be True or False"):
        ActivePlanner(errors, corr, PRIOR, bounded="yes")
