"""Simulation throughput, measured side by side in one run.

Episodes per second of
  1. a plain per-step Python loop (mj_step, recording the 33 observation values), 1 thread;
  2. raw ``mujoco.rollout`` over a list of per-episode models, on all cores;
  3. the project's generator end to end (``sim.dataset.generate``: pose and stiffness
     per episode, warning checks, observation assembly, writing the file),
all on the same first N episodes of a split (every shape), and the ratios.

    python benchmarks/bench_sim.py [--split iid] [--episodes 12] [--workers 2]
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
        scene = build_scene(s.shape, s.size)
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
        groups.setdefault((scene.shape, scene.size), []).append((scene, model))
    for items in groups.values():
        scene = items[0][0]
        models = [m for _, m in items]
        init = np.stack([initial_state(scene, m) for m in models])
        datas = [mujoco.MjData(models[0]) for _ in range(workers)]
        mujoco.rollout.rollout(models, datas, init, scene.control(q_cmd)[None], nstep=EPISODE_STEPS)
    return time.perf_counter() - t0


def generator(split: str, n: int, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate(split, data_dir=tmp, limit=n, workers=workers, progress=False)
        return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--split", default="iid")
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    args = p.parse_args()
    specs = split_episodes(get_split(args.split), args.episodes)
    for s in {(s.shape, s.size) for s in specs}:
        build_scene(*s)  # compile outside the timings

    n = len(specs)
    t_loop = python_loop(specs)
    t_raw = raw_rollout(specs, args.workers)
    t_gen = generator(args.split, n, args.workers)
    rates = {
        "python loop, 1 thread": n / t_loop,
        f"raw rollout, {args.workers} threads": n / t_raw,
        f"generator end to end, {args.workers} workers": n / t_gen,
    }
    print(f"{n} episodes of {args.split!r} ({EPISODE_STEPS} steps each), MuJoCo {mujoco.__version__}")
    for name, r in rates.items():
        print(f"  {name:<38s} {r:6.3f} episodes/s")
    print(f"  generator / raw rollout   {t_raw / t_gen:6.3f}  (goal >= 0.90)")
    print(f"  raw rollout / python loop {t_loop / t_raw:6.3f}")
    standard = get_split("standard").n_episodes
    print(
        f"  => standard split ({standard} episodes, mixed shapes) at the generator's rate: "
        f"{standard / rates[f'generator end to end, {args.workers} workers'] / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
