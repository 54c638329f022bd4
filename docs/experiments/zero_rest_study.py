"""Does causal zeroing at rest make a model immune to per-episode sensor offsets? Validation only.

Usage: python docs/experiments/zero_rest_study.py MODEL_A MODEL_B ... [--out JSON]

Each model is evaluated (final chunk, its own uncalibrated beliefs) on ``val`` as it is and
with one constant offset per episode and q / q_dot channel added, at the ``offset_noise``
level (N(0, 8e-4)) and at twice its standard deviation; seeded, the same offsets for every
model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from percept.checkpoint import load_checkpoint
from percept.evaluation import predict
from percept.metrics import Predictions, point_metrics
from sim.dataset import load_split
from sim.splits import OFFSET_VAR

LEVELS = {"clean": 0.0, "offset 1x": 1.0, "offset 2x": 2.0}


def with_offsets(obs: np.ndarray, std: float, seed: int = 41) -> np.ndarray:
    """A copy of (N, T, 33) episodes with one N(0, std^2) offset per episode and sensed channel."""
    out = np.asarray(obs, dtype=np.float64).copy()
    out[..., :22] += np.random.default_rng(seed).normal(0.0, std, (len(obs), 1, 22))
    return out.astype(np.float32)


def main() -> None:
    """Print and optionally write MAE, shape accuracy, mean z^2 and coverage per model and level."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    ds = load_split("val")
    result = {}
    for folder in args.models:
        model, meta = load_checkpoint(folder)
        rows = {}
        for name, factor in LEVELS.items():
            obs = ds.obs if factor == 0 else with_offsets(ds.obs, factor * np.sqrt(OFFSET_VAR))
            mu, var, probs, times = predict(model, obs)
            m = point_metrics(Predictions(mu, var, probs, ds.stiffness, ds.shape.astype(int), times))
            rows[name] = {k: m[k] for k in ("mae", "shape_accuracy", "mean_z2", "coverage_90")}
            print(
                f"{folder} zero_rest={model.config.zero_rest:3d} {name:10s} "
                + ", ".join(f"{k} {v:.3f}" for k, v in rows[name].items())
            )
        result[str(folder)] = {"zero_rest": model.config.zero_rest, "levels": rows}
    if args.out:
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
