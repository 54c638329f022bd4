"""The figures of a closed-loop comparison (:func:`scenarios.closed_loop.compare`).

:func:`plot_tradeoff`: failure rate against mean probes, the swept planners as curves;
:func:`plot_abstain`: the hand-over, expected cost against the cost of abstaining.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from scenarios.closed_loop import ABSTAINING  # noqa: E402
from scenarios.policies import is_plugin  # noqa: E402
from sim.files import save_figure_atomic  # noqa: E402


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
    star = "threshold-no-abstain" if "threshold-no-abstain" in result["policies"] else "threshold"
    for name, s in result["policies"].items():
        if name == star:
            continue
        f = s["failure"]
        ax.errorbar(
            s["mean_probes"]["value"],
            f["value"],
            yerr=_yerr(f),
            fmt="s",
            ms=5,
            capsize=3,
            label=name,
        )
    if star in result["policies"]:  # the tuned point of the swept curves
        s = result["policies"][star]
        ax.plot(s["mean_probes"]["value"], s["failure"]["value"], "*", ms=12, color="k", label=f"{star} (tuned)")
    ax.set_xlabel("mean probes per object")
    ax.set_ylabel("failure rate (crush or drop)")
    ax.set_title(_title(result))
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save_figure(fig, path)


def _errorbar(ax, x: float, stat: dict, **style: object) -> None:
    ax.errorbar(x, stat["value"], yerr=_yerr(stat), capsize=3, **style)


def _yerr(stat: dict) -> list[list[float]]:
    """Error-bar lengths below and above ``stat["value"]``, clipped at 0.

    A percentile interval of a few resamples (``--bootstrap 1``) need not contain the
    estimate, and matplotlib refuses negative lengths.
    """
    v = stat["value"]
    return [[max(v - stat["lo"], 0.0)], [max(stat["hi"] - v, 0.0)]]


def plot_abstain(result: dict, path: Path) -> Path:
    """The hand-over: expected cost against c_abstain, failure against abstain rate, and per source.

    Left: each abstaining policy's expected cost at every swept cost of abstaining, the
    policies that never abstain as horizontal lines (their cost does not depend on it).
    Middle: failure rate against abstain rate, one point per swept cost. Right (a mixed world
    only): failure and abstain rates of every policy per source, at the comparison's c_abstain.
    """
    sweep = result["abstain_sweep"]
    panels = 3 if "sources" in result else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.0 * panels, 4))
    ax, ax2 = axes[0], axes[1]
    cs = [row["c_abstain"] for row in sweep]
    colour = {name: f"C{i % 10}" for i, name in enumerate(result["policies"])}  # one colour per policy
    never = [n for n in result["policies"] if n not in ABSTAINING and n != "oracle"]
    for name in never:
        c = result["policies"][name]["expected_cost"]["value"]
        # a plug-in may abstain: its line is its cost at the comparison's c_abstain only
        held = "never abstains" if not is_plugin(name) else f"at c_abstain {result['costs']['c_abstain']:g}"
        ax.axhline(c, ls=":", lw=1, color=colour[name], label=f"{name} ({held})")
        f = result["policies"][name]["failure"]
        abstains = result["policies"][name]["abstain"]["value"]  # 0 but for a plug-in that hands over
        _errorbar(ax2, abstains, f, fmt="s", ms=4, color=colour[name], label=name)
    for name in (n for n in ABSTAINING if n in sweep[0]["policies"]):
        color = colour[name]
        stats = [row["policies"][name] for row in sweep]
        ax.plot(cs, [s["expected_cost"]["value"] for s in stats], "-", lw=1, color=color)
        ax2.plot([s["abstain"]["value"] for s in stats], [s["failure"]["value"] for s in stats], "-", lw=1, color=color)
        for k, (c, s) in enumerate(zip(cs, stats, strict=True)):
            label = name if k == 0 else None
            _errorbar(ax, c, s["expected_cost"], fmt="o", ms=5, color=color, label=label)
            _errorbar(ax2, s["abstain"]["value"], s["failure"], fmt="o", ms=5, color=color, label=label)
            ax2.annotate(
                f"{c:g}",
                (s["abstain"]["value"], s["failure"]["value"]),
                fontsize=6,
                xytext=(3, 3),
                textcoords="offset points",
            )
    ax.set_xlabel("cost of abstaining, c_abstain")
    ax.set_ylabel("expected cost per object")
    ax.legend(fontsize=6)
    ax2.set_xlabel("abstain rate (points: c_abstain)")
    ax2.set_ylabel("failure rate (crush or drop)")
    ax2.legend(fontsize=6)
    if panels == 3:
        ax3 = axes[2]
        labels = list(result["sources"])
        names = list(result["policies"])
        width = 0.8 / len(names)
        for i, name in enumerate(names):
            xs = [k + (i - (len(names) - 1) / 2) * width for k in range(len(labels))]
            fail = [result["sources"][lab][name]["failure"]["value"] for lab in labels]
            abst = [result["sources"][lab][name]["abstain"]["value"] for lab in labels]
            ax3.bar(xs, fail, width, color=colour[name], label=name)
            ax3.bar(xs, abst, width, bottom=fail, color=colour[name], alpha=0.35)
        ax3.set_xticks(range(len(labels)), labels)
        ax3.set_ylabel("failure (solid) and abstain (light) rate")
        ax3.set_title(f"per source, c_abstain = {result['costs']['c_abstain']:g}", fontsize=9)
        ax3.legend(fontsize=6)
    fig.suptitle(_title(result), fontsize=10)
    fig.tight_layout()
    return _save_figure(fig, path)


def _title(result: dict) -> str:
    orders = result.get("orders", 1)
    replayed = f" x {orders} orders of their grasps" if orders > 1 else ""
    if "mix" in result:
        mix = result["mix"]
        weights = ", ".join(f"{lab} {w:g}" for lab, w in mix["weights"].items())
        return f"W = {result['window']:g}, {mix['draws']} draws of {result['objects']} objects\n({weights})"
    return f"W = {result['window']:g}, {result['objects']} objects{replayed}"


def _save_figure(fig, path: Path) -> Path:
    """Write a figure atomically (a temporary file in the same folder, then a rename) and close it."""
    try:
        return save_figure_atomic(fig, path, dpi=110)
    finally:
        plt.close(fig)
