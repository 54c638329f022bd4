"""Closed-loop comparison of decision policies on a probe source, or on a mixed world.

Thresholds are tuned on a validation source only (``val`` bank) and then evaluated on the
test source. Reports, per policy: success, crush, drop, failure and abstain rates, mean
probes and expected cost with 95 % bootstrap intervals over objects; the threshold planner's
curve of failure rate against mean probes as its threshold is swept (and fixed-N as points);
and the fused 90 % interval's coverage after 1, 2, 3, 5 grasps for rho = 0 and the bank's rho
(:func:`decide.bank.coverage_table`). The text report is :mod:`scenarios.closed_loop_report`,
the figures :mod:`scenarios.closed_loop_plots`.

The hand-over: ``threshold`` and ``expected-cost`` may abstain; ``threshold-no-abstain`` and
``expected-cost-no-abstain`` are the same planners without it, run beside them. Every part of
the report about re-probing (the swept curves, the equal-budget reading, the paired
comparison of expected-cost with the cheapest threshold, the value of a second grasp) uses
the planners without the hand-over, so it reads the same with or without it. The threshold
planner's abstention floor (and, where the validation beliefs carry shift scores, its bound on
the score and expected-cost's) is tuned on the validation source for expected cost; the
comparison is repeated for every cost of abstaining in ``ABSTAIN_COST_SWEEP``, each
abstaining policy set against the others by paired differences.

A mixed world (:class:`decide.MixedSource`, ``--mix`` on the command line) is a seeded
stream of objects drawn from several banks; the report then breaks every rate down by the
bank an object came from, beside the pooled ones.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from decide import (
    PLANNERS,
    BankSource,
    CostConfig,
    FixedProbesPlanner,
    GripConfig,
    MixedSource,
    make_planner,
    paired_cost_difference,
    realised_cost,
    reprobe_value_check,
    run_policy,
    success_reliability,
    summarise,
)
from decide.beliefs import TYPICAL_SHIFT
from decide.closed_loop import BOOTSTRAP, FusedPrefixes, ThresholdReplay, with_shift_bound
from decide.outcome import ABSTAIN_COST_SWEEP, DEFAULT_WINDOW
from decide.planners import DEFAULT_MAX_PROBES, PLANNER_NAMES
from decide.sources import MIX_WEIGHT_TOL, ProbeOrders, ProbeSource
from scenarios.policies import is_plugin, plugin_planner
from sim.splits import TUNING_SPLIT

POLICIES = PLANNER_NAMES  # every built-in planner, in report order
# Each planner that may hand over, and the same planner without the hand-over.
ABSTAINING = {"threshold": "threshold-no-abstain", "expected-cost": "expected-cost-no-abstain"}
THRESHOLDS = ("threshold", "threshold-no-abstain")
EXPECTED_COSTS = ("expected-cost", "expected-cost-no-abstain")
# min_success values swept (and tuned over on val); up to 1.0, which re-probes to the maximum
# (= fixed-5), so the curve spans every budget of the fixed-N policies.
THRESHOLD_SWEEP = (
    0.3,
    0.5,
    0.6,
    0.7,
    0.8,
    0.85,
    0.9,
    0.93,
    0.95,
    0.97,
    0.98,
    0.99,
    0.995,
    0.999,
    0.9999,
    0.999999,
    1.0,
)
# The threshold planner's maximum (the design card's "up to a maximum") is tuned on val with
# min_success: small maxima stop the planner spending a long run of probes on objects no
# number of grasps saves. The source's own limit is always added (the curve the plot shows).
THRESHOLD_MAX_PROBES = (2, 3, 5)
# The price of a probe the expected-cost planner decides with (its threshold: re-probe iff the
# predicted saving exceeds it), swept to trace its curve; outcomes are still costed with the
# comparison's CostConfig. 0.05 is the shared c_probe, so the curve passes through the policy.
EXPECTED_COST_PROBE_PRICES = (0.0002, 0.0005, 0.001, 0.005, 0.01, 0.02, 0.05, 0.1)
# Grasps per object in the shipped banks (and those the CLI builds): headroom above fixed-5, so
# that threshold held to fixed-5's mean budget can still give some objects more probes.
BANK_PROBES = 10
# How the threshold planner is tuned on val, over min_success x max_probes. "failure": the
# lowest failure rate, ties broken by fewer mean probes (the planner is the reliability-first
# design-card rule; cost is what expected-cost optimises). "cost": the lowest expected cost
# under the shared CostConfig.
TUNING_OBJECTIVES = ("failure", "cost")
# The threshold planner's abstention floor, tuned on val for expected cost once min_success and
# the maximum are (a failure objective would hand everything over). The break-even of the
# comparison's costs, 1 - c_abstain / c_fail, is always among them and wins ties.
ABSTAIN_FLOOR_SWEEP = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
# Bounds on the fused shift score tried on val (None: no bound), in units of the score typical
# of the estimator's training data; only where the val beliefs carry scores.
MAX_SHIFT_SWEEP = (None, 1.25, 1.5, 2.0, 3.0, 5.0)
# Objects in a mixed world's stream, unless the caller says otherwise.
MIX_OBJECTS = 2000
# The validation world the closed loop tunes on where the model's banks for it ship: familiar
# validation objects and the constructed shifted splits (sizes 0.75-1.25, the same with 1.5x
# the offset level), so the hand-over's bound on the shift score has unfamiliar objects to be
# tuned on (docs/experiments/2026-12-15-hand-over.md).
DEFAULT_VAL_MIX = "val_log=0.8,shift_val=0.1,shift_val_offset=0.1"
# The same with validation objects off the model's training sizes that nothing of the model is
# fitted on (sim.splits' beyond_val, so far for world): where its bank ships, the hand-over is
# tuned against objects as far off as the farthest test objects
# (docs/experiments/2026-12-21-far-off-validation.md).
FAR_VAL_MIX = "val_log=0.7,shift_val=0.1,shift_val_offset=0.1,beyond_val=0.1"
VAL_MIXES = (FAR_VAL_MIX, DEFAULT_VAL_MIX)
"""The validation worlds a comparison tunes on by default, the first whose banks all ship for the model."""
DEFAULT_MAX_FAILURE = 0.05
"""The ``closed-loop`` command's failure cap on the shifted validation objects (issue 15's bar for
shifted objects; ``tune_abstain``'s ``max_failure``, off in the API)."""


def _limit(source: ProbeSource) -> int:
    """Probes an object may get: all a bank holds; a live source has no limit of its own."""
    return source.max_probes or DEFAULT_MAX_PROBES


# Sweeps run every planner setting over the same bank objects: one memo of fused beliefs per
# bank-backed source, and the threshold planner's replays on it (a tuning grid replays the same
# objects under some 200 settings, each a vectorised pass over prefix tables). Both are kept on
# the source itself, so they go with it: a registry keyed by the source would keep it alive for
# good, as they refer to it (and one comparison makes new replayed sources).
_MEMO_ATTR = "_closed_loop_memo"
_REPLAYS_ATTR = "_closed_loop_replays"
FAST_REPLAYS = True
"""Whether sweeps on a bank-backed source take the fast replays: the threshold planner's
episodes from :class:`decide.closed_loop.ThresholdReplay`, a shift bound's episodes from those
without it (:func:`decide.closed_loop.with_shift_bound`). The same episodes as the plain loop's,
to the last bit; False runs the plain loop (tests compare the two)."""


def _memo(source: ProbeSource) -> FusedPrefixes | None:
    """The fused-belief memo of a bank-backed source; None for a live one (not replayed)."""
    if not isinstance(source, (BankSource, ProbeOrders, MixedSource)):
        return None
    memo = vars(source).get(_MEMO_ATTR)
    if memo is None:
        memo = FusedPrefixes(source)
        setattr(source, _MEMO_ATTR, memo)
    return memo


def _replay(source: ProbeSource, grip: GripConfig) -> ThresholdReplay | None:
    """The threshold planner's replay on a bank-backed source; None for a live one (or with replays off)."""
    memo = _memo(source) if FAST_REPLAYS else None
    if memo is None:
        return None
    per_grip = vars(source).setdefault(_REPLAYS_ATTR, {})
    if grip not in per_grip:
        per_grip[grip] = ThresholdReplay(memo, grip, _limit(source))
    return per_grip[grip]


def clear_memos(*sources: ProbeSource) -> None:
    """Forget the fused-belief memos and threshold replays kept on ``sources`` (benchmarks time a comparison cold)."""
    for source in sources:
        held = getattr(source, "__dict__", {})  # a live source may have none: nothing kept on it
        held.pop(_MEMO_ATTR, None)
        held.pop(_REPLAYS_ATTR, None)


def _run(planner, source: ProbeSource, grip: GripConfig, costs: CostConfig) -> list:
    replay = _replay(source, grip)
    if replay is not None and replay.serves(planner, source, grip, _limit(source)):
        return replay.run(planner, costs)
    loop = {"grip": grip, "costs": costs, "max_probes": _limit(source)}
    prefetch = getattr(source, "prefetch", None)
    if prefetch is not None and _built_in(planner):
        # A live source simulates the grasps the planner will ask for in rounds, every object at
        # once; a plug-in may keep state across objects, so it is asked grasp by grasp.
        prefetch(planner, **loop)
    return run_policy(planner, source, fused=_memo(source), **loop)


def _built_in(planner: object) -> bool:
    """Whether the planner is one of decide's own (each decides by its beliefs alone)."""
    return type(planner).__module__ == "decide.planners"


def _planner(name: str, source: ProbeSource, grip: GripConfig, costs: CostConfig, tuned: dict | None = None):
    """A policy's planner; ``tuned`` holds what validation chose (min_success, max_probes, ...)."""
    max_probes = _limit(source)
    tuned = tuned or {}
    if name in THRESHOLDS:
        kwargs = {"min_success": tuned["min_success"], "max_probes": tuned.get("max_probes") or max_probes}
        if name == "threshold":
            kwargs |= {"abstain_below": tuned["abstain_below"], "max_shift": tuned.get("max_shift")}
        return make_planner(name, grip=grip, **kwargs)
    if name in EXPECTED_COSTS:
        kwargs = {}
        if name == "expected-cost":
            kwargs = {"max_shift": tuned.get("ec_max_shift"), "abstain_below": tuned.get("ec_abstain_below")}
        return make_planner(
            name, costs=costs, grip=grip, rho=source.rho, prior=source.prior, max_probes=max_probes, **kwargs
        )
    if name.startswith("fixed-") or name in ("single-shot", "oracle"):
        return make_planner(name, grip=grip)
    return make_planner(name)


def threshold_curve(
    source: BankSource, grip: GripConfig, costs: CostConfig, max_probes: int | None = None
) -> list[dict]:
    """Failure rate, mean probes and expected cost of the threshold planner per min_success.

    ``max_probes`` is the planner's maximum (default: every grasp the source holds). The
    planner never abstains here: the curve is the trade-off between probes and failures.
    """
    limit = _limit(source) if max_probes is None else min(int(max_probes), _limit(source))
    rows = []
    for t in THRESHOLD_SWEEP:
        planner = _planner("threshold-no-abstain", source, grip, costs, {"min_success": t, "max_probes": limit})
        s = summarise(_run(planner, source, grip, costs), n_boot=0)
        rows.append(
            {
                "min_success": t,
                "max_probes": limit,
                "failure": s["failure"]["value"],
                "mean_probes": s["mean_probes"]["value"],
                "expected_cost": s["expected_cost"]["value"],
            }
        )
    return rows


def expected_cost_curve(source: ProbeSource, grip: GripConfig, costs: CostConfig) -> list[dict]:
    """Failure rate, mean probes and expected cost of expected-cost per decision probe price.

    Each row's planner decides with ``c_probe = probe_price`` (EXPECTED_COST_PROBE_PRICES);
    its episodes are costed with ``costs``, so the rows are comparable with every policy. The
    planner never abstains here (as :func:`threshold_curve`).
    """
    rows = []
    for price in EXPECTED_COST_PROBE_PRICES:
        priced = CostConfig(c_probe=price, c_fail=costs.c_fail, c_abstain=costs.c_abstain)
        planner = _planner("expected-cost-no-abstain", source, grip, priced)
        s = summarise(_run(planner, source, grip, costs), n_boot=0)
        rows.append(
            {
                "probe_price": price,
                "failure": s["failure"]["value"],
                "mean_probes": s["mean_probes"]["value"],
                "expected_cost": s["expected_cost"]["value"],
            }
        )
    return rows


def threshold_grid(source: BankSource, grip: GripConfig, costs: CostConfig) -> list[dict]:
    """:func:`threshold_curve` for every maximum of THRESHOLD_MAX_PROBES and the source's own."""
    limits = sorted({min(m, _limit(source)) for m in THRESHOLD_MAX_PROBES} | {_limit(source)})
    return [row for m in limits for row in threshold_curve(source, grip, costs, m)]


def _check_objective(objective: str) -> None:
    if objective not in TUNING_OBJECTIVES:
        raise ValueError(f"unknown tuning objective {objective!r}; expected one of {TUNING_OBJECTIVES}")


def best_setting(curve: list[dict], objective: str, tolerance: float = 0.0) -> tuple[float, int]:
    """The (min_success, max_probes) of a threshold grid that ``objective`` prefers (TUNING_OBJECTIVES).

    ``failure``: the fewest mean probes among the settings whose failure is within
    ``tolerance`` (>= 0) of the least; ``cost``: the least expected cost. Remaining ties go to
    the lower min_success, then the lower maximum.
    """
    _check_objective(objective)
    if not 0.0 <= tolerance < math.inf:
        raise ValueError(f"tolerance must be a finite failure rate >= 0, got {tolerance!r}")
    if objective == "cost":
        row = min(curve, key=lambda r: (r["expected_cost"], r["min_success"], r["max_probes"]))
    else:
        least = min(r["failure"] for r in curve)
        tied = [r for r in curve if r["failure"] <= least + tolerance]
        row = min(tied, key=lambda r: (r["mean_probes"], r["failure"], r["min_success"], r["max_probes"]))
    return row["min_success"], row["max_probes"]


def failure_tolerance(source: ProbeSource) -> float:
    """The failure difference a validation source cannot resolve: one of its objects' worth, 1 / objects.

    Rates are over episodes (every order of each object's grasps), but the independent units are
    the objects (docs/experiments/2026-12-21-far-off-validation.md).
    """
    return 1.0 / _objects(source)


def tune_threshold(
    val: BankSource, grip: GripConfig, costs: CostConfig, objective: str = "failure"
) -> tuple[float, int]:
    """The (min_success, max_probes) the validation source prefers under ``objective``.

    Failure-first, differences under one validation object (:func:`failure_tolerance`) are ties.
    """
    _check_objective(objective)
    tolerance = failure_tolerance(val) if objective == "failure" else 0.0
    return best_setting(threshold_grid(val, grip, costs), objective, tolerance)


def _break_even(costs: CostConfig) -> float:
    """The success probability below which handing over is cheaper than gripping."""
    return 1.0 - costs.c_abstain / costs.c_fail


FLAG_PERCENTILE = 98.0
"""The familiar validation grasps' shift-score percentile taken as the model's own flag
threshold (rule 3 of docs/experiments/2026-12-15-shift-aware-beliefs.md)."""


def familiar_flag(val: ProbeSource) -> float | None:
    """The flag threshold of the estimator behind ``val``, from its familiar validation bank.

    Shift scores of different estimators live on different scales (``standard``'s familiar
    grasps score about 0.55, ``world``'s about 1.07), so besides the absolute bounds of
    MAX_SHIFT_SWEEP the hand-over is also tried at this one: the FLAG_PERCENTILE-th
    percentile of every grasp's score in the familiar bank (a mixed world's first
    component). None where that bank has no scores.
    """
    scores = _bank_scores(val)
    if not scores or scores[0] is None:
        return None
    return float(np.percentile(scores[0], FLAG_PERCENTILE))


def _max_score(source: ProbeSource) -> float | None:
    """The highest shift score of any grasp a bank-backed source holds (None: not known for every bank)."""
    scores = _bank_scores(source)
    if not scores or any(s is None for s in scores):
        return None
    return float(max(np.max(s) for s in scores))


def _bank_scores(source: ProbeSource) -> list[np.ndarray | None]:
    """The shift scores of every bank behind ``source``, a mixed world's in component order (empty: no bank)."""
    while isinstance(source, ProbeOrders):
        source = source.source
    if isinstance(source, MixedSource):
        return [s for part in source.sources for s in _bank_scores(part)]
    bank = getattr(source, "bank", None)
    return [] if bank is None else [bank.shift]


def _has_shift(source: ProbeSource) -> bool:
    """Whether any first grasp of the source carries a shift score."""
    return any(source.probe(i, 0).shift is not None for i in range(source.n_objects))


def _recost(results: list, costs: CostConfig) -> list:
    """The same episodes costed under ``costs`` (exact for a planner whose decisions ignore costs)."""
    return [replace(r, cost=realised_cost(r.outcome, r.probes, costs)) for r in results]


def tune_abstain(
    val: ProbeSource,
    grip: GripConfig,
    costs: Sequence[CostConfig],
    min_success: float | None,
    max_probes: int | None,
    planners: tuple[str, ...] = tuple(ABSTAINING),
    max_failure: float | None = None,
) -> list[tuple[dict, list[dict]]]:
    """What the validation source prefers for the hand-over, for expected cost under each of ``costs``.

    ``threshold`` keeps ``min_success`` and ``max_probes`` (tuned without the hand-over) and
    gets the floor of ABSTAIN_FLOOR_SWEEP, or the break-even ``1 - c_abstain / c_fail``,
    that costs least on val; ties keep the floor nearest the break-even, then no bound on the
    shift score. Where the val beliefs carry shift scores, its bound (MAX_SHIFT_SWEEP) is
    tuned with the floor. ``expected-cost`` gets a floor and a bound the same way (its floor
    None where the break-even wins: the planner choosing the cheaper end by its belief). The
    threshold planner's
    decisions do not depend on the costs, so each of its settings is run once and costed
    under every entry of ``costs``. With ``max_failure``, only the settings whose failure is at
    most that on every shifted component of a mixed validation world (all but the first, the
    familiar one, whose failures re-probing answers for) compete on cost; where none is, the
    one of least worst-component failure is chosen. A plain validation source has no shifted
    component, so no cap binds there.

    Args:
        val: The validation source.
        grip: Outcome parameters.
        costs: The costs to choose a setting for, one choice each.
        min_success: The threshold planner's tuned min_success (needed with ``threshold``).
        max_probes: Its tuned maximum (None: all the source holds).
        planners: Which of ``threshold`` and ``expected-cost`` to tune.
        max_failure: The failure cap, a probability in (0, 1), or None (cost alone decides).

    Returns:
        Per entry of ``costs``: ``({"abstain_below", "max_shift", "ec_max_shift", "ec_abstain_below"}, rows)``,
        the choice (None for what was not tuned) and one row per setting tried (``planner``,
        the setting, failure, abstain, mean_probes, expected_cost; with a cap also
        ``worst_failure``, the largest failure over the capped components).
    """
    if "threshold" in planners and min_success is None:
        raise ValueError("tuning the threshold planner's floor needs its tuned min_success")
    cap = _check_max_failure(max_failure)
    labels = _labels(val) if cap is not None else None
    # A mix's shifted components; a plain source has none (its failures are the re-probe's): no cap binds.
    capped_parts = set() if labels is None else set(labels) - {_first_label(val)}
    bounds: list[float | None] = [None]
    if _has_shift(val):
        bounds = [None if m is None else m * TYPICAL_SHIFT for m in MAX_SHIFT_SWEEP]
        flag = familiar_flag(val)
        if flag is not None and flag not in bounds:
            bounds.append(flag)
        top = _max_score(val)
        if top is not None:  # a bound no validation score exceeds decides as no bound does (and ties keep None)
            bounds = [b for b in bounds if b is None or b < top]
    thr_runs: dict[tuple, list] = {}  # the plain loop's episodes per (floor, bound), costed again per cost
    replay = _replay(val, grip)

    def loosest(bound: float | None) -> tuple[int, float]:
        return (0, 0.0) if bound is None else (1, -bound)  # ties: no bound, then the loosest

    def row(name: str, setting: dict, results: list) -> dict:
        s = summarise(results, n_boot=0)
        out = {"planner": name, **setting} | {
            k: s[k]["value"] for k in ("failure", "abstain", "mean_probes", "expected_cost")
        }
        if cap is not None:
            out["worst_failure"] = worst_failure(results, labels, capped_parts)
        return out

    def capped(tried: list[dict]) -> list[dict]:
        """The settings that keep the cap (all of them without one); the least failing where none does."""
        if cap is None:
            return tried
        kept = [r for r in tried if r["worst_failure"] <= cap]
        return kept or [min(tried, key=lambda r: r["worst_failure"])]

    def cheapest(tried: list[dict], floor: str, bound: str, even: float) -> dict:
        """The cheapest setting within the cap; ties keep the floor nearest the break-even, then the loosest bound."""
        return min(capped(tried), key=lambda r: (r["expected_cost"], abs(r[floor] - even), r[floor], loosest(r[bound])))

    out = []
    for cost in costs:
        choice: dict = {"abstain_below": None, "max_shift": None, "ec_max_shift": None, "ec_abstain_below": None}
        rows: list[dict] = []
        if "threshold" in planners:
            even = _break_even(cost)
            tried = []
            for bound in bounds:
                for floor in sorted(set(ABSTAIN_FLOOR_SWEEP) | {even}):
                    setting = {"abstain_below": floor, "max_shift": bound}
                    tuned = {"min_success": min_success, "max_probes": max_probes, **setting}
                    planner = _planner("threshold", val, grip, cost, tuned)
                    if replay is not None and replay.serves(planner, val, grip, _limit(val)):
                        # the replay keeps each setting's decisions: costing them again is cheap
                        tried.append(row("threshold", setting, replay.run(planner, cost)))
                        continue
                    if (floor, bound) not in thr_runs:
                        thr_runs[floor, bound] = _run(planner, val, grip, cost)
                    tried.append(row("threshold", setting, _recost(thr_runs[floor, bound], cost)))
            best = cheapest(tried, "abstain_below", "max_shift", even)
            choice |= {"abstain_below": best["abstain_below"], "max_shift": best["max_shift"]}
            rows += tried
        if "expected-cost" in planners:
            even = _break_even(cost)
            tried = []
            # Each bound's episodes follow from those without a bound (the planner's only use of it
            # is to hand over first), where the beliefs are a memo's.
            memo = _memo(val) if FAST_REPLAYS else None
            for floor in sorted(set(ABSTAIN_FLOOR_SWEEP) | {even}):
                ec_floor = None if floor == even else floor  # the break-even: the planner as it is
                unbounded = None
                if memo is not None:
                    free = {"ec_max_shift": None, "ec_abstain_below": ec_floor}
                    unbounded = _run(_planner("expected-cost", val, grip, cost, free), val, grip, cost)
                for bound in bounds:
                    setting = {"ec_max_shift": bound, "ec_abstain_below": ec_floor}
                    if unbounded is not None:
                        results = with_shift_bound(unbounded, bound, memo, cost)
                    else:
                        results = _run(_planner("expected-cost", val, grip, cost, setting), val, grip, cost)
                    tried.append(row("expected-cost", {**setting, "ec_floor": floor}, results))
            best = cheapest(tried, "ec_floor", "ec_max_shift", even)
            choice |= {"ec_max_shift": best["ec_max_shift"], "ec_abstain_below": best["ec_abstain_below"]}
            rows += tried
        out.append((choice, rows))
    return out


def familiar_part(val: ProbeSource) -> ProbeSource:
    """The part of a validation world the threshold's re-probing knobs are tuned on: its first component.

    A mixed world's first bank holds the familiar objects (``val_log``); its shifted ones fail
    whatever the threshold (they are the hand-over's to handle), so their share would only add
    noise to the failure-first argmin (docs/experiments/2026-12-21-far-off-validation.md). A
    plain source is its own familiar part.
    """
    return val.sources[0] if isinstance(val, MixedSource) else val


def _first_label(val: ProbeSource) -> str | None:
    """The label of a mixed world's first component (through a replay of it); None for a plain source."""
    if isinstance(val, ProbeOrders):
        return _first_label(val.source)
    return val.labels[0] if isinstance(val, MixedSource) else None


def _check_max_failure(value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"max_failure must be a probability in (0, 1) or None (no cap), got {value!r}")
    cap = float(value)
    if not 0.0 < cap < 1.0:  # also refuses NaN
        raise ValueError(f"max_failure must be a probability in (0, 1) or None (no cap), got {value!r}")
    return cap


def worst_failure(results: list, labels: list[str] | None = None, parts: set[str] | None = None) -> float:
    """The largest failure rate (crush or drop) over the components named by ``labels``.

    ``labels`` gives each result's component (:func:`_labels`); None takes the results as one.
    ``parts`` keeps only those components (None: every one); 0 where none is left.
    """
    if labels is None:
        labels = [""] * len(results)
    if len(labels) != len(results):
        raise ValueError(f"{len(labels)} labels for {len(results)} results")
    failed: dict[str, list[bool]] = {}
    for r, lab in zip(results, labels, strict=True):
        if parts is None or lab in parts:
            failed.setdefault(lab, []).append(r.outcome.failed)
    return max(float(np.mean(f)) for f in failed.values()) if failed else 0.0


def _labels(source: ProbeSource) -> list[str] | None:
    """The component each object of a mixed source (or a replay of one) was drawn from; None otherwise."""
    if isinstance(source, MixedSource):
        return [source.label_of(i) for i in range(source.n_objects)]
    if isinstance(source, ProbeOrders):
        inner = _labels(source.source)
        return None if inner is None else [inner[source.object_of(i)] for i in range(source.n_objects)]
    return None


def _by_source(results: list, labels: list[str], n_boot: int) -> dict:
    """Summaries of the results of each component of a mixture, in the mixture's order."""
    order = list(dict.fromkeys(labels))
    return {
        lab: summarise([r for r, x in zip(results, labels, strict=True) if x == lab], n_boot=n_boot) for lab in order
    }


def _versus(runs: dict, name: str, others: list[str], n_boot: int) -> dict:
    """Paired differences in cost per object: ``name`` minus each of ``others``."""
    return {o: paired_cost_difference(runs[name], runs[o], n_boot=n_boot) for o in others if o in runs}


def compare(
    test: ProbeSource,
    val: ProbeSource | None,
    *,
    policies: tuple[str, ...] = POLICIES,
    window: float = DEFAULT_WINDOW,
    costs: CostConfig | None = None,
    n_boot: int = BOOTSTRAP,
    tune: str = "failure",
    orders: int | str = 1,
    abstain_costs: tuple[float, ...] = ABSTAIN_COST_SWEEP,
    policy_args: Mapping[str, Mapping[str, object]] | None = None,
    max_failure: float | None = None,
) -> dict:
    """Run every policy on ``test``; thresholds tuned on ``val`` (required for 'threshold').

    A policy is a built-in name or a ``module:Class`` plug-in (:func:`decide.make_planner`),
    built with ``policy_args[spec]`` as its keyword arguments and nothing else: it is not
    tuned, and never sees the window or the costs. Its decisions are taken to ignore the
    costs, so the abstain sweep re-costs its episodes at each c_abstain.

    ``orders`` > 1 replays every bank object (test and val) in that many cyclic orders of its
    grasps (:class:`decide.sources.ProbeOrders`; ``"all"``: as many as it holds grasps, so
    every grasp is a first grasp once): rates over the episodes, intervals over objects. A
    live test source is run once per object; a mixed one draws from its replayed components.

    The abstaining policies (``threshold``, ``expected-cost``) are run again at every cost of
    abstaining in ``abstain_costs`` (``abstain_sweep``; the threshold's floor re-tuned on
    ``val`` each time), beside the policies that never abstain, whose costs do not depend on
    it; their differences are paired over objects. ``max_failure`` caps the failure of the
    hand-over's tuned settings on the shifted components of ``val`` (:func:`tune_abstain`).
    The threshold's min_success and maximum are tuned on :func:`familiar_part` of ``val``,
    the hand-over's knobs on the whole of it.
    """
    costs = costs or CostConfig()
    _check_max_failure(max_failure)
    test, val = _replayed(test, orders), _replayed(val, orders)
    grip = GripConfig(window=window)
    unknown = [p for p in policies if p not in PLANNERS and not is_plugin(p)]
    if unknown:
        raise ValueError(f"unknown policies {unknown}; expected any of {list(PLANNERS)} or 'module:Class'")
    policy_args = {name: dict(kwargs) for name, kwargs in (policy_args or {}).items()}
    stray = [name for name in policy_args if not is_plugin(name) or name not in policies]
    if stray:
        raise ValueError(f"policy arguments for {stray}: only the module:Class policies compared take them")
    _check_objective(tune)
    wants_threshold = any(p in THRESHOLDS for p in policies)
    if wants_threshold and val is None:
        raise ValueError("the threshold planner is tuned on a validation bank: give one")
    familiar = familiar_part(val) if val is not None else None
    val_grid = threshold_grid(familiar, grip, costs) if familiar is not None else None
    tolerance = failure_tolerance(familiar) if familiar is not None and tune == "failure" else 0.0
    tuned, tuned_max = best_setting(val_grid, tune, tolerance) if wants_threshold else (None, None)
    abstainers = tuple(p for p in policies if p in ABSTAINING)
    setting: dict = {"min_success": tuned, "max_probes": tuned_max}
    swept = [costs] + [
        CostConfig(c_probe=costs.c_probe, c_fail=costs.c_fail, c_abstain=c)
        for c in abstain_costs
        if 0.0 < c <= costs.c_fail and c != costs.c_abstain
    ]
    choices: list[dict] = [{} for _ in swept]
    abstain_rows = None
    if abstainers and val is not None:
        tuning = tune_abstain(val, grip, swept, tuned, tuned_max, abstainers, max_failure=max_failure)
        choices = [choice for choice, _ in tuning]
        abstain_rows = tuning[0][1]
        setting |= choices[0]
    val_split = _split_name(val) if val is not None else None
    labels = _labels(test)
    out = {
        "window": window,
        "costs": {"c_probe": costs.c_probe, "c_fail": costs.c_fail, "c_abstain": costs.c_abstain},
        "rho": test.rho,
        "objects": _objects(test),
        "max_probes": test.max_probes,
        "threshold_min_success": tuned,
        "threshold_max_probes": tuned_max,
        "threshold_tuned_for": tune if tuned is not None else None,
        "threshold_tuned_on": _split_name(familiar) if tuned is not None else None,
        "threshold_failure_tolerance": tolerance if tuned is not None and tune == "failure" else None,
        "threshold_abstain_below": setting.get("abstain_below") if "threshold" in policies else None,
        "threshold_max_shift": setting.get("max_shift") if "threshold" in policies else None,
        "expected_cost_max_shift": setting.get("ec_max_shift") if "expected-cost" in policies else None,
        "expected_cost_abstain_below": setting.get("ec_abstain_below") if "expected-cost" in policies else None,
        "abstain_tuned_on": val_split if abstain_rows else None,
        "abstain_max_failure": max_failure if abstain_rows and _first_label(val) is not None else None,
        "orders": _orders(test),
        "val_split": val_split,
        "policies": {},
    }
    if labels is not None:
        out["mix"] = _mix_description(test)
    plugins = [name for name in policies if is_plugin(name)]
    if plugins:  # what each plug-in was built with, for the report (values the JSON cannot hold as repr)
        out["policy_args"] = {name: _jsonable(policy_args.get(name, {})) for name in plugins}
    runs = {}
    for name in policies:
        if is_plugin(name):
            planner = plugin_planner(name, policy_args.get(name))
        else:
            planner = _planner(name, test, grip, costs, setting)
        runs[name] = _run(planner, test, grip, costs)
        out["policies"][name] = summarise(runs[name], n_boot=n_boot)
    # The threshold planner's episodes at each of its hand-over settings (they ignore costs).
    thr_runs = {}
    if "threshold" in runs:
        thr_runs[setting["abstain_below"], setting["max_shift"]] = runs["threshold"]
    if labels is not None:
        per = {name: _by_source(r, labels, n_boot) for name, r in runs.items()}
        out["sources"] = {lab: {name: per[name][lab] for name in runs} for lab in dict.fromkeys(labels)}
    if test.max_probes is not None:  # the all-probes bound: fuse every grasp the source holds, then grip
        bound = FixedProbesPlanner(test.max_probes, grip=grip)
        out["all_probes"] = summarise(_run(bound, test, grip, costs), n_boot=n_boot)
    out["threshold_grid"] = grid = threshold_grid(test, grip, costs)
    out["threshold_curve"] = [r for r in grid if r["max_probes"] == _limit(test)]  # up to all the source holds
    out["success_reliability"] = success_reliability(test, grip=grip)
    if any(p in EXPECTED_COSTS for p in policies):
        # Re-probing, compared without the hand-over: the threshold setting (min_success and
        # maximum) cheapest on the test objects themselves, the hardest bar; and, per maximum,
        # the cheapest min_success.
        base = runs.get("expected-cost-no-abstain")
        if base is None:
            base = _run(_planner("expected-cost-no-abstain", test, grip, costs), test, grip, costs)

        def versus(rows: list[dict]) -> dict:
            best, best_max = best_setting(rows, "cost")
            planner = _planner("threshold-no-abstain", test, grip, costs, {"min_success": best, "max_probes": best_max})
            diff = paired_cost_difference(base, _run(planner, test, grip, costs), n_boot=n_boot)
            return {"min_success": best, "max_probes": best_max, "difference": diff}

        per_max = {
            m: versus([r for r in grid if r["max_probes"] == m]) for m in sorted({r["max_probes"] for r in grid})
        }
        # the grid's cheapest setting is the cheapest of its own maximum's curve
        out["expected_cost_vs_best_threshold"] = per_max[best_setting(grid, "cost")[1]]
        out["expected_cost_vs_best_threshold_per_max"] = list(per_max.values())
        if val_grid is not None:  # the best setting the tuning protocol can pick: cheapest on val
            out["expected_cost_vs_val_tuned_threshold"] = versus(val_grid)
        out["expected_cost_curve"] = expected_cost_curve(test, grip, costs)
        if test.max_probes is None or test.max_probes >= 2:
            ec = _planner("expected-cost-no-abstain", test, grip, costs)
            out["expected_cost_value_check"] = reprobe_value_check(
                ec, test, grip=grip, costs=costs, n_boot=n_boot, fused=_memo(test)
            )
    if val_grid is not None:
        out["threshold_grid_val"] = val_grid
    if abstain_rows:
        out["abstain_tuning_val"] = abstain_rows
    if abstainers:
        by_cost = {c.c_abstain: (c, setting | choice) for c, choice in zip(swept, choices, strict=True)}
        out["abstain_sweep"] = [
            _abstain_row(*by_cost[c], costs, runs, thr_runs, test, grip, labels, n_boot)
            for c in sorted(set(abstain_costs) & set(by_cost))
        ]
    return out


def _abstain_row(
    costs: CostConfig,
    chosen: dict,
    main: CostConfig,
    runs: dict,
    thr_runs: dict,
    test: ProbeSource,
    grip: GripConfig,
    labels: list[str] | None,
    n_boot: int,
) -> dict:
    """The abstaining policies at one cost of abstaining, against those that never abstain (paired).

    ``runs`` are the comparison's episodes (under ``main``); the policies that never abstain cost the same at
    any c_abstain, the abstaining ones are run with ``chosen`` (the threshold planner's
    episodes shared through ``thr_runs`` and re-costed: its decisions ignore costs).
    """
    here = dict(runs)
    for name in filter(is_plugin, runs):  # a plug-in never sees the costs: its episodes hold at any c_abstain
        here[name] = _recost(runs[name], costs)
    if "threshold" in runs:
        key = (chosen["abstain_below"], chosen["max_shift"])
        if key not in thr_runs:
            thr_runs[key] = _run(_planner("threshold", test, grip, costs, chosen), test, grip, costs)
        here["threshold"] = _recost(thr_runs[key], costs)
    if "expected-cost" in runs and costs != main:
        here["expected-cost"] = _run(_planner("expected-cost", test, grip, costs, chosen), test, grip, costs)
    never = [n for n in runs if n not in ABSTAINING and n != "oracle"]
    row = {
        "c_abstain": costs.c_abstain,
        "threshold_abstain_below": chosen.get("abstain_below") if "threshold" in runs else None,
        "threshold_max_shift": chosen.get("max_shift") if "threshold" in runs else None,
        "expected_cost_max_shift": chosen.get("ec_max_shift") if "expected-cost" in runs else None,
        "expected_cost_abstain_below": chosen.get("ec_abstain_below") if "expected-cost" in runs else None,
        "policies": {name: summarise(here[name], n_boot=n_boot) for name in ABSTAINING if name in runs},
        "versus": {name: _versus(here, name, never, n_boot) for name in ABSTAINING if name in runs},
    }
    if labels is not None:
        row["sources"] = {name: _by_source(here[name], labels, n_boot) for name in ABSTAINING if name in runs}
    return row


def _jsonable(kwargs: Mapping[str, object]) -> dict[str, object]:
    """Keyword arguments as the JSON report can hold them: JSON values kept, anything else as its repr."""
    out: dict[str, object] = {}
    for key, value in kwargs.items():
        try:
            json.dumps(value)
        except (TypeError, ValueError):
            value = repr(value)
        out[key] = value
    return out


def _objects(source: ProbeSource) -> int:
    """Physical objects behind a source: a replay's source's, a mixture's distinct draws."""
    if isinstance(source, ProbeOrders) and not isinstance(source.source, MixedSource):
        return source.source.n_objects
    if isinstance(source, MixedSource | ProbeOrders):
        return len({source.group_of(i) for i in range(source.n_objects)})
    return source.n_objects


def _orders(source: ProbeSource) -> int:
    """Orders of its grasps each object is replayed in (a mixture: the most of its components)."""
    if isinstance(source, ProbeOrders):
        return source.orders
    if isinstance(source, MixedSource):
        return max(_orders(s) for s in source.sources)
    return 1


def _mix_description(source: ProbeSource) -> dict:
    """Weights, stream length and seed of a mixed source (or a replay of one)."""
    while isinstance(source, ProbeOrders):
        source = source.source
    assert isinstance(source, MixedSource)
    return {
        "weights": dict(zip(source.labels, source.weights, strict=True)),
        "draws": source.n_objects,
        "seed": source.seed,
        "component_objects": {lab: _objects(s) for lab, s in zip(source.labels, source.sources, strict=True)},
    }


ORDERS_ALL = "all"


def _replayed(source: ProbeSource | None, orders: int | str) -> ProbeSource | None:
    """A bank source replayed in ``orders`` orders (ORDERS_ALL: one per grasp it holds).

    A mixed source is rebuilt from its components replayed so (the same draw of components
    and objects, each object now one of its replays).
    """
    if isinstance(source, MixedSource):
        parts = [
            (lab, _replayed(s, orders), w)
            for lab, s, w in zip(source.labels, source.sources, source.weights, strict=True)
        ]
        return MixedSource(parts, source.n_objects, source.seed)
    if orders == ORDERS_ALL:
        orders = source.max_probes if isinstance(source, BankSource) else 1
    if isinstance(orders, bool) or not isinstance(orders, int):
        raise ValueError(f"orders must be an integer >= 1 or {ORDERS_ALL!r}, got {orders!r}")
    if orders == 1 or not isinstance(source, BankSource):
        return source
    return ProbeOrders(source, orders)


def _split_name(source: ProbeSource) -> str:
    """The split a bank-backed source was built from ('val' if it does not say); a mixture's weights."""
    if isinstance(source, ProbeOrders):
        return _split_name(source.source)
    if isinstance(source, MixedSource):
        return ",".join(f"{lab}={w:g}" for lab, w in zip(source.labels, source.weights, strict=True))
    bank = getattr(source, "bank", None)
    return bank.metadata.get("split", "val") if bank is not None else "val"


def _read_at(curve: list[dict], n: float) -> float | None:
    """A curve's failure rate interpolated at ``n`` mean probes (None where it does not reach n)."""
    curve = sorted(curve, key=lambda r: r["mean_probes"])
    x = np.array([r["mean_probes"] for r in curve])
    y = np.array([r["failure"] for r in curve])
    return float(np.interp(n, x, y)) if x[0] <= n <= x[-1] + 1e-9 else None


def equal_budget(result: dict) -> list[dict]:
    """Threshold's lowest failure rate at the mean probes of each fixed-N, over its maxima.

    Each maximum's curve (min_success swept) is interpolated at N where it reaches N; the row
    keeps the maximum whose curve fails least there (a tie keeps the smaller maximum). Where
    the result holds expected-cost's curve (its probe price swept), the row also reads it at
    N (``expected_cost_failure``; None where the curve does not reach N).
    """
    grid = result.get("threshold_grid") or result["threshold_curve"]
    by_max: dict[int | None, list[dict]] = {}
    for row in grid:
        by_max.setdefault(row.get("max_probes"), []).append(row)
    rows = []
    for name, n in (("fixed-2", 2), ("fixed-3", 3), ("fixed-5", 5)):
        if name not in result["policies"]:
            continue
        best = None
        for max_probes, curve in sorted(by_max.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)):
            failure = _read_at(curve, n)
            if failure is not None and (best is None or failure < best[0] - 1e-12):
                best = (failure, max_probes)
        if best is not None:
            row = {
                "policy": name,
                "mean_probes": n,
                "fixed_failure": result["policies"][name]["failure"]["value"],
                "threshold_failure": best[0],
                "threshold_max_probes": best[1],
            }
            if "expected_cost_curve" in result:
                row["expected_cost_failure"] = _read_at(result["expected_cost_curve"], n)
            rows.append(row)
    return rows


def parse_mix(text: str) -> list[tuple[str, float]]:
    """``NAME=WEIGHT,NAME=WEIGHT,...`` (``--mix``) as (name, weight) pairs.

    Raises:
        ValueError: For an entry without ``=``, a weight that is not a number > 0, a name
            given twice, or weights that do not sum to 1 (within MIX_WEIGHT_TOL).
    """
    entries = [e.strip() for e in str(text).split(",") if e.strip()]
    if not entries:
        raise ValueError(f"--mix {text!r}: expected NAME=WEIGHT,... (for example iid=0.8,bigger=0.1,smaller=0.1)")
    out: list[tuple[str, float]] = []
    for entry in entries:
        name, eq, raw = entry.rpartition("=")
        name = name.strip()
        if not eq or not name:
            raise ValueError(f"--mix entry {entry!r}: expected NAME=WEIGHT (a bank name or file, then its weight)")
        try:
            weight = float(raw)
        except ValueError:
            raise ValueError(f"--mix entry {entry!r}: the weight {raw.strip()!r} is not a number") from None
        if not 0.0 < weight < math.inf:
            raise ValueError(f"--mix entry {entry!r}: the weight must be a number > 0, got {raw.strip()!r}")
        if name in (n for n, _ in out):
            raise ValueError(f"--mix names {name!r} twice")
        out.append((name, weight))
    total = math.fsum(w for _, w in out)
    if abs(total - 1.0) > MIX_WEIGHT_TOL:
        raise ValueError(
            f"--mix {text!r}: the weights must sum to 1 (within {MIX_WEIGHT_TOL:g}), they sum to {total!r}"
        )
    return out


BANK_SUFFIXES = (".npz", ".json")


def known_banks(banks_dir: Path, model: str | None = None) -> dict[str, Path]:
    """Bank names in ``banks_dir``: every file's stem, and for ``model``'s banks (``SPLIT_MODEL``) the split alone."""
    found: dict[str, Path] = {}
    for path in sorted(Path(banks_dir).glob("*")):
        if path.suffix in BANK_SUFFIXES and not path.name.startswith("."):
            found.setdefault(path.stem, path)
    if model:
        suffix = f"_{model}"
        for stem, path in list(found.items()):
            if stem.endswith(suffix) and len(stem) > len(suffix):
                found.setdefault(stem[: -len(suffix)], path)
    return found


def default_val_mix(banks_dir: Path, model: str) -> str | None:
    """The first of :data:`VAL_MIXES` whose every bank ships for ``model``, else None."""
    known = known_banks(banks_dir, model)
    for mix in VAL_MIXES:
        if all(f"{name}_{model}" in known for name, _ in parse_mix(mix)):
            return mix
    return None


def resolve_bank(name: str, banks_dir: Path, model: str | None = None) -> Path:
    """The bank file ``name`` means: a path to a file, or a name of :func:`known_banks`.

    Raises:
        ValueError: For a name that is neither, naming the known banks.
    """
    path = Path(name)
    if path.suffix in BANK_SUFFIXES or len(path.parts) > 1:
        if not path.is_file():
            raise ValueError(f"bank file {name!r} does not exist")
        return path
    known = known_banks(banks_dir, model)
    if name not in known:
        names = ", ".join(sorted(known)) or "none"
        raise ValueError(
            f"unknown bank {name!r}; known banks (in {banks_dir}, model {model!r}): {names}; or give a bank file's path"
        )
    return known[name]


def mixed_source(
    spec: str | list[tuple[str, float]],
    banks_dir: Path,
    *,
    model: str | None = None,
    n_objects: int = MIX_OBJECTS,
    seed: int = 0,
) -> MixedSource:
    """A mixed world of banks: ``spec`` as ``--mix`` takes it (names or files, weights summing to 1).

    Every component fuses with the first one's rho: a robot meets the objects of every source
    with one estimator and one planner, which fuses at the rho of its familiar validation bank
    (name that bank first). A validation bank of shifted objects stores the rho estimated on
    its own objects; it is kept in the bank, not used here.
    """
    pairs = parse_mix(spec) if isinstance(spec, str) else list(spec)
    paths = [(name, resolve_bank(name, banks_dir, model), w) for name, w in pairs]
    first = BankSource(paths[0][1])
    parts = [(paths[0][0], first, paths[0][2])]
    parts += [(name, BankSource(path, rho=first.rho), w) for name, path, w in paths[1:]]
    return MixedSource(parts, n_objects, seed)


def _fingerprint(source: BankSource) -> str | None:
    """The fingerprint of the model whose beliefs a bank holds (None where it does not say)."""
    return source.bank.metadata.get("model_fingerprint")


def comparison_sources(
    model: Path,
    *,
    bank: Path | None = None,
    val_bank: Path | None = None,
    val_mix: str | None = None,
    mix: str | None = None,
    split: str | None = None,
    live: int | None = None,
    val_split: str = TUNING_SPLIT,
    mix_objects: int | None = None,
    seed: int = 0,
    data_dir: Path | None = None,
    workers: int | None = None,
    backend: str = "local",
    say: Callable[[str], None] = print,
) -> tuple[ProbeSource, ProbeSource]:
    """The (test, validation) sources of a comparison, as the ``closed-loop`` command's options name them.

    Validation: the bank ``val_bank`` (default the shipped one), or the mixed world
    ``val_mix``; with neither, and no ``split`` or ``live``, :func:`default_val_mix` where
    its banks ship for ``model``. Test: the mixed world ``mix``; or a bank of ``split``
    built with ``model`` (``live``: that many objects grasped as the policies ask); or the
    bank ``bank`` (default the shipped one). Without a validation source given, the test
    beliefs must be the shipped validation bank's model's (thresholds tuned on another
    estimator's beliefs would not mean the same thing), except with ``split``/``live``,
    where a model other than the shipped one gets a ``val_split`` bank of its own
    (:data:`BANK_PROBES` grasps per object, built first, saying so through ``say``). Banks
    built here simulate their missing grasps on ``backend``.

    Raises:
        ValueError: For options that exclude each other, or test banks of another model
            than the validation bank's.
    """
    from decide.env import BANKS_DIR, DEFAULT_BANK, DEFAULT_VAL_BANK

    model_name = Path(model).name
    draws = MIX_OBJECTS if mix_objects is None else mix_objects
    if val_mix is not None and val_bank is not None:
        raise ValueError("give --val-bank or --val-mix, not both")
    val_given = val_bank is not None or val_mix is not None
    shipped_val = BankSource(val_bank or DEFAULT_VAL_BANK)  # the shipped val bank: whose beliefs they are
    if val_mix is None and val_bank is None and live is None and split is None:
        val_mix = default_val_mix(BANKS_DIR, model_name)  # the validation world, where its banks ship
    val = (
        shipped_val
        if val_mix is None
        else mixed_source(val_mix, BANKS_DIR, model=model_name, n_objects=draws, seed=seed)
    )
    if mix is not None:
        if bank is not None or split is not None or live is not None:
            raise ValueError("--mix is the test world: give it without --bank, --split or --live")
        test = mixed_source(mix, BANKS_DIR, model=model_name, n_objects=draws, seed=seed)
        shipped = _fingerprint(shipped_val) if not val_given else None
        for label, src in zip(test.labels, test.sources, strict=True):
            made_by = _fingerprint(src)
            if not val_given and made_by != shipped:
                raise ValueError(
                    f"the --mix bank {label!r} was made by another model than the shipped validation bank"
                    f" (fingerprint {str(made_by)[:12]} vs {str(shipped)[:12]}); give --val-bank FILE or --val-mix,"
                    " validation banks of the same model (grasp-belief probe-bank --split val_log --model M)"
                )
    elif live is not None or split is not None:
        from scenarios.probes import LiveSource, build_bank, model_fingerprint
        from sim.backends import RayBackend, connect_ray, open_backend

        if live is not None and backend != "local":
            connect_ray(workers)  # kept up for the live re-grasps: Ray shuts down with the process
        with open_backend(backend, workers) as runner:  # the banks' missing grasps, the live first grasps
            sim = {"data_dir": data_dir, "workers": workers, "backend": runner}
            if not val_given and _fingerprint(shipped_val) != model_fingerprint(model):
                # Tune and take rho on the beliefs of the estimator the test objects get.
                say(f"building a {val_split} bank of {BANK_PROBES} grasps per object with {model}")
                val = BankSource(build_bank(val_split, model, BANK_PROBES, **sim))
            if live is None:
                test = BankSource(build_bank(split, model, BANK_PROBES, rho=val.rho, **sim))
            else:  # every object's first grasp at once on the backend, then each policy's re-grasps in rounds
                held = RayBackend() if runner is not None else None  # outlives this block (above)
                test = LiveSource(split or "iid", model, rho=val.rho, n_objects=live, runner=held, workers=workers)
                test.fetch_first_grasps()
    else:
        test = BankSource(bank or DEFAULT_BANK)
        made_by = (_fingerprint(test), None if val_given else _fingerprint(shipped_val))
        if not val_given and made_by[0] != made_by[1]:
            # Thresholds tuned on another estimator's beliefs would not mean the same thing.
            raise ValueError(
                f"the test bank {bank} was made by another model than the shipped validation bank"
                f" (fingerprint {str(made_by[0])[:12]} vs {str(made_by[1])[:12]}); give --val-bank FILE,"
                " a validation bank of the same model (grasp-belief probe-bank --split val_log --model M)"
            )
    return test, val


def compare_with_readings(test: ProbeSource, val: ProbeSource, **kwargs: object) -> dict:
    """:func:`compare`, with a bank's fused coverage (``coverage_90``) and the ``equal_budget`` reading.

    ``kwargs`` go to :func:`compare`; the coverage is read where ``test`` is a bank.
    """
    from decide.bank import coverage_table

    result = compare(test, val, **kwargs)
    if isinstance(test, BankSource):
        result["coverage_90"] = coverage_table(test.bank)
    result["equal_budget"] = equal_budget(result)
    return result
