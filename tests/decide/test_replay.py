"""The fast replays of the closed loop give the plain loop's episodes, to the last bit."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import BankSource, CostConfig, GripConfig, grip_rule, make_planner, run_policy
from decide.closed_loop import FusedPrefixes, ThresholdReplay, with_shift_bound
from decide.planners import ThresholdPlanner
from decide.sources import ProbeOrders
from tests.decide.banks import shifted_bank, synthetic_bank, with_shift


@st.composite
def sources(draw):
    """A small bank-backed source: scores or none, familiar or shifted objects, maybe replayed in orders."""
    probes = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**16))
    n = draw(st.integers(1, 25))
    rho = draw(st.sampled_from([0.0, 0.3, 0.7]))
    kind = draw(st.sampled_from(["plain", "scored", "shifted"]))
    if kind == "shifted":
        bank = shifted_bank(n=n, probes=probes, rho=rho, seed=seed)
    else:
        bank = synthetic_bank(n=n, probes=probes, rho=rho, rel_sd=draw(st.sampled_from([0.05, 0.3, 0.8])), seed=seed)
        if kind == "scored":
            bank = with_shift(bank, level=1.0, spread=0.5, seed=seed + 1)
    source = BankSource(bank)
    orders = draw(st.integers(1, probes))
    return source if orders == 1 else ProbeOrders(source, orders)


def _seen(source, grip):
    """The grip rule's success probabilities, shift scores and sds of the fused prefixes: ties decide edges."""
    memo = FusedPrefixes(source)
    beliefs = [memo(i, n) for i in range(source.n_objects) for n in range(1, source.max_probes + 1)]
    ps = sorted({grip_rule(b, grip).p_success for b in beliefs})
    shifts = sorted({b.shift for b in beliefs if b.shift is not None})
    return ps, shifts, sorted({b.std for b in beliefs}), sorted({b.entropy for b in beliefs})


@st.composite
def threshold_planners(draw, grip, seen):
    """A threshold planner with any of its settings: the comparison's, odd ones, and values the prefixes take."""
    ps, shifts, stds, entropies = seen
    prob = st.sampled_from([0.0, 0.3, 0.7, 0.9, 0.99, 0.999999, 1.0]) | st.floats(0.0, 1.0) | st.sampled_from(ps)
    shift = st.none() | st.floats(0.0, 4.0) | (st.sampled_from(shifts) if shifts else st.none())
    return ThresholdPlanner(
        max_std=draw(st.sampled_from([math.inf, 5.0, 20.0, 60.0]) | st.sampled_from(stds)),
        max_entropy=draw(st.sampled_from([1.0, 0.0, 0.3, 0.8]) | st.sampled_from(entropies)),
        min_success=draw(prob),
        max_probes=draw(st.integers(1, 7)),
        abstain_below=draw(prob),
        max_shift=draw(shift),
        grip=grip,
    )


GRIPS = st.sampled_from([GripConfig(), GripConfig(window=1.5), GripConfig(window=4.0)])
COSTS = st.sampled_from([CostConfig(), CostConfig(c_probe=0.01, c_abstain=0.1), CostConfig(c_abstain=1.0)])


@settings(max_examples=80, deadline=None)
@given(data=st.data(), source=sources(), grip=GRIPS, costs=COSTS, limit=st.integers(1, 7))
def test_the_threshold_replay_gives_the_loops_episodes(data, source, grip, costs, limit):
    memo = FusedPrefixes(source)
    replay = ThresholdReplay(memo, grip, limit)
    seen = _seen(source, grip)
    # Several settings on one replay: its tables are shared, each setting's episodes its own.
    for _ in range(3):
        planner = data.draw(threshold_planners(grip, seen))
        assert replay.serves(planner, source, grip, limit)
        plain = run_policy(planner, source, grip=grip, costs=costs, max_probes=limit)
        assert replay.run(planner, costs) == plain
        assert run_policy(planner, source, grip=grip, costs=costs, max_probes=limit, fused=memo) == plain
        assert replay.run(planner, costs) == plain  # again, from its memo of the setting


@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    source=sources(),
    grip=GRIPS,
    costs=COSTS,
    name=st.sampled_from(["threshold", "expected-cost"]),
    limit=st.integers(1, 6),
)
def test_a_shift_bounds_episodes_follow_from_those_without_it(data, source, grip, costs, name, limit):
    memo = FusedPrefixes(source)
    shifts = _seen(source, grip)[1]
    bound = data.draw(st.floats(0.0, 4.0) | (st.sampled_from(shifts) if shifts else st.floats(0.0, 4.0)))

    def planner(max_shift):
        if name == "threshold":
            return make_planner(name, grip=grip, min_success=0.95, abstain_below=0.7, max_shift=max_shift)
        return make_planner(name, grip=grip, costs=costs, rho=source.rho, prior=source.prior, max_shift=max_shift)

    def run(max_shift):
        return run_policy(planner(max_shift), source, grip=grip, costs=costs, max_probes=limit, fused=memo)

    free = run(None)
    assert with_shift_bound(free, bound, memo, costs) == run(bound)
    assert with_shift_bound(free, None, memo, costs) == free


def test_the_replay_serves_only_the_built_in_threshold_planner_on_its_own_source_and_grip():
    source = BankSource(synthetic_bank(n=10, probes=3, seed=4))
    grip = GripConfig()
    replay = ThresholdReplay(FusedPrefixes(source), grip, 5)
    assert replay.limit == 3  # the bank's own limit holds
    planner = make_planner("threshold", grip=grip)
    assert replay.serves(planner, source, grip, 5)
    assert replay.serves(planner, source, grip, 3)  # the same limit

    class Cautious(ThresholdPlanner):
        pass

    other = BankSource(synthetic_bank(n=10, probes=3, seed=4))
    wide = GripConfig(window=4.0)
    assert not replay.serves(Cautious(grip=grip), source, grip, 5)
    assert not replay.serves(planner, other, grip, 5)
    assert not replay.serves(planner, source, grip, 2)
    assert not replay.serves(planner, source, wide, 5)
    assert not replay.serves(make_planner("threshold", grip=wide), source, grip, 5)
    assert not replay.serves(make_planner("fixed-2", grip=grip), source, grip, 5)
    with pytest.raises(ValueError, match="other outcome parameters"):
        replay.run(make_planner("threshold", grip=wide))
    with pytest.raises(ValueError, match="max_probes"):
        ThresholdReplay(FusedPrefixes(source), grip, 0)
