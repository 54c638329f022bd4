import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import BankSource, fuse, make_planner, run_policy, summarise
from decide.closed_loop import FusedPrefixes, run_object
from decide.sources import ProbeOrders
from tests.decide.banks import synthetic_bank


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
