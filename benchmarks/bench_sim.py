"""Simulation throughput, measured side by side in one run.

Episodes per second of
  1. a plain per-step Python loop (mj_step, recording the 33 observation values), 1 thread;
  2. raw ``mujoco.rollout`` over a list of per-episode models, on all cores;
  3. the project's generator end to end (``sim.dataset.generate``: pose and stiffness
     per episode, warning checks, observation assembly, writing the file),
  4. the same generator on the Ray backend (``--backend ray``): a local Ray of ``--workers``
     CPUs started before the clock, timed once with fresh worker processes and once warm,
all on the same first N episodes of a split (every shape), and the ratios. For the scaling
estimate (docs/scale_out.md) it also prints the bytes per episode and the round trip of an
empty Ray task.

    python benchmarks/bench_sim.py [--split iid] [--episodes 12] [--workers 2] [--no-baselines] [--no-ray]

Ray starts its worker processes at niceness 15 (its default); on a machine busy with other
work that alone slows them against local threads at niceness 0: ``RAY_worker_niceness=0``
in the environment starts them level, for a fair comparison.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import mujoco
import mujoco.rollout
import numpy as np

from sim.constants import EPISODE_STEPS, SENSED_SLICE
from sim.dataset import generate
from sim.episode import SOLVER, initial_state, observations
from sim.profiles import TABLE1
from sim.scene import build_scene, episode_model
from sim.splits import get_split, split_episodes


def _models(specs):
    out = []
    for s in specs:
        scene = build_scene(s.shape, s.scale)
        m = episode_model(scene, s.stiffness, s.pose)
        m.opt.solver = SOLVER
        out.append((scene, m))
    return out


def python_loop(specs) -> float:
    q_cmd = TABLE1.commands()
    t0 = time.perf_counter()
    for scene, model in _models(specs):
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, initial_state(scene, model), mujoco.mjtState.mjSTATE_FULLPHYSICS)
        ctrl = scene.control(q_cmd)
        sensed = np.empty((EPISODE_STEPS, SENSED_SLICE.stop))
        for t in range(EPISODE_STEPS):
            data.ctrl[:] = ctrl[t]
            mujoco.mj_step(model, data)
            sensed[t] = data.sensordata  # after the step; the delay shift is immaterial here
        observations(sensed, q_cmd)
    return time.perf_counter() - t0


def raw_rollout(specs, workers: int) -> float:
    q_cmd = TABLE1.commands()
    t0 = time.perf_counter()
    # Rollout needs one size signature per call: batch the episodes by scene.
    groups: dict[tuple, list] = {}
    for scene, model in _models(specs):
        groups.setdefault((scene.shape, scene.scale), []).append((scene, model))
    for items in groups.values():
        scene = items[0][0]
        models = [m for _, m in items]
        init = np.stack([initial_state(scene, m) for m in models])
        datas = [mujoco.MjData(models[0]) for _ in range(workers)]
        mujoco.rollout.rollout(models, datas, init, scene.control(q_cmd)[None], nstep=EPISODE_STEPS)
    return time.perf_counter() - t0


def generator(split: str, n: int, workers: int, backend=None) -> tuple[float, int]:
    """Seconds to generate the first n episodes into a fresh folder, and the file's bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = generate(split, data_dir=tmp, limit=n, workers=workers, progress=False, backend=backend)
        return time.perf_counter() - t0, os.path.getsize(path)


def local_and_ray(split: str, n: int, workers: int, repeats: int) -> dict:
    """Local and Ray generator runs, alternated ``repeats`` times (a busy machine drifts), and Ray's overheads.

    A local Ray of ``workers`` CPUs is started before the clock; its first run starts the
    worker processes (``cold``), the later ones find them (``ray``).
    """
    import ray

    from sim.backends import RayBackend

    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level="WARNING")
    out = {"init": time.perf_counter() - t0, "local": [], "ray": []}
    try:
        backend = RayBackend()
        out["cold"], _ = generator(split, n, workers, backend)  # worker processes start and import sim
        for _ in range(repeats):
            out["local"].append(generator(split, n, workers)[0])
            out["ray"].append(generator(split, n, workers, backend)[0])
        noop = ray.remote(num_cpus=1)(lambda: None)
        ray.get([noop.remote() for _ in range(20)])
        t0 = time.perf_counter()
        ray.get([noop.remote() for _ in range(200)])
        out["task"] = (time.perf_counter() - t0) / 200 * workers  # per task and CPU: tasks overlap on the CPUs
    finally:
        ray.shutdown()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--split", default="iid")
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    p.add_argument("--repeats", type=int, default=1, help="local/Ray pairs, alternated (medians reported)")
    p.add_argument("--no-baselines", action="store_true", help="skip the Python loop and raw rollout")
    p.add_argument("--no-ray", action="store_true", help="skip the Ray backend")
    args = p.parse_args()
    specs = split_episodes(get_split(args.split), args.episodes)
    for s in {(s.shape, s.scale) for s in specs}:
        build_scene(*s)  # compile outside the timings

    n = len(specs)
    local = f"generator end to end, {args.workers} workers"
    rates = {}
    if not args.no_baselines:
        t_loop = python_loop(specs)
        t_raw = raw_rollout(specs, args.workers)
        rates["python loop, 1 thread"] = n / t_loop
        rates[f"raw rollout, {args.workers} threads"] = n / t_raw
    t_gen, size = generator(args.split, n, args.workers)
    if not args.no_ray:
        r = local_and_ray(args.split, n, args.workers, args.repeats)
        t_gen = float(np.median([t_gen, *r["local"]]))
        rates[local] = n / t_gen  # listed before Ray's
        rates[f"generator on Ray, {args.workers} CPUs, cold workers"] = n / r["cold"]
        rates[f"generator on Ray, {args.workers} CPUs"] = n / float(np.median(r["ray"]))
    else:
        rates[local] = n / t_gen
    print(f"{n} episodes of {args.split!r} ({EPISODE_STEPS} steps each), MuJoCo {mujoco.__version__}")
    for name, rate in rates.items():
        print(f"  {name:<50s} {rate:6.3f} episodes/s")
    if not args.no_baselines:
        print(f"  generator / raw rollout   {t_raw / t_gen:6.3f}  (goal >= 0.90)")
        print(f"  raw rollout / python loop {t_loop / t_raw:6.3f}")
    if not args.no_ray:
        pairs = [a / b for a, b in zip(r["local"], r["ray"], strict=True)]
        print(
            f"  Ray / local               {float(np.median(pairs)):6.3f}  (goal >= 0.90; median of {len(pairs)}"
            f" alternated pairs: {', '.join(f'{x:.3f}' for x in pairs)})"
        )
        print(f"  Ray / local, cold workers {t_gen / r['cold']:6.3f}")
        print(f"  Ray start (local, {args.workers} CPUs) {r['init']:.1f} s, not in the rates")
        print(f"  empty Ray task round trip {r['task'] * 1e3:.2f} ms per task and CPU")
    print(f"  per episode: {args.workers / rates[local]:.3f} s per core (local), {size / n / 1e3:.0f} kB in the file")
    standard = get_split("standard").n_episodes
    print(
        f"  => standard split ({standard} episodes, mixed shapes) at the generator's rate: "
        f"{standard / rates[local] / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
