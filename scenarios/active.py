"""Active probing in closed loop: the ``active`` planner against single-profile policies, paired.

Every policy runs in one loop (:func:`decide.run_active_policy`) on the same objects and
poses: a bank per probe profile of a test split (:class:`decide.ProfileBanks`), fused with
the correlation matrix estimated on the validation banks of the same profiles; ``active``'s
error model is fitted on those validation banks too, and each single-profile threshold policy
is tuned there. Nothing is tuned on the test split.

What it reports (failure and drop rates with 95 % bootstrap intervals over objects):

- curves of failure rate against mean probe cost, without the hand-over: threshold and
  expected-cost with each single profile (min_success and the decision's probe price swept),
  ``lookahead@p`` (``active``'s own planner allowed profile p alone: its look-ahead without the
  choice of profile) and ``active`` (each with its decision's probe price swept);
- at equal cost: each single-profile policy's operating point on the test split, and the
  ``active`` curve read at that point's mean probe cost, with a paired bootstrap interval of
  the difference (objects resampled, every curve recomputed, the read repeated);
- the same for the drops of the softest objects (k <= :data:`SOFT_K`);
- with the hand-over, at the comparison's costs: expected cost of ``active``, of
  expected-cost and of ``lookahead@p`` with each profile, paired differences;
- what each object class gets: the share of each profile among ``active``'s grasps, and of its
  first decision after the opening grasp (grip, hand-over or a profile), against true k (PNG).

``active``'s first grasp is the one choice it makes on the prior alone, the same for every
object: it is tuned on the validation banks (:func:`tune_opening`), as the thresholds are, and
along the curve at each decision price (:func:`openings_by_price`), so that the curve reaches
the cheap single-profile points too.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np

from decide import (
    ActivePlanner,
    BankSource,
    CostConfig,
    GripConfig,
    Outcome,
    ProbeBank,
    ProfileBanks,
    ProfileErrorModel,
    ReadingCalibration,
    ShapeReadingCalibration,
    SingleProfile,
    SuccessCalibration,
    estimate_profile_correlation,
    make_planner,
    run_active_object,
    run_active_policy,
    summarise,
)
from decide.active import ActiveResult
from decide.env import BANKS_DIR, ENV_ID_ACTIVE
from decide.profile_sources import bank_profile
from scenarios.closed_loop import EXPECTED_COST_PROBE_PRICES, THRESHOLD_SWEEP, resolve_bank, tune_threshold
from sim.files import save_figure_atomic, write_text_atomic
from sim.profiles import get_profile

Calibration = ReadingCalibration | ShapeReadingCalibration
"""A reading calibration of every grasp: one per profile, or one per profile and shape."""

SOFT_K = 4.0
"""N/m: the soft end whose drops the comparison counts apart (iid's k = 3 objects; val_log's 2 and 4)."""

ACTIVE_PROBE_PRICES = (0.00005, 0.0001, *EXPECTED_COST_PROBE_PRICES, 0.2, 0.5, 1.0)
"""The decision probe prices ``active``'s curve is traced over: expected-cost's, and beyond both
ends, so that the curve reaches every single-profile operating point it is read at (with the
0.8 s ``tap`` a tap-only policy costs less than ``active`` at expected-cost's dearest price)."""

BOOTSTRAP = 1000
MAX_K_ROWS = 12
"""Objects of at most this many distinct k are reported per k; more (iid_log's 70) per band of K_BANDS."""
K_BANDS = (2.0, 3.0, 4.0, 5.0, 10.0, 30.0, 110.0)
"""N/m: band edges of the per-class report, fine at the soft end where the probe choice differs
(5, 30 and 110 are the profile screen's bands, docs/profiles.md)."""
COST_TICKS = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
"""Mean probe costs labelled on the curves' log axis (Table 1 probes)."""
OWN_CHOICE = "own choice"
"""The key of ``active``'s unforced opening in a report's ``opening_validation_costs``."""

DEFAULT_TEST_BANKS = ("iid_standard", "iid_stair", "iid_quickstair", "iid_tap", "iid_easeoff")
"""The shipped banks ``grasp-belief active`` compares on: iid's objects grasped with Table 1's
probe (read by ``models/standard``), with ``stair`` (``models/stair``), with the 1.3 s
``quickstair`` (``models/quickstair``), with the 0.8 s ``tap`` (``models/tap``; it joined
by a rule read on validation, docs/experiments/2026-12-17-active-probing.md) and with the 1.3 s
``easeoff`` (``models/easeoff``; by a rule read on validation,
docs/experiments/2026-12-25-ease-off-probe.md). ``press`` (``iid_press``, ``models/press``)
reads less than ``quickstair`` in every band at the same duration, so it is left out by default."""
DEFAULT_VAL_BANKS = (
    "val_log_standard",
    "val_log_stair",
    "val_log_quickstair",
    "val_log_tap",
    "val_dense_standard",
    "val_dense_stair",
    "val_dense_quickstair",
    "val_dense_tap",
    "val_log_easeoff",
    "val_dense_easeoff",
)
"""The validation banks of the same estimators (the banks of one profile taken together):
reading calibration, error model, correlation, opening and thresholds' tuning. ``val_dense``
(80 log-spaced stiffnesses, 24 at or below 5 N/m) joined ``val_log``'s eight by a rule read on
validation, docs/experiments/2026-12-22-active-soft-classes.md."""


@dataclass
class Curve:
    """A policy family's episodes per setting (no hand-over): per-object probe costs, failures, soft drops."""

    name: str
    settings: list[float]
    cost: np.ndarray  # (settings, objects): probe cost per object (mean probes at equal durations)
    failed: np.ndarray  # (settings, objects) bool
    soft_drop: np.ndarray  # (settings, objects) bool: a drop of an object with k <= SOFT_K

    def point(self, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per setting: mean probe cost, failure rate, soft-drop count scaled to all objects (objects ``index``)."""
        idx = slice(None) if index is None else index
        return self.cost[:, idx].mean(1), self.failed[:, idx].mean(1), self.soft_drop[:, idx].mean(1)


def profile_banks(
    paths: Sequence[Path | str | ProbeBank],
    val: ProfileBanks | None = None,
    calibration: Calibration | None = None,
) -> ProfileBanks:
    """Banks of one split's objects per profile (several banks of one profile: their objects together).

    Each grasp is calibrated by ``calibration`` (None: as read); the correlation is estimated
    on the (calibrated) banks (``val`` None) or taken from ``val``.
    """
    named = banks_by_profile(paths)
    if calibration is not None:
        named = {p: calibration.bank(p, b) for p, b in named.items()}
    correlation = estimate_profile_correlation(named) if val is None else val.correlation
    durations = {name: get_profile(name).duration for name in named}
    return ProfileBanks(list(named.values()), correlation=correlation, durations=durations)


def banks_by_profile(paths: Sequence[Path | str | ProbeBank]) -> dict[str, ProbeBank]:
    """Load the banks and join those of one profile (:meth:`decide.ProbeBank.concatenate`), in first-seen order."""
    grouped: dict[str, list[ProbeBank]] = {}
    for p in paths:
        bank = p if isinstance(p, ProbeBank) else ProbeBank.load(Path(p))
        grouped.setdefault(bank_profile(bank), []).append(bank)
    return {name: bs[0] if len(bs) == 1 else ProbeBank.concatenate(bs) for name, bs in grouped.items()}


def sources(
    test: Sequence[Path | str | ProbeBank],
    val: Sequence[Path | str | ProbeBank],
    calibrate: bool = True,
    two_sided: bool = True,
    exponents: tuple[float, ...] | None = None,
    by_shape: bool = False,
) -> tuple[ProfileBanks, ProfileBanks, Calibration | None]:
    """The comparison's test and validation sources, and the reading calibration (None if not ``calibrate``).

    The calibration is fitted on ``val`` and applied to both (``two_sided`` and ``exponents``
    go to :meth:`decide.ReadingCalibration.fit`: by default the shipped one, its variance set
    partly by the reading and narrowed or widened; ``by_shape``: one per profile and shape,
    :class:`decide.ShapeReadingCalibration`); the correlation is estimated on the calibrated
    validation banks.
    """
    raw = banks_by_profile(val)
    kind = ShapeReadingCalibration if by_shape else ReadingCalibration
    calibration = kind.fit(raw, two_sided=two_sided, exponents=exponents) if calibrate else None
    val_source = profile_banks(list(raw.values()), calibration=calibration)
    return profile_banks(test, val_source, calibration), val_source, calibration


def shipped_env(
    test: Sequence[str] = DEFAULT_TEST_BANKS,
    val: Sequence[str] = DEFAULT_VAL_BANKS,
    *,
    by_shape: bool = False,
    **kwargs: object,
) -> gym.Env:
    """``grasp_belief/ActiveRegrasp-v0`` on shipped banks, calibrated as ``grasp-belief active`` is.

    ``test``, ``val``: shipped bank names or files, one test bank per profile (:func:`sources`:
    the reading calibration and the correlation come from ``val``). ``by_shape``: the reading
    calibration per profile and shape (``--calibration reading-shape``). ``kwargs`` go to the
    env (``costs``, ``grip``, ``max_probes``).
    """
    test_paths, val_paths = [resolve_bank(n, BANKS_DIR) for n in test], [resolve_bank(n, BANKS_DIR) for n in val]
    source, _, _ = sources(test_paths, val_paths, by_shape=by_shape)
    return gym.make(ENV_ID_ACTIVE, source=source, **kwargs)


def _probe_cost(results: Sequence[ActiveResult], source: ProfileBanks, costs: CostConfig) -> np.ndarray:
    """Probe cost per object in Table 1 probes (= probes when every profile lasts Table 1's 2.2 s)."""
    unit = replace(costs, c_probe=1.0)
    return np.array([math.fsum(source.probe_cost(p, unit) for p in r.profiles) for r in results])


def _curve(name: str, settings: Sequence[float], runs: Sequence[list[ActiveResult]], source, costs) -> Curve:
    k = np.array([source.truth(i).stiffness for i in range(source.n_objects)])
    soft = k <= SOFT_K
    return Curve(
        name,
        list(settings),
        np.stack([_probe_cost(r, source, costs) for r in runs]),
        np.stack([[x.outcome.failed for x in r] for r in runs]),
        np.stack([[x.outcome is Outcome.DROP for x in r] for r in runs]) & soft[None, :],
    )


def threshold_planner(source: ProfileBanks, profile: str, min_success: float, max_probes: int, grip: GripConfig):
    """Threshold (no hand-over) with one profile."""
    planner = make_planner("threshold-no-abstain", grip=grip, min_success=min_success, max_probes=max_probes)
    return SingleProfile(planner, profile)


def expected_cost_planner(
    source: ProfileBanks, profile: str, price: float, costs: CostConfig, grip: GripConfig, abstain: bool
):
    """expected-cost with one profile, deciding with probe price ``price`` (rho: the profile's own)."""
    priced = CostConfig(c_probe=price, c_fail=costs.c_fail, c_abstain=costs.c_abstain)
    name = "expected-cost" if abstain else "expected-cost-no-abstain"
    rho = source.correlation.rho(profile, profile)
    planner = make_planner(name, costs=priced, grip=grip, rho=rho, prior=source.prior, max_probes=source.max_probes)
    return SingleProfile(planner, profile)


def active_planner(
    source: ProfileBanks,
    errors: ProfileErrorModel,
    price: float,
    costs: CostConfig,
    grip: GripConfig,
    abstain: bool,
    opening: str | None = None,
    horizon: int | None = None,
    success: SuccessCalibration | None = None,
    profiles: Sequence[str] | None = None,
    bounded: bool = True,
) -> ActivePlanner:
    """``active`` over ``source``'s profiles (or ``profiles``), deciding with probe price ``price`` (per Table 1 probe).

    ``horizon``: the most grasps of one profile a plan looks ahead (None: the source's
    ``max_probes``, as shipped; 1: the one-step preposterior; :class:`decide.ActivePlanner`).
    ``success``: its claims mapped per profile (:class:`decide.SuccessCalibration`; None: as they are).
    ``profiles``: the profiles it may probe with; one profile is ``lookahead@p``, the look-ahead
    without the choice of profile. ``bounded``: False works every plan out in full (the same
    choices, slower; for timing the bound).
    """
    priced = CostConfig(c_probe=price, c_fail=costs.c_fail, c_abstain=costs.c_abstain)
    durations = {p: source.duration(p) for p in source.profiles}
    return ActivePlanner(
        errors,
        source.correlation,
        source.prior,
        priced,
        grip,
        durations=None if None in durations.values() else durations,
        max_probes=source.max_probes,
        abstain=abstain,
        opening=opening,
        horizon=horizon,
        success=success,
        profiles=profiles,
        bounded=bounded,
    )


def opening_costs(
    val: ProfileBanks,
    errors: ProfileErrorModel,
    grip: GripConfig,
    costs: CostConfig,
    horizon: int | None = None,
    success: SuccessCalibration | None = None,
) -> dict[str | None, float]:
    """``active``'s mean expected cost on ``val`` with each opening (None: its own choice), with the hand-over."""
    return _opening_costs_at(val, errors, grip, [costs], horizon, success)[0]


def _opening_costs_at(
    val: ProfileBanks,
    errors: ProfileErrorModel,
    grip: GripConfig,
    priced: Sequence[CostConfig],
    horizon: int | None,
    success: SuccessCalibration | None,
) -> list[dict[str | None, float]]:
    """:func:`opening_costs` at each of ``priced``'s probe prices: every opening and price, object by object."""
    openings = (None, *val.profiles)
    planners = [
        active_planner(val, errors, c.c_probe, c, grip, True, o, horizon, success) for c in priced for o in openings
    ]
    results = _runs(planners, val, grip, [c for c in priced for _ in openings])
    n = len(openings)
    return [
        {
            o: float(np.mean([r.cost for r in res]))
            for o, res in zip(openings, results[k * n : (k + 1) * n], strict=True)
        }
        for k in range(len(priced))
    ]


def tune_opening(
    val: ProfileBanks,
    errors: ProfileErrorModel,
    grip: GripConfig,
    costs: CostConfig,
    tolerance: float | None = None,
    measured: dict[str | None, float] | None = None,
    horizon: int | None = None,
    success: SuccessCalibration | None = None,
) -> str | None:
    """The first grasp's profile that gives ``active`` the lowest expected cost on ``val`` (None: its own choice).

    Candidates (:func:`opening_costs`, or ``measured``) are taken in order, the planner's own
    choice first, then the profiles; one replaces the best so far only if it is cheaper by
    more than ``tolerance``, by default one validation object's failure (``c_fail /
    objects``): a smaller difference is below what the validation set resolves.
    """
    tol = costs.c_fail / val.n_objects if tolerance is None else float(tolerance)
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"tolerance={tolerance!r} must be a finite cost >= 0")
    best, best_cost = None, math.inf
    for opening, cost in (measured or opening_costs(val, errors, grip, costs, horizon, success)).items():
        if cost < best_cost - tol or best_cost == math.inf:
            best, best_cost = opening, cost
    return best


def _run(planner, source: ProfileBanks, grip: GripConfig, costs: CostConfig) -> list[ActiveResult]:
    return run_active_policy(planner, source, grip=grip, costs=costs, max_probes=source.max_probes)


def _runs(
    planners: Sequence, source: ProfileBanks, grip: GripConfig, costs: CostConfig | Sequence[CostConfig]
) -> list[list[ActiveResult]]:
    """:func:`_run` of each planner (with ``costs``, or its own of a sequence), object by object.

    The results are :func:`_run`'s (an episode depends on its planner and its object alone), but
    every planner of a sweep meets one object's beliefs in turn, while the grip rule's and the
    preposterior's memos still hold them, instead of a whole pass of objects later.
    """
    each = list(costs) if isinstance(costs, Sequence) else [costs] * len(planners)
    out: list[list[ActiveResult]] = [[] for _ in planners]
    for i in range(source.n_objects):
        for res, planner, c in zip(out, planners, each, strict=True):
            res.append(run_active_object(planner, source, i, grip=grip, costs=c, max_probes=source.max_probes))
    return out


def openings_by_price(
    val: ProfileBanks,
    errors: ProfileErrorModel,
    grip: GripConfig,
    costs: CostConfig,
    measured: dict[str | None, float] | None = None,
    horizon: int | None = None,
    success: SuccessCalibration | None = None,
) -> list[str | None]:
    """``active``'s opening tuned on ``val`` at each price of ACTIVE_PROBE_PRICES (:func:`tune_opening` there).

    ``measured``: the opening costs at ``costs.c_probe`` already worked out (reused at that price).
    """
    priced = [replace(costs, c_probe=c) for c in ACTIVE_PROBE_PRICES]
    known = [measured if measured is not None and pc.c_probe == costs.c_probe else None for pc in priced]
    worked = iter(
        _opening_costs_at(
            val, errors, grip, [pc for pc, m in zip(priced, known, strict=True) if m is None], horizon, success
        )
    )
    return [
        tune_opening(val, errors, grip, pc, measured=m if m is not None else next(worked))
        for pc, m in zip(priced, known, strict=True)
    ]


def curves(
    source: ProfileBanks,
    errors: ProfileErrorModel,
    grip: GripConfig,
    costs: CostConfig,
    opening: str | None | Sequence[str | None] = None,
    horizon: int | None = None,
    success: SuccessCalibration | None = None,
) -> dict[str, Curve]:
    """Every family's curve on ``source`` (threshold@p, expected-cost@p, lookahead@p per profile; active).

    ``opening``: ``active``'s first grasp at every price, or one per price of ACTIVE_PROBE_PRICES
    (:func:`openings_by_price`).
    """
    if opening is None or isinstance(opening, str):
        per_price = [opening] * len(ACTIVE_PROBE_PRICES)
    else:
        per_price = list(opening)
        if len(per_price) != len(ACTIVE_PROBE_PRICES):
            raise ValueError(f"give one opening per price of {ACTIVE_PROBE_PRICES}, got {len(per_price)}")
    out = {}
    for p in source.profiles:
        runs = _runs(
            [threshold_planner(source, p, t, source.max_probes, grip) for t in THRESHOLD_SWEEP], source, grip, costs
        )
        out[f"threshold@{p}"] = _curve(f"threshold@{p}", THRESHOLD_SWEEP, runs, source, costs)
        planners = [expected_cost_planner(source, p, c, costs, grip, False) for c in EXPECTED_COST_PROBE_PRICES]
        runs = _runs(planners, source, grip, costs)
        out[f"expected-cost@{p}"] = _curve(f"expected-cost@{p}", EXPECTED_COST_PROBE_PRICES, runs, source, costs)
        planners = [
            active_planner(source, errors, c, costs, grip, False, None, horizon, success, [p])
            for c in ACTIVE_PROBE_PRICES
        ]
        out[f"lookahead@{p}"] = _curve(
            f"lookahead@{p}", ACTIVE_PROBE_PRICES, _runs(planners, source, grip, costs), source, costs
        )
    planners = [
        active_planner(source, errors, c, costs, grip, False, o, horizon, success)
        for c, o in zip(ACTIVE_PROBE_PRICES, per_price, strict=True)
    ]
    out["active"] = _curve("active", ACTIVE_PROBE_PRICES, _runs(planners, source, grip, costs), source, costs)
    return out


def _read(curve: Curve, at: float, index: np.ndarray | None = None) -> tuple[float, float] | None:
    """The curve's failure rate and soft-drop rate interpolated at mean probe cost ``at`` (None: out of reach)."""
    x, fail, soft = curve.point(index)
    order = np.argsort(x, kind="stable")
    x, fail, soft = x[order], fail[order], soft[order]
    if not x[0] - 1e-9 <= at <= x[-1] + 1e-9:
        return None
    return float(np.interp(at, x, fail)), float(np.interp(at, x, soft))


def _interval(values: list[float]) -> tuple[float, float]:
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def equal_cost(
    test_curves: Mapping[str, Curve], points: Mapping[str, tuple[str, int]], n_boot: int, seed: int = 0
) -> list[dict]:
    """Each single-profile operating point against ``active``'s curve read at its mean probe cost.

    ``points`` maps a policy's label to (curve name, setting index) on the test curves. Per
    row: the point's mean cost, failure rate and soft drops; active's read values; the
    differences with paired bootstrap intervals (objects resampled once for both).
    """
    active = test_curves["active"]
    n = active.cost.shape[1]
    rng = np.random.default_rng(seed)
    draws = [rng.integers(0, n, n) for _ in range(n_boot)]
    rows = []
    for label, (name, i) in points.items():
        c = test_curves[name]
        cost, fail, soft = (float(v[i]) for v in c.point())
        read = _read(active, cost)
        row = {"policy": label, "mean_cost": cost, "failure": fail, "soft_drops": soft * n}
        if read is None:
            row["active"] = None
            rows.append(row)
            continue
        boot_f, boot_s, boot_fail, boot_soft = [], [], [], []
        for idx in draws:
            cb, fb, sb = (float(v[i]) for v in c.point(idx))
            rb = _read(active, cb, idx)
            if rb is None:
                continue
            boot_f.append(rb[0] - fb)
            boot_s.append((rb[1] - sb) * n)
            boot_fail.append(fb)
            boot_soft.append(sb * n)
        row |= {
            "failure_interval": _interval(boot_fail),
            "soft_drops_interval": _interval(boot_soft),
            "active": {"failure": read[0], "soft_drops": read[1] * n},
            "active_minus_policy": {
                "failure": read[0] - fail,
                "failure_interval": _interval(boot_f),
                "soft_drops": (read[1] - soft) * n,
                "soft_drops_interval": _interval(boot_s),
            },
            "bootstrap_reads": len(boot_f),
        }
        rows.append(row)
    return rows


def _nearest(curve: Curve, at: float) -> int:
    """The setting whose mean probe cost is nearest ``at``."""
    return int(np.argmin(np.abs(curve.point()[0] - at)))


def k_class(k: float, distinct: int) -> tuple[float, str]:
    """The row object of stiffness ``k`` is reported in: its own k on a small grid, else its band of K_BANDS.

    Returns a sort key and the row's label; ``distinct`` is the number of distinct k of the objects.
    """
    if distinct <= MAX_K_ROWS:
        return k, f"{k:g}"
    i = bisect.bisect_right(K_BANDS, k)
    if i == 0:
        return 0.0, f"< {K_BANDS[0]:g}"
    if i == len(K_BANDS):
        return K_BANDS[-1], f">= {K_BANDS[-1]:g}"
    return K_BANDS[i - 1], f"{K_BANDS[i - 1]:g}-{K_BANDS[i]:g}"


def first_decisions(results: Sequence[ActiveResult], source: ProfileBanks) -> dict:
    """Per true k: share of each profile among all grasps, and of each first decision after the opening grasp.

    On more than MAX_K_ROWS distinct k the rows are bands of k (:func:`k_class`).
    """
    out: dict[str, dict] = {}
    by_k: dict[tuple[float, str], list[ActiveResult]] = {}
    distinct = len({source.truth(r.obj).stiffness for r in results})
    for r in results:
        by_k.setdefault(k_class(source.truth(r.obj).stiffness, distinct), []).append(r)
    for (_, label), rs in sorted(by_k.items()):
        grasps = [p for r in rs for p in r.profiles]
        second = []
        for r in rs:
            if len(r.profiles) >= 2:
                second.append(r.profiles[1])
            elif r.outcome is Outcome.ABSTAIN:
                second.append("abstain")
            else:
                second.append("grip")
        choices = [*source.profiles, "grip", "abstain"]
        out[label] = {
            "objects": len(rs),
            "opening": {p: sum(r.profiles[:1] == (p,) for r in rs) / len(rs) for p in source.profiles},
            "grasp_share": {p: grasps.count(p) / max(len(grasps), 1) for p in source.profiles},
            "after_opening": {c: second.count(c) / len(rs) for c in choices},
            "mean_probes": float(np.mean([r.probes for r in rs])),
        }
    return out


def compare_active(
    test: ProfileBanks,
    val: ProfileBanks,
    *,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    n_boot: int = BOOTSTRAP,
    calibration: Calibration | None = None,
    horizon: int | None = None,
    success_map: bool = False,
) -> dict:
    """The whole comparison (module docstring); ``val`` fits the error model and tunes the thresholds.

    ``horizon``: ``active``'s look-ahead (:func:`active_planner`; None: the banks' ``max_probes``).
    ``success_map``: ``active`` and ``lookahead@p`` act on their claims mapped by a
    :class:`decide.SuccessCalibration` fitted on ``val`` (off as shipped; the other policies as they are).

    ``calibration`` is recorded in the result only: the sources come calibrated (:func:`sources`).
    """
    grip = grip or GripConfig()
    costs = costs or CostConfig()
    if test.profiles != val.profiles:
        raise ValueError(f"test banks hold profiles {list(test.profiles)}, validation banks {list(val.profiles)}")
    errors = ProfileErrorModel.fit(val)
    success = SuccessCalibration.fit(val, grip) if success_map else None
    tuned = {}
    for p in val.profiles:
        rho = val.correlation.rho(p, p)
        tuned[p] = tune_threshold(BankSource(val.bank(p), rho=rho), grip, costs, "cost")
    val_costs = opening_costs(val, errors, grip, costs, horizon, success)
    opening = tune_opening(val, errors, grip, costs, measured=val_costs)
    curve_openings = openings_by_price(val, errors, grip, costs, measured=val_costs, horizon=horizon, success=success)
    test_curves = curves(test, errors, grip, costs, curve_openings, horizon, success)
    points = {}
    for p in test.profiles:
        min_success, max_probes = tuned[p]
        runs = [_run(threshold_planner(test, p, min_success, max_probes, grip), test, grip, costs)]
        test_curves[f"threshold@{p} (tuned)"] = _curve(f"threshold@{p}", [min_success], runs, test, costs)
        points[f"threshold@{p}, tuned on validation (min_success {min_success:g}, max {max_probes})"] = (
            f"threshold@{p} (tuned)",
            0,
        )
        ec = test_curves[f"expected-cost@{p}"]
        points[f"expected-cost@{p} at the probe price c_probe = {costs.c_probe:g}"] = (
            f"expected-cost@{p}",
            list(ec.settings).index(costs.c_probe),
        )
        la = test_curves[f"lookahead@{p}"]
        points[f"lookahead@{p} at the probe price c_probe = {costs.c_probe:g}"] = (
            f"lookahead@{p}",
            list(la.settings).index(costs.c_probe),
        )
    rows = equal_cost(test_curves, points, n_boot)
    with_abstain = {}
    planner = active_planner(test, errors, costs.c_probe, costs, grip, True, opening, horizon, success)
    runs = {"active": _run(planner, test, grip, costs)}
    for p in test.profiles:
        runs[f"expected-cost@{p}"] = _run(
            expected_cost_planner(test, p, costs.c_probe, costs, grip, True), test, grip, costs
        )
        lookahead = active_planner(test, errors, costs.c_probe, costs, grip, True, None, horizon, success, [p])
        runs[f"lookahead@{p}"] = _run(lookahead, test, grip, costs)
    for name, res in runs.items():
        with_abstain[name] = summarise(res, n_boot)
        if name != "active":
            with_abstain[name]["active_minus_this_cost"] = _paired(runs["active"], res, n_boot)
    default = _run(
        active_planner(test, errors, costs.c_probe, costs, grip, False, opening, horizon, success), test, grip, costs
    )
    return {
        "profiles": list(test.profiles),
        "objects": test.n_objects,
        "max_probes": test.max_probes,
        "correlation": test.correlation.to_dict(),
        "error_model": errors.to_dict(),
        "reading_calibration": None if calibration is None else calibration.to_dict(),
        "success_calibration": None if success is None else success.to_dict(),
        "tuned_thresholds": {p: {"min_success": t[0], "max_probes": t[1]} for p, t in tuned.items()},
        "opening": opening,
        "horizon": planner.horizon,
        "opening_validation_costs": {OWN_CHOICE if o is None else o: c for o, c in val_costs.items()},
        "opening_tolerance": costs.c_fail / val.n_objects,
        "curve_openings": [
            {"c_probe": c, "opening": OWN_CHOICE if o is None else o}
            for c, o in zip(ACTIVE_PROBE_PRICES, curve_openings, strict=True)
        ],
        "costs": {"c_probe": costs.c_probe, "c_fail": costs.c_fail, "c_abstain": costs.c_abstain},
        "window": grip.window,
        "curves": {
            name: {
                "settings": c.settings,
                "mean_cost": c.point()[0].tolist(),
                "failure": c.point()[1].tolist(),
                "soft_drops": (c.point()[2] * test.n_objects).tolist(),
            }
            for name, c in test_curves.items()
        },
        "equal_cost": rows,
        "with_abstain": with_abstain,
        "first_decisions": first_decisions(default, test),
        "soft_objects": int(sum(test.truth(i).stiffness <= SOFT_K for i in range(test.n_objects))),
    }


def _paired(a: Sequence[ActiveResult], b: Sequence[ActiveResult], n_boot: int, seed: int = 0) -> dict:
    """Mean cost of ``a`` minus ``b`` on the same objects, paired bootstrap (95 %)."""
    da = np.array([r.cost for r in a]) - np.array([r.cost for r in b])
    rng = np.random.default_rng(seed)
    boots = [float(da[rng.integers(0, len(da), len(da))].mean()) for _ in range(n_boot)]
    lo, hi = _interval(boots)
    return {"value": float(da.mean()), "lo": lo, "hi": hi}


def _opening(opening: str | None) -> str:
    return "its own choice (the preposterior)" if opening is None else f"`{opening}`"


def _opening_costs(result: dict) -> str:
    costs = ", ".join(f"{name} {c:.5f}" for name, c in result["opening_validation_costs"].items())
    return (
        f"validation expected cost per opening: {costs}; a forced opening must be cheaper by more than"
        f" {result['opening_tolerance']:.5f}, one validation object's failure"
    )


def _curve_openings(result: dict) -> str:
    """Runs of equal openings along the curve's prices, e.g. ``own choice at 5e-05-0.01, quickstair at 0.02-0.1``."""
    runs: list[list] = []
    for entry in result.get("curve_openings", []):
        if runs and runs[-1][0] == entry["opening"]:
            runs[-1][2] = entry["c_probe"]
        else:
            runs.append([entry["opening"], entry["c_probe"], entry["c_probe"]])
    return ", ".join(f"{o} at {lo:g}" + ("" if lo == hi else f"-{hi:g}") for o, lo, hi in runs)


def _shares(shares: Mapping[str, float]) -> str:
    return ", ".join(f"{name} {_pct(v)}" for name, v in shares.items() if v > 0)


def _calibration(result: dict) -> str:
    if result.get("reading_calibration") is None:
        return "Every grasp as its estimator reads it. "
    calibration = result["reading_calibration"]
    shares = [b for row in calibration.get("var_exponent") or [] for b in row]
    if any(b < 1.0 for b in shares):
        sides = "set partly by the reading where the estimator's own spread says less, then narrowed or widened"
    elif calibration.get("two_sided", False):
        sides = "narrowed or widened"
    else:
        sides = "only widened"
    kind = "`decide.ShapeReadingCalibration`, per profile and shape" if calibration.get("by_shape") else None
    return (
        f"Every grasp calibrated against its own reading ({kind or '`decide.ReadingCalibration`'}, fitted on the"
        f" validation banks; its variance {sides}). "
    )


def _horizon(result: dict) -> str:
    h = result["horizon"]
    if h == 1:
        text = "`active` values each profile by one more grasp of it (the one-step preposterior)."
    else:
        text = f"`active` values each profile by its best plan of up to {h} more grasps of it."
    if result.get("success_calibration") is not None:
        text += (
            " `active` and `lookahead@p` act on the grip rule's claim mapped per profile to the success rate it"
            " realised on the validation banks (`decide.SuccessCalibration`)."
        )
    return text


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def format_report(result: dict, test_name: str, val_name: str) -> str:
    """README.md of the comparison."""
    lines = [
        "# Active probing: choosing the probe profile, against single-profile policies",
        "",
        f"Objects of `{test_name}` ({result['objects']}), each grasped by every profile at the same poses"
        f" ({', '.join(result['profiles'])}; at most {result['max_probes']} grasps). {_calibration(result)}"
        f"Error model, correlation matrix and the thresholds' tuning from `{val_name}` (never the test split)."
        " Costs: c_probe"
        f" {result['costs']['c_probe']:g} per 2.2 s probe, c_fail {result['costs']['c_fail']:g}, c_abstain"
        f" {result['costs']['c_abstain']:g}; grip window W = {result['window']:g}. {_horizon(result)} Its first grasp,"
        " tuned on the validation banks:"
        f" {_opening(result['opening'])} ({_opening_costs(result)}). Along its curve the opening is tuned the"
        f" same way at each decision price: {_curve_openings(result)}. 95 % bootstrap intervals over objects.",
        "",
        "## At equal mean probe cost (no hand-over)",
        "",
        f"Failure rate, and drops of the {result['soft_objects']} objects with k <= {SOFT_K:g} N/m, of each"
        " single-profile operating point (`lookahead@p`: `active`'s planner allowed profile p alone, its"
        " look-ahead without the choice of profile); `active`'s curve (its decision's probe price swept) read at that"
        " point's mean probe cost; the difference with a paired interval.",
        "",
        "| policy | mean probe cost | failure | k <= 4 drops | active: failure | difference"
        " | active: k <= 4 drops | difference |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in result["equal_cost"]:
        if row.get("active") is None:
            lines.append(
                f"| {row['policy']} | {row['mean_cost']:.2f} | {_pct(row['failure'])} | {row['soft_drops']:.0f}"
                " | out of reach | | | |"
            )
            continue
        d = row["active_minus_policy"]
        fi, si = d["failure_interval"], d["soft_drops_interval"]
        lines.append(
            f"| {row['policy']} | {row['mean_cost']:.2f} | {_pct(row['failure'])} | {row['soft_drops']:.0f} |"
            f" {_pct(row['active']['failure'])} |"
            f" {100 * d['failure']:+.1f} [{100 * fi[0]:+.1f}, {100 * fi[1]:+.1f}] pp |"
            f" {row['active']['soft_drops']:.1f} | {d['soft_drops']:+.1f} [{si[0]:+.1f}, {si[1]:+.1f}] |"
        )
    lines += [
        "",
        "## With the hand-over, at the comparison's costs",
        "",
        "| policy | failure | abstain | mean probes | expected cost | active minus this |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in result["with_abstain"].items():
        diff = s.get("active_minus_this_cost")
        dtext = "" if diff is None else f"{diff['value']:+.4f} [{diff['lo']:+.4f}, {diff['hi']:+.4f}]"
        lines.append(
            f"| {name} | {_pct(s['failure']['value'])} | {_pct(s['abstain']['value'])} |"
            f" {s['mean_probes']['value']:.2f} | {s['expected_cost']['value']:.4f}"
            f" [{s['expected_cost']['lo']:.4f}, {s['expected_cost']['hi']:.4f}] | {dtext} |"
        )
    corr = result["correlation"]
    lines += [
        "",
        "## What each object class gets (active at c_probe, no hand-over)",
        "",
        "| true k | opening grasp | share of grasps | first decision after the opening grasp | mean probes |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k, d in result["first_decisions"].items():
        lines.append(
            f"| {k} | {_shares(d['opening'])} | {_shares(d['grasp_share'])} | {_shares(d['after_opening'])}"
            f" | {d['mean_probes']:.2f} |"
        )
    lines += [
        "",
        "Correlation matrix of the grasps' errors (estimated on the validation banks):",
        "",
        "| | " + " | ".join(corr["profiles"]) + " |",
        "| --- | " + " | ".join("---" for _ in corr["profiles"]) + " |",
    ]
    for name, row in zip(corr["profiles"], corr["matrix"], strict=True):
        lines.append(f"| {name} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    lines += ["", "Curves: `active_curves.png`; shares: `active_first_probe.png`; every number: `active.json`."]
    return "\n".join(lines)


def plot(result: dict, out_dir: Path) -> list[Path]:
    """``active_curves.png`` (failure and k <= 4 drops against mean probe cost) and ``active_first_probe.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    colour = {p: f"C{i}" for i, p in enumerate(result["profiles"])}  # one colour per profile, a dash per family
    for name, c in result["curves"].items():
        if name.endswith("(tuned)"):
            continue
        family, _, profile = name.partition("@")
        style = {"color": "k", "marker": "o"} if name == "active" else {"color": colour.get(profile)}
        dashes = {"threshold": "--", "expected-cost": ":", "lookahead": "-."}
        style["linestyle"] = "-" if name == "active" else dashes.get(family, ":")
        order = np.argsort(c["mean_cost"])
        # A blind grip (no probe: a planner at a high enough price) has no place on the log axis.
        order = order[np.array(c["mean_cost"])[order] > 0.0]
        x = np.array(c["mean_cost"])[order]
        axes[0].plot(x, np.array(c["failure"])[order], label=name, ms=3, **style)
        axes[1].plot(x, np.array(c["soft_drops"])[order], label=name, ms=3, **style)
    for row in result["equal_cost"]:
        axes[0].plot(row["mean_cost"], row["failure"], "rx")
        axes[1].plot(row["mean_cost"], row["soft_drops"], "rx")
    axes[0].set_ylabel("failure rate (no hand-over)")
    axes[1].set_ylabel(f"drops of objects with k <= {SOFT_K:g} N/m")
    for ax in axes:
        ax.set_xscale("log")  # the curves span a 0.8 s tap per object to five 2.2 s probes
        ax.set_xticks(COST_TICKS, [f"{t:g}" for t in COST_TICKS])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("mean probe cost (Table 1 probes, log scale)")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    paths.append(save_figure_atomic(fig, out_dir / "active_curves.png", format="png", dpi=120))
    plt.close(fig)

    fd = result["first_decisions"]
    ks = list(fd)
    choices = list(next(iter(fd.values()))["after_opening"])
    fig, ax = plt.subplots(figsize=(7, 4))
    bottom = np.zeros(len(ks))
    for choice in choices:
        share = np.array([fd[k]["after_opening"][choice] for k in ks])
        ax.bar(ks, share, bottom=bottom, label=choice)
        bottom += share
    ax.set_xlabel("true stiffness k (N/m)")
    ax.set_ylabel("share of objects")
    openings = {p: np.mean([fd[k]["opening"][p] for k in ks]) for p in next(iter(fd.values()))["opening"]}
    ax.set_title(f"active: first decision after the opening grasp (opening: {_shares(openings)})", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(save_figure_atomic(fig, out_dir / "active_first_probe.png", format="png", dpi=120))
    plt.close(fig)
    return paths


def write_report(result: dict, out_dir: Path, test_name: str, val_name: str) -> list[Path]:
    """``active.json``, ``README.md`` and the two PNGs under ``out_dir``, atomically."""
    paths = [
        write_text_atomic(out_dir / "active.json", json.dumps(result, indent=2) + "\n"),
        write_text_atomic(out_dir / "README.md", format_report(result, test_name, val_name) + "\n"),
    ]
    return paths + plot(result, out_dir)
