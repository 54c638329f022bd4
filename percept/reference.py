"""A non-neural reference estimator: what the proprioceptive signal allows without an LSTM.

Features: q and q_dot averaged over 100 ms windows of the closing phase (0.4 to 1.8 s,
14 windows x 22 channels), standardised with the training statistics. Stiffness: kernel
ridge regression (RBF kernel) on log k; shape: the nearest training episode. The kernel
width and ridge strength are chosen on a held-out 30 % of the training episodes, then the
model is refitted on all of them. It sees the whole closing phase, so it is compared with
the estimator's final-chunk output.

Fitted on noise-free training features it is a specialist for clean data. With
``train_noise`` it is fitted instead on ``copies`` noisy replicas of every training episode,
each with its own sensor noise level drawn as the estimator's augmentation draws it
(log10 sigma uniform on the range, on q and q_dot): the like-for-like reference for an
estimator trained to be robust to noise. The window mean of i.i.d. N(0, sigma^2) noise over w
samples is N(0, sigma^2 / w), so the replicas are drawn on the features directly (exact in
distribution, without materialising noisy trajectories).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial.distance import cdist

WINDOW_S = 0.1
CLOSING_S = (0.4, 1.8)  # Table 1: the slow closing phase
SENSED = slice(0, 22)  # q and q_dot (sim.constants.SENSED_SLICE)
LENGTH_SCALES = (0.5, 1.0, 2.0, 4.0)  # x sqrt(number of features)
RIDGES = (1e-3, 1e-2, 1e-1, 1.0)


def features(obs: np.ndarray, dt: float = 1e-3) -> np.ndarray:
    """(N, T, 33) observations -> (N, 14 x 22) window means of q and q_dot."""
    obs = np.asarray(obs)
    a, b = (round(t / dt) for t in CLOSING_S)
    w = round(WINDOW_S / dt)
    if obs.ndim != 3 or obs.shape[1] < b:
        raise ValueError(f"obs must have shape (N, T >= {b}, 33), got {obs.shape}")
    x = obs[:, a:b, SENSED].astype(np.float64)  # slice first: the full split is gigabytes in float64
    return x.reshape(len(obs), (b - a) // w, w, x.shape[-1]).mean(2).reshape(len(obs), -1)


def noisy_features(
    x: np.ndarray, log10_sigma: tuple[float, float], copies: int, rng: np.random.Generator, dt: float = 1e-3
) -> np.ndarray:
    """``copies`` noisy replicas of window features (N, F), stacked copy-major.

    Each replica of each episode is what its q and q_dot window means would have been with
    white noise of its own sigma on every sample (log10 sigma ~ U(log10_sigma)).
    """
    lo, hi = log10_sigma
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi) or copies < 1:
        raise ValueError(f"need a finite range low <= high and copies >= 1, got {log10_sigma} and {copies}")
    w = round(WINDOW_S / dt)
    sigma = 10.0 ** rng.uniform(lo, hi, (copies, len(x), 1))
    return (x[None] + sigma / math.sqrt(w) * rng.standard_normal((copies, *x.shape))).reshape(-1, x.shape[1])


@dataclass
class ReferenceEstimator:
    """Kernel ridge on log k plus 1-nearest-neighbour shape, fitted by :meth:`fit`."""

    length_scale: float = 1.0
    ridge: float = 1e-2
    train_noise: tuple[float, float] | None = None  # log10 sigma range of the noisy replicas; None: clean
    copies: int = 4
    seed: int = 0

    def fit(self, obs: np.ndarray, k: np.ndarray, shape: np.ndarray) -> ReferenceEstimator:
        """Fit on training episodes (features from ``obs``; noisy replicas with ``train_noise``)."""
        x = features(obs)
        k, shape = np.asarray(k, dtype=float), np.asarray(shape)
        if self.train_noise is not None:
            x = noisy_features(x, self.train_noise, self.copies, np.random.default_rng([self.seed, 13]))
            k, shape = np.tile(k, self.copies), np.tile(shape, self.copies)
        self._mean, self._std = x.mean(0), x.std(0) + 1e-9
        self._x = (x - self._mean) / self._std
        self._shape = np.asarray(shape)
        y = np.log(np.asarray(k, dtype=float))
        self._y_mean = y.mean()
        kern = self._kernel(self._x, self._x)
        self._alpha = cho_solve(cho_factor(kern + self.ridge * np.eye(len(y))), y - self._y_mean)
        return self

    def _kernel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ell = self.length_scale * math.sqrt(a.shape[1])
        return np.exp(-cdist(a, b, "sqeuclidean") / (2 * ell**2))

    def predict(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness (N/m) and shape index of each episode."""
        x = (features(obs) - self._mean) / self._std
        k = np.exp(self._kernel(x, self._x) @ self._alpha + self._y_mean)
        nearest = cdist(x, self._x).argmin(1)
        return k, self._shape[nearest]

    @classmethod
    def tuned(
        cls,
        obs: np.ndarray,
        k: np.ndarray,
        shape: np.ndarray,
        seed: int = 0,
        train_noise: tuple[float, float] | None = None,
    ) -> ReferenceEstimator:
        """Choose length scale and ridge on a held-out 30 % of episodes, then refit on all.

        The held-out episodes are noise-free either way (as the estimator's validation is).
        """
        perm = np.random.default_rng([seed, 11]).permutation(len(k))
        n_val = max(1, round(0.3 * len(k)))
        va, tr = perm[:n_val], perm[n_val:]
        best = None
        for ell in LENGTH_SCALES:
            for lam in RIDGES:
                est = cls(ell, lam, train_noise, seed=seed).fit(obs[tr], k[tr], shape[tr])
                mae = np.abs(est.predict(obs[va])[0] - k[va]).mean()
                if best is None or mae < best[0]:
                    best = (mae, ell, lam)
        return cls(best[1], best[2], train_noise, seed=seed).fit(obs, k, shape)
