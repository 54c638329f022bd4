"""Recalibration after training: the mean's bias, and the variance per chunk and by mean.

A network trained by NLL can end up over- or under-confident, differently at different times
of the grasp and for different stiffnesses. The shipped standard model's sigma, for example,
never fell below about 7 N/m: right for stiff objects, five times too wide for the softest
(final-chunk mean z^2 of 0.04 at k = 3 N/m), which made the grip rule drop them.

The recalibrated log-variance is::

    log sigma^2 = log sigma_net^2 + o_l + h(mu)

with one offset ``o_l`` per chunk index and ``h`` piecewise linear in the predicted mean
``mu`` over fixed knots (flat outside them). Both are fitted together by maximum Gaussian
likelihood on held-out episodes; the problem is convex (``log sigma^2`` is linear in the
parameters), solved by L-BFGS. With no knots it reduces to sigma scaling per chunk (Levi et
al. 2019): ``o_l = log mean z^2`` at chunk l. The correction uses only the prediction
(``mu``), never the truth, so it runs unchanged in streaming; it lives in the model's buffers
(``log_var_offset``, ``log_var_at_knots``), so batch, streaming and banks all see it.

Before the variance, an optional shift of the mean corrects the network's systematic error
as a function of its own prediction::

    mu = mu_net + b(mu_net)

with ``b`` piecewise linear over fixed knots, fitted by least squares to the final chunk's
residuals ``k - mu_net`` (the chunk a grip uses): ``mu_net + b(mu_net)`` estimates E[k | mu_net].
The pooled-input model, for one, put every soft object about 2 N/m too stiff (k = 2 read as
4.2, a factor 2 for a relative grip window) in held-out, ``val`` and ``iid`` alike. The
variance is then fitted to the residuals of the shifted mean, which is what a user sees.

A model already calibrated can be rescaled instead (:func:`fit_rescale`): every variance
times one factor, fitted on other episodes (for example a validation split's re-grasps, off
the training grid of k), keeping the shape of the calibration it has.

Which episodes: by default those that training held out of its own split (30 % by episode;
used only to pick the best epoch): they span the whole training range of k, soft end
included, which the ``val`` split (k = 19 to 179) does not, and they leave ``val`` untouched
for tuning the decision layer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import minimize

from percept.checkpoint import load_checkpoint, save_checkpoint, training_profile
from percept.ensemble import Ensemble, fit_variance_factor
from percept.evaluation import predict
from percept.model import Estimator
from percept.train import episode_split_seed, split_episodes

# Knots of h (N/m): dense at the soft end, where the relative error matters most.
DEFAULT_VARIANCE_KNOTS = (0.0, 5.0, 10.0, 20.0, 40.0, 70.0, 100.0, 140.0, 200.0)
DEFAULT_MEAN_KNOTS = DEFAULT_VARIANCE_KNOTS  # the same grid for the mean's shift b
CALIBRATION_BUFFERS = ("log_var_offset", "log_var_at_knots", "mean_shift_at_knots")
KNOT_RIDGE = 1e-6  # pins the constant shared by the offsets and h (otherwise a flat direction)


def _hat_basis(mu: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(N, len(knots)) weights of piecewise-linear interpolation at ``mu`` (np.interp semantics)."""
    eye = np.eye(len(knots))
    return np.stack([np.interp(mu, knots, eye[j]) for j in range(len(knots))], axis=-1)


def raw_predictions(model: Estimator, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The network's own means and log-variances (no calibration) on (N, T, 33) observations."""
    saved = {n: b.clone() for n, b in model.named_buffers() if n in CALIBRATION_BUFFERS}
    with torch.no_grad():
        for n in saved:
            getattr(model, n).zero_()
    try:
        mu, var, _, _ = predict(model, obs)
    finally:
        with torch.no_grad():
            for n, b in saved.items():
                getattr(model, n).copy_(b)
    return mu, np.log(var)


def fit_variance_calibration(
    model: Estimator,
    obs: np.ndarray,
    k: np.ndarray,
    knots: tuple[float, ...] = DEFAULT_VARIANCE_KNOTS,
    mean_knots: tuple[float, ...] = DEFAULT_MEAN_KNOTS,
) -> dict:
    """Fit the mean's shift, then the per-chunk offsets and h(mu), on held-out episodes (N, T, 33).

    ``mean_knots=()`` leaves the mean as the network gives it.
    """
    k = np.asarray(k, dtype=float)
    if obs.ndim != 3 or len(obs) != len(k) or len(k) < 2:
        raise ValueError(f"need (N, T, 33) observations and N >= 2 stiffnesses, got {obs.shape} and {k.shape}")
    mu, log_var = raw_predictions(model, obs)
    shift = fit_mean_shift(mu[:, -1], k, mean_knots)
    mu_shifted = mu + np.interp(mu, mean_knots, shift) if mean_knots else mu
    fit = fit_log_variance(mu_shifted, log_var, k, knots, model.config.max_chunks)
    return fit | {
        "mean_knots": [float(x) for x in mean_knots],
        "mean_shift_at_knots": [float(x) for x in shift],
        "mae_final_before": float(np.abs(mu[:, -1] - k).mean()),
        "mae_final_after": float(np.abs(mu_shifted[:, -1] - k).mean()),
    }


def fit_mean_shift(mu: np.ndarray, k: np.ndarray, knots: tuple[float, ...], ridge: float = KNOT_RIDGE) -> np.ndarray:
    """Values of b at ``knots`` minimising sum (k - mu - b(mu))^2 over (N,) means.

    A tiny ridge keeps knots without data at 0.
    """
    if not knots:
        return np.zeros(0)
    basis = _hat_basis(np.asarray(mu, dtype=float), np.asarray(knots, dtype=float))
    gram = basis.T @ basis + ridge * len(mu) * np.eye(len(knots))
    return np.linalg.solve(gram, basis.T @ (np.asarray(k, dtype=float) - mu))


def fit_log_variance(
    mu: np.ndarray, log_var: np.ndarray, k: np.ndarray, knots: tuple[float, ...], max_chunks: int
) -> dict:
    """The fit itself, on (N, L) raw means and log-variances and (N,) true stiffnesses."""
    n, lam = mu.shape
    e2 = ((k[:, None] - mu) ** 2).ravel()
    base = log_var.ravel()
    chunk_idx = np.tile(np.arange(lam), n)
    kn = np.asarray(knots, dtype=float)
    basis = _hat_basis(mu.ravel(), kn) if len(kn) else np.zeros((n * lam, 0))

    def nll(theta: np.ndarray) -> tuple[float, np.ndarray]:
        o, v = theta[:lam], theta[lam:]
        ell = base + o[chunk_idx] + basis @ v
        r = e2 * np.exp(-ell)
        g = 1.0 - r
        grad = np.concatenate([np.bincount(chunk_idx, g, lam), basis.T @ g]) / len(g)
        grad[lam:] += 2 * KNOT_RIDGE * v
        return float((ell + r).mean() + KNOT_RIDGE * (v @ v)), grad

    # Start from per-chunk sigma scaling (the exact answer without knots).
    o0 = np.log(np.bincount(chunk_idx, e2 * np.exp(-base), lam) / n)
    res = minimize(nll, np.concatenate([o0, np.zeros(len(kn))]), jac=True, method="L-BFGS-B")
    if not res.success and not np.isfinite(res.fun):
        raise RuntimeError(f"variance calibration did not converge: {res.message}")
    o, v = res.x[:lam], res.x[lam:]
    offset = np.zeros(max_chunks)
    offset[:lam] = o
    offset[lam:] = o[-1]
    z2_before = e2.reshape(n, lam) * np.exp(-log_var)
    z2_after = e2.reshape(n, lam) * np.exp(-(log_var + o[None] + (basis @ v).reshape(n, lam)))
    return {
        "log_var_offset": [float(x) for x in offset],
        "variance_knots": [float(x) for x in kn],
        "log_var_at_knots": [float(x) for x in v],
        "episodes": int(n),
        "mean_z2_final_before": float(z2_before[:, -1].mean()),
        "mean_z2_final_after": float(z2_after[:, -1].mean()),
        "nll_before": float((log_var.ravel() + z2_before.ravel()).mean() / 2 + 0.5 * np.log(2 * np.pi)),
        "nll_after": float(res.fun / 2 + 0.5 * np.log(2 * np.pi)),
    }


def calibrated(model: Estimator, fit: dict) -> Estimator:
    """A copy of ``model`` carrying the fitted calibration (its config gains the knots)."""
    offset = np.asarray(fit["log_var_offset"], dtype=float)
    values = np.asarray(fit["log_var_at_knots"], dtype=float)
    knots = tuple(float(x) for x in fit["variance_knots"])
    if offset.shape != (model.config.max_chunks,) or values.shape != (len(knots),):
        raise ValueError(
            f"calibration needs {model.config.max_chunks} offsets and one value per knot,"
            f" got {offset.shape} and {values.shape} for {len(knots)} knots"
        )
    if not (np.isfinite(offset).all() and np.isfinite(values).all()):
        raise ValueError("calibration values must be finite")
    mean_knots = tuple(float(x) for x in fit.get("mean_knots", ()))
    shift = np.asarray(fit.get("mean_shift_at_knots", ()), dtype=float)
    if shift.shape != (len(mean_knots),) or not np.isfinite(shift).all():
        raise ValueError(
            f"the mean shift needs one finite value per knot, got {shift.shape} for {len(mean_knots)} knots"
        )
    out = Estimator(replace(model.config, variance_knots=knots, mean_knots=mean_knots))
    replaced = {"variance_knots", "log_var_at_knots", "mean_knots", "mean_shift_at_knots"}
    state = {k: v for k, v in model.state_dict().items() if k not in replaced}
    missing, unexpected = out.load_state_dict(state, strict=False)
    if unexpected or set(missing) - replaced:
        raise ValueError(f"state does not fit the calibrated model: missing {missing}, unexpected {unexpected}")
    with torch.no_grad():
        out.log_var_offset.copy_(torch.from_numpy(offset).float())
        if knots:
            out.log_var_at_knots.copy_(torch.from_numpy(values).float())
        if mean_knots:
            out.mean_shift_at_knots.copy_(torch.from_numpy(shift).float())
    return out.to(next(model.parameters()).device).eval()


def fit_rescale(model: Estimator, obs: np.ndarray, k: np.ndarray) -> dict:
    """One variance factor for a (calibrated) model: final-chunk mean z^2 = 1 on (N, T, 33) episodes.

    Returns the factor and the model's per-chunk offsets with its log added, ready for
    :func:`rescaled`.
    """
    k = np.asarray(k, dtype=float)
    if obs.ndim != 3 or len(obs) != len(k) or len(k) < 2:
        raise ValueError(f"need (N, T, 33) observations and N >= 2 stiffnesses, got {obs.shape} and {k.shape}")
    mu, var, _, _ = predict(model, obs)
    log_s = fit_variance_factor(mu[:, -1], var[:, -1], k)
    return {
        "variance_factor": float(np.exp(log_s)),
        "log_var_offset": [float(x) for x in model.log_var_offset.detach().cpu().numpy() + log_s],
        "episodes": int(len(k)),
        "mae_final": float(np.abs(mu[:, -1] - k).mean()),
    }


def rescaled(model: Estimator, fit: dict) -> Estimator:
    """A copy of ``model`` whose per-chunk offsets are those of a :func:`fit_rescale`."""
    offset = np.asarray(fit["log_var_offset"], dtype=float)
    if offset.shape != (model.config.max_chunks,) or not np.isfinite(offset).all():
        raise ValueError(f"rescaling needs {model.config.max_chunks} finite offsets, got shape {offset.shape}")
    out = Estimator(model.config)
    out.load_state_dict(model.state_dict())
    with torch.no_grad():
        out.log_var_offset.copy_(torch.from_numpy(offset).float())
    return out.to(next(model.parameters()).device).eval()


def held_out_split(meta: dict) -> tuple[str, int | None, float, int]:
    """(split, episodes or None for all, val_fraction, split seed) of a training run's hold-out."""
    data, train = meta["data"], meta["train"]
    return (
        data["split"],
        None if data["complete"] else data["episodes"],
        train["val_fraction"],
        episode_split_seed(train),
    )


def held_out_episodes(meta: dict, data_dir: Path | None) -> tuple[np.ndarray, np.ndarray, str]:
    """Observations, stiffness and a description of the episodes training held out of its split."""
    from sim.dataset import load_split

    split, limit, fraction, seed = held_out_split(meta)
    ds = load_split(split, data_dir, limit, generate_missing=True, profile=training_profile(meta))
    _, held_out = split_episodes(len(ds), fraction, seed)
    return ds.obs[held_out], ds.stiffness[held_out], f"held-out episodes of {split}"


def calibration_episodes(
    meta: dict, split: str, probes: int = 1, *, data_dir: Path | None = None, workers: int | None = None
) -> tuple[np.ndarray, np.ndarray, str]:
    """Observations, stiffness and a description of the episodes to calibrate a model on.

    ``split`` "held-out": the episodes training held out of its own split (they only chose
    the best epoch); else a validation split, with ``probes`` re-grasps of its objects.

    Raises:
        ValueError: For ``probes`` < 1, re-grasps of held-out episodes, or a test split.
    """
    from sim.dataset import load_split
    from sim.splits import get_split

    if probes < 1:
        raise ValueError(f"--probes must be at least 1 (grasps per object), got {probes}")
    if split == "held-out":
        if probes != 1:
            raise ValueError(f"held-out episodes have no re-grasps: --probes must be 1 with them, got {probes}")
        return held_out_episodes(meta, data_dir)
    if get_split(split).role == "test":
        raise ValueError(f"calibrate on held-out or validation episodes, not the test split {split!r}")
    # Re-grasps of the same objects (fresh pose jitter) add episodes off the training grid.
    profile = training_profile(meta)  # the model reads grasps made with its own probe profile
    sets = [
        load_split(split, data_dir, generate_missing=True, workers=workers, probe=j, profile=profile)
        for j in range(probes)
    ]
    obs = np.concatenate([ds.obs for ds in sets])
    k = np.concatenate([ds.stiffness for ds in sets])
    return obs, k, split if probes == 1 else f"{split}, {probes} grasps per object"


def _kept_metadata(meta: dict, *drop: str) -> dict:
    """A checkpoint's metadata to write again: without what saving fills in, and without ``drop``."""
    return {key: v for key, v in meta.items() if key not in ("format_version", "model", *drop)}


def calibrate_checkpoint(
    model_dir: Path,
    split: str = "held-out",
    *,
    probes: int = 1,
    rescale: bool = False,
    mean_correction: bool = True,
    mean_shift: bool = True,
    data_dir: Path | None = None,
    workers: int | None = None,
) -> tuple[dict, str]:
    """Recalibrate the checkpoint in ``model_dir`` in place; returns the fit and what it was fitted on.

    ``rescale``: keep its calibration and multiply every variance by one factor
    (:func:`fit_rescale`; the record keeps the previous one's); else fit the mean's shift
    (unless not ``mean_shift``) and the variance per chunk and by mean (by mean unless not
    ``mean_correction``). The episodes are :func:`calibration_episodes`'.

    An ensemble keeps its members as they are (their means and calibrations) and refits its
    own variance, one factor and, by mean unless not ``mean_correction``, ``h``
    (:func:`fit_ensemble_variance`); ``rescale`` multiplies its variance by one factor.

    Raises:
        ValueError: For episodes :func:`calibration_episodes` refuses.
    """
    model, meta = load_checkpoint(model_dir)
    obs, k, source = calibration_episodes(meta, split, probes, data_dir=data_dir, workers=workers)
    if isinstance(model, Ensemble):
        return _calibrate_ensemble_checkpoint(model_dir, model, meta, obs, k, split, source, rescale, mean_correction)
    if rescale:
        fit = fit_rescale(model, obs, k)
        previous = meta.get("calibration") or {}
        record = previous | {
            "log_var_offset": fit["log_var_offset"],
            "rescale": {key: v for key, v in fit.items() if key != "log_var_offset"}
            | {"split": split, "source": source}
            | ({"previous_rescale": previous["rescale"]} if "rescale" in previous else {}),
        }
        save_checkpoint(model_dir, rescaled(model, fit), _kept_metadata(meta) | {"calibration": record})
        return fit, source
    fit = fit_variance_calibration(
        model,
        obs,
        k,
        knots=DEFAULT_VARIANCE_KNOTS if mean_correction else (),
        mean_knots=DEFAULT_MEAN_KNOTS if mean_shift else (),
    )
    save_checkpoint(
        model_dir,
        calibrated(model, fit),
        _kept_metadata(meta) | {"calibration": {"split": split, "source": source, **fit}},
    )
    return fit, source


def fit_ensemble_variance(
    mu: np.ndarray, var: np.ndarray, k: np.ndarray, knots: tuple[float, ...] = DEFAULT_VARIANCE_KNOTS
) -> dict:
    """An ensemble's variance calibration from the final chunk of its unscaled mixture, (N,) each.

    Without knots, one factor (:func:`~percept.ensemble.fit_variance_factor`, mean z^2 = 1);
    with them, the factor and ``h`` at the knots together by maximum Gaussian likelihood
    (:func:`fit_log_variance` on one chunk). ``mean_z2_final_before`` is the unscaled mean z^2.
    """
    log_s = fit_variance_factor(mu, var, k)  # validates the inputs
    mu, var, k = (np.asarray(a, dtype=float) for a in (mu, var, k))
    record = {
        "episodes": int(len(k)),
        "mean_z2_final_before": math.exp(log_s),
        "mae_final": float(np.abs(k - mu).mean()),
        "variance_knots": [],
        "log_var_at_knots": [],
    }
    if not knots:
        return record | {"log_var_scale": log_s}
    fit = fit_log_variance(mu[:, None], np.log(var)[:, None], k, knots, 1)
    return record | {
        "log_var_scale": fit["log_var_offset"][0],
        "variance_knots": fit["variance_knots"],
        "log_var_at_knots": fit["log_var_at_knots"],
        "mean_z2_final_after": fit["mean_z2_final_after"],
        "nll_scalar": float(0.5 * (np.log(2 * np.pi * var) + log_s + 1.0).mean()),
        "nll_after": fit["nll_after"],
    }


def ensemble_with_variance(ens: Ensemble, fit: dict) -> Ensemble:
    """A copy of ``ens`` (the same members) carrying the variance calibration of ``fit``."""
    knots = tuple(float(x) for x in fit["variance_knots"])
    values = np.asarray(fit["log_var_at_knots"], dtype=float)
    if values.shape != (len(knots),) or not (np.isfinite(values).all() and math.isfinite(fit["log_var_scale"])):
        raise ValueError(f"an ensemble's variance needs a finite factor and one value per knot, got {fit!r}")
    out = Ensemble.of(list(ens.members), knots)
    with torch.no_grad():
        out.log_var_scale.fill_(float(fit["log_var_scale"]))
        if knots:
            out.log_var_at_knots.copy_(torch.from_numpy(values).float())
    return out


def _raw_mixture(ens: Ensemble, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Final-chunk mean and variance of ``ens``'s members mixed without its own calibration."""
    mu, var, _, _ = predict(Ensemble.of(list(ens.members)), obs)
    return mu[:, -1], var[:, -1]


def _calibrate_ensemble_checkpoint(
    model_dir: Path, ens: Ensemble, meta: dict, obs: np.ndarray, k: np.ndarray, split: str, source: str,
    rescale: bool, mean_correction: bool,
) -> tuple[dict, str]:  # fmt: skip
    """:func:`calibrate_checkpoint` for an ensemble (its members untouched)."""
    previous = meta.get("calibration") or {}
    if rescale:
        mu, var, _, _ = predict(ens, obs)
        log_s = fit_variance_factor(mu[:, -1], var[:, -1], k)
        term = ens.mean_correction_np()
        fit = {
            "variance_factor": math.exp(log_s),
            "episodes": int(len(k)),
            "mae_final": float(np.abs(mu[:, -1] - k).mean()),
            "log_var_scale": float(ens.log_var_scale) + log_s,
            "variance_knots": list(ens.config.variance_knots),
            "log_var_at_knots": [] if term is None else term[1].tolist(),
        }
        record = previous | {
            "log_var_scale": fit["log_var_scale"],
            "rescale": {"variance_factor": fit["variance_factor"], "episodes": fit["episodes"], "split": split}
            | {"source": source},
        }
    else:
        fit = fit_ensemble_variance(*_raw_mixture(ens, obs), k, DEFAULT_VARIANCE_KNOTS if mean_correction else ())
        record = {"split": split, "source": source, **fit}
    save_checkpoint(
        model_dir, ensemble_with_variance(ens, fit), _kept_metadata(meta, "calibration") | {"calibration": record}
    )
    return fit, source


def calibrate_ensemble(
    members: Sequence[Path], out: Path, data_dir: Path | None = None, mean_correction: bool = True
) -> dict:
    """Mix the checkpoints ``members`` into one :class:`~percept.ensemble.Ensemble` written to ``out``.

    Its variance factor and, unless not ``mean_correction``, its term ``h`` by mean
    (:func:`fit_ensemble_variance`) are fitted on the episodes every member's training held
    out, so the members must share the held-out episodes and the training prior.
    Returns the calibration record written into the ensemble's metadata.

    Raises:
        ValueError: For a member that is itself an ensemble, or members that differ in their
            held-out episodes or prior.
    """
    loaded = [load_checkpoint(m) for m in members]
    if any(isinstance(m, Ensemble) for m, _ in loaded):
        raise ValueError("ensemble members must be single estimators, not ensembles")
    metas = [meta for _, meta in loaded]
    for name, key in (("held-out episodes", held_out_split), ("training prior", lambda m: m["prior"])):
        values = [key(m) for m in metas]
        if any(v != values[0] for v in values[1:]):
            raise ValueError(
                f"members differ in their {name} ({values}): train them on the same split with the same"
                " --split-seed, so that the ensemble is calibrated on episodes none of them trained on"
            )
    ens = Ensemble.of([m for m, _ in loaded])
    obs, k, source = held_out_episodes(metas[0], data_dir)
    fit = fit_ensemble_variance(*_raw_mixture(ens, obs), k, DEFAULT_VARIANCE_KNOTS if mean_correction else ())
    ens = ensemble_with_variance(ens, fit)
    meta = _kept_metadata(metas[0], "calibration")
    meta |= {
        "members": [
            {"path": str(p), "train": m["train"], "calibration": m.get("calibration")}
            for p, m in zip(members, metas, strict=True)
        ],
        "calibration": {"split": "held-out", "source": source, **fit},
    }
    save_checkpoint(out, ens, meta)
    return meta["calibration"]
