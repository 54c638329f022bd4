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

A fitted reference is stored as a :class:`ReferenceState` (``reference.npz``: the training
features and labels, and each variant's dual weights; no pickle): the shipped models carry
theirs, so evaluating them needs the test split only, never the training split.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.distance import cdist
from tqdm.auto import tqdm

from sim.constants import OBS_DIM, SENSED_SLICE
from sim.progress import announce

WINDOW_S = 0.1
CLOSING_S = (0.4, 1.8)  # Table 1: the slow closing phase
SENSED = SENSED_SLICE  # q and q_dot
LENGTH_SCALES = (0.5, 1.0, 2.0, 4.0)  # x sqrt(number of features)
RIDGES = (1e-3, 1e-2, 1e-1, 1.0)
FIT_S_PER_ROW_SQUARED = 3.2e-7
"""Seconds per (training rows)^2 of one kernel-ridge fit and its validation (distances dominate
up to ~20,000 rows): measured on 2 busy cores, about 50 s per fit on 12,600 rows (world's
tuning fits on noisy replicas) and 7 s on 4,200 (standard's)."""


def n_windows(window: tuple[float, float], dt: float = 1e-3) -> int:
    """How many 100 ms feature windows the pressing interval ``window`` (s) holds (ValueError unless whole)."""
    a, b = (round(t / dt) for t in window)
    w = round(WINDOW_S / dt)
    if (b - a) % w or a < 0 or b <= a:
        raise ValueError(f"window {window} s must be a positive whole number of {WINDOW_S} s windows from t >= 0")
    return (b - a) // w


def features(obs: np.ndarray, dt: float = 1e-3, window: tuple[float, float] = CLOSING_S) -> np.ndarray:
    """(N, T, 33) observations -> (N, W x 22) window means of q and q_dot.

    ``window`` is the pressing interval (s) of the probe profile (``CommandProfile.sense_window``;
    Table 1's closing by default, 14 windows of 100 ms).
    """
    obs = np.asarray(obs)
    count = n_windows(window, dt)
    a, b = (round(t / dt) for t in window)
    if obs.ndim != 3 or obs.shape[1] < b:
        raise ValueError(f"obs must have shape (N, T >= {b}, {OBS_DIM}), got {obs.shape}")
    x = obs[:, a:b, SENSED].astype(np.float64)  # slice first: the full split is gigabytes in float64
    return x.reshape(len(obs), count, (b - a) // count, x.shape[-1]).mean(2).reshape(len(obs), -1)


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
    window: tuple[float, float] = CLOSING_S  # the probe profile's pressing interval (s)

    def fit(self, obs: np.ndarray, k: np.ndarray, shape: np.ndarray) -> ReferenceEstimator:
        """Fit on training episodes (features from ``obs``; noisy replicas with ``train_noise``)."""
        return self.fit_features(features(obs, window=self.window), k, shape)

    def fit_features(self, x: np.ndarray, k: np.ndarray, shape: np.ndarray) -> ReferenceEstimator:
        """Fit on the :func:`features` ``x`` (N, F) of training episodes."""
        y = self._prepare(x, k, shape)
        kern = self._kernel(self._x, self._x)
        kern[np.diag_indices_from(kern)] += self.ridge  # K + ridge I, in place (no second N x N matrix)
        # torch's LAPACK: scipy's bundled OpenBLAS (0.3.31) segfaults in its threaded Cholesky
        # from about 16,000 rows on 2 threads (the noisy replicas of a 4,500-episode split).
        chol = torch.linalg.cholesky(torch.from_numpy(kern))
        del kern
        self._alpha = torch.cholesky_solve(torch.from_numpy(y)[:, None], chol)[:, 0].numpy()
        return self

    def restore(self, x: np.ndarray, k: np.ndarray, shape: np.ndarray, alpha: np.ndarray) -> ReferenceEstimator:
        """The estimator :meth:`fit_features` made on ``x``, from its dual weights (no solve)."""
        self._prepare(x, k, shape)
        if np.shape(alpha) != (len(self._x),):
            raise ValueError(f"expected {len(self._x)} dual weights for these features, got shape {np.shape(alpha)}")
        self._alpha = np.asarray(alpha, dtype=np.float64)
        return self

    @property
    def alpha(self) -> np.ndarray:
        """The kernel-ridge dual weights, one per (replica of a) training episode."""
        return self._alpha

    def _prepare(self, x: np.ndarray, k: np.ndarray, shape: np.ndarray) -> np.ndarray:
        """Standardised (replicated) features and labels; returns the centred log k."""
        x = np.asarray(x, dtype=np.float64)
        k, shape = np.asarray(k, dtype=float), np.asarray(shape)
        if self.train_noise is not None:
            x = noisy_features(x, self.train_noise, self.copies, np.random.default_rng([self.seed, 13]))
            k, shape = np.tile(k, self.copies), np.tile(shape, self.copies)
        self._mean, self._std = x.mean(0), x.std(0) + 1e-9
        self._x = (x - self._mean) / self._std
        self._shape = np.asarray(shape)
        y = np.log(np.asarray(k, dtype=float))
        self._y_mean = y.mean()
        return y - self._y_mean

    def _kernel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ell = self.length_scale * math.sqrt(a.shape[1])
        d = cdist(a, b, "sqeuclidean")
        np.divide(d, -2 * ell**2, out=d)  # in place: equal to -d / (2 ell^2), bit for bit
        return np.exp(d, out=d)

    def predict(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness (N/m) and shape index of each episode."""
        return self.predict_features(features(obs, window=self.window))

    def predict_features(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness (N/m) and shape index of episodes with :func:`features` ``x``."""
        x = (np.asarray(x, dtype=np.float64) - self._mean) / self._std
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
        window: tuple[float, float] = CLOSING_S,
    ) -> ReferenceEstimator:
        """Choose length scale and ridge on a held-out 30 % of episodes, then refit on all.

        The held-out episodes are noise-free either way (as the estimator's validation is).
        """
        return cls.tuned_features(features(obs, window=window), k, shape, seed, train_noise, window=window)

    @classmethod
    def tuned_features(
        cls,
        x: np.ndarray,
        k: np.ndarray,
        shape: np.ndarray,
        seed: int = 0,
        train_noise: tuple[float, float] | None = None,
        progress: bool = False,
        window: tuple[float, float] = CLOSING_S,
    ) -> ReferenceEstimator:
        """:meth:`tuned` on the :func:`features` ``x`` (N, F) of the training episodes (read over ``window``)."""
        k, shape = np.asarray(k), np.asarray(shape)
        perm = np.random.default_rng([seed, 11]).permutation(len(k))
        n_val = max(1, round(0.3 * len(k)))
        va, tr = perm[:n_val], perm[n_val:]
        best = None
        grid = [(ell, lam) for ell in LENGTH_SCALES for lam in RIDGES]
        bar = tqdm(total=len(grid) + 1, unit="fit", desc="reference estimator", disable=not progress)
        for ell, lam in grid:
            est = cls(ell, lam, train_noise, seed=seed, window=window).fit_features(x[tr], k[tr], shape[tr])
            mae = np.abs(est.predict_features(x[va])[0] - k[va]).mean()
            if best is None or mae < best[0]:
                best = (mae, ell, lam)
            bar.update(1)
        est = cls(best[1], best[2], train_noise, seed=seed, window=window).fit_features(x, k, shape)
        bar.update(1)
        bar.close()
        return est

    @staticmethod
    def tuning_seconds(n: int, train_noise: tuple[float, float] | None = None, copies: int = 4) -> float:
        """About how long :meth:`tuned` takes on ``n`` episodes (:data:`FIT_S_PER_ROW_SQUARED`)."""
        rows = n * (1 if train_noise is None else copies)
        return FIT_S_PER_ROW_SQUARED * (len(LENGTH_SCALES) * len(RIDGES) * (0.7 * rows) ** 2 + rows**2)


REFERENCE_FILE = "reference.npz"
"""The fitted reference of a checkpoint, stored next to its ``config.json`` (or in the data cache)."""
STATE_KIND = "grasp-belief reference estimator"
STATE_VERSION = 1
FEATURES = {"window_s": WINDOW_S, "closing_s": list(CLOSING_S), "channels": [SENSED.start, SENSED.stop]}
"""How a state's features were read (Table 1's; another profile's state names its own ``closing_s``)."""


def features_meta(window: tuple[float, float]) -> dict:
    """The ``features`` metadata of a state read over the pressing interval ``window`` (s)."""
    return FEATURES | {"closing_s": [float(window[0]), float(window[1])]}


class ReferenceStateError(ValueError):
    """A reference state that cannot be used (damaged, or fitted on other data): names the file."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def _same_noise(a: tuple[float, float] | None, b: tuple[float, float] | None) -> bool:
    return (a is None) == (b is None) and (a is None or [float(v) for v in a] == [float(v) for v in b])


def describe_data(fitted_on: dict, fingerprint: str | None) -> str:
    """``'standard' (1500 episodes, data 5aa29330d02a)``."""
    part = "" if fitted_on.get("complete", True) else ", the first ones"
    fp = "" if fingerprint is None else f", data {fingerprint[:12]}"
    return f"{fitted_on.get('split')!r} ({fitted_on.get('episodes')} episodes{part}{fp})"


@dataclass
class ReferenceState:
    """Reference estimators fitted on one training set, as ``reference.npz`` stores them.

    The file is an uncompressed ``.npz`` read with ``allow_pickle=False``, written atomically:

    ===================  ============  ===========================================================
    array                shape, dtype  meaning
    ===================  ============  ===========================================================
    ``features``         (N, F) f8     :func:`features` of the N training episodes (F = 14 x 22)
    ``stiffness``        (N,) f8       their k (N/m)
    ``shape``            (N,) i1       their shape index
    ``alpha_{variant}``  (M,) f8       the kernel-ridge dual weights of each fitted variant
                                       (M = N noise-free, ``copies`` x N on noisy replicas)
    ``metadata``         () unicode    JSON: ``kind``, ``version``, ``fitted_on`` (split,
                                       episodes, complete, base_seed, ...), ``data_fingerprint``
                                       (SHA-256 of the training obs, stiffness and shape, as a
                                       checkpoint's ``data_fingerprint``), ``features`` (window,
                                       closing phase, channels) and ``variants`` (per variant:
                                       length_scale, ridge, train_noise_log10_sigma, copies, seed)
    ===================  ============  ===========================================================

    A variant is restored from the features and its dual weights exactly as it was fitted (the
    noisy replicas are drawn again from their seed), so it predicts what the fitted one did;
    a variant not stored is fitted from the stored features, never from the simulator.
    """

    features: np.ndarray
    stiffness: np.ndarray
    shape: np.ndarray
    fitted_on: dict
    data_fingerprint: str | None
    estimators: dict[str, ReferenceEstimator] = field(default_factory=dict)
    window: tuple[float, float] = CLOSING_S  # the training profile's pressing interval (s)

    @classmethod
    def from_episodes(
        cls,
        obs: np.ndarray,
        k: np.ndarray,
        shape: np.ndarray,
        fitted_on: dict,
        data_fingerprint: str | None,
        window: tuple[float, float] = CLOSING_S,
    ) -> ReferenceState:
        """The features of training episodes (read over ``window``), no variant fitted yet."""
        x = features(obs, window=window)
        k, shape = np.asarray(k, dtype=np.float64), np.asarray(shape).astype(int)
        return cls(x, k, shape, fitted_on, data_fingerprint, window=tuple(float(t) for t in window))

    def __len__(self) -> int:
        return len(self.stiffness)

    def variant(self, name: str, train_noise: tuple[float, float] | None = None) -> ReferenceEstimator | None:
        """The fitted variant ``name`` if it was fitted with this noise range, else None."""
        est = self.estimators.get(name)
        return est if est is not None and _same_noise(est.train_noise, train_noise) else None

    def fit(
        self, name: str, train_noise: tuple[float, float] | None = None, seed: int = 0, progress: bool = True
    ) -> ReferenceEstimator:
        """Tune and fit variant ``name`` on the stored features (announced when it is long)."""
        what = "noise-free" if train_noise is None else f"on noisy replicas, log10 sigma in {list(train_noise)}"
        long = progress and announce(
            f"fitting the reference estimator ({what}) on {len(self)} episodes of {self.fitted_on.get('split')!r}",
            ReferenceEstimator.tuning_seconds(len(self), train_noise),
            "kernel ridge, 17 fits, at the rate measured on 2 busy cores",
            "It is stored afterwards; evaluate --no-reference skips it.",
        )
        est = ReferenceEstimator.tuned_features(
            self.features, self.stiffness, self.shape, seed, train_noise, long, window=self.window
        )
        self.estimators[name] = est
        return est

    def check(self, path: Path, fitted_on: dict, data_fingerprint: str | None, model: str = "the checkpoint") -> None:
        """Refuse a state fitted on other data than ``fitted_on`` (split, episodes) and its fingerprint."""
        keys = ("split", "episodes")
        same = all(self.fitted_on.get(k) == fitted_on.get(k) for k in keys)
        if data_fingerprint is not None and self.data_fingerprint != data_fingerprint:
            same = False
        if not same:
            raise ReferenceStateError(
                path,
                f"a reference estimator fitted on {describe_data(self.fitted_on, self.data_fingerprint)}, but"
                f" {model} was trained on {describe_data(fitted_on, data_fingerprint)}; remove the file to fit"
                " the reference on the checkpoint's training split again (or skip it: evaluate --no-reference)",
            )

    def save(self, path: Path) -> Path:
        """Write the state (every fitted variant) atomically; return the path."""
        from sim.dataset import write_npz  # atomic, byte-reproducible, no pickle

        path = Path(path)
        variants = {}
        arrays = {
            "features": np.asarray(self.features, dtype=np.float64),
            "stiffness": np.asarray(self.stiffness, dtype=np.float64),
            "shape": np.asarray(self.shape).astype(np.int8),
        }
        for name, est in sorted(self.estimators.items()):
            variants[name] = {
                "length_scale": est.length_scale,
                "ridge": est.ridge,
                "train_noise_log10_sigma": None if est.train_noise is None else [float(v) for v in est.train_noise],
                "copies": est.copies,
                "seed": est.seed,
            }
            arrays[f"alpha_{name}"] = np.asarray(est.alpha, dtype=np.float64)
        meta = {
            "kind": STATE_KIND,
            "version": STATE_VERSION,
            "fitted_on": self.fitted_on,
            "data_fingerprint": self.data_fingerprint,
            "features": features_meta(self.window),
            "variants": variants,
        }
        arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True))
        write_npz(path, arrays)
        return path

    @classmethod
    def load(cls, path: Path) -> ReferenceState:
        """Read a state written by :meth:`save`; :class:`ReferenceStateError` for anything wrong with it."""
        from sim.files import read_npz

        arrays = read_npz(path, ReferenceStateError, "a reference-estimator state (.npz)")
        try:
            meta = json.loads(str(arrays["metadata"]))
        except (KeyError, ValueError):
            raise ReferenceStateError(path, "no JSON 'metadata' entry: not a reference-estimator state") from None
        if not isinstance(meta, dict) or meta.get("kind") != STATE_KIND:
            raise ReferenceStateError(path, "not a reference-estimator state (its metadata names no such kind)")
        if meta.get("version") != STATE_VERSION:
            raise ReferenceStateError(path, f"state version {meta.get('version')!r}, expected {STATE_VERSION}")
        window = _stored_window(meta.get("features"))
        if window is None:
            raise ReferenceStateError(
                path, f"fitted on features {meta.get('features')}, this version's are {FEATURES} (any closing_s)"
            )
        x, k, shape = (arrays.get(n) for n in ("features", "stiffness", "shape"))
        if x is None or k is None or shape is None:
            raise ReferenceStateError(path, "expected the arrays 'features', 'stiffness' and 'shape'")
        n_feat = n_windows(window) * (SENSED.stop - SENSED.start)
        if x.dtype != np.float64 or x.ndim != 2 or x.shape[1] != n_feat or k.shape != (len(x),):
            raise ReferenceStateError(path, f"expected features (N, {n_feat}) f8 and stiffness (N,), got {x.shape}")
        if shape.shape != (len(x),) or not np.isfinite(x).all() or not (k > 0).all():
            raise ReferenceStateError(path, "shape labels, features or stiffness do not fit one set of episodes")
        state = cls(x, k, shape.astype(int), meta.get("fitted_on") or {}, meta.get("data_fingerprint"), window=window)
        for name, v in (meta.get("variants") or {}).items():
            alpha = arrays.get(f"alpha_{name}")
            if alpha is None:
                raise ReferenceStateError(path, f"variant {name!r} has no 'alpha_{name}' array")
            try:
                noise = v["train_noise_log10_sigma"]
                est = ReferenceEstimator(
                    float(v["length_scale"]),
                    float(v["ridge"]),
                    None if noise is None else (float(noise[0]), float(noise[1])),
                    int(v["copies"]),
                    int(v["seed"]),
                    window,
                )
                state.estimators[name] = est.restore(x, k, state.shape, alpha)
            except (KeyError, TypeError, IndexError, ValueError) as err:
                raise ReferenceStateError(
                    path, f"variant {name!r} cannot be restored ({type(err).__name__}: {err})"
                ) from None
        return state


def _stored_window(meta: object) -> tuple[float, float] | None:
    """A state's pressing interval from its ``features`` metadata; None if it was read otherwise."""
    if not isinstance(meta, dict) or set(meta) != set(FEATURES):
        return None
    if meta["window_s"] != WINDOW_S or meta["channels"] != FEATURES["channels"]:
        return None
    window = meta["closing_s"]
    if not (isinstance(window, list) and len(window) == 2 and all(type(t) in (int, float) for t in window)):
        return None
    try:
        n_windows(window)
    except ValueError:
        return None
    return float(window[0]), float(window[1])
