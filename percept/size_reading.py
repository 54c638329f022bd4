"""Size reading: the object's scale read from the joint angles, and how far it lies off the trained sizes.

A model trained on objects of one size cannot tell a smaller stiff object from a normal soft
one: in its inputs the first lies inside the fan of the second's trajectories, and a
nearest-neighbour shift score (:mod:`percept.familiarity`) on its own training data finds it
familiar. The size is in the signal all the same (the fingers stop later on a smaller object,
by an amount that varies little with k); what the model's training data lack is contrast in
size. So the read-out is fitted on episodes that vary it (a training split of other sizes,
``world``): per chunk prefix ``l`` a linear ridge regression

    scale_hat_l = b_l + sum over chunks m <= l and channels f of W[l, m, f] x[m, f]

on the chunk means ``x`` of the model's input channels (after its rest zeroing, as the network
sees them). Being linear, white sensor noise of variance sigma^2 on every sample of a channel
group adds ``sigma^2 g_l`` to its squared error exactly (``g_l`` the read-out's gain on white
noise through the chunk means, :func:`chunk_noise_cov`), so its size score is a standard
normal deviation at every noise level:

    z_l = dist(scale_hat_l, [lo, hi]) / sqrt(sd_l^2 + sigma_q^2 g_q,l + sigma_qd^2 g_qd,l)

with ``[lo, hi]`` the scales the model was trained on, ``sd_l`` the read-out's residual spread
on held-out objects, and sigma read from the episode's rest (:func:`percept.familiarity.rest_noise_var`).
A read-out that averages many features is sharp on clean data and amplifies noise; one that
shrinks harder is robust and blunter. So a few ridge strengths are kept, and each episode is
read by the one whose expected error at its own noise level (read at rest, causally) is least:
the choice depends on the noise only, never on the reading, so ``z`` stays a standard normal
deviation. Everything is NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from percept.model import SENSED_DIM

RIDGES = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
"""Candidate ridge strengths (times the number of episodes, on standardised features)."""
HELDOUT_FRACTION = 0.3  # of the objects, to choose the ridge and measure the residual spread
_STD_FLOOR = 1e-6  # at rest every episode reads the same: a feature without spread carries nothing
_N_DOF = SENSED_DIM // 2
_GROUPS = {"sensors": (slice(0, _N_DOF), slice(_N_DOF, SENSED_DIM)), "q": (slice(0, _N_DOF), None)}


def chunk_noise_cov(chunk: int, n_chunks: int, zero_rest: int) -> np.ndarray:
    """(L, L) covariance of the chunk-mean features of one channel under unit white noise per sample.

    A chunk mean keeps 1/K of a sample's variance and chunks do not overlap; with rest zeroing
    every sample also loses its running rest mean, a linear combination of earlier samples,
    which correlates the chunks: the covariance is ``C C^T`` with ``C`` the chunk features'
    coefficients on the samples.
    """
    steps = n_chunks * chunk
    if not zero_rest:
        return np.eye(n_chunks) / chunk
    last = np.minimum(np.arange(steps), zero_rest - 1)  # sample t subtracts the mean of samples 0 .. last[t]
    coef = np.eye(steps) - (np.arange(steps)[None, :] <= last[:, None]) / (last[:, None] + 1.0)
    chunk_coef = coef.reshape(n_chunks, chunk, steps).mean(1)  # (L, T)
    return chunk_coef @ chunk_coef.T


@dataclass(frozen=True)
class SizeReading:
    """Per-prefix linear read-outs of the object's scale at R ridge strengths, and the size score.

    Attributes:
        features: ``q`` or ``sensors`` (q and q_dot): the chunk-mean channels read.
        weights: (R, L, L, F) raw-unit weights, ``W[r, l, m]`` zero for m > l (causal).
        bias: (R, L) intercepts.
        sd: (R, L) residual spread of each noise-free read-out on held-out objects.
        gain: (R, L, 2) white-noise gains of the q and q_dot groups (``g_l``).
        trained: (lo, hi) the scales the model was trained on.
        ridges: (R,) the ridge strengths.
    """

    features: str
    weights: np.ndarray
    bias: np.ndarray
    sd: np.ndarray
    gain: np.ndarray
    trained: tuple[float, float]
    ridges: np.ndarray

    def __post_init__(self) -> None:
        if self.features not in _GROUPS:
            raise ValueError(f"size reading features {self.features!r}; expected one of {tuple(_GROUPS)}")
        if not isinstance(self.bias, np.ndarray) or self.bias.ndim != 2:
            raise ValueError(f"size reading bias must be an (R, L) array, got {getattr(self.bias, 'shape', self.bias)}")
        r, lam = self.bias.shape
        f = _N_DOF if self.features == "q" else SENSED_DIM
        shapes = {"weights": (r, lam, lam, f), "sd": (r, lam), "gain": (r, lam, 2), "ridges": (r,)}
        for name, shape in shapes.items():
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray) or arr.shape != shape or not np.isfinite(arr).all():
                got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
                raise ValueError(f"size reading {name} must be a finite array of shape {shape}, got {got}")
        if not np.isfinite(self.bias).all() or (self.sd <= 0).any() or (self.gain < 0).any():
            raise ValueError("size reading intercepts must be finite, spreads > 0 and noise gains >= 0")
        lo, hi = self.trained
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"trained scales {self.trained!r} must be finite with 0 < lo <= hi")

    @property
    def n_chunks(self) -> int:
        """Chunks the read-out covers."""
        return int(self.bias.shape[1])

    def channels(self, x: np.ndarray) -> np.ndarray:
        """(..., 22) chunk means of q and q_dot -> the channels this read-out uses."""
        return x[..., :_N_DOF] if self.features == "q" else x[..., :SENSED_DIM]

    @classmethod
    def fit(
        cls,
        feats: np.ndarray,
        scale: np.ndarray,
        objects: np.ndarray,
        *,
        features: str,
        trained: tuple[float, float],
        noise_cov: np.ndarray,
        seed: int = 0,
        ridges: tuple[float, ...] = RIDGES,
    ) -> tuple[SizeReading, dict]:
        """Fit on (N, L, 22) chunk means of episodes whose ``scale`` varies; return it and a report.

        ``objects`` (N,) names each episode's object, so that held-out episodes are of objects
        the fit never saw (they give ``sd``); the read-outs are then refitted on every episode.
        ``noise_cov`` is :func:`chunk_noise_cov` for the model's chunking.
        """
        feats, scale = np.asarray(feats, dtype=np.float64), np.asarray(scale, dtype=np.float64)
        if feats.ndim != 3 or feats.shape[2] != SENSED_DIM or scale.shape != feats.shape[:1]:
            raise ValueError(f"need (N, L, {SENSED_DIM}) chunk means and (N,) scales, got {feats.shape}, {scale.shape}")
        if not (np.isfinite(feats).all() and np.isfinite(scale).all() and (scale > 0).all()):
            raise ValueError("chunk means must be finite and scales finite and > 0")
        if np.ptp(scale) <= 0:
            raise ValueError(f"every episode has scale {scale[0]}: a size read-out needs episodes of several sizes")
        if features not in _GROUPS:
            raise ValueError(f"size reading features {features!r}; expected one of {tuple(_GROUPS)}")
        lam = feats.shape[1]
        if noise_cov.shape != (lam, lam):
            raise ValueError(f"noise_cov must be ({lam}, {lam}), got {noise_cov.shape}")
        names, obj_idx = np.unique(np.asarray(objects), return_inverse=True)
        if len(names) < 4:
            raise ValueError(f"{len(names)} distinct objects; a held-out part needs at least 4")
        rng = np.random.default_rng([seed, 41])
        held_obj = rng.permutation(len(names))[: max(1, round(HELDOUT_FRACTION * len(names)))]
        held = np.isin(obj_idx, held_obj)
        groups = _GROUPS[features]
        x_all = feats[..., : _N_DOF if features == "q" else SENSED_DIM]  # (N, L, F)
        n_r, n_feat = len(ridges), x_all.shape[2]
        weights = np.zeros((n_r, lam, lam, n_feat))
        bias, sd, gain = np.zeros((n_r, lam)), np.zeros((n_r, lam)), np.zeros((n_r, lam, 2))
        for lo_ in range(lam):
            x = x_all[:, : lo_ + 1].reshape(len(x_all), -1)
            part, whole = _RidgePath(x[~held], scale[~held]), _RidgePath(x, scale)
            for r, ridge in enumerate(ridges):
                w, b = part.solve(ridge)
                sd[r, lo_] = max(math.sqrt(float(((x[held] @ w + b - scale[held]) ** 2).mean())), 1e-6)
                w, b = whole.solve(ridge)
                weights[r, lo_, : lo_ + 1] = w.reshape(lo_ + 1, n_feat)
                bias[r, lo_] = b
                gain[r, lo_] = _noise_gain(weights[r, lo_, : lo_ + 1], noise_cov[: lo_ + 1, : lo_ + 1], groups)
        reading = cls(
            features, weights, bias, sd, gain, (float(trained[0]), float(trained[1])), np.asarray(ridges, float)
        )
        report = {
            "episodes": int(len(scale)),
            "objects": int(len(names)),
            "heldout_objects": int(len(held_obj)),
            "scale_range": [float(scale.min()), float(scale.max())],
            "ridges": list(map(float, ridges)),
            "final_heldout_rmse": sd[:, -1].tolist(),
            "final_noise_gain": gain[:, -1].tolist(),
        }
        return reading, report

    def choose(self, noise_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., L, 2) noise variances -> (read-out index, its spread^2), both (..., L): the least spread."""
        lam = noise_var.shape[-2]
        spread2 = self.sd[:, :lam] ** 2 + np.einsum("...lg,rlg->...rl", noise_var, self.gain[:, :lam])
        r = spread2.argmin(-2)
        return r, np.take_along_axis(spread2, r[..., None, :], axis=-2)[..., 0, :]

    def read(self, feats: np.ndarray) -> np.ndarray:
        """(N, L, 22) chunk means -> (R, N, L) read scales of every read-out at every prefix."""
        x = self.channels(np.asarray(feats, dtype=np.float64))
        lam = min(x.shape[1], self.n_chunks)
        return np.einsum("nmf,rlmf->rnl", x[:, :lam], self.weights[:, :lam, :lam]) + self.bias[:, None, :lam]

    def excess(self, read: np.ndarray) -> np.ndarray:
        """How far read scales lie outside the trained scales (0 inside)."""
        lo, hi = self.trained
        return np.maximum(lo - read, 0.0) + np.maximum(read - hi, 0.0)

    def z(self, feats: np.ndarray, noise_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, L, 22) chunk means, (N, L, 2) noise variances -> (size scores, read scales), both (N, L)."""
        reads = self.read(feats)
        lam = reads.shape[2]
        r, spread2 = self.choose(noise_var[:, :lam])
        read = np.take_along_axis(reads, r[None], axis=0)[0]
        return self.excess(read) / np.sqrt(spread2), read

    def choice_per_chunk(self, noise: np.ndarray) -> tuple[list[int], list[float]]:
        """At (2,) noise variances: per chunk the read-out :meth:`choose` picks and its spread^2.

        For a stream, which reads the same noise level at every chunk after the rest; with
        :meth:`partial_reads` and :meth:`complete_read` it gives :meth:`z` chunk by chunk.
        """
        spread2 = self.sd**2 + self.gain @ np.asarray(noise, dtype=np.float64)  # (R, L)
        r = spread2.argmin(0)
        return r.tolist(), spread2[r, np.arange(spread2.shape[1])].tolist()

    def partial_reads(self, chunk_means: np.ndarray, lo: int) -> np.ndarray:
        """(R,) every read-out's reading at chunk ``lo`` from the (lo, 22) means of the chunks before it.

        A stream adds chunk ``lo``'s own term once it completes (:meth:`complete_read`).
        """
        x = self.channels(np.asarray(chunk_means, dtype=np.float64)[:lo])
        return np.einsum("rmf,mf->r", self.weights[:, lo, :lo], x) + self.bias[:, lo]

    def complete_read(self, partial: float, r: int, lo: int, chunk_mean: np.ndarray) -> float:
        """Read-out ``r``'s reading at chunk ``lo``: its :meth:`partial_reads` plus the chunk's own (22,) mean."""
        return partial + float(self.weights[r, lo, lo] @ self.channels(chunk_mean))

    def excess_one(self, read: float) -> float:
        """:meth:`excess` of one read scale."""
        lo, hi = self.trained
        return max(lo - read, 0.0) + max(read - hi, 0.0)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays to store (``size_*`` entries of ``familiarity.npz``)."""
        return {
            "size_weights": self.weights,
            "size_bias": self.bias,
            "size_sd": self.sd,
            "size_gain": self.gain,
            "size_ridges": self.ridges,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], features: str, trained: tuple[float, float]) -> SizeReading:
        """Inverse of :meth:`arrays` (KeyError where one is missing)."""
        names = ("weights", "bias", "sd", "gain", "ridges")
        get = {k: np.asarray(arrays[f"size_{k}"], dtype=np.float64) for k in names}
        return cls(
            features, get["weights"], get["bias"], get["sd"], get["gain"], (float(trained[0]), float(trained[1])),
            get["ridges"],
        )  # fmt: skip


class _RidgePath:
    """Ridge regressions of y on x at several strengths, from one eigendecomposition.

    Columns are standardised (a column without spread is left out); weights are returned in
    raw units with their intercept.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.mx, self.my = x.mean(0), float(y.mean())
        spread = x.std(0)
        self.live = spread > _STD_FLOOR
        self.sx = spread[self.live]
        a = (x[:, self.live] - self.mx[self.live]) / self.sx
        self.n, self.dim = len(x), x.shape[1]
        self.evals, self.evecs = np.linalg.eigh(a.T @ a)
        self.proj = self.evecs.T @ (a.T @ (y - self.my))

    def solve(self, ridge: float) -> tuple[np.ndarray, float]:
        """(raw weights, intercept) at ``ridge`` (times the number of rows)."""
        w = np.zeros(self.dim)
        w[self.live] = self.evecs @ (self.proj / (np.maximum(self.evals, 0.0) + ridge * self.n)) / self.sx
        return w, float(self.my - self.mx @ w)


def _noise_gain(w: np.ndarray, cov: np.ndarray, groups: tuple[slice, slice | None]) -> np.ndarray:
    """(M, F) raw weights -> (2,) the read-out's variance per unit white-noise variance of each group."""
    out = np.zeros(2)
    for i, cols in enumerate(groups):
        if cols is not None:
            out[i] = float(np.einsum("mf,mn,nf->", w[:, cols], cov, w[:, cols]))
    return out
