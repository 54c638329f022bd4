"""Give a checkpoint its familiarity: shift scores from its training split, the map on validation.

:func:`fit_familiarity` is what ``grasp-belief familiarity`` runs:

1. references and the typical distance from the checkpoint's own training split (the
   episodes it trained on, and the ones it held out: both already chosen by training);
2. (after 3) the epistemic map fitted on validation splits the caller names (never a test split:
   refused), on the final-chunk beliefs of the network. The first validation split is the
   familiar one; it is also used a second time with white sensor noise at levels drawn as
   the model's training augmentation draws them, so that noise the model was trained to
   ignore does not read as unfamiliar;
3. a flag threshold: the 98th percentile of the familiar validation episodes' final shift
   scores (clean and noisy together), the score above which a belief counts as unfamiliar
   and the epistemic term begins (``s_min``; below it the network's belief is kept as it is).

The result is written to ``familiarity.npz`` in the checkpoint folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from percept.checkpoint import load_checkpoint, training_profile
from percept.evaluation import predict
from percept.familiarity import Familiarity, FamiliarityConfig, Prior, auroc
from percept.metrics import LATE_S
from percept.train import AUG_LOG10_SIGMA, episode_split_seed, split_episodes

FLAG_PERCENTILE = 98.0  # of familiar validation scores: the flag threshold (about 2 % false alarms there)
NOISE_SEED = 29


def augmentation_noise(obs: np.ndarray, log10_sigma: tuple[float, float], seed: int = NOISE_SEED) -> np.ndarray:
    """A copy of (N, T, 33) episodes with white noise on q and q_dot, one sigma per episode.

    log10 sigma is uniform on the range, as the training augmentation draws it per episode.
    """
    rng = np.random.default_rng([seed, len(obs)])
    sigma = 10.0 ** rng.uniform(*log10_sigma, (len(obs), 1, 1))
    out = np.asarray(obs, dtype=np.float64).copy()
    out[..., :22] += sigma * rng.standard_normal(out[..., :22].shape)
    return out.astype(np.float32)


def fit_familiarity(
    model_dir: Path,
    val_splits: Sequence[str],
    *,
    config: FamiliarityConfig | None = None,
    data_dir: Path | None = None,
    workers: int | None = None,
    limit: int | None = None,
    keep_mean: bool = True,
    save: bool = True,
) -> tuple[Familiarity, dict]:
    """Fit a checkpoint's familiarity and epistemic map (module docstring); return it and a report.

    ``limit`` takes the first episodes of each validation split only (quick runs);
    ``keep_mean`` chooses the form of the epistemic belief (:class:`EpistemicMap`).
    """
    from sim.dataset import load_split
    from sim.splits import get_split

    config = config or FamiliarityConfig()
    if not val_splits:
        raise ValueError("name at least one validation split (the first is the familiar one)")
    for name in val_splits:
        role = get_split(name).role
        if role != "val":
            raise ValueError(f"split {name!r} is a {role} split; the epistemic map is fitted on validation splits only")
    model_dir = Path(model_dir)
    model, meta = load_checkpoint(model_dir)
    cfg = model.config
    if not cfg.variance_head:
        raise ValueError(f"{model_dir}: a model without a variance head has no belief to widen")
    data, train = meta.get("data"), meta.get("train")
    if not data or not train:
        raise ValueError(
            f"{model_dir}: config.json records no training split ('data', 'train'); cannot find references"
        )
    members = meta.get("members") or []
    seeds = {episode_split_seed(m["train"]) for m in members if "train" in m}
    if len(seeds) > 1:
        raise ValueError(
            f"{model_dir}: ensemble members hold out different episodes (split seeds {sorted(seeds)}); the typical"
            " distance needs episodes no member trained on"
        )
    train_limit = None if data.get("complete", True) else data["episodes"]
    profile = training_profile(meta)  # every split below is read as the model's probe profile makes it
    tr = load_split(data["split"], data_dir, train_limit, generate_missing=True, workers=workers, profile=profile)
    train_idx, held_idx = split_episodes(len(tr), train["val_fraction"], episode_split_seed(train))
    fam = Familiarity.fit(
        tr.obs[train_idx], tr.obs[held_idx], chunk=cfg.chunk, zero_rest=cfg.zero_rest, prior=Prior.from_meta(meta),
        config=config,
    )  # fmt: skip
    aug = tuple(train.get("aug_log10_sigma", AUG_LOG10_SIGMA)) if train.get("augment", True) else (-9.0, -9.0)

    parts = []  # (name, obs, k, shape)
    for i, name in enumerate(val_splits):
        ds = load_split(name, data_dir, limit, generate_missing=True, workers=workers, profile=profile)
        parts.append((name, ds.obs, ds.stiffness, ds.shape.astype(int)))
        if i == 0:
            parts.append((f"{name}+noise", augmentation_noise(ds.obs, aug), ds.stiffness, ds.shape.astype(int)))
    mus, vars_, probs, ks, shapes, shifts, owner, whole = [], [], [], [], [], [], [], {}
    for name, obs, k, shape in parts:
        mu, var, p, times = predict(model, obs)
        s = fam.scores(obs)
        lam = s.shape[1]
        whole[name] = (mu[:, :lam], var[:, :lam], p[:, :lam], s, times[:lam])
        mus.append(mu[:, lam - 1])
        vars_.append(var[:, lam - 1])
        probs.append(p[:, lam - 1])
        shifts.append(s[:, -1])
        ks.append(k)
        shapes.append(shape)
        owner += [name] * len(k)
    cat = np.concatenate
    familiar = cat(shifts[:2])
    threshold = float(np.percentile(familiar, FLAG_PERCENTILE))
    fam = fam.fit_epistemic(
        cat(mus), cat(vars_), cat(probs), cat(ks), cat(shapes), cat(shifts), keep_mean, s_min=threshold
    )
    owner = np.array(owner)
    report = {
        "model": str(model_dir),
        "config": config.__dict__,
        "validation": list(val_splits),
        "augmentation_log10_sigma": list(aug),
        "flag_threshold": threshold,
        "epistemic": fam.epistemic.__dict__,
        "epistemic_fit": fam.fitted["epistemic_fit"],
        "by_part": {},
    }
    for name, *_ in parts:
        m = owner == name
        mu2, var2, p2 = fam.apply(cat(mus)[m], cat(vars_)[m], cat(probs)[m], cat(shifts)[m])
        k, shape, s = cat(ks)[m], cat(shapes)[m], cat(shifts)[m]
        z2 = (k - mu2) ** 2 / var2
        wm, wv, wp, ws, times = whole[name]
        late = times > LATE_S
        lm, lv, _ = fam.apply(wm[:, late], wv[:, late], wp[:, late], ws[:, late])
        sig, err = np.sqrt(lv).ravel(), np.abs(k[:, None] - lm).ravel()
        report["by_part"][name] = {
            "r_late": float(np.corrcoef(sig, err)[0, 1]) if sig.std() > 0 and err.std() > 0 else None,
            "episodes": int(m.sum()),
            "median_shift": float(np.median(s)),
            "flagged": float((s > threshold).mean()),
            "auroc_vs_familiar": None if name in (parts[0][0], parts[1][0]) else auroc(familiar, s),
            "mae": float(np.abs(k - mu2).mean()),
            "mean_z2": float(z2.mean()),
            "coverage_90": float((z2 <= 1.6448536269514722**2).mean()),
            "shape_accuracy": float((p2.argmax(-1) == shape).mean()),
        }
    fam = fam.with_epistemic(fam.epistemic, {"flag_threshold": threshold, "validation": list(val_splits)})
    if save:
        fam.save(model_dir)
    return fam, report
