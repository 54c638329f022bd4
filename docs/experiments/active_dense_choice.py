"""What ``active`` is fitted on, chosen on validation objects only (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/active_dense_choice.py [OUT_JSON] [--with-h]

(``--with-h``: also candidate H of the third rule, a calibration of each grasp's mean;
``--with-l``: also candidate L of the fourth, the inverse of each profile's bias given k.)

1. Diagnostic: the shipped comparison (fitted on ``val_log``) run on ``val_dense``'s 240
   validation objects in place of a test split: does ``iid_log``'s loss appear there?
2. Candidates, cross-fitted on ``val_dense``: its objects are split in two folds by alternate
   stiffness (40 of the 80 k each, 120 objects); each candidate's fitting banks (error model,
   correlation, opening, thresholds) are built without the held-out fold, and ``active`` (with
   the hand-over, W = 2.25) runs on the held-out fold. Per candidate, over both folds' 240
   objects: the mean expected cost of ``active`` and of expected-cost with each single profile,
   and ``active``'s paired difference to the shipped candidate and to the best single profile.
   The rule (written before the run): a candidate replaces the shipped one only if its
   ``active`` costs less by more than one validation object's failure (c_fail / 240).
No test split is read.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from decide import CostConfig, GripConfig, ProbeBank, ProfileBanks, ProfileErrorModel, ReadingCalibration
from decide.profile_sources import bank_profile
from scenarios.active import (
    _run,
    active_planner,
    compare_active,
    expected_cost_planner,
    profile_banks,
    tune_opening,
)

BANKS = Path(__file__).resolve().parents[2] / "decide" / "banks"
PROFILES = ("standard", "stair", "quickstair", "tap")
BOOT = 1000
CAL_BINS = 8  # reading calibration: quantile bins of the log of a grasp's own mean


class VarianceCalibration:
    """Per profile: a variance scale against the log of the grasp's own mean (>= 1; rule D/E)."""

    def __init__(self, banks: dict[str, ProbeBank]) -> None:
        self.knots, self.log_scale = {}, {}
        for p, b in banks.items():
            x = np.log(b.mean).ravel()
            z2 = ((b.mean - b.stiffness[:, None]) ** 2 / b.var).ravel()
            edges = np.quantile(x, np.linspace(0.0, 1.0, CAL_BINS + 1))
            index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, CAL_BINS - 1)
            groups = [index == i for i in range(CAL_BINS) if np.any(index == i)]
            self.knots[p] = np.array([x[g].mean() for g in groups])
            self.log_scale[p] = np.log(np.maximum(1.0, [z2[g].mean() for g in groups]))

    def apply(self, p: str, bank: ProbeBank) -> ProbeBank:
        """``bank`` with every grasp's variance scaled by profile ``p``'s calibration at its mean."""
        scale = np.exp(np.interp(np.log(bank.mean), self.knots[p], self.log_scale[p]))
        return replace(bank, var=bank.var * scale)

    def to_dict(self) -> dict:
        """Plain data: per profile, the knots (log of the mean) and the scales."""
        return {
            p: {"log_mean": self.knots[p].tolist(), "scale": np.exp(self.log_scale[p]).tolist()} for p in self.knots
        }


class MeanCalibration:
    """Per profile: a grasp's mean shifted by the offset of log k against the log of its own mean (rule H)."""

    def __init__(self, banks: dict[str, ProbeBank]) -> None:
        self.knots, self.offset = {}, {}
        for p, b in banks.items():
            x = np.log(b.mean).ravel()
            d = (np.log(b.stiffness)[:, None] - np.log(b.mean)).ravel()
            edges = np.quantile(x, np.linspace(0.0, 1.0, CAL_BINS + 1))
            index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, CAL_BINS - 1)
            groups = [index == i for i in range(CAL_BINS) if np.any(index == i)]
            knots = np.array([x[g].mean() for g in groups])
            corrected = np.maximum.accumulate(knots + np.array([d[g].mean() for g in groups]))
            self.knots[p], self.offset[p] = knots, corrected - knots

    def apply(self, p: str, bank: ProbeBank) -> ProbeBank:
        """``bank`` with every grasp's mean (and its variance's scale) shifted by profile ``p``'s offset."""
        shift = np.exp(np.interp(np.log(bank.mean), self.knots[p], self.offset[p]))
        return replace(bank, mean=bank.mean * shift, var=bank.var * shift**2)

    def to_dict(self) -> dict:
        """Plain data: per profile, the knots (log of the mean) and the offsets."""
        return {p: {"log_mean": self.knots[p].tolist(), "offset": self.offset[p].tolist()} for p in self.knots}


def load(split: str, profiles=PROFILES) -> dict[str, ProbeBank]:
    """The shipped banks of ``split``, one per profile."""
    return {p: ProbeBank.load(BANKS / f"{split}_{p}.npz") for p in profiles}


def folds(bank: ProbeBank) -> list[np.ndarray]:
    """Object indices of the two folds: alternate distinct stiffnesses."""
    distinct = np.unique(bank.stiffness)
    rank = np.searchsorted(distinct, bank.stiffness)
    return [np.flatnonzero(rank % 2 == f) for f in (0, 1)]


def cross_fit(
    val_log: dict,
    dense: dict,
    parts: list[np.ndarray],
    f: int,
    two_sided: bool = False,
    exponents=(1.0,),
    profiles=PROFILES,
):
    """Fold ``f`` with the fitting L: calibration, fitting and held-out sources, error model.

    Fitted on ``val_log`` and the other fold of ``val_dense``, reading-calibrated with the
    variance step only widening (L, what the rules up to the sixth fitted; ``two_sided``: it
    narrows too, the seventh rule's N; ``exponents=None`` with it: the ninth rule's O, shipped
    since); the held-out fold takes the fitting banks' correlation and calibration. ``profiles``:
    the bank names' profile suffixes (the four shipped by default).
    """
    raw = {
        bank_profile(val_log[p]): ProbeBank.concatenate([val_log[p], dense[p].objects(parts[1 - f])]) for p in profiles
    }
    cal = ReadingCalibration.fit(raw, two_sided=two_sided, exponents=exponents)
    fit = profile_banks(list(raw.values()), calibration=cal)
    held = profile_banks([dense[p].objects(parts[f]) for p in profiles], val=fit, calibration=cal)
    return cal, fit, held, ProfileErrorModel.fit(fit)


def rule_summary(per: dict[str, dict[str, list[np.ndarray]]], new: str, old: str, margin: float) -> dict:
    """Per candidate the mean cost of each policy; ``active``'s paired ``new`` minus ``old``; whether ``new`` wins.

    ``new`` is chosen if its ``active`` costs less by more than ``margin``. Printed as well.
    """
    summary: dict = {name: {n: float(np.concatenate(c).mean()) for n, c in runs.items()} for name, runs in per.items()}
    key = f"active_{new}_minus_{old}"
    summary[key] = paired(np.concatenate(per[new]["active"]), np.concatenate(per[old]["active"]))
    summary["chosen"] = bool(summary[key]["value"] < -margin)
    for k, v in summary.items():
        print(k, v)
    return summary


def dump(out: str | None, result: dict) -> None:
    """Write ``result`` as JSON to ``out`` (nothing if None)."""
    if out:
        Path(out).write_text(json.dumps(result, indent=1, default=float) + "\n")


def paired(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean of ``a - b`` over objects, with a 95 % paired bootstrap interval."""
    d = a - b
    rng = np.random.default_rng(0)
    boots = [d[rng.integers(0, len(d), len(d))].mean() for _ in range(BOOT)]
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return {"value": float(d.mean()), "lo": float(lo), "hi": float(hi)}


def run_candidate(fit: ProfileBanks, held: ProfileBanks, grip: GripConfig, costs: CostConfig) -> dict:
    """Per held-out object: the cost of ``active`` fitted on ``fit``, and of expected-cost per profile."""
    errors = ProfileErrorModel.fit(fit)
    opening = tune_opening(fit, errors, grip, costs, horizon=1)
    out = {"opening": opening}
    res = _run(active_planner(held, errors, costs.c_probe, costs, grip, True, opening, horizon=1), held, grip, costs)
    out["active"] = np.array([r.cost for r in res])
    out["active_failed"] = np.array([r.outcome.failed for r in res])
    out["active_probes"] = np.array([r.probes for r in res])
    for p in held.profiles:
        res = _run(expected_cost_planner(held, p, costs.c_probe, costs, grip, True), held, grip, costs)
        out[f"expected-cost@{p}"] = np.array([r.cost for r in res])
    return out


def main(out: str | None = None) -> dict:
    """The diagnostic and the rule; print and return the figures."""
    grip, costs = GripConfig(), CostConfig()
    val_log, dense = load("val_log"), load("val_dense")
    result: dict = {}

    # 1. the diagnostic
    shipped = profile_banks(list(val_log.values()))
    stand_in = profile_banks(list(dense.values()), val=shipped)
    diag = compare_active(stand_in, shipped, grip=grip, costs=costs, horizon=1)
    result["diagnostic"] = {
        "opening": diag["opening"],
        "equal_cost": diag["equal_cost"],
        "with_abstain": {
            n: {
                "expected_cost": v["expected_cost"],
                **({"minus": v["active_minus_this_cost"]} if n != "active" else {}),
            }
            for n, v in diag["with_abstain"].items()
        },
        "first_decisions": diag["first_decisions"],
    }
    print("diagnostic: opening", diag["opening"])
    for row in diag["equal_cost"]:
        a = row.get("active_minus_policy")
        print(
            f"  {row['policy'][:40]:40s} cost {row['mean_cost']:.2f} fail {row['failure']:.3f}",
            ""
            if a is None
            else f"active-minus {a['failure']:+.3f} [{a['failure_interval'][0]:+.3f}, {a['failure_interval'][1]:+.3f}]",
        )
    for n, v in diag["with_abstain"].items():
        print(f"  hand-over {n:24s} {v['expected_cost']['value']:.4f}")

    # 2. the candidates, cross-fitted
    parts = folds(dense[PROFILES[0]])
    candidates = {
        "A: val_log (shipped)": lambda f: {p: val_log[p] for p in PROFILES},
        "B: val_dense's other fold": lambda f: {p: dense[p].objects(parts[1 - f]) for p in PROFILES},
        "C: val_log and val_dense's other fold": lambda f: {
            p: ProbeBank.concatenate([val_log[p], dense[p].objects(parts[1 - f])]) for p in PROFILES
        },
    }
    candidates["D: A, reading-calibrated"] = candidates["A: val_log (shipped)"]
    candidates["E: C, reading-calibrated"] = candidates["C: val_log and val_dense's other fold"]
    if "--with-h" in sys.argv:
        candidates["H: C, mean- and reading-calibrated"] = candidates["C: val_log and val_dense's other fold"]
    if "--with-l" in sys.argv:
        candidates["L: C, likelihood- and reading-calibrated"] = candidates["C: val_log and val_dense's other fold"]
    order = np.concatenate(parts)
    per: dict[str, dict[str, np.ndarray]] = {}
    for name, make in candidates.items():
        pieces = []
        for f in (0, 1):
            fitting = make(f)
            held_banks = {p: dense[p].objects(parts[f]) for p in PROFILES}
            if "mean-" in name:
                shift = MeanCalibration(fitting)
                fitting = {p: shift.apply(p, b) for p, b in fitting.items()}
                held_banks = {p: shift.apply(p, b) for p, b in held_banks.items()}
                result.setdefault("mean_calibrations", {}).setdefault(name, []).append(shift.to_dict())
            if "likelihood-" in name:  # L is decide.ReadingCalibration as shipped, its variance step included
                shipped = ReadingCalibration.fit(fitting, two_sided=False)
                fitting = {p: shipped.bank(p, b) for p, b in fitting.items()}
                held_banks = {p: shipped.bank(p, b) for p, b in held_banks.items()}
                result.setdefault("likelihood_calibrations", {}).setdefault(name, []).append(shipped.to_dict())
            elif "calibrated" in name:
                cal = VarianceCalibration(fitting)
                fitting = {p: cal.apply(p, b) for p, b in fitting.items()}
                held_banks = {p: cal.apply(p, b) for p, b in held_banks.items()}
                result.setdefault("calibrations", {}).setdefault(name, []).append(cal.to_dict())
            fit = profile_banks(list(fitting.values()))
            held = profile_banks(list(held_banks.values()), val=fit)
            pieces.append(run_candidate(fit, held, grip, costs))
        per[name] = {k: np.concatenate([pc[k] for pc in pieces]) for k in pieces[0] if k != "opening"}
        per[name]["openings"] = [pc["opening"] for pc in pieces]
    tol = costs.c_fail / len(order)
    base = per["A: val_log (shipped)"]["active"]
    table = {}
    for name, r in per.items():
        singles = {k: float(v.mean()) for k, v in r.items() if k.startswith("expected-cost@")}
        best = min(singles, key=singles.get)
        table[name] = {
            "openings": r["openings"],
            "active": float(r["active"].mean()),
            "active_failure": float(r["active_failed"].mean()),
            "active_mean_probes": float(r["active_probes"].mean()),
            "single": singles,
            "best_single": best,
            "active_minus_best_single": paired(r["active"], r[best]),
            "active_minus_shipped": paired(r["active"], base),
        }
        t = table[name]
        print(
            f"{name:40s} openings {t['openings']} active {t['active']:.4f} (fail {t['active_failure']:.3f},"
            f" probes {t['active_mean_probes']:.2f}); best single {best} {singles[best]:.4f};"
            f" minus best {t['active_minus_best_single']}; minus shipped {t['active_minus_shipped']}"
        )
    ranked = sorted(table, key=lambda n: table[n]["active"])
    chosen = "A: val_log (shipped)"
    for n in ranked:
        if table[n]["active"] < table[chosen]["active"] - tol:
            chosen = n
    result |= {"candidates": table, "tolerance": tol, "chosen": chosen}
    print("chosen:", chosen)
    if out:
        Path(out).write_text(json.dumps(result, indent=1, default=float) + "\n")
    return result


if __name__ == "__main__":
    main(*[a for a in sys.argv[1:] if not a.startswith("--")])
