"""``active`` against its own look-ahead allowed one profile, on every test split read (a report; decides nothing).

Usage: python docs/experiments/active_lookahead_alone.py [OUT_JSON]

(with OUT_JSON, also the plot beside it: the same name, .png)

Every split was read before (``iid`` and the six ``iid_log`` draws). On each, as ``grasp-belief
active`` runs it (validation banks ``val_log`` and ``val_dense``, reading calibration O, opening
tuned on them), the expected cost per object with the hand-over at c_probe of ``active`` (all
four profiles), of ``lookahead@p`` (the same planner allowed profile p alone) and of
expected-cost@p (the one-step single-profile planner the comparison has set beside it). Per
split and over the six draws' 420 objects: each policy's mean cost, and ``active``'s paired
difference to each (95 % bootstrap over objects, resampled within each draw).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from active_dense_choice import dump
from active_draws_pooled import DRAWS, MODELS, VAL_BANKS, _paired

import scenarios.active as sa
from decide import CostConfig, GripConfig, ProfileErrorModel
from decide.env import BANKS_DIR
from sim.files import save_figure_atomic

SPLITS = ("iid", *DRAWS)


def main(out: str | None = None) -> dict:
    """Every split's costs, and the six draws pooled; print and return them."""
    grip, costs = GripConfig(), CostConfig()
    val = [BANKS_DIR / f"{n}.npz" for n in VAL_BANKS]
    per: dict[str, dict[str, np.ndarray]] = {}
    for split in SPLITS:
        paths = [BANKS_DIR / f"{split}_{m}.npz" for m in MODELS]
        test, fit, _ = sa.sources(paths, val)
        errors = ProfileErrorModel.fit(fit)
        opening = sa.tune_opening(fit, errors, grip, costs)
        planners = {"active": sa.active_planner(test, errors, costs.c_probe, costs, grip, True, opening)}
        for p in test.profiles:
            planners[f"lookahead@{p}"] = sa.active_planner(test, errors, costs.c_probe, costs, grip, True, profiles=[p])
            planners[f"expected-cost@{p}"] = sa.expected_cost_planner(test, p, costs.c_probe, costs, grip, True)
        per[split] = {n: np.array([r.cost for r in sa._run(pl, test, grip, costs)]) for n, pl in planners.items()}
        print(f"{split}: " + ", ".join(f"{n} {c.mean():.4f}" for n, c in per[split].items()), flush=True)
    result: dict = {"splits": {s: {n: float(c.mean()) for n, c in v.items()} for s, v in per.items()}}
    for s in SPLITS:
        result["splits"][s]["active_minus"] = {
            n: _paired([per[s]["active"]], [c]) for n, c in per[s].items() if n != "active"
        }
    names = list(per[SPLITS[0]])
    result["draws_pooled"] = {
        "mean_cost": {n: float(np.concatenate([per[d][n] for d in DRAWS]).mean()) for n in names},
        "active_minus": {
            n: _paired([per[d]["active"] for d in DRAWS], [per[d][n] for d in DRAWS]) for n in names if n != "active"
        },
    }
    for n, d in result["draws_pooled"]["active_minus"].items():
        print(f"six draws: active minus {n}: {d['value']:+.4f} [{d['lo']:+.4f}, {d['hi']:+.4f}]")
    dump(out, result)
    if out:
        plot(result, Path(out).with_suffix(".png"))
    return result


def plot(result: dict, path: Path) -> None:
    """Mean cost per object with the hand-over, per split, of ``active`` and the single-profile planners."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ("active", "lookahead@quickstair", "expected-cost@quickstair", "lookahead@stair", "lookahead@tap")
    fig, ax = plt.subplots(figsize=(9, 3.6))
    width = 0.8 / len(shown)
    for j, name in enumerate(shown):
        values = [result["splits"][s][name] for s in SPLITS]
        ax.bar(np.arange(len(SPLITS)) + (j - (len(shown) - 1) / 2) * width, values, width, label=name)
    ax.set_xticks(np.arange(len(SPLITS)), SPLITS)
    ax.set_ylabel("expected cost per object (with the hand-over)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, path, format="png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(*sys.argv[1:])
