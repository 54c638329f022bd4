"""A screen of 1.3 s probes for the soft end beside ``quickstair`` (2026-12-22-active-soft-classes.md).

Usage: python docs/experiments/soft_probe_screen.py OUT_JSON [POSES] [all | down]

Not a registered profile and not a test split: grasps of the three shapes (normal size) at
k in {1, 3, 5, 9, 17, 33, 65, 129, 197}, POSES random poses each (default 10), every candidate
on the same grasps; the kernel-ridge reference (``percept/reference.py``, tuned on a held-out
30 %) fitted with one pose left out at a time and read on it. Mean relative error |k_hat - k|
/ k per band, and each candidate minus ``quickstair`` on the same grasps (95 % bootstrap over
grasps). ``all``: also the wider and the three-level candidates; ``down``: instead of them all,
``quickstair``'s two levels in the other order (1.2 A from 0.4 s, eased to 0.7 A from 0.85 s),
and the same from deeper (1.6 A, eased to 0.9 A).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from percept.reference import ReferenceEstimator
from sim.episode import EpisodeSpec, run_episodes
from sim.profiles import _CLOSING, _PRETOUCH, QUICKSTAIR, TIMESTEP, CommandProfile, Phase, _scaled
from sim.splits import pose_rng, sample_pose

KS = (1, 3, 5, 9, 17, 33, 65, 129, 197)
SHAPES = ("cylinder", "box", "sphere")
BANDS = ((0.0, 5.0), (5.0, 20.0), (20.0, 60.0), (60.0, np.inf))
END = 1.3  # s: quickstair's duration


def held_levels(name: str, levels: list[tuple[float, float]]) -> CommandProfile:
    """Rest, Table 1's pre-touch, then each (start s, level x A_j) held until the next, to END."""
    phases = [Phase(0.0, 0.2, "hold", {}), Phase(0.2, 0.4, "hold", _PRETOUCH)]
    for i, (t0, a) in enumerate(levels):
        t1 = levels[i + 1][0] if i + 1 < len(levels) else END
        phases.append(Phase(t0, t1, "hold", _scaled(_CLOSING, a)))
    return CommandProfile(name=name, phases=tuple(phases), steps=round(END / TIMESTEP), sense=(0.4, END), summary=name)


def main(out: str, poses: str = "10", which: str = "") -> dict:
    """Screen the candidates; print and write the errors per band."""
    n_poses = int(poses)
    cands = {"quickstair": QUICKSTAIR, "deep 0.9/1.6": held_levels("deep", [(0.4, 0.9), (0.85, 1.6)])}
    if which == "all":
        cands["wide 0.6/1.6"] = held_levels("wide", [(0.4, 0.6), (0.85, 1.6)])
        cands["three 0.7/1.1/1.5"] = held_levels("three", [(0.4, 0.7), (0.7, 1.1), (1.0, 1.5)])
    if which == "down":  # pressed in, then eased off: quickstair's two levels in the other order, and deeper
        cands = {
            "quickstair": QUICKSTAIR,
            "down 1.2/0.7": held_levels("down", [(0.4, 1.2), (0.85, 0.7)]),
            "down 1.6/0.9": held_levels("down_deep", [(0.4, 1.6), (0.85, 0.9)]),
        }
    specs = []
    for p in range(n_poses):
        for i, k in enumerate(KS):
            for j, shape in enumerate(SHAPES):
                seed = 1000 + 97 * p + 7 * i + j  # distinct per grasp: 7 i + j < 97
                specs.append(
                    EpisodeSpec(shape=shape, scale=1.0, stiffness=float(k), pose=sample_pose(pose_rng(seed)), seed=seed)
                )
    k = np.array([s.stiffness for s in specs])
    shape = np.array([SHAPES.index(s.shape) for s in specs])
    pose = np.repeat(np.arange(n_poses), len(KS) * len(SHAPES))
    errors = {}
    for name, profile in cands.items():
        obs = np.stack([r.obs for r in run_episodes(specs, profile, workers=2)])
        err = np.zeros(len(specs))
        for p in range(n_poses):
            held = pose == p
            est = ReferenceEstimator.tuned(obs[~held], k[~held], shape[~held], window=profile.sense)
            err[held] = np.abs(est.predict(obs[held])[0] - k[held]) / k[held]
        errors[name] = err
        print(name, [round(float(err[(k > lo) & (k <= hi)].mean()), 3) for lo, hi in BANDS], flush=True)
    rng = np.random.default_rng(0)
    result: dict = {"poses": n_poses, "bands": [list(b) for b in BANDS], "candidates": {}}
    for name, err in errors.items():
        rows = []
        for lo, hi in BANDS:
            m = (k > lo) & (k <= hi)
            d = (err - errors["quickstair"])[m]
            boots = [d[rng.integers(0, len(d), len(d))].mean() for _ in range(2000)]
            rows.append(
                {
                    "error": float(err[m].mean()),
                    "minus_quickstair": float(d.mean()),
                    "interval": [float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))],
                }
            )
        result["candidates"][name] = rows
        if name != "quickstair":
            print(
                name,
                "minus quickstair:",
                [f"{r['minus_quickstair']:+.3f} [{r['interval'][0]:+.3f}, {r['interval'][1]:+.3f}]" for r in rows],
            )
    Path(out).write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
