"""Closed-loop comparison of decision policies on a probe source.

Thresholds are tuned on a validation source only (``val`` bank) and then evaluated on the
test source. Reports, per policy: success, crush, drop and failure rates, mean probes and
expected cost with 95 % bootstrap intervals over objects; the threshold planner's curve of
failure rate against mean probes as its threshold is swept (and fixed-N as points); and the
fused 90 % interval's coverage after 1, 2, 3, 5 grasps for rho = 0 and the bank's rho.
"""

from __future__ import annotations

import json
import weakref
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from decide import (  # noqa: E402
    PLANNERS,
    BankSource,
    CostConfig,
    FixedProbesPlanner,
    GripConfig,
    ProbeBank,
    make_planner,
    paired_cost_difference,
    reprobe_value_check,
    run_policy,
    success_reliability,
    summarise,
)
from decide.bank import fused_coverage  # noqa: E402
from decide.closed_loop import FusedPrefixes  # noqa: E402
from decide.planners import DEFAULT_MAX_PROBES  # noqa: E402
from decide.sources import ProbeOrders, ProbeSource  # noqa: E402

POLICIES = ("single-shot", "fixed-2", "fixed-3", "fixed-5", "threshold", "expected-cost", "oracle")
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
COVERAGE_GRASPS = (1, 2, 3, 5)
# Grasps per object in the shipped banks (and those the CLI builds): headroom above fixed-5, so
# that threshold held to fixed-5's mean budget can still give some objects more probes.
BANK_PROBES = 10
# How the threshold planner is tuned on val, over min_success x max_probes. "failure": the
# lowest failure rate, ties broken by fewer mean probes (the planner is the reliability-first
# design-card rule; cost is what expected-cost optimises). "cost": the lowest expected cost
# under the shared CostConfig.
TUNING_OBJECTIVES = ("failure", "cost")


def _limit(source: ProbeSource) -> int:
    """Probes an object may get: all a bank holds; a live source has no limit of its own."""
    return source.max_probes or DEFAULT_MAX_PROBES


# Sweeps run every planner setting over the same bank objects: one memo of fused beliefs per
# bank-backed source, dropped with the source.
_MEMOS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _memo(source: ProbeSource) -> FusedPrefixes | None:
    """The fused-belief memo of a bank-backed source; None for a live one (not replayed)."""
    if not isinstance(source, (BankSource, ProbeOrders)):
        return None
    if source not in _MEMOS:
        _MEMOS[source] = FusedPrefixes(source)
    return _MEMOS[source]


def _run(planner, source: ProbeSource, grip: GripConfig, costs: CostConfig) -> list:
    return run_policy(planner, source, grip=grip, costs=costs, max_probes=_limit(source), fused=_memo(source))


def _planner(
    name: str,
    source: BankSource,
    grip: GripConfig,
    costs: CostConfig,
    min_success: float | None,
    threshold_max: int | None = None,
):
    max_probes = _limit(source)
    if name == "threshold":
        return make_planner(name, min_success=min_success, max_probes=threshold_max or max_probes, grip=grip)
    if name == "expected-cost":
        return make_planner(name, costs=costs, grip=grip, rho=source.rho, prior=source.prior, max_probes=max_probes)
    if name.startswith("fixed-") or name in ("single-shot", "oracle"):
        return make_planner(name, grip=grip)
    return make_planner(name)


def threshold_curve(
    source: BankSource, grip: GripConfig, costs: CostConfig, max_probes: int | None = None
) -> list[dict]:
    """Failure rate, mean probes and expected cost of the threshold planner per min_success.

    ``max_probes`` is the planner's maximum (default: every grasp the source holds).
    """
    limit = _limit(source) if max_probes is None else min(int(max_probes), _limit(source))
    rows = []
    for t in THRESHOLD_SWEEP:
        s = summarise(_run(_planner("threshold", source, grip, costs, t, limit), source, grip, costs), n_boot=0)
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
    its episodes are costed with ``costs``, so the rows are comparable with every policy.
    """
    rows = []
    for price in EXPECTED_COST_PROBE_PRICES:
        planner = _planner("expected-cost", source, grip, CostConfig(c_probe=price, c_fail=costs.c_fail), None)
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


def best_setting(curve: list[dict], objective: str) -> tuple[float, int]:
    """The (min_success, max_probes) of a threshold grid that ``objective`` prefers (TUNING_OBJECTIVES)."""
    _check_objective(objective)
    first = ("expected_cost",) if objective == "cost" else ("failure", "mean_probes")
    row = min(curve, key=lambda r: (*(r[f] for f in first), r["min_success"], r["max_probes"]))
    return row["min_success"], row["max_probes"]


def tune_threshold(
    val: BankSource, grip: GripConfig, costs: CostConfig, objective: str = "failure"
) -> tuple[float, int]:
    """The (min_success, max_probes) the validation source prefers under ``objective``."""
    _check_objective(objective)
    return best_setting(threshold_grid(val, grip, costs), objective)


def compare(
    test: BankSource,
    val: BankSource | None,
    *,
    policies: tuple[str, ...] = POLICIES,
    window: float = 2.25,
    costs: CostConfig | None = None,
    n_boot: int = 1000,
    tune: str = "failure",
    orders: int | str = 1,
) -> dict:
    """Run every policy on ``test``; thresholds tuned on ``val`` (required for 'threshold').

    ``orders`` > 1 replays every bank object (test and val) in that many cyclic orders of its
    grasps (:class:`decide.sources.ProbeOrders`; ``"all"``: as many as it holds grasps, so
    every grasp is a first grasp once): rates over the episodes, intervals over objects. A
    live test source is run once per object.
    """
    costs = costs or CostConfig()
    test, val = _replayed(test, orders), _replayed(val, orders)
    grip = GripConfig(window=window)
    unknown = [p for p in policies if p not in PLANNERS]
    if unknown:
        raise ValueError(f"unknown policies {unknown}; expected any of {list(PLANNERS)}")
    _check_objective(tune)
    if "threshold" in policies and val is None:
        raise ValueError("the threshold planner is tuned on a validation bank: give one")
    val_grid = threshold_grid(val, grip, costs) if val is not None else None
    tuned, tuned_max = best_setting(val_grid, tune) if "threshold" in policies else (None, None)
    val_split = _split_name(val) if val is not None else None
    out = {
        "window": window,
        "costs": {"c_probe": costs.c_probe, "c_fail": costs.c_fail},
        "rho": test.rho,
        "objects": test.source.n_objects if isinstance(test, ProbeOrders) else test.n_objects,
        "max_probes": test.max_probes,
        "threshold_min_success": tuned,
        "threshold_max_probes": tuned_max,
        "threshold_tuned_for": tune if tuned is not None else None,
        "threshold_tuned_on": val_split if tuned is not None else None,
        "orders": test.orders if isinstance(test, ProbeOrders) else 1,
        "val_split": val_split,
        "policies": {},
    }
    runs = {}
    for name in policies:
        runs[name] = _run(_planner(name, test, grip, costs, tuned, tuned_max), test, grip, costs)
        out["policies"][name] = summarise(runs[name], n_boot=n_boot)
    if test.max_probes is not None:  # the all-probes bound: fuse every grasp the source holds, then grip
        bound = FixedProbesPlanner(test.max_probes, grip=grip)
        out["all_probes"] = summarise(_run(bound, test, grip, costs), n_boot=n_boot)
    out["threshold_grid"] = grid = threshold_grid(test, grip, costs)
    out["threshold_curve"] = [r for r in grid if r["max_probes"] == _limit(test)]  # up to all the source holds
    out["success_reliability"] = success_reliability(test, grip=grip)
    if "expected-cost" in runs:
        # The threshold setting (min_success and maximum) cheapest on the test objects
        # themselves: the hardest bar; and, per maximum, the cheapest min_success.

        def versus(rows: list[dict]) -> dict:
            best, best_max = best_setting(rows, "cost")
            thr = _run(_planner("threshold", test, grip, costs, best, best_max), test, grip, costs)
            diff = paired_cost_difference(runs["expected-cost"], thr, n_boot=n_boot)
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
            ec = _planner("expected-cost", test, grip, costs, None)
            out["expected_cost_value_check"] = reprobe_value_check(ec, test, grip=grip, costs=costs, n_boot=n_boot)
    if val_grid is not None:
        out["threshold_grid_val"] = val_grid
    return out


ORDERS_ALL = "all"


def _replayed(source: ProbeSource | None, orders: int | str) -> ProbeSource | None:
    """A bank source replayed in ``orders`` orders (ORDERS_ALL: one per grasp it holds)."""
    if orders == ORDERS_ALL:
        orders = source.max_probes if isinstance(source, BankSource) else 1
    if isinstance(orders, bool) or not isinstance(orders, int):
        raise ValueError(f"orders must be an integer >= 1 or {ORDERS_ALL!r}, got {orders!r}")
    if orders == 1 or not isinstance(source, BankSource):
        return source
    return ProbeOrders(source, orders)


def _split_name(source: ProbeSource) -> str:
    """The split a bank-backed source was built from ('val' if it does not say)."""
    bank = source.source.bank if isinstance(source, ProbeOrders) else getattr(source, "bank", None)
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


def coverage_table(bank: ProbeBank, level: float = 0.9) -> list[dict]:
    """Fused interval coverage after n grasps for rho = 0 and the bank's rho."""
    rows = []
    for n in COVERAGE_GRASPS:
        if n <= bank.probes:
            rows.append(
                {
                    "grasps": n,
                    "rho_0": fused_coverage(bank, n, 0.0, level),
                    "rho_est": fused_coverage(bank, n, bank.rho, level),
                }
            )
    return rows


def format_report(result: dict) -> str:
    """Plain-text table of the comparison."""
    orders = result.get("orders", 1)
    replayed = f" x {orders} orders of their grasps" if orders > 1 else ""
    unit = "episodes" if orders > 1 else "objects"
    lines = [
        f"{result['objects']} objects{replayed}, W = {result['window']:g}, rho = {result['rho']:.3f},"
        f" c_probe = {result['costs']['c_probe']:g}, c_fail = {result['costs']['c_fail']:g}"
        + (
            f", threshold min_success = {result['threshold_min_success']:g}"
            f" up to {result['threshold_max_probes']} probes"
            f" (tuned on {result.get('threshold_tuned_on', 'val')} for {result.get('threshold_tuned_for', 'cost')})"
            if result["threshold_min_success"] is not None
            else ""
        )
    ]
    lines.append(
        f"  {'policy':<14s} {'success':>16s} {'crush':>7s} {'drop':>7s} {'failure':>16s}"
        f" {'probes':>6s} {'exp. cost':>18s}"
    )
    for name, s in result["policies"].items():
        f = s["failure"]
        c = s["expected_cost"]
        lines.append(
            f"  {name:<14s} {s['success']['value']:7.3f}          {s['crush']['value']:7.3f}"
            f" {s['drop']['value']:7.3f} {f['value']:6.3f} [{f['lo']:.3f},{f['hi']:.3f}]"
            f" {s['mean_probes']['value']:6.2f} {c['value']:6.3f} [{c['lo']:.3f},{c['hi']:.3f}]"
        )
    if "all_probes" in result:
        f = result["all_probes"]["failure"]
        lines.append(
            f"  all-probes bound (fuse all {result['max_probes']}, then grip): failure"
            f" {f['value']:.3f} [{f['lo']:.3f},{f['hi']:.3f}]"
        )
    if "success_reliability" in result:
        bins = [b for b in result["success_reliability"]["bins"] if b["objects"]]
        lines.append(
            f"  after one grasp the grip rule claims success (realised, {unit}): "
            + ", ".join(f"{b['predicted']:.3f} ({b['realised']:.3f}, {b['objects']})" for b in bins)
        )
    if "expected_cost_vs_best_threshold" in result:
        val_split = result.get("val_split") or "val"
        for key, against in (
            ("expected_cost_vs_best_threshold", "the cheapest threshold on these objects"),
            ("expected_cost_vs_val_tuned_threshold", f"the threshold tuned for cost on {val_split}"),
        ):
            if key in result:
                e, d = result[key], result[key]["difference"]
                lines.append(
                    f"  expected-cost minus {against} (min_success {e['min_success']:g}, up to {e['max_probes']}):"
                    f" {d['value']:+.3f} [{d['lo']:+.3f},{d['hi']:+.3f}] per object (paired)"
                )
        for e in result.get("expected_cost_vs_best_threshold_per_max", []):
            d = e["difference"]
            lines.append(
                f"    against the cheapest min_success up to {e['max_probes']} probes ({e['min_success']:g}):"
                f" {d['value']:+.3f} [{d['lo']:+.3f},{d['hi']:+.3f}]"
            )
    if "expected_cost_value_check" in result:
        v = result["expected_cost_value_check"]
        for label, key in (("every object", "all"), ("the ones it re-probes", "reprobed")):
            part = v[key]
            if part["objects"]:
                r = part["realised"]
                count = f"{part['objects']} objects" + (f", {part['episodes']} episodes" if orders > 1 else "")
                lines.append(
                    f"  expected-cost's value of a 2nd grasp, {label} ({count}):"
                    f" predicted {part['predicted']:.3f}, realised {r['value']:+.3f} [{r['lo']:+.3f},{r['hi']:+.3f}]"
                )
    return "\n".join(lines)


def _plot_curve(ax, rows: list[dict], fmt: str, label: str, **style: object) -> None:
    """One swept curve of failure rate against mean probes."""
    curve = sorted(rows, key=lambda r: r["mean_probes"])
    ax.plot([r["mean_probes"] for r in curve], [r["failure"] for r in curve], fmt, lw=1, label=label, **style)


def plot_tradeoff(result: dict, path: Path) -> Path:
    """Failure rate against mean probes: the swept planners as curves, the others as points."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    rows = result.get("threshold_grid", result["threshold_curve"])
    for m in sorted({r.get("max_probes") for r in rows}, key=lambda m: m or 0):
        label = f"threshold up to {m} (min_success swept)" if m else "threshold (min_success swept)"
        _plot_curve(ax, [r for r in rows if r.get("max_probes") == m], "-o", label, ms=2.5)
    if "expected_cost_curve" in result:
        _plot_curve(ax, result["expected_cost_curve"], "--^", "expected-cost (probe price swept)", ms=3, color="0.3")
    for name, s in result["policies"].items():
        if name == "threshold":
            continue
        f = s["failure"]
        ax.errorbar(
            s["mean_probes"]["value"],
            f["value"],
            yerr=[[f["value"] - f["lo"]], [f["hi"] - f["value"]]],
            fmt="s",
            ms=5,
            capsize=3,
            label=name,
        )
    if "threshold" in result["policies"]:
        s = result["policies"]["threshold"]
        ax.plot(s["mean_probes"]["value"], s["failure"]["value"], "*", ms=12, color="k", label="threshold (tuned)")
    ax.set_xlabel("mean probes per object")
    ax.set_ylabel("failure rate (crush or drop)")
    orders = result.get("orders", 1)
    replayed = f" x {orders} orders of their grasps" if orders > 1 else ""
    ax.set_title(f"W = {result['window']:g}, {result['objects']} objects{replayed}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(result: dict, out_dir: Path, name: str = "closed_loop") -> list[Path]:
    """JSON and PNG of one comparison."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / f"{name}.json"
    js.write_text(json.dumps(result, indent=2) + "\n")
    return [js, plot_tradeoff(result, out_dir / f"{name}.png")]
