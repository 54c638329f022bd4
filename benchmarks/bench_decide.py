"""Decision-layer speed, measured side by side in one run.

Microseconds per ``fuse`` (1, 3 and 5 grasps, rho = 0 and the bank's rho), per ``threshold``
decision and per ``expected-cost`` decision, on real beliefs from a probe bank (the grip rule's
and the preposterior's memos cleared before every pass, so each decision computes), and
seconds for the whole closed-loop comparison (every policy, threshold tuning on val_log,
sweeps, bootstrap) on that bank, once per object and over every order of its grasps (the
CLI's default).

    python benchmarks/bench_decide.py [--bank decide/banks/iid_standard.npz] [--val-bank ...]
"""

from __future__ import annotations

import argparse
import time

from decide import BankSource, fuse, make_planner
from decide.env import DEFAULT_BANK, DEFAULT_VAL_BANK
from decide.grip import clear_grip_cache
from decide.planners import clear_preposterior_cache
from scenarios.closed_loop import compare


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bank", default=DEFAULT_BANK)
    p.add_argument("--val-bank", default=DEFAULT_VAL_BANK)
    args = p.parse_args()
    src, val = BankSource(args.bank), BankSource(args.val_bank)
    prior, rho = src.prior, src.rho
    objs = range(src.n_objects)
    print(f"bank {args.bank}: {src.n_objects} objects x {src.max_probes} grasps, rho = {rho:.3f}")
    for n in (1, 3, 5):
        groups = [[src.probe(i, j) for j in range(n)] for i in objs]
        for r in (0.0, rho):
            us = per_call_us(lambda g, r=r: fuse(g, prior, rho=r), groups)
            print(f"  fuse, {n} grasp(s), rho = {r:.3f}: {us:8.1f} us   (goal <= 20 us)")
    fused = [fuse([src.probe(i, 0), src.probe(i, 1)], prior, rho=rho) for i in objs]
    thr = make_planner("threshold", min_success=0.9)
    ec = make_planner("expected-cost", rho=rho, prior=prior)
    print(f"  threshold decision:      {per_call_us(lambda b: thr.decide(b, 2), fused):8.1f} us   (goal <= 20 us)")
    print(f"  expected-cost decision:  {per_call_us(lambda b: ec.decide(b, 2), fused):8.1f} us   (goal <= 1000 us)")
    for orders in (1, "all"):
        clear_grip_cache()
        clear_preposterior_cache()
        t0 = time.perf_counter()
        compare(src, val, orders=orders)
        print(
            f"  whole comparison (7 policies, tuning, sweeps, 1000 bootstrap), orders = {orders}:"
            f" {time.perf_counter() - t0:6.2f} s   (goal <= 10 s)"
        )


if __name__ == "__main__":
    main()
