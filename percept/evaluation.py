"""Evaluate a trained estimator on a split: predictions, metrics, the reference estimator."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from percept.checkpoint import check_profile, checkpoint_profile, load_checkpoint
from percept.chunking import chunk, chunk_end_times
from percept.defaults import AUG_LOG10_SIGMA
from percept.familiarity import Familiarity
from percept.metrics import BOOTSTRAP, Predictions, bootstrap, evaluate
from percept.model import Estimator
from percept.reference import REFERENCE_FILE, ReferenceEstimator, ReferenceState, ReferenceStateError
from sim.files import write_text_atomic

REFERENCE_CACHE = "references"  # the data cache's folder of fitted reference states


@torch.no_grad()
def predict(model: Estimator, obs: np.ndarray, batch: int = 64, dt: float = 1e-3) -> tuple[np.ndarray, ...]:
    """mu, var (N, L) and probs (N, L, C) for (N, T, 33) observations, plus chunk times (L,).

    var is None for a model without a variance head (the eq. 13 baseline).
    """
    model.eval()
    device = next(model.parameters()).device
    mus, vars_, probs = [], [], []
    for a in range(0, len(obs), batch):
        x = torch.from_numpy(chunk(np.asarray(obs[a : a + batch], dtype=np.float32), model.config.chunk)).to(device)
        mu, log_var, logits, _ = model(x)
        mus.append(mu.double().cpu().numpy())
        if log_var is not None:
            vars_.append(np.exp(log_var.double().cpu().numpy()))
        probs.append(torch.softmax(logits.double(), -1).cpu().numpy())
    times = chunk_end_times(obs.shape[1], model.config.chunk, dt)
    var = np.concatenate(vars_) if vars_ else None
    return np.concatenate(mus), var, np.concatenate(probs), times


def predict_with_familiarity(
    model: Estimator, obs: np.ndarray, familiarity: Familiarity | None, batch: int = 64, dt: float = 1e-3
) -> tuple[np.ndarray, ...]:
    """:func:`predict` plus the shift scores (N, L), the beliefs widened by the epistemic map.

    Without a familiarity the shift is None and the beliefs are the network's own. With one,
    only the chunks it covers are returned (a last partial chunk is dropped, as streaming does).
    """
    mu, var, probs, times = predict(model, obs, batch, dt)
    if familiarity is None:
        return mu, var, probs, times, None
    familiarity.check_model(model.config.chunk, model.config.zero_rest)
    shift, read = familiarity.scores_and_reads(obs)
    lam = shift.shape[1]
    mu, var, probs = familiarity.apply(mu[:, :lam], var[:, :lam], probs[:, :lam], shift, read)
    return mu, var, probs, times[:lam], shift


def reference_metrics(
    ref: ReferenceEstimator, obs: np.ndarray, k: np.ndarray, shape: np.ndarray, n_boot: int = BOOTSTRAP
) -> dict:
    """MAE, RMSE and shape accuracy of the reference estimator, with bootstrap intervals."""
    k_hat, s_hat = ref.predict(obs)
    one = np.ones((len(k), 1))
    # Reuse the bootstrap over episodes: wrap point predictions as one-chunk Predictions.
    p = Predictions(k_hat[:, None], one, np.eye(3)[s_hat][:, None], k, shape, np.array([1.0]))

    def fn(q: Predictions) -> dict[str, float]:
        err = q.k - q.mu[:, -1]
        return {
            "mae": float(np.abs(err).mean()),
            "rmse": float(np.sqrt((err**2).mean())),
            "rel_mae": float((np.abs(err) / q.k).mean()),
            "shape_accuracy": float((q.probs[:, -1].argmax(-1) == q.shape).mean()),
        }

    out = bootstrap(p, fn, n_boot)
    out["by_stiffness"] = [{"k": float(v), "mae": float(np.abs(k_hat[k == v] - v).mean())} for v in np.unique(k)]
    return out


def evaluate_on_split(
    model_dir: Path,
    split: str,
    *,
    data_dir: Path | None = None,
    limit: int | None = None,
    reference: bool = True,
    augmented_reference: bool = False,
    n_boot: int = BOOTSTRAP,
    workers: int | None = None,
    device: str | None = None,
    familiarity: bool = True,
) -> dict:
    """Metrics of a checkpoint on a split (generated into the cache if missing).

    The reference estimators come from the checkpoint's fitted state (:func:`fitted_reference`:
    its ``reference.npz`` or the data cache), fitted on its training split only when neither
    holds one. With ``augmented_reference`` a second reference is fitted on noisy replicas of the
    training features, with the noise range the checkpoint's own training augmentation used
    (``result["reference_augmented"]``): the like-for-like reference for that model. A
    checkpoint with a ``familiarity.npz`` is evaluated with its epistemic term (unless
    ``familiarity`` is False), and the result holds every episode's final shift score.
    """
    from sim.dataset import load_split
    from sim.profiles import get_profile

    model, meta = load_checkpoint(model_dir, device or ("cuda" if torch.cuda.is_available() else "cpu"))
    profile = get_profile(checkpoint_profile(meta))
    ds = load_split(split, data_dir, limit, generate_missing=True, workers=workers, profile=profile)
    check_profile(meta, ds.metadata["profile"], model_dir)
    if not model.config.variance_head:
        raise ValueError(f"{model_dir}: a model without a variance head (the eq. 13 baseline) has no sigma to evaluate")
    fam = Familiarity.load(model_dir) if familiarity else None
    mu, var, probs, times, shift = predict_with_familiarity(model, ds.obs, fam)
    result = {
        "split": split,
        "profile": profile.name,
        "complete": ds.metadata["complete"],
        "model": str(model_dir),
        "model_fingerprint": meta.get("data_fingerprint"),
        "epistemic": fam is not None,
        "metrics": evaluate(Predictions(mu, var, probs, ds.stiffness, ds.shape.astype(int), times), n_boot=n_boot),
    }
    if shift is not None:
        result["shift_final"] = [float(s) for s in shift[:, -1]]
    if reference:
        variants = reference_variants(meta, augmented_reference)
        state, source = fitted_reference(model_dir, meta, variants, data_dir=data_dir, workers=workers)
        for key, noise in variants.items():
            ref = state.variant(key, noise)
            result[key] = {
                "trained_on": state.fitted_on.get("split"),
                "train_noise_log10_sigma": None if noise is None else [float(v) for v in noise],
                "length_scale": ref.length_scale,
                "ridge": ref.ridge,
                "state": source,
                **reference_metrics(ref, ds.obs, ds.stiffness, ds.shape.astype(int), n_boot),
            }
    return result


def reference_variants(meta: dict, augmented: bool = True) -> dict[str, tuple[float, float] | None]:
    """The reference variants of a checkpoint: noise-free, and on replicas with its own augmentation noise."""
    variants = {"reference": None}
    if augmented:
        variants["reference_augmented"] = tuple(meta.get("train", {}).get("aug_log10_sigma", AUG_LOG10_SIGMA))
    return variants


def write_reference(model_dir: Path, *, data_dir: Path | None = None, workers: int | None = None) -> Path:
    """Fit (or take from the cache) a checkpoint's reference variants and store them next to it.

    This is how the shipped models' ``reference.npz`` were made, from the cached training splits:
    ``python -c "from percept.evaluation import write_reference; write_reference('models/standard')"``.
    """
    meta = load_checkpoint(model_dir, "cpu")[1]
    state, _ = fitted_reference(model_dir, meta, reference_variants(meta), data_dir=data_dir, workers=workers)
    return state.save(Path(model_dir) / REFERENCE_FILE)


def reference_cache_path(data_dir: Path | None, split: str, episodes: int, data_fingerprint: str) -> Path:
    """Where the data cache keeps the reference fitted on a training set (named by its fingerprint)."""
    from sim.dataset import default_data_dir

    folder = Path(data_dir) if data_dir is not None else default_data_dir()
    return folder / REFERENCE_CACHE / f"{split}-{episodes}-{data_fingerprint[:16]}.npz"


def fitted_reference(
    model_dir: Path,
    meta: dict,
    variants: dict[str, tuple[float, float] | None],
    *,
    data_dir: Path | None = None,
    workers: int | None = None,
) -> tuple[ReferenceState, str]:
    """The reference estimators of a checkpoint, fitted on its training split; and where they came from.

    Looked for, in this order, as ``reference.npz`` next to the checkpoint (the shipped models
    have one) and in the data cache (:func:`reference_cache_path`); a state fitted on other
    data than the checkpoint's (split, episodes, fingerprint) is refused with
    :class:`~percept.reference.ReferenceStateError`. A variant that is not stored is fitted on the stored
    features. Without any state the training split is loaded (simulated first if missing,
    which is announced), the reference fitted, and the state cached for the next run.
    """
    from percept.train import fingerprint_arrays
    from sim.dataset import load_split
    from sim.profiles import get_profile

    model_dir = Path(model_dir)
    data_meta = meta.get("data", {})
    profile = get_profile(checkpoint_profile(meta))
    fitted_on = {"split": data_meta.get("split", "standard"), "episodes": data_meta.get("episodes")}
    fitted_on |= {
        k: data_meta[k] for k in ("complete", "base_seed", "object_model", "mujoco_version") if k in data_meta
    }
    fingerprint = meta.get("data_fingerprint")
    paths = [model_dir / REFERENCE_FILE]
    cache = None
    if fingerprint is not None and fitted_on["episodes"] is not None:
        cache = reference_cache_path(data_dir, fitted_on["split"], fitted_on["episodes"], fingerprint)
        paths.append(cache)
    found = None
    for path in paths:
        if not path.exists():
            continue
        state = ReferenceState.load(path)
        state.check(path, fitted_on, fingerprint, str(model_dir))
        if state.window != profile.sense_window:
            raise ReferenceStateError(
                path,
                f"read over {list(state.window)} s, but {model_dir}'s probe profile {profile.name!r} presses over"
                f" {list(profile.sense_window)} s; remove the file to fit the reference again",
            )
        if all(state.variant(name, noise) is not None for name, noise in variants.items()):
            return state, str(path)
        found = found or (state, path)
    if found is not None:
        state, source = found[0], f"{found[1]} (with variants fitted on its features)"
    else:
        split, episodes = fitted_on["split"], fitted_on["episodes"]
        limit = None if data_meta.get("complete", True) else episodes
        print(
            f"{model_dir}: no fitted reference estimator stored ({' or '.join(map(str, paths))});"
            f" fitting it on the checkpoint's training split {split!r}"
            + ("" if episodes is None else f" ({episodes} episodes)")
            + (f", then caching it in {cache}" if cache is not None else "")
            + " (evaluate --no-reference skips the reference).",
            file=sys.stderr,
            flush=True,
        )
        tr = load_split(split, data_dir, limit, generate_missing=True, workers=workers, profile=profile)
        got = fingerprint_arrays(tr.obs, tr.stiffness, tr.shape)
        if fingerprint is not None and got != fingerprint:
            warnings.warn(
                f"the cached training split {split!r} is not the data {model_dir} was trained on (fingerprint"
                f" {got[:12]}, the checkpoint's {fingerprint[:12]}); the reference is fitted on it all the same"
                " and not cached",
                stacklevel=2,
            )
            cache = None
        state = ReferenceState.from_episodes(
            tr.obs, tr.stiffness, tr.shape, fitted_on | {"episodes": len(tr)}, got, window=profile.sense_window
        )
        source = f"fitted on the training split {split!r}"
    for name, noise in variants.items():
        if state.variant(name, noise) is None:
            state.fit(name, noise)
    if cache is not None:
        try:
            state.save(cache)
        except OSError as err:
            warnings.warn(f"could not cache the fitted reference in {cache} ({err})", stacklevel=2)
    return state, source


TABLE_ROWS = (
    ("mae", "stiffness MAE (N/m)", 1),
    ("rmse", "stiffness RMSE (N/m)", 1),
    ("rel_mae", "relative error |k - mu| / k", 3),
    ("shape_accuracy", "shape accuracy", 3),
    ("shape_nll", "shape NLL", 3),
    ("r", "r(sigma, |err|) after 0.75 s", 3),
    ("r_ref", "r_ref (calibrated, same sigmas)", 3),
    ("r_ratio", "r / r_ref", 3),
    ("spearman", "Spearman", 3),
    ("nll", "Gaussian NLL", 2),
    ("crps", "CRPS (N/m)", 2),
    ("mean_z2", "mean z^2", 2),
    ("ence", "ENCE", 3),
    ("coverage_50", "coverage 50 %", 3),
    ("coverage_90", "coverage 90 %", 3),
    ("coverage_95", "coverage 95 %", 3),
)


def format_table(result: dict) -> str:
    """A plain-text table of the metrics with their 95 % intervals."""
    m = result["metrics"]
    part = "" if result.get("complete", True) else " (first episodes only)"
    lines = [f"{result['split']}: {m['episodes']} episodes{part}, model {result['model']}"]
    for key, label, digits in TABLE_ROWS:
        v = m[key]
        lines.append(f"  {label:<34s} {v['value']:8.{digits}f}  [{v['lo']:.{digits}f}, {v['hi']:.{digits}f}]")
    for name in ("reference", "reference_augmented"):
        if name not in result:
            continue
        r = result[name]
        noise = r.get("train_noise_log10_sigma")
        how = "noise-free" if noise is None else f"with noise, log10 sigma in [{noise[0]:g}, {noise[1]:g}]"
        lines.append(f"  reference (kernel ridge + 1-NN, trained on {r['trained_on']} {how}):")
        for key in ("mae", "rmse", "rel_mae", "shape_accuracy"):
            v = r[key]
            lines.append(f"    {key:<32s} {v['value']:8.3f}  [{v['lo']:.3f}, {v['hi']:.3f}]")
    return "\n".join(lines)


def write_result(result: dict, out_dir: Path) -> Path:
    """Write ``metrics_{split}.json`` into ``out_dir``."""
    return write_text_atomic(Path(out_dir) / f"metrics_{result['split']}.json", json.dumps(result, indent=2) + "\n")
