"""Streaming inference: one 33-value observation at a time, a belief per completed chunk.

The estimator's LSTM state is carried between chunks, so a stream of T samples gives the
same beliefs as the batch forward pass over the chunked episode, and a belief never
depends on a later sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from percept.chunking import chunk
from percept.model import Estimator


@dataclass(frozen=True)
class ChunkBelief:
    """The estimate after one chunk: Gaussian stiffness and categorical shape.

    ``time`` (s) is when the chunk's last sample was taken; ``entropy`` is eq. 12 (log base
    C, in [0, 1]).
    """

    chunk: int
    time: float
    stiffness_mean: float
    stiffness_var: float
    shape_probs: tuple[float, ...]
    entropy: float


def shape_entropy(probs: np.ndarray) -> np.ndarray:
    """Eq. 12: H = -sum_c p_c log_C p_c over the last axis."""
    p = np.clip(np.asarray(probs, dtype=float), 1e-300, 1.0)
    return -(p * np.log(p)).sum(-1) / math.log(p.shape[-1])


def _check_obs(obs: np.ndarray, dim: int) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 2 or obs.shape[1] != dim or obs.shape[0] < 1:
        raise ValueError(f"observations must have shape (T, {dim}) with T >= 1, got {obs.shape}")
    if not np.isfinite(obs).all():
        bad = np.argwhere(~np.isfinite(obs))[0]
        raise ValueError(f"observation at step {bad[0]}, channel {bad[1]} is {obs[tuple(bad)]}; expected finite")
    return obs


class StreamingEstimator:
    """Feed ``push(y)`` one observation per step; it returns a belief when a chunk completes."""

    def __init__(self, model: Estimator, dt: float = 1e-3) -> None:
        if model.log_var_head is None:
            raise ValueError("streaming needs a model with a variance head (not the eq. 13 baseline)")
        self.model = model.eval()
        self.dt = dt
        self._device = next(model.parameters()).device
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self._buffer: list[np.ndarray] = []
        self._state = None
        self._steps = 0
        self._chunks = 0

    def push(self, y: np.ndarray) -> ChunkBelief | None:
        """Add one (33,) observation; return the new belief if it completes a chunk."""
        y = _check_obs(np.asarray(y, dtype=np.float32).reshape(1, -1), self.model.config.obs_dim)[0]
        self._buffer.append(y)
        self._steps += 1
        if len(self._buffer) < self.model.config.chunk:
            return None
        x = torch.from_numpy(np.concatenate(self._buffer))[None, None].to(self._device)
        self._buffer = []
        with torch.no_grad():
            mu, log_var, logits, self._state = self.model(x, self._state, start=self._chunks)
        belief = _beliefs(mu[0], log_var[0], logits[0], [self._steps * self.dt], first=self._chunks)[0]
        self._chunks += 1
        return belief

    def run(self, obs: np.ndarray) -> list[ChunkBelief]:
        """Stream a whole (T, 33) episode from a fresh state; a last partial chunk is dropped."""
        obs = _check_obs(obs, self.model.config.obs_dim)
        self.reset()
        return [b for y in obs if (b := self.push(y)) is not None]


def batch_beliefs(model: Estimator, obs: np.ndarray, dt: float = 1e-3) -> list[list[ChunkBelief]]:
    """Beliefs of every chunk of a batch (B, T, 33) in one forward pass.

    A last partial chunk is padded with its last sample (see :func:`percept.chunking.chunk`).
    """
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 3:
        raise ValueError(f"observations must have shape (B, T, {model.config.obs_dim}), got {obs.shape}")
    for o in obs:
        _check_obs(o, model.config.obs_dim)
    k, steps = model.config.chunk, obs.shape[1]
    device = next(model.parameters()).device
    with torch.no_grad():
        mu, log_var, logits, _ = model.eval()(torch.from_numpy(chunk(obs, k)).to(device))
    times = [min((i + 1) * k, steps) * dt for i in range(mu.shape[1])]
    return [_beliefs(mu[b], log_var[b], logits[b], times) for b in range(obs.shape[0])]


def _beliefs(
    mu: torch.Tensor, log_var: torch.Tensor, logits: torch.Tensor, times: list[float], first: int = 0
) -> list[ChunkBelief]:
    mu = mu.double().cpu().numpy()
    var = np.exp(log_var.double().cpu().numpy())
    probs = torch.softmax(logits.double(), -1).cpu().numpy()
    ent = shape_entropy(probs)
    out = []
    for i, t in enumerate(times):
        if not (np.isfinite(mu[i]) and np.isfinite(var[i]) and var[i] > 0 and np.isfinite(probs[i]).all()):
            raise FloatingPointError(
                f"estimator produced a non-finite belief at chunk {first + i}:"
                f" mu={mu[i]}, var={var[i]}, probs={probs[i]}"
            )
        out.append(
            ChunkBelief(
                first + i, float(t), float(mu[i]), float(var[i]), tuple(float(p) for p in probs[i]), float(ent[i])
            )
        )
    return out
