"""``grasp-belief paper``: the paper's evaluation on every test split, beside its numbers.

For each shipped model (``standard``, ``full``) and each test split this evaluates the
estimator and the non-neural reference, draws the paper's figures (6, 7, 9 to 13) plus a
reliability diagram and the coverage after n fused grasps, and writes one Markdown report
headed by what produced it. Nothing in the report is typed by hand: every number is
computed here, and the comparison with the paper is worded from those numbers.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
import torch
from tqdm.auto import tqdm

from decide import estimate_rho
from decide.bank import coverage_table
from percept.checkpoint import load_checkpoint
from percept.evaluation import fitted_reference, predict, predict_with_familiarity, reference_metrics
from percept.familiarity import Familiarity, auroc
from percept.metrics import BOOTSTRAP, LATE_S, Predictions, evaluate
from percept.reference import ReferenceEstimator
from percept.shipped import models_dir
from scenarios import figures
from scenarios.baseline_sweep import plot_sweep
from scenarios.probes import RHO_PROBES, build_bank, model_fingerprint
from sim.dataset import load_split
from sim.files import write_text_atomic
from sim.splits import PAPER_TEST_SPLITS, TEST_SPLITS, TUNING_SPLIT, WORLD_TEST_SPLITS, get_split

REPO = Path(__file__).resolve().parents[1]
MODELS_DIR = models_dir()  # the shipped models, wherever the package is installed
DEFAULT_OUT = Path("results/paper")

# Table 3 of the paper: Pearson r between sigma and |k - mu| over chunks after 0.75 s.
PAPER_TABLE3 = {
    "standard": {"iid": 0.659, "bigger": 0.322, "small_noise": 0.308, "large_noise": 0.176},
    "full": {"iid": 0.712, "bigger": 0.661, "small_noise": 0.457, "large_noise": 0.286},
}
# Figure 7 shows the box at k = 99 N/m (Sec. 3.1).
TOUCH_EPISODE = ("box", 99.0)

# --quick: a few episodes per split, enough to run every step of the pipeline.
QUICK_EPISODES = 6  # pose 0 at k = 3 and 195, three shapes (the split order puts them first)
QUICK_REFERENCE_EPISODES = 6
QUICK_BOOTSTRAP = 50
QUICK_FUSED_PROBES = 2
QUICK_FUSED_OBJECTS = 3

METRIC_COLUMNS = (
    ("mae", "MAE", 1),
    ("rmse", "RMSE", 1),
    ("shape_accuracy", "shape acc.", 3),
    ("shape_nll", "shape NLL", 3),
    ("nll", "NLL", 2),
    ("crps", "CRPS", 2),
    ("mean_z2", "mean z²", 2),
    ("ence", "ENCE", 3),
    ("coverage_50", "cov. 50 %", 3),
    ("coverage_90", "cov. 90 %", 3),
    ("coverage_95", "cov. 95 %", 3),
)


@dataclass(frozen=True)
class PaperConfig:
    """What the report evaluates, and on how much data."""

    out: Path = DEFAULT_OUT
    report: Path | None = None  # the Markdown file (default: out/report.md)
    models: tuple[tuple[str, Path], ...] = (("standard", MODELS_DIR / "standard"), ("full", MODELS_DIR / "full"))
    splits: tuple[str, ...] = PAPER_TEST_SPLITS
    # test splits of random objects, evaluated for the distribution-shift section only (no figures)
    shift_splits: tuple[str, ...] = WORLD_TEST_SPLITS
    limit: int | None = None  # episodes per test split (None: all)
    reference_limit: int | None = None  # training episodes for the reference (None: the model's own)
    n_boot: int = BOOTSTRAP
    fused_probes: int = 5  # grasps per iid object for the fused-coverage figure
    fused_limit: int | None = None  # objects of the val and iid banks (None: all)
    data_dir: Path | None = None
    workers: int | None = None
    command: str = "grasp-belief paper"
    sweep: Path | None = None  # a baseline sweep's folder; its sweep.json is included (Figure 8)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for s in (*self.splits, *self.shift_splits):
            if get_split(s).role != "test":
                raise ValueError(f"split {s!r} is not a test split; expected some of {TEST_SPLITS}")
        if not self.models:
            raise ValueError("no models to evaluate")

    @classmethod
    def quick(cls, **kw: object) -> PaperConfig:
        """The --quick configuration: a few episodes per split, a short bootstrap."""
        base = cls(
            limit=QUICK_EPISODES,
            reference_limit=QUICK_REFERENCE_EPISODES,
            n_boot=QUICK_BOOTSTRAP,
            fused_probes=QUICK_FUSED_PROBES,
            fused_limit=QUICK_FUSED_OBJECTS,
        )
        return replace(base, **kw)


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _shown(path: Path) -> str:
    """A path as the report shows it: relative to the working folder when inside it."""
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def provenance(cfg: PaperConfig) -> dict:
    """What produced the report: command, commit, versions (no time stamps: reruns give the same bytes)."""
    commit = _git("rev-parse", "HEAD")
    dirty = _git(
        "status", "--porcelain", "--untracked-files=no", "--", "sim", "percept", "decide", "scenarios", "models"
    )
    return {
        "command": cfg.command,
        "commit": (commit or "unknown") + (" (with uncommitted changes)" if dirty else ""),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
    }


def _touch_episode(p: Predictions) -> int:
    shape = figures.SHAPES.index(TOUCH_EPISODE[0])
    idx = np.flatnonzero((p.shape == shape) & (p.k == TOUCH_EPISODE[1]))
    if len(idx):
        return int(idx[0])
    return int(np.flatnonzero(p.shape == shape)[0]) if np.any(p.shape == shape) else 0


def _calibration_text(cal: dict) -> str | None:
    """Where a checkpoint's calibration was fitted, and any variance factor on top of it."""
    if not cal:
        return None
    text = str(cal.get("split"))
    if "rescale" in cal:
        r = cal["rescale"]
        text += f", variances x {r['variance_factor']:.3f} fitted on {r['source']}"
    return text


def evaluate_model(name: str, model_dir: Path, cfg: PaperConfig, fig_dir: Path) -> dict:
    """Metrics, reference, figures and fused coverage of one model on every split of ``cfg``."""
    model, meta = load_checkpoint(model_dir, "cuda" if torch.cuda.is_available() else "cpu")
    data_meta = meta.get("data", {})
    train_split = data_meta.get("split", "standard")
    if cfg.reference_limit is None:  # the checkpoint's fitted state (reference.npz), else fitted once and cached
        state, _ = fitted_reference(model_dir, meta, {"reference": None}, data_dir=cfg.data_dir, workers=cfg.workers)
        ref, ref_episodes = state.variant("reference"), len(state)
    else:
        tr = load_split(train_split, cfg.data_dir, cfg.reference_limit, generate_missing=True, workers=cfg.workers)
        ref, ref_episodes = ReferenceEstimator.tuned(tr.obs, tr.stiffness, tr.shape.astype(int)), len(tr)
    out: dict = {
        "model": name,
        "path": _shown(model_dir),
        "fingerprint": model_fingerprint(model_dir),
        "trained_on": train_split,
        "train_episodes": data_meta.get("episodes"),
        "epochs": meta.get("train", {}).get("epochs_run"),
        "calibrated_on": _calibration_text(meta.get("calibration") or {}),
        "reference": {
            "trained_on": train_split,
            "episodes": ref_episodes,
            "length_scale": ref.length_scale,
            "ridge": ref.ridge,
        },
        "splits": {},
        "figures": {},
    }
    preds: dict[str, Predictions] = {}
    fam = Familiarity.load(model_dir)
    if fam is not None:
        out["familiarity"] = {"features": fam.config.features, "std_floor": fam.config.std_floor}
    out["shift"] = {}
    for split in tqdm((*cfg.splits, *cfg.shift_splits), desc=f"paper: {name}", unit="split"):
        ds = load_split(split, cfg.data_dir, cfg.limit, generate_missing=True, workers=cfg.workers)
        mu, var, probs, times = predict(model, ds.obs)
        p = Predictions(mu, var, probs, ds.stiffness, ds.shape.astype(int), times)
        shift = {"episodes": len(ds), "metrics": evaluate(p, n_boot=cfg.n_boot)}
        if fam is not None:
            mu, var, probs, times, s = predict_with_familiarity(model, ds.obs, fam)
            q = Predictions(mu, var, probs, ds.stiffness, ds.shape.astype(int), times)
            threshold = fam.fitted.get("flag_threshold")
            shift |= {
                "epistemic": evaluate(q, n_boot=cfg.n_boot),
                "shift_final": [float(x) for x in s[:, -1]],
                "flagged": None if threshold is None else float((s[:, -1] > threshold).mean()),
            }
        out["shift"][split] = shift
        if split not in cfg.splits:
            continue
        preds[split] = p
        out["splits"][split] = {
            "episodes": len(ds),
            "complete": ds.metadata["complete"],
            "metrics": shift["metrics"],
            "reference": reference_metrics(ref, ds.obs, ds.stiffness, ds.shape.astype(int), cfg.n_boot),
            "reliability": figures.reliability(p).tolist(),
        }
        path = figures.plot_estimates(p, f"{name} model on {split}", fig_dir / f"estimates_{name}_{split}.png")
        out["figures"][f"estimates_{split}"] = path.name
    base = out["shift"].get("iid", {}).get("shift_final")
    for split, sh in out["shift"].items():
        if base is not None and split != "iid" and "shift_final" in sh:
            sh["auroc"] = auroc(base, sh["shift_final"])
    f = out["figures"]
    if "iid" in preds:
        p = preds["iid"]
        i = _touch_episode(p)
        title = f"{name} model, iid, {figures.SHAPES[p.shape[i]]} at k = {p.k[i]:g} N/m"
        f["touch"] = figures.plot_touch(p, i, title, fig_dir / f"touch_{name}.png").name
    f["sigma_vs_error"] = figures.plot_sigma_vs_error(
        preds, f"{name} model: sigma against |error| after {LATE_S} s", fig_dir / f"sigma_vs_error_{name}.png"
    ).name
    f["sigma_entropy"] = figures.plot_sigma_entropy(
        preds, f"{name} model: mean sigma and entropy after {LATE_S} s", fig_dir / f"sigma_entropy_{name}.png"
    ).name
    f["reliability"] = figures.plot_reliability(preds, f"{name} model", fig_dir / f"reliability_{name}.png").name
    out["fused"] = fused_coverage(model_dir, cfg)
    return out


def fused_coverage(model_dir: Path, cfg: PaperConfig) -> dict:
    """Rho from the tuning split's bank, then the fused 90 % coverage after n iid grasps for rho = 0 and rho."""
    val = build_bank(
        TUNING_SPLIT, model_dir, RHO_PROBES, data_dir=cfg.data_dir, workers=cfg.workers, limit=cfg.fused_limit
    )
    rho = estimate_rho(val)
    bank = build_bank(
        "iid", model_dir, cfg.fused_probes, data_dir=cfg.data_dir, workers=cfg.workers, rho=rho, limit=cfg.fused_limit
    )
    rows = [r | {"rho": rho} for r in coverage_table(bank)]
    return {
        "rho": rho,
        "rho_from": f"{TUNING_SPLIT}, {val.n_objects} objects x {RHO_PROBES} grasps",
        "objects": bank.n_objects,
        "rows": rows,
    }


def run_paper(cfg: PaperConfig) -> dict:
    """Evaluate every model, write ``report.md``, ``report.json`` and the PNGs into ``cfg.out``."""
    out = Path(cfg.out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    result = {"provenance": provenance(cfg), "models": {}, "missing_models": [], "config": _config_dict(cfg)}
    for name, path in cfg.models:
        if not (Path(path) / "config.json").exists():
            result["missing_models"].append({"model": name, "path": _shown(Path(path))})
            continue
        result["models"][name] = evaluate_model(name, Path(path), cfg, fig_dir)
    if not result["models"]:
        raise FileNotFoundError(f"none of the models was found: {[str(p) for _, p in cfg.models]}")
    fused = {n: m["fused"]["rows"] for n, m in result["models"].items() if m["fused"]["rows"]}
    if fused:
        result["fused_figure"] = figures.plot_fused_coverage(
            fused, "iid: fused interval coverage", fig_dir / "fused_coverage.png"
        ).name
    if cfg.sweep is not None and (Path(cfg.sweep) / "sweep.json").exists():
        result["sweep"] = json.loads((Path(cfg.sweep) / "sweep.json").read_text())
        plot_sweep(result["sweep"], fig_dir / "baseline_sweep.png")
    report = Path(cfg.report) if cfg.report is not None else out / "report.md"
    report.parent.mkdir(parents=True, exist_ok=True)
    result["figure_prefix"] = Path(os.path.relpath(fig_dir.resolve(), report.parent.resolve())).as_posix()
    write_text_atomic(out / "report.json", json.dumps(result, indent=2, sort_keys=True) + "\n")
    write_text_atomic(report, format_report(result))
    result["report"] = str(report)
    return result


def _config_dict(cfg: PaperConfig) -> dict:
    return {
        "splits": list(cfg.splits),
        "shift_splits": list(cfg.shift_splits),
        "episodes_per_split": cfg.limit or "all",
        "reference_episodes": cfg.reference_limit or "all of the model's training split",
        "bootstrap": cfg.n_boot,
        "fused_probes": cfg.fused_probes,
        "fused_objects": cfg.fused_limit or "all",
    }


def _ci(v: dict, digits: int) -> str:
    return f"{v['value']:.{digits}f} [{v['lo']:.{digits}f}, {v['hi']:.{digits}f}]"


def _compare_r(ours: dict, paper: float) -> str:
    if ours["lo"] <= paper <= ours["hi"]:
        return "consistent"
    return "higher" if ours["lo"] > paper else "lower"


def format_report(result: dict) -> str:
    """The Markdown report (every number from ``result``)."""
    prov, cfg = result["provenance"], result["config"]
    lines = [
        "# grasp-belief: the paper's evaluation, reproduced",
        "",
        "Generated by the command below; do not edit by hand.",
        "",
        f"- command: `{prov['command']}`",
        f"- commit: `{prov['commit']}`",
        f"- versions: Python {prov['python']}, MuJoCo {prov['mujoco']}, torch {prov['torch']}, NumPy {prov['numpy']}",
        f"- episodes per split: {cfg['episodes_per_split']}; bootstrap: {cfg['bootstrap']} resamples over episodes"
        " (95 % intervals in brackets)",
    ]
    for name, m in result["models"].items():
        lines.append(
            f"- model `{name}` ({m['path']}): weights SHA-256 `{m['fingerprint'][:16]}`, trained on {m['trained_on']}"
            f" ({m['train_episodes']} episodes, {m['epochs']} epochs),"
            f" variance calibrated on {m['calibrated_on'] or 'nothing'}"
        )
        r = m["reference"]
        lines.append(f"  - its reference estimator: fitted on {r['episodes']} episodes of {r['trained_on']}")
    for miss in result["missing_models"]:
        lines.append(f"- model `{miss['model']}`: not found at {miss['path']}, so not in this report")
    lines += ["", "## Table 3: r between sigma and |k - mu| after 0.75 s", ""]
    lines += [
        "r_ref is the r a perfectly calibrated predictor with the same sigmas would reach (errors drawn from"
        " N(0, sigma²)): r alone has no scale, and r / r_ref near 1 means sigma tracks the error as well as it can.",
        "",
        "| trained on | split | paper r | this r [95 %] | r_ref | r / r_ref | vs paper |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    differs = []
    for name, m in result["models"].items():
        for split, s in m["splits"].items():
            mt = s["metrics"]
            paper = PAPER_TABLE3.get(name, {}).get(split)
            verdict = "" if paper is None else _compare_r(mt["r"], paper)
            if verdict in ("higher", "lower"):
                differs.append((name, split, paper, mt["r"], verdict))
            lines.append(
                f"| {name} | {split} | {'-' if paper is None else f'{paper:.3f}'} | {_ci(mt['r'], 3)} |"
                f" {mt['r_ref']['value']:.3f} | {mt['r_ratio']['value']:.3f} | {verdict or '-'} |"
            )
    lines += ["", "## Per split: final-chunk accuracy and calibration", ""]
    lines.append(
        "Stiffness in N/m. The reference is a non-neural estimator (kernel ridge on log k and 1-nearest-neighbour"
        " shape over the closing-phase features, fitted on the model's noise-free training split): it shows what"
        " the data allow."
    )
    for name, m in result["models"].items():
        lines += ["", f"### `{name}` model", ""]
        head = ["split", "episodes", *[c[1] for c in METRIC_COLUMNS], "reference MAE", "reference shape acc."]
        lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for split, s in m["splits"].items():
            mt, ref = s["metrics"], s["reference"]
            cells = [split, str(s["episodes"])]
            cells += [_ci(mt[key], d) for key, _, d in METRIC_COLUMNS]
            cells += [_ci(ref["mae"], 1), f"{ref['shape_accuracy']['value']:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "MAE by true stiffness (final chunk; this model / reference):", ""]
        ks = [r["k"] for r in next(iter(m["splits"].values()))["metrics"]["by_stiffness"]]
        lines += ["| split | " + " | ".join(f"k = {k:g}" for k in ks) + " |", "|" + " --- |" * (len(ks) + 1)]
        for split, s in m["splits"].items():
            ours = {r["k"]: r["mae"] for r in s["metrics"]["by_stiffness"]}
            theirs = {r["k"]: r["mae"] for r in s["reference"]["by_stiffness"]}
            cells = [f"{ours[k]:.1f} / {theirs[k]:.1f}" if k in ours else "-" for k in ks]
            lines.append(f"| {split} | " + " | ".join(cells) + " |")
    lines += _shift_section(result)
    lines += _findings(result, differs)
    lines += ["", "## Figures", ""]
    for name, m in result["models"].items():
        f = m["figures"]
        lines += [f"### `{name}` model", ""]
        for split in m["splits"]:
            lines += [
                f"Estimates over time on {split} (Figures 6, 9, 10, 11):",
                "",
                f"![]({_fig(result, f['estimates_' + split])})",
                "",
            ]
        if "touch" in f:
            lines += ["One episode before and after touch (Figure 7):", "", f"![]({_fig(result, f['touch'])})", ""]
        lines += [
            "Sigma against |error| (Figure 12):",
            "",
            f"![]({_fig(result, f['sigma_vs_error'])})",
            "",
            "Mean sigma and entropy against true stiffness (Figure 13):",
            "",
            f"![]({_fig(result, f['sigma_entropy'])})",
            "",
            "Reliability of the final chunk's central intervals:",
            "",
            f"![]({_fig(result, f['reliability'])})",
            "",
        ]
    lines += _fused_section(result)
    lines += _sweep_section(result)
    return "\n".join(lines).rstrip() + "\n"


def _shift_section(result: dict) -> list[str]:
    """Every model on every shifted split: the network's belief beside the one with the epistemic term."""
    lines = ["", "## Distribution shift: beliefs off the training grid", ""]
    lines.append(
        "Final chunk unless noted; r is Table 3's (after 0.75 s). 'network' is the estimator's own belief, 'epistemic'"
        " the same with its familiarity's epistemic term (percept/familiarity.py), where the checkpoint has one;"
        " AUROC is that of the final shift score between iid episodes and the split's, 'flagged' the share of the"
        " split's episodes above the flag threshold chosen on validation."
    )
    lines += [
        "",
        "| model | split | paper r | r: network / epistemic | MAE | 90 % coverage: network / epistemic"
        " | mean z²: network / epistemic | AUROC | flagged |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, m in result["models"].items():
        for split, sh in m.get("shift", {}).items():
            if split == "iid" and "epistemic" not in sh:
                continue
            net, epi = sh["metrics"], sh.get("epistemic")
            paper = PAPER_TABLE3.get(name, {}).get(split)

            def pair(key: str, digits: int, net=net, epi=epi) -> str:
                text = _ci(net[key], digits)
                return text if epi is None else f"{text} / {_ci(epi[key], digits)}"

            auc, flagged = sh.get("auroc"), sh.get("flagged")
            lines.append(
                f"| {name} | {split} | {'-' if paper is None else f'{paper:.3f}'} | {pair('r', 3)}"
                f" | {_ci(net['mae'], 1)} | {pair('coverage_90', 3)} | {pair('mean_z2', 2)}"
                f" | {'-' if auc is None else f'{auc:.3f}'} | {'-' if flagged is None else f'{flagged:.3f}'} |"
            )
    return lines


def _fig(result: dict, name: str) -> str:
    return f"{result.get('figure_prefix', 'figures')}/{name}"


def _findings(result: dict, differs: list) -> list[str]:
    """Where the numbers differ from the paper, said plainly, with the likely reasons."""
    lines = ["", "## Where this differs from the paper", ""]
    if not differs:
        lines.append("Every Table 3 correlation of the paper lies inside this project's 95 % interval.")
    for name, split, paper, ours, verdict in differs:
        lines.append(
            f"- `{name}` on {split}: r = {ours['value']:.3f} [{ours['lo']:.3f}, {ours['hi']:.3f}] is {verdict} than the"
            f" paper's {paper:.3f}."
        )
    models = result["models"]
    if "standard" in models and "full" in models and "bigger" in models["standard"]["splits"]:
        a = models["standard"]["splits"]["bigger"]["metrics"]["mae"]
        b = models["full"]["splits"]["bigger"]["metrics"]["mae"]
        word = "lowers" if b["hi"] < a["lo"] else ("raises" if b["lo"] > a["hi"] else "does not clearly change")
        lines.append(
            f"- The paper finds that training on `full` fixes the bigger objects. Here `full` {word} the bigger-object"
            f" MAE: {_ci(a, 1)} -> {_ci(b, 1)} N/m."
        )
    for name, m in models.items():
        for split, v in m["splits"].items():
            ours, ref = v["metrics"]["mae"], v["reference"]["mae"]
            if ours["lo"] > ref["hi"]:
                ks = _where_reference_wins(v)
                lines.append(
                    f"- `{name}` on {split}: the non-neural reference has the lower final-chunk MAE"
                    f" ({_ci(ref, 1)} against {_ci(ours, 1)} N/m); it is better at k = {ks} N/m (per-k table)."
                )
            elif ref["lo"] > ours["hi"] and split != "iid" and v["reference"]["shape_accuracy"]["value"] < 0.5:
                lines.append(
                    f"- `{name}` on {split}: the reference, fitted on noise-free normal-size episodes, breaks down"
                    f" (MAE {_ci(ref, 1)} N/m, shape accuracy {v['reference']['shape_accuracy']['value']:.2f});"
                    " the LSTM, trained with the paper's noise augmentation, does not."
                )
    epochs = ", ".join(f"`{n}` {m['epochs']}" for n, m in models.items() if m.get("epochs"))
    lines += [
        "",
        f"Likely reasons for differences: (1) training here runs to a time budget on two CPU cores ({epochs} epochs),"
        " not the paper's 50,000 on a GPU; (2) the scene is a MuJoCo 4 rebuild (the port notes: the thumb's first"
        " joint is held at its lower limit, the solver is CG), so the trajectories are not the authors'; (3) the"
        " training/validation split is by episode here, by chunk in the authors' scripts (which leaks episodes into"
        " validation); (4) the variances here are recalibrated after training (per chunk and as a function of the"
        " predicted mean, on the episodes training held out; percept/calibration.py), which changes r; (5) with 210"
        " test episodes, r carries the bootstrap interval shown, which the paper does not report.",
    ]
    return lines


def _where_reference_wins(split_result: dict) -> str:
    ours = {r["k"]: r["mae"] for r in split_result["metrics"]["by_stiffness"]}
    ref = {r["k"]: r["mae"] for r in split_result["reference"]["by_stiffness"]}
    return ", ".join(f"{k:g}" for k in sorted(ours) if k in ref and ref[k] < ours[k]) or "none"


def _fused_section(result: dict) -> list[str]:
    lines = ["## Coverage after n fused grasps (iid)", ""]
    lines.append(
        "Repeated grasps of one object share a bias, so fusing them as independent (rho = 0) is overconfident;"
        " rho is the within-object error correlation estimated on the val_log bank (decide.estimate_rho)."
    )
    for name, m in result["models"].items():
        fz = m["fused"]
        lines += [
            "",
            f"`{name}`: rho = {fz['rho']:.3f} ({fz['rho_from']}); {fz['objects']} iid objects.",
            "",
            "| grasps | 90 % coverage, rho = 0 | 90 % coverage, rho |",
            "| --- | --- | --- |",
        ]
        lines += [f"| {r['grasps']} | {r['rho_0']:.3f} | {r['rho_est']:.3f} |" for r in fz["rows"]]
    if "fused_figure" in result:
        lines += ["", f"![]({_fig(result, result['fused_figure'])})"]
    return lines + [""]


def _sweep_section(result: dict) -> list[str]:
    if "sweep" not in result:
        return [
            "## Figure 8: baseline sweep",
            "",
            "Not in this report: run `grasp-belief paper --baseline-sweep` to train the eq. 13 baselines.",
        ]
    sw = result["sweep"]
    lines = [
        "## Figure 8: the baseline (eq. 13) against the proposed loss",
        "",
        f"Every run trained on {sw['split']} ({sw['episodes']} episodes) with the same recipe and a"
        f" {sw['time_budget_min']:g}-minute budget; evaluated on {sw['eval_split']} ({sw['eval_episodes']} episodes).",
        "",
        "| loss | alpha | MAE (N/m) | shape accuracy | epochs |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in sw["runs"]:
        alpha = "-" if r["alpha"] is None else f"{r['alpha']:g}"
        lines.append(f"| {r['loss']} | {alpha} | {_ci(r['mae'], 1)} | {_ci(r['shape_accuracy'], 3)} | {r['epochs']} |")
    lines += ["", f"![]({_fig(result, 'baseline_sweep.png')})", ""]
    return lines
