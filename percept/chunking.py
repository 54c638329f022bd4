"""Chunking (paper eq. 9): K consecutive 33-value samples become one 33K vector.

``Lambda = ceil(T / K)`` chunks. A last partial chunk (T not a multiple of K) is padded by
repeating the last sample, so it carries no invented values and stays causal; with the
paper's T = 2200 and K = 50 there is none (44 chunks, 20 Hz).
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_CHUNK = 50  # K of the authors' scripts


def n_chunks(steps: int, k: int = DEFAULT_CHUNK) -> int:
    """Lambda = ceil(T / K)."""
    _check_k(k)
    if steps < 1:
        raise ValueError(f"steps={steps} must be >= 1")
    return math.ceil(steps / k)


def chunk(obs: np.ndarray, k: int = DEFAULT_CHUNK) -> np.ndarray:
    """Reshape (..., T, D) samples into (..., ceil(T/K), K*D) chunks, sample-major.

    Chunk ``lam`` holds ``[y[lam K], y[lam K + 1], ..., y[(lam + 1) K - 1]]`` concatenated.
    """
    _check_k(k)
    obs = np.asarray(obs)
    if obs.ndim < 2:
        raise ValueError(f"obs must have shape (..., T, D), got {obs.shape}")
    steps, dim = obs.shape[-2:]
    lam = n_chunks(steps, k)
    pad = lam * k - steps
    if pad:
        edge = np.repeat(obs[..., -1:, :], pad, axis=-2)
        obs = np.concatenate([obs, edge], axis=-2)
    return obs.reshape(*obs.shape[:-2], lam, k * dim)


def chunk_end_times(steps: int, k: int = DEFAULT_CHUNK, dt: float = 1e-3) -> np.ndarray:
    """Time (s) at which each chunk's last sample is taken: when its belief is available."""
    lam = n_chunks(steps, k)
    return np.minimum((np.arange(lam) + 1) * k, steps) * dt


def _check_k(k: int) -> None:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"chunk size K={k!r} must be an integer >= 1")
