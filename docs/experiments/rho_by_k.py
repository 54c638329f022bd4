"""Experiment: fuse with a rho that depends on the belief, binned in k.

rho is fitted on the shipped ``val_log`` bank per bin of each object's rho = 0 fused mean (the
ICC of :func:`decide.estimate_rho` within the bin); in the closed loop every prefix of grasps
is fused with the rho of its own rho = 0 fused mean's bin. Prints failure rates (every order
of each object's grasps) with the bank's single rho and with rho(k), on ``val_log`` (and on
``iid`` with ``--iid``). Measured in docs/experiments/README.md.

    python docs/experiments/rho_by_k.py 10 [--iid]     # bin edges in N/m, comma-separated
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

import scenarios.closed_loop as scl
from decide import BankSource, Belief, FusedPrefixes, ProbeBank, fuse
from decide.bank import estimate_rho
from decide.env import DEFAULT_BANK, DEFAULT_VAL_BANK
from scenarios.closed_loop import compare, equal_budget

POLICIES = ("single-shot", "fixed-2", "fixed-3", "fixed-5", "threshold")


def fit_rho_by_k(bank: ProbeBank, edges: list[float]) -> list[float]:
    """The rho of each bin of the objects' rho = 0 fused means (the bank's rho for a bin under 2 objects)."""
    prior = bank.prior
    mu = np.array(
        [fuse([bank.belief(i, j) for j in range(bank.probes)], prior).stiffness_mean for i in range(bank.n_objects)]
    )
    which = np.searchsorted(edges, mu)
    rhos = []
    for b in range(len(edges) + 1):
        sel = which == b
        fields = ("stiffness", "shape", "mean", "var", "probs", "seed")
        sub = replace(bank, **{f: getattr(bank, f)[sel] for f in fields})
        rhos.append(estimate_rho(sub) if sel.sum() >= 2 else bank.rho)
    return rhos


def memo_with(edges: list[float], rhos: list[float]) -> type:
    """A FusedPrefixes whose every prefix is fused with the rho of its rho = 0 mean's bin."""

    class RhoByK(FusedPrefixes):
        def __call__(self, obj: int, n: int) -> Belief:
            key = (obj, n)
            if key not in self._fused:
                grasps = [self.source.probe(obj, j) for j in range(n)]
                m0 = fuse(grasps, self.source.prior).stiffness_mean
                rho = rhos[int(np.searchsorted(edges, m0))]
                self._fused[key] = fuse(grasps, self.source.prior, rho=rho)
            return self._fused[key]

    return RhoByK


def main() -> None:
    """Print the comparison with one rho and with rho(k)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("edges", help="bin edges in N/m, comma-separated")
    p.add_argument("--iid", action="store_true", help="also run the iid test bank")
    args = p.parse_args()
    edges = [float(x) for x in args.edges.split(",")]
    rhos = fit_rho_by_k(ProbeBank.load(DEFAULT_VAL_BANK), edges)
    print("edges", edges, "rho per bin", [round(r, 3) for r in rhos])
    banks = {"val_log": DEFAULT_VAL_BANK, **({"iid": DEFAULT_BANK} if args.iid else {})}
    for label, memo in (("one rho", FusedPrefixes), ("rho(k)", memo_with(edges, rhos))):
        scl.FusedPrefixes = memo  # the memo class the comparison builds for bank sources
        for name, path in banks.items():
            r = compare(BankSource(path), BankSource(DEFAULT_VAL_BANK), policies=POLICIES, n_boot=0, orders="all")
            fail = {k: round(100 * s["failure"]["value"], 2) for k, s in r["policies"].items()}
            thr = r["policies"]["threshold"]["mean_probes"]["value"]
            print(f"{label}, {name}: failure % {fail}, threshold at {thr:.2f} probes")
            print(f"  all fused {100 * r['all_probes']['failure']['value']:.2f} %; equal budget", end=" ")
            print(
                [
                    (e["mean_probes"], round(100 * e["fixed_failure"], 2), round(100 * e["threshold_failure"], 2))
                    for e in equal_budget(r)
                ]
            )


if __name__ == "__main__":
    main()
