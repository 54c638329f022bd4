"""Rules 1 and 4 of 2026-12-17-size-reading.md, on validation and training data only.

Usage: python docs/experiments/size_reading_choice.py MODEL_DIR FAMILIAR_VAL SIZE_SPLIT SIZE_LIMIT [OUT_JSON]

1. Fits the size reading on SIZE_SPLIT's first SIZE_LIMIT episodes with q and with q and
   q_dot, and reports the held-out RMSE of the sharpest read-out at the final chunk; takes
   q and q_dot only if it is lower by more than 10 %.
2. Refits the model's familiarity (its stored nearest-neighbour references kept) without and
   with that size reading, on FAMILIAR_VAL, shift_val and shift_val_offset, and reports the
   AUROC of each final-chunk score between the familiar episodes (clean and with the
   augmentation's noise) and the ``shift_val`` episodes whose scale lies 4-14 % outside the
   model's training scales, beside the share of noisy familiar episodes above the clean
   familiar 98th percentile. No test split is read.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from percept.checkpoint import load_checkpoint
from percept.defaults import AUG_LOG10_SIGMA
from percept.epistemic import augmentation_noise, fit_familiarity
from percept.familiarity import Familiarity, auroc, chunk_features
from percept.size_reading import SizeReading, chunk_noise_cov
from sim.dataset import load_split
from sim.splits import episode_labels, get_split

BAND = (0.04, 0.14)  # relative distance outside the training scales where the nearest-neighbour score fails
SENSORS_GAIN = 0.10  # q and q_dot must beat q alone by this share of held-out RMSE


def main(model_dir: str, familiar_val: str, size_split: str, size_limit: str, out: str | None = None) -> dict:
    """Both rules; print and return the figures."""
    model_dir = Path(model_dir)
    model, meta = load_checkpoint(model_dir)
    stored = Familiarity.load(model_dir)
    labels = episode_labels(get_split(meta["data"]["split"]))
    lo = min(lab.scale for lab in labels)
    hi = max(lab.scale for lab in labels)
    ds = load_split(size_split, limit=int(size_limit))
    feats = chunk_features(ds.obs, stored.chunk, stored.zero_rest, "sensors")[:, : stored.n_chunks]
    objects = np.array([f"{k:.6g}@{c:.6g}" for k, c in zip(ds.stiffness, ds.scale, strict=True)])
    cov = chunk_noise_cov(stored.chunk, stored.n_chunks, stored.zero_rest)
    result = {"model": str(model_dir), "trained_scales": [lo, hi], "size_split": size_split, "episodes": len(ds)}
    rmse = {}
    for features in ("q", "sensors"):
        _, rep = SizeReading.fit(feats, ds.scale, objects, features=features, trained=(lo, hi), noise_cov=cov)
        rmse[features] = min(rep["final_heldout_rmse"])
        print(features, "held-out RMSE per ridge", np.round(rep["final_heldout_rmse"], 4).tolist())
    chosen = "sensors" if rmse["sensors"] < (1 - SENSORS_GAIN) * rmse["q"] else "q"
    result["rule1"] = {"heldout_rmse": rmse, "chosen": chosen}
    print("rule 1:", result["rule1"])

    val = load_split(familiar_val)
    train = meta["train"]
    aug = tuple(train.get("aug_log10_sigma", AUG_LOG10_SIGMA))
    noisy = augmentation_noise(val.obs, aug)
    sv = load_split("shift_val")
    rel = np.where(sv.scale < lo, (lo - sv.scale) / lo, np.where(sv.scale > hi, (sv.scale - hi) / hi, 0.0))
    band = (rel >= BAND[0]) & (rel <= BAND[1])
    result["band_episodes"] = int(band.sum())
    splits = [familiar_val, "shift_val", "shift_val_offset"]
    rows = {}
    for name, size in (("nearest-neighbour", None), ("with size reading", size_split)):
        fam, report = fit_familiarity(
            model_dir, splits, reuse_reference=True, size_split=size, size_limit=int(size_limit),
            size_features=chosen, save=False,
        )  # fmt: skip
        clean, noise, shifted = (fam.scores(o)[:, -1] for o in (val.obs, noisy, sv.obs))
        familiar = np.concatenate([clean, noise])
        rows[name] = {
            "auroc_band": auroc(familiar, shifted[band]),
            "auroc_band_smaller": auroc(familiar, shifted[band & (sv.scale < lo)]),
            "auroc_band_bigger": auroc(familiar, shifted[band & (sv.scale > hi)]),
            "auroc_all_shift_val_outside_4pct": auroc(familiar, shifted[rel >= BAND[0]]),
            "noisy_above_clean_p98": float((noise > np.percentile(clean, 98)).mean()),
            "flag_threshold": report["flag_threshold"],
            "by_part": report["by_part"],
            "size_unit": fam.size_unit if fam.size is not None else None,
        }
        print(name, json.dumps({k: v for k, v in rows[name].items() if k != "by_part"}))
        for part, r in report["by_part"].items():
            print(f"   {part:18s} flagged {r['flagged']:.3f} MAE {r['mae']:.1f} z2 {r['mean_z2']:.2f}"
                  f" cov {r['coverage_90']:.3f} r {r['r_late'] or float('nan'):.3f}")  # fmt: skip
    a, b = rows["nearest-neighbour"], rows["with size reading"]
    result["rows"] = rows
    result["rule4_adopt"] = bool(b["auroc_band"] > a["auroc_band"] and b["noisy_above_clean_p98"] <= 0.05)
    print("rule 4 adopt:", result["rule4_adopt"])
    if out:
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
