"""Decision-layer speed, measured side by side in one run.

Microseconds per ``fuse`` (1, 3 and 5 grasps, rho = 0 and the bank's rho, without and with
shift scores), per ``threshold`` decision (without and with the hand-over) and per
``expected-cost`` decision (two-way, and three-way with the hand-over; over all the bank's
fused beliefs, and over those that need the preposterior's quadrature, there also with every
node summed, ``bounded=False``), on real beliefs from
a probe bank (the grip rule's and the preposterior's memos cleared before every pass, so each
decision computes); and seconds for the whole closed-loop comparison (every policy, threshold
tuning on val_log, sweeps, the hand-over's tuning and its c_abstain sweep, bootstrap) on that
bank, once per object and over every order of its grasps (the CLI's default), beside the same
comparison without the hand-over (the policies and report of before); and microseconds per
``active`` decision (before the first grasp, after one and after two grasps of mixed
profiles) on the shipped banks of every probe profile, with its look-ahead as shipped and,
beside it, the one-step planner (``horizon=1``), each also with every plan worked out in
full (``bounded=False``: the same choices without the bound); the first choice is worked out when
the planner is built (timed apart: building a planner, and working a choice out for a new
prior), so the loop's first decision reads it. ``--plain`` also times
the whole comparison with the plain loop instead of the fast replays
(``scenarios.closed_loop.FAST_REPLAYS``; the same report), alternated with it.

    python benchmarks/bench_decide.py [--bank decide/banks/iid_standard.npz] [--val-bank ...] [--plain]
        [--active-test iid_standard,iid_stair,iid_press] [--active-val val_log_standard,val_log_stair,val_log_press]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import scenarios.closed_loop
from decide import (
    BankSource,
    Belief,
    CostConfig,
    GripConfig,
    ProfileErrorModel,
    SuccessCalibration,
    fuse,
    fuse_profiles,
    make_planner,
)
from decide.env import DEFAULT_BANK, DEFAULT_VAL_BANK
from decide.grip import clear_grip_cache, grip_rule
from decide.planners import clear_preposterior_cache
from scenarios.active import DEFAULT_TEST_BANKS, DEFAULT_VAL_BANKS
from scenarios.closed_loop import ABSTAINING, POLICIES, clear_memos, compare


def per_call_us(fn, items, repeats: int = 5) -> float:
    """Best-of-``repeats`` mean microseconds of ``fn(item)`` over ``items``."""
    best = float("inf")
    for _ in range(repeats):
        clear_grip_cache()
        clear_preposterior_cache()
        t0 = time.perf_counter()
        for it in items:
            fn(it)
        best = min(best, (time.perf_counter() - t0) / len(items))
    return best * 1e6


def _whole(src, val, orders, fast: bool = True, **kwargs) -> float:
    """Seconds of one whole comparison from cold caches (``fast``: with the fast replays)."""
    clear_grip_cache()
    clear_preposterior_cache()
    clear_memos(src, val)  # with orders = 1 the comparison memoises on these very sources
    held = scenarios.closed_loop.FAST_REPLAYS
    scenarios.closed_loop.FAST_REPLAYS = fast
    try:
        t0 = time.perf_counter()
        compare(src, val, orders=orders, **kwargs)
        return time.perf_counter() - t0
    finally:
        scenarios.closed_loop.FAST_REPLAYS = held


def bench_active(test_names: str, val_names: str) -> None:
    """Microseconds per ``active`` decision on real beliefs of every profile (memos cleared every pass)."""
    from decide.env import BANKS_DIR
    from scenarios.active import active_planner, banks_by_profile, sources
    from scenarios.closed_loop import resolve_bank

    test_paths = [resolve_bank(n, BANKS_DIR) for n in test_names.split(",")]
    test, val, calibration = sources(test_paths, [resolve_bank(n, BANKS_DIR) for n in val_names.split(",")])
    errors = ProfileErrorModel.fit(val)
    costs, profiles = CostConfig(), test.profiles
    print(f"active: {test.n_objects} objects, profiles {list(profiles)}, reading-calibrated as shipped")
    raw = banks_by_profile(test_paths)
    grasps = [(p, raw[p].belief(i, 0)) for p in profiles for i in range(raw[p].n_objects)]
    calibrate = per_call_us(lambda g: calibration.belief(*g), grasps)
    print(f"  reading calibration of one grasp's belief {calibrate:8.1f} us")
    success = SuccessCalibration.fit(val)  # the optional claim map (off as shipped), timed beside
    for horizon, abstain, mapped in ((None, False, None), (None, True, None), (1, True, None), (None, True, success)):
        planner = active_planner(
            test, errors, costs.c_probe, costs, GripConfig(), abstain, horizon=horizon, success=mapped
        )
        cases = {0: [(test.prior, ())]}
        for n in (1, 2):
            cases[n] = []
            for i in range(test.n_objects):
                grasps = tuple(
                    (profiles[j % len(profiles)], test.probe(i, profiles[j % len(profiles)], j)) for j in range(n)
                )
                cases[n].append((fuse_profiles(grasps, test.prior, correlation=test.correlation), grasps))

        def fresh(c, pl=planner):
            pl.clear_memo()  # work the first choice out, as for a new prior
            return pl.decide(*c)

        times = {n: per_call_us(fresh, items) for n, items in cases.items() if n}
        worked_out = per_call_us(fresh, cases[0])
        built = per_call_us(
            lambda _, ab=abstain, h=horizon, m=mapped: active_planner(
                test, errors, costs.c_probe, costs, GripConfig(), ab, horizon=h, success=m
            ),
            [None],
        )
        first = per_call_us(lambda c, pl=planner: pl.decide(*c), cases[0] * 100)
        # The same choices with every plan worked out in full (bounded=False), timed beside.
        in_full = active_planner(
            test, errors, costs.c_probe, costs, GripConfig(), abstain, horizon=horizon, success=mapped, bounded=False
        )
        full = {n: per_call_us(lambda c, pl=in_full: pl.decide(*c), items) for n, items in cases.items() if n}

        def fresh_in_full(c, pl=in_full):
            pl.clear_memo()
            return pl.decide(*c)

        full_first = per_call_us(fresh_in_full, cases[0])
        label = ("with the hand-over" if abstain else "no hand-over") + (", one-step" if horizon == 1 else "")
        label += ", claims mapped (SuccessCalibration)" if mapped is not None else ""
        print(
            f"  active decision ({label}): before any grasp {first:8.1f} us, after 1 grasp {times[1]:8.1f} us,"
            f" after 2 (mixed profiles) {times[2]:8.1f} us   (goal <= 1000 us);"
            f" building the planner {built:.0f} us, of which the first choice {worked_out:.0f} us"
        )
        print(
            f"    every plan in full instead (bounded=False): after 1 grasp {full[1]:8.1f} us"
            f" ({full[1] / times[1]:.1f} x), after 2 {full[2]:8.1f} us ({full[2] / times[2]:.1f} x),"
            f" the first choice {full_first:.0f} us ({full_first / worked_out:.1f} x)"
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bank", default=DEFAULT_BANK)
    p.add_argument("--val-bank", default=DEFAULT_VAL_BANK)
    p.add_argument("--plain", action="store_true", help="also time the whole comparison with the plain loop")
    p.add_argument("--active-test", default=",".join(DEFAULT_TEST_BANKS), help="a shipped bank per profile (active)")
    p.add_argument("--active-val", default=",".join(DEFAULT_VAL_BANKS), help="their validation banks")
    args = p.parse_args()
    bench_active(args.active_test, args.active_val)
    src, val = BankSource(args.bank), BankSource(args.val_bank)
    prior, rho = src.prior, src.rho
    objs = range(src.n_objects)
    rng = np.random.default_rng(0)
    print(f"bank {args.bank}: {src.n_objects} objects x {src.max_probes} grasps, rho = {rho:.3f}")
    for n in (1, 3, 5):
        groups = [[src.probe(i, j) for j in range(n)] for i in objs]
        scored = [
            [Belief(b.stiffness_mean, b.stiffness_var, b.shape_probs, float(rng.gamma(4, 0.25))) for b in g]
            for g in groups
        ]
        for r in (0.0, rho):
            us = per_call_us(lambda g, r=r: fuse(g, prior, rho=r), groups)
            us_s = per_call_us(lambda g, r=r: fuse(g, prior, rho=r), scored)
            print(
                f"  fuse, {n} grasp(s), rho = {r:.3f}: {us:8.1f} us, with shift scores {us_s:8.1f} us   (goal <= 20 us)"
            )
    fused = [fuse([src.probe(i, 0), src.probe(i, 1)], prior, rho=rho) for i in objs]
    costs = CostConfig()
    thr = make_planner("threshold-no-abstain", min_success=0.9)
    thr_a = make_planner("threshold", min_success=0.9, max_shift=2.0)
    ec2 = make_planner("expected-cost-no-abstain", costs=costs, rho=rho, prior=prior)
    ec3 = make_planner("expected-cost", costs=costs, rho=rho, prior=prior)
    # The beliefs on which the three-way planner integrates (neither end is obviously cheapest).
    hard = [b for b in fused if min(costs.c_fail * (1 - grip_rule(b).p_success), costs.c_abstain) > costs.c_probe]
    t2, t3 = (per_call_us(lambda b, pl=pl: pl.decide(b, 2), fused) for pl in (thr, thr_a))
    print(f"  threshold decision:                   {t2:8.1f} us, with the hand-over {t3:8.1f} us   (goal <= 20 us)")
    e2, e3 = (per_call_us(lambda b, pl=pl: pl.decide(b, 2), fused) for pl in (ec2, ec3))
    print(f"  expected-cost decision, two-way:      {e2:8.1f} us, three-way {e3:8.1f} us   (goal <= 100 us)")
    if hard:
        h2, h3 = (per_call_us(lambda b, pl=pl: pl.decide(b, 2), hard) for pl in (ec2, ec3))
        print(
            f"    on the {len(hard)} beliefs that need the quadrature: two-way {h2:8.1f} us,"
            f" three-way {h3:8.1f} us   (goal <= 100 us)"
        )
        # The same decisions with every node summed (bounded=False), timed beside.
        f2, f3 = (
            per_call_us(lambda b, pl=pl: pl.decide(b, 2), hard)
            for pl in (
                make_planner("expected-cost-no-abstain", costs=costs, rho=rho, prior=prior, bounded=False),
                make_planner("expected-cost", costs=costs, rho=rho, prior=prior, bounded=False),
            )
        )
        print(
            f"      every node summed instead (bounded=False): two-way {f2:8.1f} us ({f2 / h2:.1f} x),"
            f" three-way {f3:8.1f} us ({f3 / h3:.1f} x)"
        )
    before = tuple(p for p in POLICIES if p not in ABSTAINING)
    for orders in (1, "all"):
        now = _whole(src, val, orders)
        old = _whole(src, val, orders, policies=before, abstain_costs=())
        print(
            f"  whole comparison (1000 bootstrap), orders = {orders}: {now:6.2f} s with the hand-over"
            f" ({len(POLICIES)} policies, its tuning, c_abstain sweep); {old:6.2f} s without ({len(before)} policies)"
            "   (goal <= 10 s)"
        )
        if args.plain:  # the plain loop after the fast replays, so both start from cold caches
            plain = _whole(src, val, orders, fast=False)
            plain_old = _whole(src, val, orders, fast=False, policies=before, abstain_costs=())
            print(
                f"    with the plain loop instead of the fast replays: {plain:6.2f} s with the hand-over"
                f" ({plain / now:.1f} x), {plain_old:6.2f} s without ({plain_old / old:.1f} x)"
            )


if __name__ == "__main__":
    main()
