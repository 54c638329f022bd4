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
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

from sim.dataset import default_data_dir, generate, read_dataset  # noqa: E402
from sim.episode import UnstableEpisodeError  # noqa: E402
from sim.objects import OBJECT_MODELS  # noqa: E402
from sim.splits import DEFAULT_SEED, SPLITS, get_split  # noqa: E402


def _common(p: argparse.ArgumentParser, *, out: str | None, data_dir: bool = True) -> None:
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
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed of every episode (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, help="simulation threads (default: all cores)")


def _cmd_generate(args: argparse.Namespace) -> int:
    if args.out is not None and args.data_dir is not None:
        raise ValueError("give either --out or --data-dir, not both")
    split = get_split(args.split)
    if args.limit is not None and not 0 < args.limit <= split.n_episodes:
        raise ValueError(f"--limit {args.limit} must be in 1..{split.n_episodes} for split {split.name!r}")
    folder = args.out or args.data_dir or default_data_dir()
    path = generate(
        split.name,
        data_dir=folder,
        limit=args.limit,
        base_seed=args.seed,
        workers=args.workers,
        object_model=args.object_model,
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
    from sim.render import write_snapshots

    folder = args.data_dir or default_data_dir()
    path = generate("iid", data_dir=folder, limit=args.limit, base_seed=args.seed, workers=args.workers)
    print(read_dataset(path).summary())
    print(f"data set: {path}")
    for p in write_snapshots(args.out)[:1]:
        print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="grasp-belief", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("generate", help="simulate a split into a data-set file")
    p.add_argument("--split", required=True, choices=list(SPLITS), metavar="NAME", help=f"one of {', '.join(SPLITS)}")
    p.add_argument("--limit", type=int, default=None, help="only the first N episodes of the split")
    p.add_argument("--object-model", default="shell", choices=sorted(OBJECT_MODELS), help="soft-object model")
    _common(p, out="")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("render", help="PNG snapshots of the three shapes and example trajectories")
    _common(p, out="results/render", data_dir=False)
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("demo", help="the main job on the shipped default (for now: a small data set and a snapshot)")
    p.add_argument("--limit", type=int, default=6, help="episodes of the iid split to simulate (default: %(default)s)")
    _common(p, out="results/demo")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``grasp-belief`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, UnstableEpisodeError) as err:
        print(f"grasp-belief {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
