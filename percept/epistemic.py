"""Give a checkpoint its familiarity: shift scores from its training split, the map on validation.

:func:`fit_familiarity` is what ``grasp-belief familiarity`` runs:

1. references and the typical distance from the checkpoint's own training split (the
   episodes it trained on, and the ones it held out: both already chosen by training);
2. (after 4) the epistemic map fitted on validation splits the caller names (never a test split:
   refused), on the final-chunk beliefs of the network. The first validation split is the
   familiar one; it is also used a second time with white sensor noise at levels drawn as
   the model's training augmentation draws them, so that noise the model was trained to
   ignore does not read as unfamiliar;
3. optionally (``size_split``) a size reading beside the nearest-neighbour score
   (:mod:`percept.size_reading`), fitted on a split whose objects vary in size (never a test
   split), and its unit ``u`` such that on the familiar validation episodes (clean and noisy)
   the 98th percentiles of ``s_knn`` and ``z / u`` coincide;
4. a flag threshold: the 98th percentile of the familiar validation episodes' final shift
   scores (clean and noisy together), the score above which a belief counts as unfamiliar
   and the epistemic term begins (``s_min``; below it the network's belief is kept as it is).

The result is written to ``familiarity.npz`` in the checkpoint folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.special import ndtri

from percept.checkpoint import load_checkpoint, training_profile
from percept.defaults import AUG_LOG10_SIGMA
from percept.evaluation import predict
from percept.familiarity import EpistemicMap, Familiarity, FamiliarityConfig, Prior, auroc, chunk_features
from percept.metrics import LATE_S
from percept.size_variance import FORMS, SizeVariance
from percept.train import episode_split_seed, split_episodes

FLAG_PERCENTILE = 98.0  # of familiar validation scores: the flag threshold (about 2 % false alarms there)
NOISE_SEED = 29
# The least size deviation (standard units) that counts like the familiar 98th percentile: z's
# own 98th percentile where z is a standard normal deviation beyond the trained scales (2.054).
Z_FLOOR = float(ndtri(FLAG_PERCENTILE / 100.0))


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
    size_split: str | None = None,
    size_limit: int | None = None,
    size_features: str = "q",
    reuse_reference: bool = False,
    size_variance: int | None = None,
    size_variance_form: str = "mixture",
) -> tuple[Familiarity, dict]:
    """Fit a checkpoint's familiarity and epistemic map (module docstring); return it and a report.

    ``limit`` takes the first episodes of each validation split only (quick runs);
    ``keep_mean`` chooses the form of the epistemic belief (:class:`EpistemicMap`);
    ``size_split`` (its first ``size_limit`` episodes) adds a size reading of ``size_features``;
    ``reuse_reference`` keeps the nearest-neighbour part stored in the checkpoint's
    ``familiarity.npz`` (its references, typical distances and config: a default ``config``
    takes the stored one, another is refused), so the training split is not needed, and
    refits the rest. ``size_variance`` (K, with a size reading) replaces the prior's term of
    flagged beliefs by the squared error of the K validation episodes of nearest (mu, read
    scale) (:class:`~percept.size_variance.SizeVariance`), in ``size_variance_form``
    (:data:`~percept.size_variance.FORMS`).
    """
    from sim.dataset import load_split
    from sim.splits import episode_labels, get_split

    config = config or FamiliarityConfig()
    if not val_splits:
        raise ValueError("name at least one validation split (the first is the familiar one)")
    for name in val_splits:
        role = get_split(name).role
        if role != "val":
            raise ValueError(f"split {name!r} is a {role} split; the epistemic map is fitted on validation splits only")
    if size_split is not None and get_split(size_split).role == "test":
        raise ValueError(
            f"split {size_split!r} is a test split; a size reading is fitted on training or validation data"
        )
    if size_variance is not None and size_split is None:
        raise ValueError("a size-aware variance is indexed by the read scale: give a size split as well")
    if size_variance is not None and not keep_mean:
        raise ValueError("a size-aware variance replaces the kept mean's spread: it needs keep_mean")
    if size_variance_form not in FORMS:
        raise ValueError(f"size variance form {size_variance_form!r} unknown; expected one of {FORMS}")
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
    labels = episode_labels(get_split(data["split"]))[:train_limit]
    trained_scales = np.array([lab.scale for lab in labels])
    if reuse_reference:
        stored = Familiarity.load(model_dir)
        if stored is None:
            raise ValueError(f"{model_dir}: no familiarity.npz to reuse the references of")
        if config != FamiliarityConfig() and config != stored.config:
            raise ValueError(f"{model_dir}: its stored familiarity has {stored.config}, not the requested {config}")
        stored.check_model(cfg.chunk, cfg.zero_rest, model_dir)
        config = stored.config
        kept = {k: v for k, v in stored.fitted.items() if k == "heldout_episodes"}
        fam = stored.replace(epistemic=EpistemicMap(), size=None, size_unit=1.0, size_variance=None, fitted=kept)
    else:
        tr = load_split(data["split"], data_dir, train_limit, generate_missing=True, workers=workers, profile=profile)
        train_idx, held_idx = split_episodes(len(tr), train["val_fraction"], episode_split_seed(train))
        fam = Familiarity.fit(
            tr.obs[train_idx], tr.obs[held_idx], chunk=cfg.chunk, zero_rest=cfg.zero_rest,
            prior=Prior.from_meta(meta), config=config,
        )  # fmt: skip
    aug = tuple(train.get("aug_log10_sigma", AUG_LOG10_SIGMA)) if train.get("augment", True) else (-9.0, -9.0)

    parts = []  # (name, obs, k, shape)
    val_scales = []
    for i, name in enumerate(val_splits):
        ds = load_split(name, data_dir, limit, generate_missing=True, workers=workers, profile=profile)
        parts.append((name, ds.obs, ds.stiffness, ds.shape.astype(int)))
        val_scales += [float(ds.scale.min()), float(ds.scale.max())]
        if i == 0:
            parts.append((f"{name}+noise", augmentation_noise(ds.obs, aug), ds.stiffness, ds.shape.astype(int)))
    size_report = None
    if size_split is not None:
        reading, size_report = _fit_size_reading(
            fam, size_split, trained_scales, size_features,
            data_dir=data_dir, limit=size_limit, workers=workers, profile=profile,
        )  # fmt: skip
        fam = fam.with_size(reading, 1.0)
    scored = {name: fam.score_parts_with_reads(obs) for name, obs, _, _ in parts}  # (knn, z, read) once per part
    if fam.size is not None:
        unit = _size_unit(scored[parts[0][0]][:2], scored[parts[1][0]][:2])
        size_report |= {"unit": unit}
        fam = fam.with_size(fam.size, unit, {"size_reading": size_report})
    mus, vars_, probs, ks, shapes, shifts, reads, owner, whole = [], [], [], [], [], [], [], [], {}
    parts_knn = {}
    for name, obs, k, shape in parts:
        mu, var, p, times = predict(model, obs)
        knn, size_z, read = scored[name]
        s = fam.combine(knn, size_z)
        parts_knn[name] = knn[:, -1]
        lam = s.shape[1]
        read = np.full(s.shape, np.nan) if read is None else read
        whole[name] = (mu[:, :lam], var[:, :lam], p[:, :lam], s, read, times[:lam])
        reads.append(read[:, -1])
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
    size_var_report = None
    if size_variance is not None:
        e = fam.epistemic
        if size_variance_form == "floor":  # the reference: every flagged episode
            w = (cat(shifts) > e.s_min).astype(float)
        else:  # the episodes the map hands to the prior more than half
            w = EpistemicMap.weight(cat(shifts), e.a, e.s0, e.s_min)
        scales = (min(val_scales), max(val_scales))
        sv = SizeVariance.fit(cat(mus), cat(reads), cat(ks), w, scales, size_variance, size_variance_form)
        fam = fam.replace(size_variance=sv)
        size_var_report = {
            "neighbours": sv.neighbours, "form": sv.form, "episodes": len(sv.mu), "read_range": list(sv.read_range),
            "validation_scales": list(scales), "by_part_in_sample": True,
        }  # fmt: skip
    owner = np.array(owner)
    report = {
        "model": str(model_dir),
        "config": config.__dict__,
        "validation": list(val_splits),
        "augmentation_log10_sigma": list(aug),
        "flag_threshold": threshold,
        "epistemic": fam.epistemic.__dict__,
        "epistemic_fit": fam.fitted["epistemic_fit"],
        "size_reading": size_report,
        "size_variance": size_var_report,
        "by_part": {},
    }
    familiar_knn = np.concatenate([parts_knn[parts[0][0]], parts_knn[parts[1][0]]])
    for name, *_ in parts:
        m = owner == name
        is_familiar = name in (parts[0][0], parts[1][0])
        mu2, var2, p2 = fam.apply(cat(mus)[m], cat(vars_)[m], cat(probs)[m], cat(shifts)[m], cat(reads)[m])
        k, shape, s = cat(ks)[m], cat(shapes)[m], cat(shifts)[m]
        z2 = (k - mu2) ** 2 / var2
        wm, wv, wp, ws, wr, times = whole[name]
        late = times > LATE_S
        lm, lv, _ = fam.apply(wm[:, late], wv[:, late], wp[:, late], ws[:, late], wr[:, late])
        sig, err = np.sqrt(lv).ravel(), np.abs(k[:, None] - lm).ravel()
        report["by_part"][name] = {
            "r_late": float(np.corrcoef(sig, err)[0, 1]) if sig.std() > 0 and err.std() > 0 else None,
            "episodes": int(m.sum()),
            "median_shift": float(np.median(s)),
            "flagged": float((s > threshold).mean()),
            "auroc_vs_familiar": None if is_familiar else auroc(familiar, s),
            "auroc_knn_vs_familiar": None if is_familiar else auroc(familiar_knn, parts_knn[name]),
            "mae": float(np.abs(k - mu2).mean()),
            "mean_z2": float(z2.mean()),
            "coverage_90": float((z2 <= 1.6448536269514722**2).mean()),
            "shape_accuracy": float((p2.argmax(-1) == shape).mean()),
        }
    fam = fam.with_epistemic(fam.epistemic, {"flag_threshold": threshold, "validation": list(val_splits)})
    if save:
        fam.save(model_dir)
    return fam, report


def _fit_size_reading(
    fam: Familiarity,
    split: str,
    trained_scales: np.ndarray,
    features: str,
    *,
    data_dir: Path | None,
    limit: int | None,
    workers: int | None,
    profile,
) -> tuple:
    """A :class:`~percept.size_reading.SizeReading` for ``fam``'s chunking, fitted on ``split``, and its report."""
    from percept.size_reading import SizeReading, chunk_noise_cov
    from sim.dataset import load_split

    ds = load_split(split, data_dir, limit, generate_missing=True, workers=workers, profile=profile)
    feats = chunk_features(ds.obs, fam.chunk, fam.zero_rest, "sensors")
    if feats.shape[1] < fam.n_chunks:
        raise ValueError(f"split {split!r} has episodes of {feats.shape[1]} chunks, the model {fam.n_chunks}")
    objects = np.array([f"{k:.6g}@{c:.6g}" for k, c in zip(ds.stiffness, ds.scale, strict=True)])
    trained = (float(np.min(trained_scales)), float(np.max(trained_scales)))
    cov = chunk_noise_cov(fam.chunk, fam.n_chunks, fam.zero_rest)
    reading, report = SizeReading.fit(
        feats[:, : fam.n_chunks], ds.scale, objects, features=features, trained=trained, noise_cov=cov
    )  # fmt: skip
    return reading, report | {"split": split, "features": features, "trained_scales": list(trained)}


def _size_unit(*familiar: tuple[np.ndarray, np.ndarray]) -> float:
    """``u`` such that the familiar episodes' 98th percentiles of ``s_knn`` and ``z / u`` coincide.

    ``familiar`` holds the (knn, z) score parts of the familiar validation episodes. A model
    trained on a range of sizes reads familiar objects inside it (z = 0 for most): then a
    deviation of :data:`Z_FLOOR` standard units, the 98th percentile of a standard normal,
    counts as the nearest-neighbour score's 98th percentile (with a floor of 1 unit, noisy
    familiar objects near the edges of the range raised 5.3 % false alarms on ``world``).
    """
    knn98 = float(np.percentile(np.concatenate([knn[:, -1] for knn, _ in familiar]), FLAG_PERCENTILE))
    z98 = float(np.percentile(np.concatenate([z[:, -1] for _, z in familiar]), FLAG_PERCENTILE))
    return max(z98, Z_FLOOR) / knn98
