"""The ``grasp-belief`` command line: one subcommand per runnable job.

Common flags: ``--out DIR`` (what a command writes), ``--data-dir DIR`` (the data-set
cache; default ``$GRASP_BELIEF_DATA``, else ``~/.cache/grasp-belief``), ``--seed`` and
``--workers``.
"""

from __future__ import annotations

import os

# Offscreen rendering needs the GL backend chosen before MuJoCo is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

from decide.closed_loop import BOOTSTRAP  # noqa: E402
from decide.env import DEFAULT_MODEL_NAME  # noqa: E402
from decide.outcome import DEFAULT_WINDOW, WINDOW_SWEEP  # noqa: E402
from decide.planners import PLANNER_NAMES  # noqa: E402
from percept import defaults  # noqa: E402  (torch-free)
from percept.size_variance import FORMS as SIZE_VARIANCE_FORMS  # noqa: E402  (NumPy only)
from scenarios.cli_args import (  # noqa: E402
    ShippedName,
    add_ranges,
    closed_unit_interval,
    finite_float,
    grip_window,
    model_arg,
    non_negative_float,
    non_negative_int,
    open_unit_interval,
    positive_float,
    positive_int,
    unit_interval,
)
from scenarios.closed_loop import DEFAULT_MAX_FAILURE, ORDERS_ALL  # noqa: E402
from scenarios.policies import ALL as ALL_POLICIES  # noqa: E402
from sim.constants import OBS_DIM, SHAPES  # noqa: E402
from sim.dataset import default_data_dir, generate, read_dataset  # noqa: E402
from sim.episode import UnstableEpisodeError  # noqa: E402
from sim.objects import DEFAULT_OBJECT_MODEL, OBJECT_MODELS  # noqa: E402
from sim.profiles import PROFILES, TABLE1, get_profile  # noqa: E402
from sim.splits import DEFAULT_SEED, SPLITS, TUNING_SPLIT, get_split  # noqa: E402

# The shipped default estimator (its banks: decide/banks), found as package data from any folder.
DEFAULT_MODEL = ShippedName(DEFAULT_MODEL_NAME)


def _common(
    p: argparse.ArgumentParser, *, out: str | None, data_dir: bool = True, seed_help: str = "base seed of every episode"
) -> None:
    if out is not None:
        p.add_argument(
            "--out",
            type=Path,
            default=Path(out) if out else None,
            help=f"output folder (default: {out or 'the data-set cache'})",
        )
    if data_dir:
        p.add_argument(
            "--data-dir",
            type=Path,
            default=None,
            help=f"data-set cache (default: ${'GRASP_BELIEF_DATA'} or {default_data_dir()})",
        )
    p.add_argument("--seed", type=non_negative_int, default=DEFAULT_SEED, help=f"{seed_help} (default: %(default)s)")
    p.add_argument("--workers", type=positive_int, default=None, help="simulation threads (default: all cores)")


def _backend_option(
    p: argparse.ArgumentParser,
    what: str = "where missing episodes are simulated: local threads (default), or Ray tasks",
) -> None:
    from sim.backends import BACKENDS

    p.add_argument(
        "--backend",
        default="local",
        choices=BACKENDS,
        help=f"{what} on the cluster at $RAY_ADDRESS, else on a local Ray (needs the extra grasp-belief[ray];"
        " docs/scale_out.md)",
    )


def _max_failure_arg(text: str) -> float | None:
    """``--max-failure``: 'none' or a probability in (0, 1)."""
    if text.strip().lower() == "none":
        return None
    value = finite_float(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1) or 'none', got {text!r}")
    return value


def _orders_arg(text: str) -> int | str:
    """``--orders``: 'all' or an integer >= 1."""
    if text == ORDERS_ALL:
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected 'all' or an integer >= 1, got {text!r}")
    return value


def _cmd_generate(args: argparse.Namespace) -> int:
    if args.out is not None and args.data_dir is not None:
        raise ValueError("give either --out or --data-dir, not both")
    split = get_split(args.split)
    if args.limit is not None and not 0 < args.limit <= split.n_episodes:
        raise ValueError(f"--limit {args.limit} must be in 1..{split.n_episodes} for split {split.name!r}")
    folder = args.out or args.data_dir or default_data_dir()
    from sim.backends import open_backend

    with open_backend(args.backend, args.workers) as backend:  # a missing Ray or cluster fails here, before any file
        path = generate(
            split.name,
            data_dir=folder,
            limit=args.limit,
            base_seed=args.seed,
            workers=args.workers,
            object_model=args.object_model,
            probe=args.probe,
            force=args.force,
            backend=backend,
            profile=get_profile(args.profile),
        )
    print(read_dataset(path).summary())
    print(f"wrote {path}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from sim.render import plot_trajectories, write_snapshots

    paths = write_snapshots(args.out)
    paths.append(plot_trajectories(args.out / "trajectories.png", workers=args.workers))
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from percept.checkpoint import load_checkpoint
    from percept.streaming import StreamingEstimator
    from percept.user_data import plot_beliefs
    from sim.render import write_snapshots

    folder = args.data_dir or default_data_dir()
    path = generate("iid", data_dir=folder, limit=args.limit, base_seed=args.seed, workers=args.workers)
    ds = read_dataset(path)
    print(ds.summary())
    print(f"data set: {path}")
    from percept.familiarity import Familiarity

    model, _ = load_checkpoint(args.model)
    stream = StreamingEstimator(model, familiarity=Familiarity.load(args.model))
    print(f"estimates of {args.model} at the final chunk (streamed sample by sample):")
    for i in range(len(ds)):
        beliefs = stream.run(ds.obs[i])
        b, shape = beliefs[-1], SHAPES[ds.shape[i]]
        guess = SHAPES[max(range(len(SHAPES)), key=lambda c: b.shape_probs[c])]
        print(
            f"  {shape:>8s} k = {ds.stiffness[i]:5.1f} N/m -> k = {b.stiffness_mean:5.1f} +- "
            f"{b.stiffness_var**0.5:4.1f}, shape {guess} (p = {max(b.shape_probs):.2f})"
            + ("" if b.shift is None else f", shift score {b.shift:.2f}")
        )
        if i == 0:
            print(f"wrote {plot_beliefs(beliefs, args.out / 'beliefs_episode0.png', ds.stiffness[i], shape)}")
    for p in write_snapshots(args.out)[:1]:
        print(f"wrote {p}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from percept.losses import LOSSES
    from percept.model import EstimatorConfig
    from percept.train import TrainConfig, train_on_split

    if not (math.isfinite(args.augment_max_sigma) and args.augment_max_sigma > 0):
        raise ValueError(f"--augment-max-sigma must be a finite value > 0 (rad), got {args.augment_max_sigma}")

    if args.loss not in LOSSES:
        raise ValueError(f"unknown loss {args.loss!r}; expected one of {LOSSES}")
    epochs = None if args.time_budget is not None and args.epochs is None else (args.epochs or TrainConfig.epochs)
    cfg = TrainConfig(
        loss=args.loss,
        alpha=args.alpha,
        beta=args.beta,
        lr=args.lr,
        aug_log10_sigma=(defaults.AUG_LOG10_SIGMA[0], math.log10(args.augment_max_sigma)),
        ema_decay=args.ema,
        aug_per=args.augment_per,
        aug_offset_std=args.augment_offset,
        epochs=epochs,
        time_budget_min=args.time_budget,
        seed=args.seed,
        split_seed=args.split_seed,
        model=EstimatorConfig(
            hidden=args.hidden,
            pool=args.pool,
            variance_head=args.loss != "baseline",
            stiffness_space=args.stiffness_space,
            zero_rest=args.zero_rest,
        ),
    )
    if args.members > 1:
        from scenarios.members import member_runs, train_ensemble

        runs = member_runs(
            args.split, args.out, cfg, args.members, data_dir=args.data_dir, limit=args.limit, profile=args.profile
        )
        result = train_ensemble(
            runs, args.out, backend=args.backend, resume=args.resume, device=args.device, workers=args.workers
        )
        cal = result["calibration"]
        print(
            f"ensemble of {args.members} members ({', '.join(result['members'])}), each calibrated on its held-out"
            f" episodes; mixed on {cal['episodes']} of them: final-chunk MAE {cal['mae_final']:.2f} N/m,"
            f" variance x {math.exp(cal['log_var_scale']):.3f}"
        )
        print(f"wrote {args.out}")
        return 0
    if args.backend != "local":
        raise ValueError("--backend ray trains ensemble members (--members N >= 2); a single run trains here")
    summary = train_on_split(
        args.split,
        args.out,
        cfg,
        data_dir=args.data_dir,
        limit=args.limit,
        resume=args.resume,
        device=args.device,
        workers=args.workers,
        profile=args.profile,
    )
    t = summary["train"]
    print(
        f"trained {t['epochs_run']} epochs in {t['elapsed_s'] / 60:.1f} min on {t['device']};"
        f" best validation loss {t['best_val_loss']:.4f} at epoch {t['best_epoch']}"
    )
    print(f"wrote {args.out}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from percept.evaluation import evaluate_on_split, format_table, write_result

    result = evaluate_on_split(
        args.model,
        args.split,
        data_dir=args.data_dir,
        limit=args.limit,
        reference=not args.no_reference,
        augmented_reference=not args.no_reference,
        n_boot=args.bootstrap,
        workers=args.workers,
    )
    print(format_table(result))
    print(f"wrote {write_result(result, args.out)}")
    return 0


def _cmd_estimate(args: argparse.Namespace) -> int:
    from percept.checkpoint import load_checkpoint
    from percept.familiarity import Familiarity
    from percept.streaming import StreamingEstimator
    from percept.user_data import plot_beliefs, read_log, write_beliefs_csv

    if args.input.is_dir():  # checked before the model is loaded: no work on a bad argument
        raise ValueError(f"--input {args.input} is a folder; expected a log file (.npz or .csv)")
    if not args.input.exists():
        raise FileNotFoundError(f"--input {args.input} does not exist")
    obs = read_log(args.input)
    model, _ = load_checkpoint(args.model)
    horizon = model.config.max_chunks * model.config.chunk
    if len(obs) > horizon:
        # The estimator (its time normalisation, its familiarity) covers one grasp's episode.
        print(
            f"{args.input}: {len(obs)} samples; using the first {horizon} ({horizon / 1000:g} s at 1 kHz),"
            " the grasp the estimator was trained on"
        )
        obs = obs[:horizon]
    beliefs = StreamingEstimator(model, familiarity=Familiarity.load(args.model)).run(obs)
    if not beliefs:
        raise ValueError(f"{args.input}: shorter than one chunk ({model.config.chunk} samples)")
    last = beliefs[-1]
    shape = SHAPES[max(range(len(SHAPES)), key=lambda i: last.shape_probs[i])]
    print(
        f"{len(beliefs)} beliefs; at t = {last.time:.2f} s: k = {last.stiffness_mean:.1f}"
        f" +- {last.stiffness_var**0.5:.1f} N/m, shape {shape} (entropy {last.entropy:.3f})"
        + ("" if last.shift is None else f", shift score {last.shift:.2f} (about 1 or below: familiar)")
    )
    for p in (write_beliefs_csv(beliefs, args.out / "beliefs.csv"), plot_beliefs(beliefs, args.out / "beliefs.png")):
        print(f"wrote {p}")
    return 0


def _cmd_probe_bank(args: argparse.Namespace) -> int:
    from scenarios.probes import build_split_bank
    from sim.backends import open_backend

    with open_backend(args.backend, args.workers) as backend:  # a missing Ray or cluster fails here, before any file
        bank = build_split_bank(
            args.split,
            args.model,
            args.probes,
            rho=args.rho,
            rho_from=args.rho_from,
            base_seed=args.seed,
            data_dir=args.data_dir,
            workers=args.workers,
            backend=backend,
        )
    path = bank.save(args.out)
    print(f"{bank.n_objects} objects x {bank.probes} grasps of {args.split!r}, rho = {bank.rho:.3f}; wrote {path}")
    return 0


def _cmd_closed_loop(args: argparse.Namespace) -> int:
    from decide import C_ABSTAIN, CostConfig
    from scenarios.closed_loop import POLICIES, compare_with_readings, comparison_sources
    from scenarios.closed_loop_report import format_comparison, write_report
    from scenarios.policies import check_policies, parse_policies, parse_policy_args

    policies = parse_policies(args.policies, POLICIES)
    policy_args = parse_policy_args(args.policy_arg, policies)
    check_policies(policies, policy_args)  # a bad plug-in fails here, before any bank is read or built
    costs = CostConfig(c_abstain=C_ABSTAIN if args.c_abstain is None else args.c_abstain)
    test, val = comparison_sources(
        args.model,
        bank=args.bank,
        val_bank=args.val_bank,
        val_mix=args.val_mix,
        mix=args.mix,
        split=args.split,
        live=args.live,
        val_split=args.val_split,
        mix_objects=args.mix_objects,
        seed=args.seed,
        data_dir=args.data_dir,
        workers=args.workers,
        backend=args.backend,
    )
    windows = WINDOW_SWEEP if args.window == "all" else (float(args.window),)
    for w in windows:
        result = compare_with_readings(
            test,
            val,
            policies=policies,
            policy_args=policy_args,
            window=w,
            costs=costs,
            n_boot=args.bootstrap,
            tune=args.tune,
            orders=args.orders,
            max_failure=args.max_failure,
        )
        print(format_comparison(result, test.rho))
        for p in write_report(result, args.out, f"closed_loop_W{w:g}"):
            print(f"wrote {p}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from percept.calibration import calibrate_checkpoint

    fit, source = calibrate_checkpoint(
        args.model,
        args.split,
        probes=args.probes,
        rescale=args.rescale,
        mean_correction=not args.no_mean_correction,
        mean_shift=not args.no_mean_shift,
        data_dir=args.data_dir,
        workers=args.workers,
    )
    if args.rescale:
        print(
            f"variance factor {fit['variance_factor']:.3f} fitted on {fit['episodes']} {source}"
            f" (their final-chunk mean z^2; MAE {fit['mae_final']:.2f} N/m); wrote {args.model}"
        )
        return 0
    if "log_var_scale" in fit:  # an ensemble: its own variance, the members kept
        by_mean = f", by mean at {len(fit['variance_knots'])} knots" if fit["variance_knots"] else ""
        print(
            f"ensemble variance fitted on {fit['episodes']} {source}: factor {math.exp(fit['log_var_scale']):.3f}"
            f"{by_mean}; final-chunk MAE {fit['mae_final']:.2f} N/m, unscaled mean z^2"
            f" {fit['mean_z2_final_before']:.3f}; wrote {args.model}"
        )
        return 0
    print(
        f"calibration fitted on {fit['episodes']} {source}: final-chunk MAE {fit['mae_final_before']:.2f} ->"
        f" {fit['mae_final_after']:.2f} N/m (mean shift), NLL {fit['nll_before']:.3f} ->"
        f" {fit['nll_after']:.3f}, final-chunk mean z^2 {fit['mean_z2_final_before']:.3f} ->"
        f" {fit['mean_z2_final_after']:.3f}; wrote {args.model}"
    )
    return 0


def _cmd_ensemble(args: argparse.Namespace) -> int:
    from percept.calibration import calibrate_ensemble

    cal = calibrate_ensemble(args.members, args.out, args.data_dir, mean_correction=not args.no_mean_correction)
    by_mean = f" and a term by mean at {len(cal['variance_knots'])} knots" if cal["variance_knots"] else ""
    print(
        f"ensemble of {len(args.members)} on {cal['episodes']} {cal['source']}: final-chunk MAE {cal['mae_final']:.2f}"
        f" N/m, unscaled mean z^2 {cal['mean_z2_final_before']:.3f}; variance x"
        f" {math.exp(cal['log_var_scale']):.3f}{by_mean}; wrote {args.out}"
    )
    return 0


def _cmd_familiarity(args: argparse.Namespace) -> int:
    from percept.epistemic import fit_familiarity
    from percept.familiarity import FamiliarityConfig
    from sim.files import write_text_atomic

    splits = tuple(s.strip() for s in args.val.split(",") if s.strip())
    cfg = FamiliarityConfig(features=args.features, neighbours=args.neighbours, std_floor=args.std_floor)
    if args.limit is not None:
        _positive(args.limit, "--limit")
    fam, report = fit_familiarity(
        args.model,
        splits,
        config=cfg,
        data_dir=args.data_dir,
        workers=args.workers,
        limit=args.limit,
        keep_mean=not args.move_mean,
        size_split=args.size_split,
        size_limit=args.size_limit,
        size_features=args.size_features,
        reuse_reference=args.reuse_reference,
        size_variance=args.size_variance,
        size_variance_form=args.size_variance_form,
    )
    e = fam.epistemic
    print(
        f"familiarity of {args.model}: {fam.config.features} features, {len(fam.reference)} references;"
        f" epistemic map a {e.a:.3g}, s0 {e.s0:.3g} (shape a {e.a_shape:.3g}, s0 {e.s0_shape:.3g});"
        f" flag threshold {report['flag_threshold']:.3f}"
    )
    if fam.size is not None:
        sr = report["size_reading"]
        print(
            f"  size reading: {sr['features']} on {sr['episodes']} {sr['split']} episodes, held-out RMSE"
            f" {min(sr['final_heldout_rmse']):.4f} (final chunk, sharpest read-out), unit {fam.size_unit:.3g}"
        )
    if fam.size_variance is not None:
        sv = report["size_variance"]
        lo, hi = sv["read_range"]
        print(
            f"  size-aware variance ({sv['form']}): {sv['neighbours']} nearest of {sv['episodes']} flagged validation"
            " episodes,"
            f" read scales {lo:.3f}-{hi:.3f} (the parts below read it in sample)"
        )
    for name, part in report["by_part"].items():
        a = part["auroc_vs_familiar"]
        print(
            f"  {name:18s} median score {part['median_shift']:7.2f}, flagged {part['flagged']:.3f},"
            f" AUROC {'-' if a is None else f'{a:.3f}'}, MAE {part['mae']:.1f}, z^2 {part['mean_z2']:.2f},"
            f" 90 % coverage {part['coverage_90']:.3f}, r {part['r_late'] or float('nan'):.3f}"
        )
    out = args.model / "familiarity_fit.json"
    write_text_atomic(out, json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.model / 'familiarity.npz'} and {out}")
    return 0


def _cmd_shift(args: argparse.Namespace) -> int:
    from scenarios.shift import format_shift, shift_report

    _positive(args.bootstrap, "--bootstrap")
    result = shift_report(
        args.model, args.split, args.out, data_dir=args.data_dir, limit=args.limit, n_boot=args.bootstrap,
        workers=args.workers,
    )  # fmt: skip
    print(format_shift(result))
    print(f"wrote {args.out / f'shift_{args.split}.json'}")
    return 0


def _cmd_profiles(args: argparse.Namespace) -> int:
    from percept.shipped import resolve_model
    from scenarios.profile_signal import check_profiles, format_report, measure_profile, write_report

    names = check_profiles(args.profiles.split(","))
    models = {}
    for item in filter(None, (args.models or "").split(",")):
        name, sep, folder = item.partition("=")
        if not sep or name not in names or not folder:
            raise ValueError(f"--models {item!r}: expected PROFILE=CHECKPOINT_DIR with PROFILE one of {names}")
        models[name] = resolve_model(folder)
    results = [
        measure_profile(
            name, train_limit=args.train_limit, data_dir=args.data_dir, workers=args.workers, model=models.get(name)
        )
        for name in names
    ]
    print(format_report(results))
    for path in write_report(results, args.out):
        print(f"wrote {path}")
    return 0


def _cmd_active(args: argparse.Namespace) -> int:
    from decide import GripConfig
    from decide.env import BANKS_DIR
    from scenarios.active import compare_active, format_report, sources, write_report
    from scenarios.closed_loop import resolve_bank

    _positive(args.bootstrap, "--bootstrap")
    val_paths = [resolve_bank(n, BANKS_DIR) for n in args.val.split(",")]
    test_paths = [resolve_bank(n, BANKS_DIR) for n in args.test.split(",")]
    test, val, calibration = sources(
        test_paths,
        val_paths,
        calibrate=args.calibration != "none",
        two_sided=args.calibration != "widen",
        exponents=(1.0,) if args.calibration in ("scale", "widen") else None,
        by_shape=args.calibration == "reading-shape",
    )
    result = compare_active(
        test,
        val,
        grip=GripConfig(window=args.window),
        n_boot=args.bootstrap,
        calibration=calibration,
        horizon=args.horizon,
        success_map=args.success_map,
    )
    test_name, val_name = (",".join(p.stem for p in paths) for paths in (test_paths, val_paths))
    print(format_report(result, test_name, val_name))
    for path in write_report(result, args.out, test_name, val_name):
        print(f"wrote {path}")
    return 0


def _positive(value: int, flag: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{flag} {value!r} must be an integer >= 1")
    return value


def _cmd_paper(args: argparse.Namespace) -> int:
    from scenarios.baseline_sweep import SweepConfig, quick, run_sweep
    from scenarios.paper import PaperConfig, run_paper

    command = "grasp-belief " + " ".join(args.argv)
    models = tuple((p.name, p) for p in args.models) if args.models else None
    kw = {
        "out": args.out,
        "report": args.report,
        "data_dir": args.data_dir,
        "workers": args.workers,
        "command": command,
    }
    if args.splits:
        kw["splits"] = tuple(s.strip() for s in args.splits.split(",") if s.strip())
    if models:
        kw["models"] = models
    if args.baseline_sweep:
        sweep = SweepConfig(
            runs_dir=args.sweep_dir,
            time_budget_min=args.sweep_budget,
            data_dir=args.data_dir,
            workers=args.workers,
            backend=args.backend,
        )
        run_sweep(quick(sweep) if args.quick else sweep)  # finished runs are kept, not trained again
        kw["sweep"] = args.sweep_dir  # only when asked: a quick report never picks up a full sweep
    cfg = PaperConfig.quick(**kw) if args.quick else PaperConfig(**kw)
    result = run_paper(cfg)
    for name, m in result["models"].items():
        for split, s in m["splits"].items():
            mt = s["metrics"]
            print(
                f"{name:>8s} {split:<12s} MAE {mt['mae']['value']:6.1f}  shape {mt['shape_accuracy']['value']:.3f}"
                f"  r {mt['r']['value']:.3f}  r/r_ref {mt['r_ratio']['value']:.3f}"
                f"  cov90 {mt['coverage_90']['value']:.3f}"
                f"  (reference MAE {s['reference']['mae']['value']:.1f})"
            )
    for miss in result["missing_models"]:
        print(f"model {miss['model']!r} not found at {miss['path']}: left out")
    print(f"wrote {result['report']}")
    return 0


PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"


def package_version() -> str:
    """The installed ``grasp-belief`` version, else the one in the checkout's ``pyproject.toml``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("grasp-belief")
    except PackageNotFoundError:
        import tomllib

        with open(PYPROJECT, "rb") as f:
            return tomllib.load(f)["project"]["version"]


def _add_generate_parser(sub: argparse._SubParsersAction) -> None:
    """The ``generate`` subcommand."""
    p = sub.add_parser("generate", help="simulate a split into a data-set file")
    p.add_argument("--split", required=True, choices=list(SPLITS), metavar="NAME", help=f"one of {', '.join(SPLITS)}")
    p.add_argument("--limit", type=positive_int, default=None, help="only the first N episodes of the split")
    p.add_argument(
        "--object-model", default=DEFAULT_OBJECT_MODEL, choices=sorted(OBJECT_MODELS), help="soft-object model"
    )
    p.add_argument(
        "--probe",
        type=non_negative_int,
        default=0,
        help="re-grasp J of the split's objects (fresh pose and noise per object; default 0: the split)",
    )
    p.add_argument(
        "--profile",
        default=TABLE1.name,
        choices=sorted(PROFILES),
        metavar="NAME",
        help=f"probe command profile: one of {', '.join(sorted(PROFILES))} (default {TABLE1.name}, the paper's)",
    )
    p.add_argument("--force", action="store_true", help="simulate again even if the file already holds this split")
    _common(p, out="")
    _backend_option(p)
    p.set_defaults(func=_cmd_generate)


def _add_render_parser(sub: argparse._SubParsersAction) -> None:
    """The ``render`` subcommand."""
    p = sub.add_parser("render", help="PNG snapshots of the three shapes and example trajectories")
    _common(p, out="results/render", data_dir=False)
    p.set_defaults(func=_cmd_render)


def _add_train_parser(sub: argparse._SubParsersAction) -> None:
    """The ``train`` subcommand."""
    p = sub.add_parser("train", help="train the estimator on a split")
    p.add_argument("--split", default="standard", choices=[n for n, s in SPLITS.items() if s.role == "train"])
    p.add_argument(
        "--profile",
        default=TABLE1.name,
        choices=sorted(PROFILES),
        metavar="NAME",
        help=f"probe profile of the training grasps: one of {', '.join(sorted(PROFILES))} (default {TABLE1.name})",
    )
    p.add_argument("--loss", default="nll", help="nll (eq. 10, default), baseline (eq. 13) or beta-nll")
    p.add_argument(
        "--alpha", type=positive_float, default=defaults.ALPHA, help="weight of the baseline's squared error (eq. 13)"
    )
    p.add_argument(
        "--beta",
        type=closed_unit_interval,
        default=defaults.BETA,
        help="beta of the beta-nll loss (default: %(default)s)",
    )
    p.add_argument(
        "--augment-max-sigma",
        type=positive_float,
        default=10.0 ** defaults.AUG_LOG10_SIGMA[1],
        metavar="RAD",
        help="largest noise sigma of the augmentation, log-uniform from 1e-4 (Sec. 2.4; default: %(default)s)",
    )
    p.add_argument(
        "--augment-per",
        default="batch",
        choices=["batch", "episode"],
        help="one noise level per mini-batch (the paper, default) or per episode",
    )
    p.add_argument(
        "--ema",
        type=open_unit_interval,
        default=None,
        metavar="DECAY",
        help="keep an exponential moving average of the weights with this per-step decay (default: off)",
    )
    p.add_argument(
        "--epochs", type=positive_int, default=None, help="epochs (default 1000, or what --time-budget allows)"
    )
    p.add_argument(
        "--time-budget", type=positive_float, default=None, metavar="MIN", help="fit the schedule into MIN minutes"
    )
    p.add_argument("--lr", type=positive_float, default=defaults.LR, help="peak learning rate (default: %(default)s)")
    p.add_argument("--hidden", type=positive_int, default=defaults.HIDDEN, help="LSTM units (default: %(default)s)")
    p.add_argument(
        "--pool",
        type=positive_int,
        default=defaults.POOL,
        help="average each chunk's samples in groups of this many before the LSTM (default 1: the paper's input)",
    )
    p.add_argument(
        "--stiffness-space",
        default="linear",
        metavar="SPACE",
        help="what the mean head is linear in: k (eq. 11, default) or log k (a lognormal belief, NLL in log k)",
    )
    p.add_argument(
        "--split-seed",
        type=non_negative_int,
        default=None,
        help="seed of the 70/30 split by episode alone (default: --seed); ensemble members share one",
    )
    p.add_argument(
        "--augment-offset",
        type=non_negative_float,
        default=0.0,
        metavar="STD",
        help="per-episode constant offset on q and q_dot, N(0, STD^2) per channel (default 0: none;"
        " offset_noise's level is 0.0283)",
    )
    p.add_argument(
        "--zero-rest",
        type=non_negative_int,
        default=0,
        metavar="SAMPLES",
        help="subtract the running mean of q and q_dot over the first SAMPLES samples, causally"
        " (Table 1 rests for 200; default 0: sensors as they are)",
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--limit", type=positive_int, default=None, help="train on the first N episodes only (quick runs)")
    p.add_argument("--device", default=None, choices=["cpu", "cuda"], help="default: cuda when present")
    p.add_argument(
        "--members",
        type=positive_int,
        default=1,
        help="train a deep ensemble of this many members (seeds --seed, --seed + 1, ...; one shared held-out split),"
        " calibrate each and mix them into --out (members in OUT/members/); default 1: one model",
    )
    _common(p, out="models/standard", seed_help="training seed: split, initialisation, batches, noise")
    _backend_option(p, "where ensemble members train: one after another here (default), or as Ray Tune trials")
    p.set_defaults(func=_cmd_train)


def _add_evaluate_parser(sub: argparse._SubParsersAction) -> None:
    """The ``evaluate`` subcommand."""
    p = sub.add_parser("evaluate", help="metrics of a trained model on a split (JSON + table)")
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder")
    p.add_argument("--split", default="iid", choices=list(SPLITS), metavar="NAME", help=f"one of {', '.join(SPLITS)}")
    p.add_argument(
        "--bootstrap", type=positive_int, default=BOOTSTRAP, help="bootstrap resamples (default: %(default)s)"
    )
    p.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the non-neural reference estimators (fitted on noise-free and on noisy training features)",
    )
    p.add_argument("--limit", type=positive_int, default=None, help="evaluate the first N episodes only (quick runs)")
    _common(p, out="results/evaluate")
    p.set_defaults(func=_cmd_evaluate)


def _add_calibrate_parser(sub: argparse._SubParsersAction) -> None:
    """The ``calibrate`` subcommand."""
    p = sub.add_parser(
        "calibrate",
        help="recalibrate the variance on held-out episodes (per chunk and by mean; an ensemble: its own factor and"
        " term by mean, the members kept)",
    )
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder (updated)")
    p.add_argument(
        "--split",
        default="held-out",
        choices=["held-out", *SPLITS],
        metavar="NAME",
        help="held-out (the episodes training held out of its split; default) or a validation split",
    )
    p.add_argument("--no-mean-correction", action="store_true", help="variance: per-chunk scaling only (no knots)")
    p.add_argument("--no-mean-shift", action="store_true", help="leave the predicted mean as the network gives it")
    p.add_argument(
        "--probes",
        type=positive_int,
        default=1,
        help="grasps per object of a validation split to fit on (its re-grasps; default: 1, the split itself)",
    )
    p.add_argument(
        "--rescale",
        action="store_true",
        help="keep the model's calibration and multiply every variance by one factor fitted on these episodes",
    )
    _common(p, out=None)
    p.set_defaults(func=_cmd_calibrate)


def _add_ensemble_parser(sub: argparse._SubParsersAction) -> None:
    """The ``ensemble`` subcommand."""
    p = sub.add_parser("ensemble", help="mix trained estimators into one, calibrated on their shared held-out episodes")
    p.add_argument("--members", type=model_arg, nargs="+", required=True, help="checkpoint folders of the members")
    p.add_argument(
        "--no-mean-correction", action="store_true", help="one variance factor only (no term by mean at knots)"
    )
    _common(p, out="results/ensemble")
    p.set_defaults(func=_cmd_ensemble)


def _add_estimate_parser(sub: argparse._SubParsersAction) -> None:
    """The ``estimate`` subcommand."""
    p = sub.add_parser("estimate", help=f"run the estimator on your own (T, {OBS_DIM}) log (npz or CSV)")
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder")
    p.add_argument(
        "--input", type=Path, required=True, help=f".npz with 'obs' (T, {OBS_DIM}) or .csv with named columns"
    )
    p.add_argument("--out", type=Path, default=Path("results/estimate"), help="output folder (default: %(default)s)")
    p.set_defaults(func=_cmd_estimate)


def _add_probe_bank_parser(sub: argparse._SubParsersAction) -> None:
    """The ``probe-bank`` subcommand."""
    p = sub.add_parser("probe-bank", help="beliefs of repeated grasps of a split's objects, for replay")
    p.add_argument("--split", default="iid", choices=list(SPLITS), metavar="NAME", help=f"one of {', '.join(SPLITS)}")
    p.add_argument("--probes", type=positive_int, default=5, help="grasps per object (default: %(default)s)")
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder")
    p.add_argument(
        "--rho", type=unit_interval, default=None, help="equicorrelation to store (default: estimated on val_log)"
    )
    p.add_argument("--rho-from", type=Path, default=None, help="take rho from this (validation) bank")
    _common(p, out="results/banks/iid.npz")
    _backend_option(p)
    p.set_defaults(func=_cmd_probe_bank)


def _add_closed_loop_parser(sub: argparse._SubParsersAction) -> None:
    """The ``closed-loop`` subcommand."""
    p = sub.add_parser("closed-loop", help="compare decision policies in closed loop")
    p.add_argument("--bank", type=Path, default=None, help="test bank (default: the shipped iid bank)")
    p.add_argument("--val-bank", type=Path, default=None, help="validation bank for tuning (default: shipped)")
    p.add_argument(
        "--val-split",
        default=TUNING_SPLIT,
        choices=[n for n, s in SPLITS.items() if s.role == "val"],
        help="validation split of the tuning bank built with --split/--live (default: %(default)s)",
    )
    p.add_argument("--split", default=None, choices=list(SPLITS), metavar="NAME", help="build a bank of this split")
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint (with --split/--live)")
    p.add_argument(
        "--policies",
        default=ALL_POLICIES,
        help=f"comma list of built-in policies ({', '.join(PLANNER_NAMES)}; 'all', the default: every one)"
        " and your own planners as module:Class, imported from the current folder or the installed packages"
        " (e.g. examples.my_planner:MyPlanner from the repository root); a plug-in is not tuned and gets only"
        " its --policy-arg values (not --window or the costs)",
    )
    p.add_argument(
        "--policy-arg",
        action="append",
        default=[],
        metavar="MODULE:CLASS.KEY=JSON",
        help="a keyword argument of a module:Class planner's constructor, the value as JSON (strings in double"
        " quotes), e.g. examples.my_planner:MyPlanner.max_probes=3; repeatable",
    )
    p.add_argument(
        "--window",
        default=str(DEFAULT_WINDOW),
        help=f"success window W, or 'all' for {', '.join(f'{w:g}' for w in WINDOW_SWEEP)}",
    )
    p.add_argument(
        "--live", type=positive_int, default=None, metavar="N", help="grasp N objects live instead of a bank"
    )
    p.add_argument(
        "--tune",
        default="failure",
        help="tune threshold on val for the lowest 'failure' rate (fewest probes among ties, default) or 'cost'",
    )
    p.add_argument(
        "--orders",
        type=_orders_arg,
        default=ORDERS_ALL,
        help="replay each bank object in this many cyclic orders of its grasps, or 'all' (one per grasp,"
        " default): rates over the episodes, intervals over objects; 1 runs each object once",
    )
    p.add_argument(
        "--bootstrap", type=positive_int, default=BOOTSTRAP, help="bootstrap resamples (default: %(default)s)"
    )
    p.add_argument(
        "--c-abstain",
        type=finite_float,
        default=None,
        help="cost of handing an object over, in (0, c_fail] (default: decide.C_ABSTAIN; the report also sweeps"
        " decide.ABSTAIN_COST_SWEEP)",
    )
    p.add_argument(
        "--max-failure",
        type=_max_failure_arg,
        default=DEFAULT_MAX_FAILURE,
        metavar="P",
        help="tune the hand-over (each planner's success floor and shift bound) as the cheapest"
        " setting whose failure is at most P, in (0, 1), on every shifted component of a mixed validation"
        " world (all but its first, familiar bank; a plain --val-bank has none; default: %(default)s), or"
        " 'none' for the cheapest setting",
    )
    p.add_argument(
        "--mix",
        default=None,
        metavar="NAME=W,...",
        help="test on a mixed world: a seeded stream drawn from banks (names of the shipped banks, SPLIT for"
        " SPLIT_MODEL, or files) with weights summing to 1, e.g. iid=0.8,bigger=0.1,smaller=0.1",
    )
    p.add_argument("--val-mix", default=None, metavar="NAME=W,...", help="tune on a mixed world of validation banks")
    p.add_argument(
        "--mix-objects",
        type=positive_int,
        default=None,
        help="draws in a mixed world's stream (default: scenarios.closed_loop.MIX_OBJECTS)",
    )
    _common(p, out="results/closed_loop", seed_help="base seed of every episode, and of a mixed world's draw")
    _backend_option(
        p,
        "where the missing grasps of the banks built with --split/--live and the --live grasps are simulated"
        " (the first grasp of every object at once, then each built-in policy's re-grasps in rounds of every"
        " object): local threads (default), or Ray tasks",
    )
    p.set_defaults(func=_cmd_closed_loop)


def _add_paper_parser(sub: argparse._SubParsersAction) -> None:
    """The ``paper`` subcommand."""
    p = sub.add_parser("paper", help="the paper's evaluation on every test split, as a Markdown report with figures")
    p.add_argument("--report", type=Path, default=None, help="the Markdown file (default: OUT/report.md)")
    p.add_argument(
        "--models", type=model_arg, nargs="+", default=None, help="checkpoint folders (default: shipped standard, full)"
    )
    p.add_argument("--splits", default=None, help="comma list of test splits (default: all)")
    p.add_argument("--quick", action="store_true", help="a few episodes per split: the whole pipeline in minutes")
    p.add_argument("--baseline-sweep", action="store_true", help="train the eq. 13 baselines first (Figure 8)")
    p.add_argument(
        "--sweep-dir", type=Path, default=Path("results/baseline_sweep"), help="baseline runs (default: %(default)s)"
    )
    p.add_argument(
        "--sweep-budget",
        type=positive_float,
        default=10.0,
        metavar="MIN",
        help="minutes per sweep run (default: %(default)s)",
    )
    _common(p, out="results/paper")
    _backend_option(
        p,
        "where the --baseline-sweep runs: here (default), or its splits as Ray tasks and its training runs as"
        " Ray Tune trials of one CPU each,",
    )
    p.set_defaults(func=_cmd_paper)


def _add_familiarity_parser(sub: argparse._SubParsersAction) -> None:
    """The ``familiarity`` subcommand."""
    p = sub.add_parser(
        "familiarity", help="give a checkpoint its shift score and epistemic term (fitted on validation splits)"
    )
    p.add_argument(
        "--model", type=model_arg, required=True, help="checkpoint folder (familiarity.npz is written into it)"
    )
    p.add_argument(
        "--val",
        required=True,
        help="comma list of validation splits: the first familiar (also used with augmentation noise), the rest"
        " shifted (e.g. val,shift_val,shift_val_offset)",
    )
    p.add_argument("--features", default="sensors", help="sensors (q and q_dot, default), q or q_dot")
    p.add_argument(
        "--neighbours",
        type=positive_int,
        default=defaults.NEIGHBOURS,
        help="nearest reference episodes (default: %(default)s)",
    )
    p.add_argument(
        "--std-floor",
        type=positive_float,
        default=defaults.STD_FLOOR,
        help="floor on a feature's spread (default: %(default)s)",
    )
    p.add_argument(
        "--limit", type=positive_int, default=None, help="the first N episodes of each validation split (quick runs)"
    )
    p.add_argument(
        "--move-mean",
        action="store_true",
        help="let the epistemic term move the mean toward the prior (the moment-matched mixture) instead of keeping"
        " the network's estimate and widening its variance (default)",
    )
    p.add_argument(
        "--size-split",
        default=None,
        metavar="SPLIT",
        help="add a size reading to the shift score, fitted on this training or validation split of varied sizes"
        " (e.g. world; default: none)",
    )
    p.add_argument(
        "--size-limit", type=positive_int, default=None, help="the first N episodes of --size-split (default: all)"
    )
    p.add_argument(
        "--size-features", choices=("q", "sensors"), default="q", help="channels the size reading reads (default: q)"
    )
    p.add_argument(
        "--size-variance",
        type=positive_int,
        default=None,
        metavar="K",
        help="with --size-split: the variance of a flagged belief is the mean squared error of the K validation"
        " episodes nearest in (mean, read scale) instead of the prior's spread (percept.size_variance; K = 5 was"
        " chosen for standard; default: off)",
    )
    p.add_argument(
        "--size-variance-form",
        choices=list(SIZE_VARIANCE_FORMS),
        default=SIZE_VARIANCE_FORMS[0],
        help="how that variance enters: in place of the prior's spread in the epistemic mixture (mixture, default;"
        " standard), or as a floor under a flagged belief's network variance (floor; world)",
    )
    p.add_argument(
        "--reuse-reference",
        action="store_true",
        help="keep the nearest-neighbour references stored in the checkpoint's familiarity.npz (the training split"
        " is not read) and refit the size reading, the map and the threshold",
    )
    _common(p, out=None)
    p.set_defaults(func=_cmd_familiarity)


def _add_shift_parser(sub: argparse._SubParsersAction) -> None:
    """The ``shift`` subcommand."""
    p = sub.add_parser("shift", help="a model's honesty on a shifted split: metrics, shift-score AUROC, plots")
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder")
    p.add_argument("--split", required=True, choices=list(SPLITS), metavar="NAME", help=f"one of {', '.join(SPLITS)}")
    p.add_argument(
        "--limit", type=positive_int, default=None, help="the first N episodes of each split only (quick runs)"
    )
    p.add_argument(
        "--bootstrap", type=positive_int, default=BOOTSTRAP, help="bootstrap resamples (default: %(default)s)"
    )
    _common(p, out="results/shift")
    p.set_defaults(func=_cmd_shift)


def _add_profiles_parser(sub: argparse._SubParsersAction) -> None:
    """The ``profiles`` subcommand."""
    p = sub.add_parser("profiles", help="what each probe profile's signal carries: the reference's error per band of k")
    p.add_argument(
        "--profiles",
        default=",".join(PROFILES),
        help=f"comma-separated profiles (default: all, {','.join(PROFILES)}); Table 1's is always the baseline",
    )
    p.add_argument(
        "--train-limit",
        type=positive_int,
        default=None,
        help="fit on the first N episodes of the training grid only (pose-major: N = 450 is 3 poses per object)",
    )
    p.add_argument(
        "--models",
        default=None,
        metavar="PROFILE=DIR,...",
        help="trained estimators to read beside the reference, each on its own profile's grasps"
        " (e.g. table1=standard,stair=runs/stair)",
    )
    _common(p, out="results/profiles")
    p.set_defaults(func=_cmd_profiles)


def _add_active_parser(sub: argparse._SubParsersAction) -> None:
    """The ``active`` subcommand."""
    from scenarios.active import BOOTSTRAP as ACTIVE_BOOTSTRAP
    from scenarios.active import DEFAULT_TEST_BANKS, DEFAULT_VAL_BANKS

    p = sub.add_parser(
        "active", help="active probing in closed loop: the profile-choosing planner against single-profile policies"
    )
    p.add_argument(
        "--test",
        default=",".join(DEFAULT_TEST_BANKS),
        metavar="BANK,...",
        help="one bank per probe profile of the objects compared on: shipped bank names or files"
        " (default: %(default)s)",
    )
    p.add_argument(
        "--val",
        default=",".join(DEFAULT_VAL_BANKS),
        metavar="BANK,...",
        help="validation banks of the same profiles (several of one profile are taken together): reading"
        " calibration, error model, correlation matrix, opening, threshold tuning (default: %(default)s)",
    )
    p.add_argument(
        "--calibration",
        choices=("reading", "reading-shape", "scale", "widen", "none"),
        default="reading",
        help="calibrate every grasp's belief against its own reading, fitted on the validation banks"
        " (decide.ReadingCalibration: its variance set partly by the reading, then narrowed or widened;"
        " 'reading-shape': the same per profile and shape, decide.ShapeReadingCalibration;"
        " 'scale': the estimator's variance kept and scaled either way; 'widen': kept and only widened),"
        " or take it as read (default: %(default)s)",
    )
    p.add_argument(
        "--horizon",
        type=positive_int,
        default=None,
        help="the most grasps of one profile active's plans look ahead: 1 is the one-step preposterior"
        " (default: the banks' grasps per object, any plan the budget allows)",
    )
    p.add_argument(
        "--success-map",
        action="store_true",
        help="active and lookahead@p act on the grip rule's success claim mapped per profile to the success"
        " rate it realised on the validation banks (decide.SuccessCalibration; off by default)",
    )
    p.add_argument(
        "--bootstrap",
        type=positive_int,
        default=ACTIVE_BOOTSTRAP,
        help="bootstrap resamples (default: %(default)s)",
    )
    p.add_argument(
        "--window",
        type=grip_window,
        default=DEFAULT_WINDOW,
        help="success window W of the grip, the crush-to-hold force ratio (default: %(default)s)",
    )
    p.add_argument("--out", type=Path, default=Path("results/active"), help="output folder (default: results/active)")
    p.set_defaults(func=_cmd_active)


def _add_demo_parser(sub: argparse._SubParsersAction) -> None:
    """The ``demo`` subcommand."""
    p = sub.add_parser("demo", help="the main job on the shipped default: simulate grasps, estimate, snapshot")
    p.add_argument(
        "--limit", type=positive_int, default=6, help="episodes of the iid split to simulate (default: %(default)s)"
    )
    p.add_argument("--model", type=model_arg, default=DEFAULT_MODEL, help="checkpoint folder")
    _common(p, out="results/demo")
    p.set_defaults(func=_cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="grasp-belief", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error instead of one line")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_generate_parser(sub)
    _add_render_parser(sub)
    _add_train_parser(sub)
    _add_evaluate_parser(sub)
    _add_calibrate_parser(sub)
    _add_ensemble_parser(sub)
    _add_estimate_parser(sub)
    _add_probe_bank_parser(sub)
    _add_closed_loop_parser(sub)
    _add_paper_parser(sub)
    _add_familiarity_parser(sub)
    _add_shift_parser(sub)
    _add_profiles_parser(sub)
    _add_active_parser(sub)
    _add_demo_parser(sub)
    for name, command in sub.choices.items():  # --debug after the command too; SUPPRESS keeps the global one's value
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        command.formatter_class = argparse.RawDescriptionHelpFormatter  # the example stays on its own line
        command.epilog = f"example:\n  {EXAMPLES[name]}"
    return add_ranges(parser)


EXAMPLES = {
    "generate": "grasp-belief generate --split iid --limit 30 --profile stair",
    "render": "grasp-belief render --out results/render",
    "train": "grasp-belief train --split standard --out runs/mine --time-budget 30",
    "evaluate": "grasp-belief evaluate --model world --split world_test",
    "calibrate": "grasp-belief calibrate --model runs/mine",
    "ensemble": "grasp-belief ensemble --members runs/m0 runs/m1 runs/m2 --out runs/ensemble",
    "estimate": "grasp-belief estimate --model world --input my_log.csv --out results/mine",
    "probe-bank": "grasp-belief probe-bank --split iid --probes 10 --model world --out banks/iid_world.npz",
    "closed-loop": "grasp-belief closed-loop --mix iid=0.8,bigger=0.1,smaller=0.1 --policies single-shot,expected-cost",
    "paper": "grasp-belief paper --out results/paper --report results/paper.md",
    "familiarity": "grasp-belief familiarity --model runs/mine --val val,shift_val,shift_val_offset",
    "shift": "grasp-belief shift --model world --split world_beyond",
    "profiles": "grasp-belief profiles --train-limit 450 --out results/profiles",
    "active": "grasp-belief active --test iid_standard,iid_stair --val val_log_standard,val_log_stair --out results/a",
    "demo": "grasp-belief demo --limit 6",
}
"""One example command line per subcommand, shown at the end of its ``--help`` (tests parse each)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``grasp-belief`` console script."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv  # reports name the command that produced them
    try:
        _check_out(args)
        return args.func(args)
    except (ValueError, OSError, UnstableEpisodeError) as err:
        # Damaged files (DataFileError, CheckpointError, BankError are ValueErrors), missing
        # ones and bad values: one line, exit 2, like argparse's own errors; --debug shows where.
        if args.debug:
            raise
        print(f"grasp-belief {args.command}: error: {err}", file=sys.stderr)
        return 2


def _check_out(args: argparse.Namespace) -> None:
    """Refuse an ``--out`` of the wrong kind before any work: a file where a folder is written, or the reverse."""
    out = getattr(args, "out", None)
    if not isinstance(out, Path) or not out.exists():
        return
    if args.command == "probe-bank":  # its --out is the bank file
        if out.is_dir():
            raise ValueError(f"--out {out} is a folder; expected the bank file to write (.npz or .json)")
    elif not out.is_dir():
        raise ValueError(f"--out {out} is an existing file; expected a folder (created if missing)")


if __name__ == "__main__":
    sys.exit(main())
