import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import BankSource, MixedSource, fuse, make_planner, run_policy, summarise
from decide.closed_loop import FusedPrefixes, run_object
from decide.sources import ProbeOrders
from tests.decide.banks import synthetic_bank, with_shift


@pytest.fixture(scope="module")
def source():
    return BankSource(synthetic_bank(n=40, probes=5, rho=0.3, seed=5))


@settings(max_examples=30, deadline=None)
@given(orders=st.integers(1, 5), obj=st.integers(0, 39))
def test_every_order_is_a_rotation_of_the_objects_own_grasps(orders, obj):
    src = BankSource(synthetic_bank(n=40, probes=5, rho=0.3, seed=5))
    replay = ProbeOrders(src, orders)
    assert replay.n_objects == 40 * orders and replay.max_probes == 5
    for r in range(orders):
        v = obj * orders + r
        assert replay.object_of(v) == obj and replay.truth(v) == src.truth(obj)
        seq = [replay.probe(v, j) for j in range(5)]
        own = [src.probe(obj, j) for j in range(5)]
        assert sorted(seq, key=lambda b: b.stiffness_mean) == sorted(own, key=lambda b: b.stiffness_mean)
    if orders == 5:  # every stored grasp is a first grasp once
        firsts = {replay.probe(obj * 5 + r, 0).stiffness_mean for r in range(5)}
        assert firsts == {b.stiffness_mean for b in own}


def test_one_order_replays_the_source_itself(source):
    a = run_policy(make_planner("threshold", min_success=0.95), source)
    b = run_policy(make_planner("threshold", min_success=0.95), ProbeOrders(source, 1))
    assert [(r.probes, r.outcome, r.depth_m) for r in a] == [(r.probes, r.outcome, r.depth_m) for r in b]
    assert summarise(a, n_boot=200) == summarise(b, n_boot=200)


def test_orders_are_refused_outside_the_grasps_held(source):
    for bad in (0, 6, 2.0, True):
        with pytest.raises(ValueError, match="orders must be an integer in 1..5"):
            ProbeOrders(source, bad)
    with pytest.raises(IndexError, match="object 200 out of range"):
        ProbeOrders(source, 5).truth(200)


def test_intervals_resample_objects_not_episodes(source):
    """Ten copies of each object's one episode are one object's worth of evidence, not ten."""
    once = run_policy(make_planner("single-shot"), source)
    copies = [r for r in once for _ in range(10)]
    a, b = summarise(once, n_boot=400), summarise(copies, n_boot=400)
    assert a["failure"]["value"] == b["failure"]["value"] and b["objects"] == 40 and b["episodes"] == 400
    for key in ("failure", "expected_cost"):  # the same draws of objects: the same interval
        assert (b[key]["lo"], b[key]["hi"]) == pytest.approx((a[key]["lo"], a[key]["hi"]), abs=1e-12)
    wide = a["expected_cost"]["hi"] - a["expected_cost"]["lo"]
    ungrouped = [dataclasses.replace(r, obj=i, group=i) for i, r in enumerate(copies)]
    naive = summarise(ungrouped, n_boot=400)["expected_cost"]
    assert naive["hi"] - naive["lo"] < 0.6 * wide  # what treating the copies as objects would claim


def test_the_fused_memo_gives_what_fusing_gives(source):
    memo = FusedPrefixes(source)
    for obj in (0, 7):
        for n in (1, 3, 5):
            want = fuse([source.probe(obj, j) for j in range(n)], source.prior, rho=source.rho)
            assert memo(obj, n) == want
    planner = make_planner("threshold", min_success=0.99)
    plain = run_policy(planner, source)
    memod = run_policy(planner, source, fused=memo)
    assert plain == memod
    with pytest.raises(ValueError, match="another source"):
        run_object(planner, BankSource(synthetic_bank(n=40, probes=5, seed=6)), 0, fused=memo)


def test_the_value_check_counts_objects_and_episodes_of_a_replayed_source(source):
    from decide import reprobe_value_check

    planner = make_planner("expected-cost", rho=source.rho, prior=source.prior)
    once = reprobe_value_check(planner, source, n_boot=100)
    every = reprobe_value_check(planner, ProbeOrders(source, 5), n_boot=100)
    assert once["all"]["objects"] == once["all"]["episodes"] == 40
    assert every["all"]["objects"] == 40 and every["all"]["episodes"] == 200
    # the first order of the replay is the source itself, so its episodes are among the 200
    assert every["reprobed"]["episodes"] >= once["reprobed"]["episodes"]


def test_the_environment_takes_a_replayed_source(source):
    from gymnasium.utils.env_checker import check_env

    from decide import RegraspEnv

    env = RegraspEnv(ProbeOrders(source, 5))
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"object": 7})  # object 1, its grasps from the third on
    assert info["stiffness"] == source.truth(1).stiffness
    assert obs[0] == np.float32(source.probe(1, 2).stiffness_mean)


def _mix(n=500, seed=0, weights=(0.7, 0.3)):
    a = BankSource(synthetic_bank(n=30, probes=5, rho=0.3, seed=1))
    b = BankSource(with_shift(synthetic_bank(n=12, probes=4, rho=0.3, seed=2), level=3.0))
    return MixedSource([("a", a, weights[0]), ("b", b, weights[1])], n, seed), a, b


def test_a_mixed_stream_draws_its_components_by_weight_and_is_seeded():
    mix, a, b = _mix(n=2000)
    labels = [mix.label_of(i) for i in range(mix.n_objects)]
    assert labels.count("b") / 2000 == pytest.approx(0.3, abs=0.03)
    assert [mix.label_of(i) for i in range(50)] == [_mix(n=2000)[0].label_of(i) for i in range(50)]
    assert [mix.label_of(i) for i in range(50)] != [_mix(n=2000, seed=1)[0].label_of(i) for i in range(50)]
    assert mix.max_probes == 4 and mix.prior == a.prior and mix.rho == a.rho  # the fewest grasps of any component
    # entries are the components' own objects: truth and grasps (with their shift scores) pass through
    i = labels.index("b")
    obj = mix.group_of(i) - 30
    assert mix.truth(i) == b.truth(obj) and mix.probe(i, 3) == b.probe(obj, 3) and mix.probe(i, 0).shift > 0
    with pytest.raises(IndexError, match="holds 4 grasps"):
        mix.probe(i, 4)
    with pytest.raises(IndexError, match="out of range"):
        mix.truth(2000)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**32 - 1), st.floats(0.05, 0.95))
def test_each_component_shows_every_object_once_before_any_twice(n, seed, w):
    mix, a, b = _mix(n=n, seed=seed, weights=(w, 1.0 - w))
    groups = {"a": [], "b": []}
    for i in range(n):
        groups[mix.label_of(i)].append(mix.group_of(i))
    for label, size in (("a", a.n_objects), ("b", b.n_objects)):
        drawn = groups[label]
        for start in range(0, len(drawn), size):  # every full pass is a permutation of the component
            chunk = drawn[start : start + size]
            assert len(set(chunk)) == len(chunk)
    assert set(groups["a"]).isdisjoint(groups["b"])  # physical objects are numbered across components


def test_a_replayed_component_groups_by_its_physical_objects():
    a = BankSource(synthetic_bank(n=10, probes=5, rho=0.3, seed=1))
    b = BankSource(synthetic_bank(n=10, probes=5, rho=0.3, seed=2))
    mix = MixedSource([("a", ProbeOrders(a, 5), 0.5), ("b", b, 0.5)], 400, seed=3)
    groups = {mix.group_of(i) for i in range(400)}
    assert len(groups) == 20  # 50 virtual objects of a, 10 of b: 20 physical objects
    results = run_policy(make_planner("single-shot"), mix)
    assert summarise(results, n_boot=20)["objects"] == 20
    replay = ProbeOrders(mix, 2)
    assert replay.group_of(7) == mix.group_of(3)


@pytest.mark.parametrize(
    ("parts", "n", "fragment"),
    [
        ([], 10, "at least one component"),
        ([("a", 0.5), ("b", 0.6)], 10, "must sum to 1"),
        ([("a", 0.5), ("b", 0.5 + 2e-9)], 10, "must sum to 1"),
        ([("a", 1.0), ("b", 0.0)], 10, "weight of 'b' must be a number > 0"),
        ([("a", 1.2), ("b", -0.2)], 10, "weight of 'b' must be a number > 0"),
        ([("a", True), ("b", 0.0)], 10, "weight of 'a' must be a number > 0"),
        ([("a", 0.5), ("a", 0.5)], 10, "distinct"),
        ([("a", 1.0)], 0, "n_objects must be an integer >= 1"),
        ([("a", 1.0)], 2.5, "n_objects must be an integer >= 1"),
    ],
)
def test_bad_mixtures_are_refused(parts, n, fragment):
    src = BankSource(synthetic_bank(n=5, probes=3))
    with pytest.raises(ValueError, match=fragment):
        MixedSource([(label, src, w) for label, w in parts], n)


def test_a_mixture_needs_one_prior_and_one_rho():
    a = BankSource(synthetic_bank(n=5, probes=3, rho=0.3))
    other_rho = BankSource(synthetic_bank(n=5, probes=3, rho=0.2))
    with pytest.raises(ValueError, match="fuses with rho = 0.2"):
        MixedSource([("a", a, 0.5), ("b", other_rho, 0.5)], 10)
    assert MixedSource([("a", a, 0.5), ("b", BankSource(other_rho.bank, rho=0.3), 0.5)], 10).rho == 0.3
    other_prior = BankSource(synthetic_bank(n=5, probes=3, rho=0.3).with_metadata(prior=None))
    with pytest.raises(ValueError, match="another prior"):
        MixedSource([("a", a, 0.5), ("b", other_prior, 0.5)], 10)
