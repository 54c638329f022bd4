"""Rule 5 of the 2026-12-15 log: which epistemic term, measured side by side on validation only.

Usage: python docs/experiments/epistemic_choice.py FAMILIAR_VAL NAME=MODEL_DIR[:plain] ... [--out JSON]

For each entry, the final-chunk Gaussian NLL, mean z^2, 90 % coverage, MAE and r (Table 3's,
after 0.75 s) on the pooled validation episodes (FAMILIAR_VAL, the same with augmentation
noise, ``shift_val``, ``shift_val_offset``) and per part. ``:plain`` evaluates the checkpoint
without its familiarity (an ensemble's own member spread is then its only epistemic term).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from percept.checkpoint import load_checkpoint
from percept.defaults import AUG_LOG10_SIGMA
from percept.epistemic import augmentation_noise
from percept.evaluation import predict_with_familiarity
from percept.familiarity import Familiarity
from percept.metrics import Predictions, point_metrics
from sim.dataset import load_split

KEYS = ("nll", "mean_z2", "coverage_90", "mae", "r", "shape_accuracy", "shape_nll")


def main() -> None:
    """Evaluate every entry on every validation part and the pool; print and optionally write."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("familiar")
    p.add_argument("entries", nargs="+")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    fam_ds = load_split(args.familiar)
    sv, svo = load_split("shift_val"), load_split("shift_val_offset")
    result = {}
    for entry in args.entries:
        name, _, spec = entry.partition("=")
        folder, _, mode = spec.partition(":")
        model, meta = load_checkpoint(Path(folder))
        fam = None if mode == "plain" else Familiarity.load(folder)
        aug = tuple(meta.get("train", {}).get("aug_log10_sigma", AUG_LOG10_SIGMA))
        parts = {
            args.familiar: (fam_ds.obs, fam_ds),
            f"{args.familiar}+noise": (augmentation_noise(fam_ds.obs, aug), fam_ds),
            "shift_val": (sv.obs, sv),
            "shift_val_offset": (svo.obs, svo),
        }
        preds = {}
        for part, (obs, ds) in parts.items():
            mu, var, probs, times, _ = predict_with_familiarity(model, obs, fam)
            preds[part] = Predictions(mu, var, probs, ds.stiffness, ds.shape.astype(int), times)
        pooled = Predictions(
            *(np.concatenate([getattr(q, f) for q in preds.values()]) for f in ("mu", "var", "probs", "k", "shape")),
            next(iter(preds.values())).times,
        )
        rows = {part: point_metrics(q) for part, q in {**preds, "pooled": pooled}.items()}
        result[name] = {part: {k: r[k] for k in KEYS} for part, r in rows.items()}
        for part, r in result[name].items():
            print(f"{name:24s} {part:22s} " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()))
    if args.out:
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
