"""The text and file report of a closed-loop comparison (:func:`scenarios.closed_loop.compare`).

:func:`format_report` is the plain-text table the ``closed-loop`` command prints;
:func:`write_report` writes the comparison's JSON beside its figures
(:mod:`scenarios.closed_loop_plots`).
"""

from __future__ import annotations

import json
from pathlib import Path

from scenarios.closed_loop_plots import plot_abstain, plot_tradeoff
from sim.files import write_text_atomic


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def _floor(value: float | None) -> str:
    """Expected-cost's hand-over floor as the report says it (None: the break-even of its costs)."""
    return "the break-even" if value is None else f"{value:g} success"


def _policy_table(policies: dict, indent: str = "  ") -> list[str]:
    """One line per policy: outcome rates (failure = crush + drop), abstentions, probes, cost."""
    width = max([24, *(len(n) for n in policies)])
    lines = [
        f"{indent}{'policy':<{width}s} {'success':>7s} {'crush':>6s} {'drop':>6s} {'failure':>20s}"
        f" {'abstain':>20s} {'probes':>6s} {'exp. cost':>20s}"
    ]
    for name, s in policies.items():
        f, a, c = s["failure"], s["abstain"], s["expected_cost"]
        lines.append(
            f"{indent}{name:<{width}s} {s['success']['value']:7.3f} {s['crush']['value']:6.3f}"
            f" {s['drop']['value']:6.3f} {f['value']:6.3f} [{f['lo']:.3f},{f['hi']:.3f}]"
            f" {a['value']:6.3f} [{a['lo']:.3f},{a['hi']:.3f}]"
            f" {s['mean_probes']['value']:6.2f} {c['value']:6.3f} [{c['lo']:.3f},{c['hi']:.3f}]"
        )
    return lines


def format_report(result: dict) -> str:
    """Plain-text table of the comparison."""
    orders = result.get("orders", 1)
    replayed = f" x {orders} orders of their grasps" if orders > 1 else ""
    unit = "episodes" if orders > 1 else "objects"
    costs = result["costs"]
    if "mix" in result:
        mix = result["mix"]
        weights = ", ".join(f"{lab} {w:g}" for lab, w in mix["weights"].items())
        replayed = f" (draws of {weights}; each draw one object in one of up to {orders} orders of its grasps)"
        head = f"{mix['draws']} draws of {result['objects']} objects{replayed}"
        unit = "draws"
    else:
        head = f"{result['objects']} objects{replayed}"
    lines = [
        f"{head}, W = {result['window']:g}, rho = {result['rho']:.3f},"
        f" c_probe = {costs['c_probe']:g}, c_fail = {costs['c_fail']:g}, c_abstain = {costs.get('c_abstain', 0):g}"
        + (
            f", threshold min_success = {result['threshold_min_success']:g}"
            f" up to {result['threshold_max_probes']} probes"
            f" (tuned on {result.get('threshold_tuned_on', 'val')} for {result.get('threshold_tuned_for', 'cost')})"
            if result["threshold_min_success"] is not None
            else ""
        )
    ]
    if result.get("threshold_abstain_below") is not None or result.get("expected_cost_max_shift") is not None:
        floor, bound = result.get("threshold_abstain_below"), result.get("threshold_max_shift")
        cap = result.get("abstain_max_failure")
        capped = f" with failure <= {cap:g} on each shifted source" if cap is not None else ""
        lines.append(
            f"  hand-over tuned on {result.get('abstain_tuned_on') or 'val'} for cost{capped}: threshold abstains below"
            f" {_fmt(floor)} success, above shift {_fmt(bound)};"
            f" expected-cost below {_floor(result.get('expected_cost_abstain_below'))},"
            f" above shift {_fmt(result.get('expected_cost_max_shift'))}"
        )
    for name, kwargs in result.get("policy_args", {}).items():
        built = ", ".join(f"{k}={json.dumps(v)}" for k, v in kwargs.items()) or "no arguments"
        lines.append(f"  plug-in {name}: built with {built} (not tuned)")
    lines.extend(_policy_table(result["policies"]))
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
    for label, policies in result.get("sources", {}).items():
        n = next(iter(policies.values()))
        lines.append(f"  from {label} ({n['objects']} objects, {n['episodes']} draws):")
        lines.extend(_policy_table(policies, indent="    "))
    for row in result.get("abstain_sweep", []):
        lines.append(
            f"  c_abstain = {row['c_abstain']:g} (threshold abstains below {_fmt(row['threshold_abstain_below'])},"
            f" shift bounds {_fmt(row['threshold_max_shift'])} / {_fmt(row['expected_cost_max_shift'])}):"
        )
        for name, s in row["policies"].items():
            f, a, c = s["failure"], s["abstain"], s["expected_cost"]
            vs = row["versus"][name]
            paired = ", ".join(f"{o} {d['value']:+.3f} [{d['lo']:+.3f},{d['hi']:+.3f}]" for o, d in vs.items())
            lines.append(
                f"    {name}: failure {f['value']:.3f} [{f['lo']:.3f},{f['hi']:.3f}], abstain {a['value']:.3f},"
                f" cost {c['value']:.3f} [{c['lo']:.3f},{c['hi']:.3f}]; minus (paired) {paired}"
            )
            for label, part in row.get("sources", {}).get(name, {}).items():
                f, a, c = part["failure"], part["abstain"], part["expected_cost"]
                lines.append(
                    f"      from {label}: failure {f['value']:.3f} [{f['lo']:.3f},{f['hi']:.3f}],"
                    f" abstain {a['value']:.3f} [{a['lo']:.3f},{a['hi']:.3f}],"
                    f" probes {part['mean_probes']['value']:.2f}, cost {c['value']:.3f} [{c['lo']:.3f},{c['hi']:.3f}]"
                )
    return "\n".join(lines)


def format_comparison(result: dict, rho: float) -> str:
    """:func:`format_report`, then the equal-budget reading and the fused coverage of a test bank of ``rho``.

    The result of :func:`scenarios.closed_loop.compare_with_readings`; the ``closed-loop``
    command prints it.
    """
    lines = [format_report(result)]
    for row in result["equal_budget"]:
        ec = row.get("expected_cost_failure")
        lines.append(
            f"  at {row['mean_probes']} probes: {row['policy']} fails {row['fixed_failure']:.3f},"
            f" threshold {row['threshold_failure']:.3f} (up to {row['threshold_max_probes']} probes)"
            + (f", expected-cost {ec:.3f} (its probe price swept)" if ec is not None else "")
        )
    for row in result.get("coverage_90", []):
        lines.append(
            f"  fused 90 % interval coverage after {row['grasps']} grasps: rho=0 {row['rho_0']:.3f},"
            f" rho={rho:.3f} {row['rho_est']:.3f}"
        )
    return "\n".join(lines)


def write_report(result: dict, out_dir: Path, name: str = "closed_loop") -> list[Path]:
    """JSON and PNG of one comparison (and a PNG of the hand-over where it swept c_abstain)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [write_text_atomic(out_dir / f"{name}.json", json.dumps(result, indent=2) + "\n")]
    paths.append(plot_tradeoff(result, out_dir / f"{name}.png"))
    if result.get("abstain_sweep"):
        paths.append(plot_abstain(result, out_dir / f"{name}_abstain.png"))
    return paths
