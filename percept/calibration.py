"""Variance recalibration on held-out objects (sigma scaling, Levi et al. 2019, per chunk).

A network trained by NLL can end up over- or under-confident on objects it has not seen,
and differently so at different times of the grasp (the shipped model was slightly
under-confident mid-closing and over-confident at the final chunk). One scale ``s_l`` per
chunk index on the variance, fitted on a validation split that shares no object with
training or test, corrects that: under a Gaussian, the maximum-likelihood scale is the mean
of ``z^2 = (k - mu)^2 / sigma^2`` over the validation episodes at that chunk. It is stored in
the model as ``log_var_offset[l] = log s_l``, so every consumer (batch, streaming, banks)
sees it.
"""

from __future__ import annotations

import numpy as np
import torch

from percept.evaluation import predict
from percept.metrics import LATE_S
from percept.model import Estimator


def fit_variance_scale(model: Estimator, obs: np.ndarray, k: np.ndarray) -> dict:
    """Per-chunk mean z^2 of the uncalibrated model on held-out episodes (N, T, 33)."""
    old = model.log_var_offset.clone()
    with torch.no_grad():
        model.log_var_offset.zero_()
    try:
        mu, var, _, _ = predict(model, obs)
    finally:
        with torch.no_grad():
            model.log_var_offset.copy_(old)
    z2 = (np.asarray(k)[:, None] - mu) ** 2 / var
    scale = np.ones(model.config.max_chunks)
    scale[: z2.shape[1]] = z2.mean(0)
    late = z2[:, -(z2.shape[1] - int(LATE_S / 0.05)) :]
    return {
        "scale": [float(s) for s in scale],
        "episodes": int(len(k)),
        "mean_z2_before_final": float(z2[:, -1].mean()),
        "mean_z2_before_late": float(late.mean()),
    }


def apply_variance_scale(model: Estimator, scale: list[float]) -> None:
    """Store ``log(scale)`` (one per chunk index) as the model's variance offset."""
    s = np.asarray(scale, dtype=float)
    if s.shape != tuple(model.log_var_offset.shape) or not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError(f"variance scales must be {tuple(model.log_var_offset.shape)} finite values > 0")
    with torch.no_grad():
        model.log_var_offset.copy_(torch.from_numpy(np.log(s)).float())
