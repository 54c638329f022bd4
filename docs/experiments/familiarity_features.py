"""Which features carry the shift score: measured on validation episodes only.

Usage: python docs/experiments/familiarity_features.py MODEL_DIR FAMILIAR_VAL [OUT_JSON]

For a checkpoint, fits a Familiarity for each feature set and floor on its own training
split (references: the episodes it trained on; typical distance: the episodes it held out)
and reports, on validation splits only, the AUROC of the final-chunk score between

- familiar: FAMILIAR_VAL (``val`` for a model of normal-size objects, ``world_val`` for the
  world model), noise-free and with white sensor noise at levels drawn as the model's
  training augmentation draws them (in its training distribution by augmentation);
- shifted by size: ``shift_val`` objects whose scale lies outside the model's training
  scales by at least 4 % (the scales it never saw);
- shifted by offset: ``shift_val_offset`` (1.5x the offset_noise level), for a model without
  rest zeroing.

plus the share of noisy familiar episodes above the 98th percentile of the clean familiar
ones (false alarms of noise), and the same AUROCs for the LSTM's hidden state as features
(kNN at the final chunk, units standardised on the references). No test split is read.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from percept.checkpoint import load_checkpoint
from percept.chunking import chunk
from percept.familiarity import FEATURES, Familiarity, FamiliarityConfig, Prior, auroc
from percept.model import zero_rest_chunks
from percept.train import episode_split_seed, split_episodes
from sim.dataset import load_split

FLOORS = (2e-3, 5e-3, 1e-2, 2e-2)
MARGIN = 0.04


def noisy(obs: np.ndarray, log10_sigma: tuple[float, float], seed: int) -> np.ndarray:
    """White noise on q and q_dot, one sigma per episode, log-uniform like the augmentation."""
    rng = np.random.default_rng(seed)
    sigma = 10.0 ** rng.uniform(*log10_sigma, (len(obs), 1, 1))
    out = obs.astype(np.float64).copy()
    out[..., :22] += sigma * rng.standard_normal(out[..., :22].shape)
    return out.astype(np.float32)


@torch.no_grad()
def hidden_final(model, obs: np.ndarray) -> np.ndarray:
    """The first member's LSTM output at the final chunk (N, H)."""
    member = model.members[0] if hasattr(model, "members") else model
    out = []
    for a in range(0, len(obs), 64):
        x = torch.from_numpy(chunk(np.asarray(obs[a : a + 64], np.float32), member.config.chunk))
        x = zero_rest_chunks(x, member.config)
        h, _ = member.lstm(member.pooled(member.normalise(x)))
        out.append(h[:, -1].numpy().astype(np.float64))
    return np.concatenate(out)


def knn_score(ref: np.ndarray, held: np.ndarray, query: np.ndarray, n: int = 5) -> np.ndarray:
    """Mean distance to the n nearest references, over its median on held-out episodes."""
    mean, std = ref.mean(0), ref.std(0) + 1e-6

    def d(q):
        z = (q - mean) / std
        zr = (ref - mean) / std
        d2 = (z**2).sum(1)[:, None] + (zr**2).sum(1)[None] - 2 * z @ zr.T
        return np.sqrt(np.partition(np.maximum(d2, 0), n - 1, axis=1)[:, :n].mean(1))

    return d(query) / np.median(d(held))


def main(model_dir: str, familiar_val: str, out: str | None = None) -> dict:
    """Every feature set and floor, then the hidden state; print and return the figures."""
    model, meta = load_checkpoint(Path(model_dir))
    cfg = model.config
    zero_rest = cfg.zero_rest
    train_meta = meta["train"]
    data = meta["data"]
    tr = load_split(data["split"], limit=None if data.get("complete", True) else data["episodes"])
    tr_idx, ho_idx = split_episodes(len(tr), train_meta["val_fraction"], episode_split_seed(train_meta))
    aug = tuple(train_meta.get("aug_log10_sigma", (-4.0, -1.0)))
    prior = Prior.from_meta(meta)
    trained_scales = np.unique(tr.scale)
    lo, hi = trained_scales.min(), trained_scales.max()

    fam_val = load_split(familiar_val)
    clean = fam_val.obs
    noisy_val = noisy(clean, aug, seed=1)
    sv, svo = load_split("shift_val"), load_split("shift_val_offset")
    outside = (sv.scale < lo * (1 - MARGIN)) | (sv.scale > hi * (1 + MARGIN))
    sets = {
        "familiar_clean": clean,
        "familiar_noisy": noisy_val,
        "size_shift": sv.obs[outside],
        "offset": svo.obs,
    }
    result = {
        "model": model_dir,
        "familiar_val": familiar_val,
        "trained_scales": [float(lo), float(hi)],
        "size_shift_episodes": int(outside.sum()),
        "augmentation_log10_sigma": list(aug),
        "zero_rest": zero_rest,
        "input_features": [],
    }
    for features in FEATURES:
        for floor in FLOORS:
            fam = Familiarity.fit(
                tr.obs[tr_idx],
                tr.obs[ho_idx],
                chunk=cfg.chunk,
                zero_rest=zero_rest,
                prior=prior,
                config=FamiliarityConfig(features=features, std_floor=floor),
            )
            s = {name: fam.scores(obs)[:, -1] for name, obs in sets.items()}
            familiar = np.concatenate([s["familiar_clean"], s["familiar_noisy"]])
            thr = np.percentile(s["familiar_clean"], 98)
            row = {
                "features": features,
                "std_floor": floor,
                "auroc_size": auroc(familiar, s["size_shift"]),
                "auroc_offset": auroc(familiar, s["offset"]),
                "noisy_above_clean_p98": float((s["familiar_noisy"] > thr).mean()),
                "median": {name: float(np.median(v)) for name, v in s.items()},
            }
            result["input_features"].append(row)
            print(json.dumps(row))
    h_ref = hidden_final(model, tr.obs[tr_idx])
    h_held = hidden_final(model, tr.obs[ho_idx])
    hs = {name: knn_score(h_ref, h_held, hidden_final(model, obs)) for name, obs in sets.items()}
    familiar = np.concatenate([hs["familiar_clean"], hs["familiar_noisy"]])
    result["hidden_state"] = {
        "auroc_size": auroc(familiar, hs["size_shift"]),
        "auroc_offset": auroc(familiar, hs["offset"]),
        "noisy_above_clean_p98": float((hs["familiar_noisy"] > np.percentile(hs["familiar_clean"], 98)).mean()),
    }
    print("hidden", json.dumps(result["hidden_state"]))
    if out:
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main(*sys.argv[1:])
