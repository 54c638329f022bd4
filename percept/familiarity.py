"""Familiarity: how unlike its training data an episode is, and the belief that follows.

An estimator trained on one distribution of objects and sensors keeps answering, with the
same confidence, on inputs it has never seen (a bigger object, a joint offset): its
variance head only knows the noise it was trained on. This module adds what it does not
know, in two parts.

**Shift score.** Each chunk ``l`` of an episode is summarised by the chunk means of its q
and q_dot channels (after the model's own rest zeroing, :func:`percept.model.zero_at_rest`),
each scaled by the spread of the reference episodes at that chunk (floored at
``std_floor``). The squared distance of an episode's feature prefix (chunks ``0..l``) to
each of ``M`` reference training episodes is a running sum over chunks, so it streams at
``O(M F)`` per chunk. The score is

    s_l = sqrt( max(mean over the n nearest references of D^2_l - N_l, 0) / typical_l )

with ``typical_l`` the median of the same mean over episodes of the training distribution
that are not in the reference set (those training held out), but at least
``TYPICAL_FLOOR (l + 1) F``: at rest, before any touch, every training episode reads the same
and the median is 0, so a few hundredths of a ``std_floor`` per feature and chunk still count
as familiar there. ``s`` is
about 1 on familiar inputs and grows with the distance; it is a nearest-neighbour distance on the curved
manifold the training data span over k, size and pose, not a distance to one Gaussian.

``N_l`` is what white sensor noise adds to ``D^2_l`` in expectation (the references are
noise-free): the episode's own noise variance, read causally from first differences of its q
and q_dot samples at rest (Table 1's first 0.2 s, where the hand does not move; the variance
of a difference of two white samples is twice theirs), times the variance a chunk mean keeps
of it. Noise the model was trained to ignore thus adds nothing to the score on average.

**Epistemic belief.** ``w(s) = 1 / (1 + (s0 / (s - s_min))^a)`` above ``s_min`` and 0 at or
below it is read as the probability that the network's belief is uninformed, the truth then
a draw from the training prior (m0, v0, p0). The estimate stays the network's mean; its
variance becomes the expected squared error of that mean under the mixture (its second
moment about ``mu``)::

    mu'  = mu
    var' = (1 - w) var + w (v0 + (mu - m0)^2)
    p'   = (1 - w_c) p + w_c p0        (its own a_c, s0_c)

so the farther an input lies from everything the model was trained on, the closer its
variance comes to what the prior and the distance of the reading from the prior mean imply,
and a familiar one keeps the network's belief exactly. ``s_min`` is the flag threshold (the
98th percentile of the familiar validation scores): a smooth ``w`` fitted by likelihood on
familiar and shifted episodes together also widened every familiar belief a little, which
for the sharp beliefs of soft objects is a lot (``standard``: mean z^2 0.20 on ``val``). With
``keep_mean=False`` the belief is instead the moment-matched mixture itself (``mu' = (1 - w)
mu + w m0``, ``var' = (1 - w) var + w v0 + w (1 - w) (mu - m0)^2``): better calibrated far from
the data on validation, but its sigma no longer ranks the errors there (every far input
returns to the same prior), which the paper's r measures. ``a`` and
``s0`` are fitted by maximum likelihood of the final-chunk belief (Gaussian NLL of k; shape
NLL for ``a_c``, ``s0_c``) on validation episodes that the caller constructs (familiar and
shifted ones), never on a test split. A fit that finds no gain leaves ``w`` near 0: whether
the shape probabilities should flatten is measured, not assumed.

**Size reading.** A model trained on one size finds a smaller stiff object familiar: in its
inputs it lies inside the fan of normal soft ones. An optional second part of the score,
:class:`percept.size_reading.SizeReading`, reads the object's scale from the same chunk means
(fitted on episodes of other sizes) and scores how far it lies outside the model's training
scales, ``z`` (a standard normal deviation). The shift score is then ``max(s_knn, z / u)``,
``u`` chosen on familiar validation episodes so that the two parts raise about as many false
alarms there (``size_unit``).

**Size-aware variance.** Off its size such a model's reading saturates, and its error follows
its own mean and the read scale, not the prior's spread about the mean. With an optional
:class:`percept.size_variance.SizeVariance` the prior part ``v0 + (mu - m0)^2`` is replaced,
wherever the episode's read scale lies inside the reference's, by ``V(mu, s_hat)``: the mean
squared error of the nearest flagged validation episodes in (mu, s_hat) (form ``mixture``);
or, for a model whose map widens flagged beliefs only a little, a flagged belief's variance is
max(network variance, V) (form ``floor``).

Everything is NumPy; it is stored beside a checkpoint as ``familiarity.npz`` (arrays and a
JSON metadata entry, no pickle), which the checkpoint's loaders pick up.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from percept.defaults import NEIGHBOURS, STD_FLOOR
from percept.model import REST_SAMPLES, SENSED_DIM
from percept.size_reading import SizeReading, chunk_noise_cov
from percept.size_variance import SizeVariance

FEATURES = ("sensors", "q", "q_dot")
"""Channels a chunk is summarised by: q and q_dot (``sensors``), or one of them."""
FAMILIARITY_FILE = "familiarity.npz"
FAMILIARITY_VERSION = 4
# 1: without a size reading; 2: without a size-aware variance; 3: its mixture form only
READABLE_VERSIONS = (1, 2, 3, 4)
_N_DOF = SENSED_DIM // 2
_CHANNELS = {"sensors": slice(0, SENSED_DIM), "q": slice(0, _N_DOF), "q_dot": slice(_N_DOF, SENSED_DIM)}
_NLL_CONST = 0.5 * math.log(2 * math.pi)
TYPICAL_FLOOR = 0.05  # floor of the typical squared distance per feature and chunk, in std_floor units
CANDIDATES = 64
"""References a stream keeps as candidates for the nearest when a chunk completes (:class:`FamiliarityStream`)."""
LR_THRESHOLD = 0.5 * 5.991  # half the chi-square(2) 95 % quantile: the log-likelihood gain a fit must show


@dataclass(frozen=True)
class FamiliarityConfig:
    """How the shift score is computed.

    Attributes:
        features: Which sensed channels summarise a chunk (one of :data:`FEATURES`).
        neighbours: Nearest reference episodes averaged (n).
        std_floor: Floor on each feature's reference spread (rad, rad/s): at rest every
            training episode reads the same, and a zero spread would turn sensor noise
            into an infinite distance.
        max_reference: Most reference episodes kept (a seeded subset beyond it).
        noise_rest: Samples at the start of an episode where the hand is at rest, from which
            its white-noise level is read (Table 1: 200); 0 turns the noise correction off.
    """

    features: str = "sensors"
    neighbours: int = NEIGHBOURS
    std_floor: float = STD_FLOOR
    max_reference: int = 2000
    noise_rest: int = REST_SAMPLES

    def __post_init__(self) -> None:
        if isinstance(self.noise_rest, bool) or not isinstance(self.noise_rest, int) or self.noise_rest < 0:
            raise ValueError(f"noise_rest={self.noise_rest!r} must be an integer >= 0 (samples)")
        if self.features not in FEATURES:
            raise ValueError(f"unknown familiarity features {self.features!r}; expected one of {FEATURES}")
        if isinstance(self.neighbours, bool) or not isinstance(self.neighbours, int) or self.neighbours < 1:
            raise ValueError(f"neighbours={self.neighbours!r} must be an integer >= 1")
        if not (math.isfinite(self.std_floor) and self.std_floor > 0):
            raise ValueError(f"std_floor={self.std_floor!r} must be a finite value > 0")
        if isinstance(self.max_reference, bool) or not isinstance(self.max_reference, int) or self.max_reference < 2:
            raise ValueError(f"max_reference={self.max_reference!r} must be an integer >= 2")


@dataclass(frozen=True)
class EpistemicMap:
    """``w(s) = 1 / (1 + (s0 / (s - s_min))^a)`` above ``s_min`` (0 below) for the stiffness and the shape.

    a = 0 turns it off.

    ``keep_mean``: the estimate stays the network's mean (module docstring); False moves it
    toward the prior mean with the mixture.
    """

    a: float = 0.0
    s0: float = 1.0
    a_shape: float = 0.0
    s0_shape: float = 1.0
    keep_mean: bool = True
    s_min: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.keep_mean, bool):
            raise ValueError(f"EpistemicMap.keep_mean={self.keep_mean!r} must be True or False")
        for name in ("a", "s0", "a_shape", "s0_shape", "s_min"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)) or v < 0 or (name.startswith("s0") and v <= 0):
                raise ValueError(f"EpistemicMap.{name}={v!r} must be finite and {'> 0' if 's0' in name else '>= 0'}")

    @staticmethod
    def weight(s: np.ndarray, a: float, s0: float, s_min: float = 0.0) -> np.ndarray:
        """The prior's weight ``w(s)`` in [0, 1) (0 where a = 0 and wherever s <= s_min)."""
        s = np.asarray(s, dtype=float)
        if a == 0.0:
            return np.zeros_like(s)
        excess = s - s_min
        # 1 / (1 + exp(a (log s0 - log excess))), written to stay finite as excess -> 0
        w = 0.5 * (1.0 + np.tanh(0.5 * a * (np.log(np.maximum(excess, 1e-300)) - math.log(s0))))
        return np.where(excess > 0.0, w, 0.0)


@dataclass(frozen=True)
class Prior:
    """The training prior a model returns to when it does not know (``prior`` of a checkpoint)."""

    k_mean: float
    k_var: float
    shape_probs: tuple[float, ...]

    @classmethod
    def from_meta(cls, meta: dict) -> Prior:
        """The prior a checkpoint's ``config.json`` records."""
        p = meta["prior"]
        return cls(float(p["k_mean"]), float(p["k_var"]), tuple(float(x) for x in p["shape_probs"]))


def rest_noise_var(obs: np.ndarray, chunk: int, rest: int = REST_SAMPLES) -> np.ndarray:
    """(N, T, 33) observations -> (N, L, 2): the white-noise variance of q and of q_dot at chunk l.

    Read causally from the samples at rest up to the end of chunk l: half the mean squared
    first difference, pooled over the 11 channels of each group.
    """
    obs = np.asarray(obs, dtype=np.float64)
    lam = obs.shape[1] // chunk
    n = min(rest, lam * chunk)
    if n < 2:
        raise ValueError(f"the noise level needs >= 2 samples at rest, got rest={rest} of {obs.shape[1]}")
    d2 = np.diff(obs[:, :n, :SENSED_DIM], axis=1) ** 2  # (N, n - 1, 22)
    groups = np.stack([d2[..., :_N_DOF].mean(-1), d2[..., _N_DOF:].mean(-1)], axis=-1)  # (N, n - 1, 2)
    cum = np.cumsum(groups, axis=1)
    ends = np.minimum((np.arange(lam) + 1) * chunk, n) - 1  # differences available at each chunk's end
    taken = np.maximum(ends, 1)
    var = cum[:, taken - 1] / taken[None, :, None] / 2.0
    var[:, ends == 0] = 0.0  # a one-sample first chunk has no difference yet: no noise known (as streamed)
    return var


def noise_keep(chunk: int, n_chunks: int, zero_rest: int) -> np.ndarray:
    """(L,) the share of a white sample's variance that chunk l's feature keeps.

    A chunk mean keeps 1/K; with rest zeroing each sample also loses its running rest mean, a
    linear combination of earlier samples: the diagonal of :func:`percept.size_reading.chunk_noise_cov`.
    """
    return np.diag(chunk_noise_cov(chunk, n_chunks, zero_rest)).copy()


def chunk_features(obs: np.ndarray, chunk: int, zero_rest: int, features: str) -> np.ndarray:
    """(N, T, 33) observations -> (N, L, F) chunk means of the chosen sensed channels.

    The model's rest zeroing is applied first (``zero_rest`` samples; 0 for none), so the
    score sees what the network sees. A last partial chunk is dropped (streaming emits none).
    """
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[2] < SENSED_DIM:
        raise ValueError(f"observations must have shape (N, T, 33), got {obs.shape}")
    lam = obs.shape[1] // chunk
    if lam < 1:
        raise ValueError(f"episodes of {obs.shape[1]} samples are shorter than one chunk ({chunk})")
    x = obs[:, : lam * chunk, :SENSED_DIM]
    if zero_rest:
        n = min(zero_rest, x.shape[1])
        mean = np.cumsum(x[:, :n], axis=1) / np.arange(1, n + 1)[None, :, None]
        x = x.copy()
        x[:, :n] -= mean
        x[:, n:] -= mean[:, -1:]
    means = x.reshape(len(x), lam, chunk, SENSED_DIM).mean(2)
    return means[..., _CHANNELS[features]]


class Familiarity:
    """Shift scores against a reference set of training episodes, and the epistemic map.

    Build with :meth:`fit`; :meth:`scores` scores whole episodes, :meth:`stream` chunk by
    chunk (the same numbers), :meth:`apply` widens beliefs by the epistemic map.
    """

    def __init__(
        self,
        config: FamiliarityConfig,
        chunk: int,
        zero_rest: int,
        reference: np.ndarray,
        scale: np.ndarray,
        typical: np.ndarray,
        prior: Prior,
        epistemic: EpistemicMap = EpistemicMap(),
        fitted: dict | None = None,
        size: SizeReading | None = None,
        size_unit: float = 1.0,
        size_variance: SizeVariance | None = None,
    ) -> None:
        lam, f = scale.shape
        if reference.ndim != 3 or reference.shape[1:] != (lam, f) or typical.shape != (lam,):
            raise ValueError(
                f"familiarity arrays do not fit: reference {reference.shape}, scale {scale.shape},"
                f" typical {typical.shape}"
            )
        if not (np.isfinite(reference).all() and np.isfinite(scale).all() and (scale > 0).all()):
            raise ValueError("familiarity reference and scale must be finite, the scale > 0")
        if not (np.isfinite(typical).all() and (typical > 0).all()):
            raise ValueError("familiarity typical distances must be finite and > 0")
        if len(reference) < config.neighbours:
            raise ValueError(f"{len(reference)} reference episodes, fewer than neighbours={config.neighbours}")
        self.config, self.chunk, self.zero_rest = config, int(chunk), int(zero_rest)
        self.reference = np.ascontiguousarray(reference / scale, dtype=np.float64)  # scaled once
        # per chunk: references as (M, F) blocks and their squared norms, for |z - r|^2 = |z|^2 - 2 z.r + |r|^2
        self._ref_blocks = np.ascontiguousarray(self.reference.transpose(1, 0, 2))  # (L, M, F)
        self._ref_norm2 = (self._ref_blocks**2).sum(-1)  # (L, M)
        self.scale, self.typical, self.prior, self.epistemic = scale, typical, prior, epistemic
        self.fitted = dict(fitted or {})
        self.keep = noise_keep(self.chunk, lam, self.zero_rest)
        if size is not None and size.n_chunks < lam:
            raise ValueError(f"the size reading covers {size.n_chunks} chunks, the reference {lam}")
        if not (isinstance(size_unit, (int, float)) and math.isfinite(size_unit) and size_unit > 0):
            raise ValueError(f"size_unit={size_unit!r} must be a finite value > 0")
        self.size, self.size_unit = size, float(size_unit)
        if size_variance is not None and size is None:
            raise ValueError("a size-aware variance needs a size reading (it is indexed by the read scale)")
        self.size_variance = size_variance

    @property
    def n_chunks(self) -> int:
        """Chunks the reference covers."""
        return int(self.scale.shape[0])

    # --- construction ---

    @classmethod
    def fit(
        cls,
        train_obs: np.ndarray,
        heldout_obs: np.ndarray,
        *,
        chunk: int,
        zero_rest: int,
        prior: Prior,
        config: FamiliarityConfig = FamiliarityConfig(),
        seed: int = 0,
    ) -> Familiarity:
        """Reference features from training episodes; the typical distance from held-out ones.

        ``heldout_obs`` are episodes of the training distribution that are not references
        (the episodes training held out of its split), so their distances are what a
        familiar input scores.
        """
        ref = chunk_features(train_obs, chunk, zero_rest, config.features)
        if len(ref) > config.max_reference:
            keep = np.sort(np.random.default_rng([seed, 23]).choice(len(ref), config.max_reference, replace=False))
            ref = ref[keep]
        scale = np.maximum(ref.std(0), config.std_floor)
        fam = cls(config, chunk, zero_rest, ref, scale, np.ones(ref.shape[1]), prior)
        held = fam.mean_knn_d2(chunk_features(heldout_obs, chunk, zero_rest, config.features))
        floor = TYPICAL_FLOOR * (np.arange(ref.shape[1]) + 1.0) * ref.shape[2]
        typical = np.maximum(np.median(held, axis=0), floor)
        return cls(config, chunk, zero_rest, ref, scale, typical, prior, fitted={"heldout_episodes": len(held)})

    def with_epistemic(self, epistemic: EpistemicMap, fitted: dict | None = None) -> Familiarity:
        """The same scores with another epistemic map."""
        return self.replace(epistemic=epistemic, fitted=self.fitted | (fitted or {}))

    def with_size(self, size: SizeReading | None, unit: float = 1.0, fitted: dict | None = None) -> Familiarity:
        """The same nearest-neighbour score with a size reading beside it (None: without)."""
        return self.replace(size=size, size_unit=unit, fitted=self.fitted | (fitted or {}))

    def replace(self, **changes) -> Familiarity:
        """The same references with other ``epistemic``, ``fitted``, ``size``, ``size_unit`` or ``size_variance``."""
        kw = dict(
            epistemic=self.epistemic, fitted=self.fitted, size=self.size, size_unit=self.size_unit,
            size_variance=self.size_variance,
        ) | changes  # fmt: skip
        ref = self.reference * self.scale
        return Familiarity(
            self.config, self.chunk, self.zero_rest, ref, self.scale, self.typical, self.prior, **kw
        )  # fmt: skip

    # --- scores ---

    def noise_d2(self, noise_var: np.ndarray) -> np.ndarray:
        """(N, L, 2) noise variances -> (N, L) what that noise adds to a prefix's D^2 in expectation."""
        lam = noise_var.shape[1]
        per_sample = np.repeat(noise_var, _N_DOF, axis=-1)[..., _CHANNELS[self.config.features]]  # (N, L, F)
        terms = per_sample * self.keep[None, :lam, None] / self.scale[None, :lam] ** 2
        return np.cumsum(terms.sum(-1), axis=1)

    def mean_knn_d2(self, feats: np.ndarray, batch: int = 16) -> np.ndarray:
        """(N, L, F) features -> (N, L) mean squared prefix distance to the nearest references."""
        lam = min(feats.shape[1], self.n_chunks)
        z = feats[:, :lam] / self.scale[:lam]
        n = self.config.neighbours
        out = np.empty((len(z), lam))
        for a in range(0, len(z), batch):
            q = z[a : a + batch]
            d2 = np.zeros((len(q), len(self.reference)))
            for lo in range(lam):
                ql = q[:, lo, :]
                d2 += (ql**2).sum(-1)[:, None] - 2.0 * ql @ self._ref_blocks[lo].T + self._ref_norm2[lo][None, :]
                out[a : a + len(q), lo] = np.partition(d2, n - 1, axis=1)[:, :n].mean(1)
        return out

    def scores(self, obs: np.ndarray) -> np.ndarray:
        """Shift score (N, L) of every chunk of (N, T, 33) episodes (at most about 1: familiar)."""
        return self.combine(*self.score_parts(obs))

    def scores_and_reads(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(N, L) shift scores and (N, L) read scales (None without a size reading), for :meth:`apply`."""
        knn, z, read = self.score_parts_with_reads(obs)
        return self.combine(knn, z), read

    def combine(self, knn: np.ndarray, size_z: np.ndarray | None) -> np.ndarray:
        """The shift score from its parts (:meth:`score_parts`): ``max(s_knn, z / size_unit)``."""
        return knn if size_z is None else np.maximum(knn, size_z / self.size_unit)

    def score_parts(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(N, L) nearest-neighbour scores and (N, L) size scores ``z`` (None without a size reading)."""
        return self.score_parts_with_reads(obs)[:2]

    def score_parts_with_reads(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(N, L) nearest-neighbour scores, size scores and read scales (the last two None without a size reading)."""
        sensed = chunk_features(obs, self.chunk, self.zero_rest, "sensors")
        if sensed.shape[1] > self.n_chunks:
            raise ValueError(f"episodes of {sensed.shape[1]} chunks are longer than the reference's {self.n_chunks}")
        d2 = self.mean_knn_d2(sensed[..., _CHANNELS[self.config.features]])
        noise = None
        if self.config.noise_rest:
            noise = rest_noise_var(obs, self.chunk, self.config.noise_rest)
            d2 = d2 - self.noise_d2(noise)
        knn = np.sqrt(np.maximum(d2, 0.0) / self.typical[: sensed.shape[1]])
        if self.size is None:
            return knn, None, None
        noise = np.zeros(sensed.shape[:2] + (2,)) if noise is None else noise
        return knn, *self.size.z(sensed, noise)

    def stream(self, candidates: int = CANDIDATES) -> FamiliarityStream:
        """A causal scorer fed one observation at a time (equal to :meth:`scores`; ``candidates``: its speed-up)."""
        return FamiliarityStream(self, candidates)

    # --- the epistemic belief ---

    def apply(
        self, mu: np.ndarray, var: np.ndarray, probs: np.ndarray, shift: np.ndarray, read: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Beliefs (mu, var, probs) widened by the epistemic map at shift scores ``shift``.

        ``read``: the read scales (:meth:`scores_and_reads`), which a size-aware variance
        needs; without them the prior's term is used.
        """
        size_variance = self.size_variance if read is not None else None
        return epistemic_belief(mu, var, probs, shift, self.prior, self.epistemic, read, size_variance)

    def apply_one(
        self, mu: float, var: float, probs: Sequence[float], shift: float, read: float | None = None
    ) -> tuple[float, float, tuple[float, ...]]:
        """:meth:`apply` of one belief in plain floats (:func:`epistemic_belief_one`)."""
        size_variance = self.size_variance if read is not None else None
        return epistemic_belief_one(mu, var, probs, shift, self.prior, self.epistemic, read, size_variance)

    def fit_epistemic(
        self,
        mu: np.ndarray,
        var: np.ndarray,
        probs: np.ndarray,
        k: np.ndarray,
        shape: np.ndarray,
        shift: np.ndarray,
        keep_mean: bool = True,
        s_min: float = 0.0,
    ) -> Familiarity:
        """Fit the epistemic map on final-chunk beliefs (N,) of validation episodes (w = 0 up to ``s_min``)."""
        emap, info = fit_epistemic_map(mu, var, probs, k, shape, shift, self.prior, keep_mean, s_min)
        return self.with_epistemic(emap, {"epistemic_fit": info})

    # --- storage ---

    def save(self, folder: Path) -> Path:
        """Write ``familiarity.npz`` into a checkpoint folder (atomically); return its path."""
        from sim.dataset import write_npz  # atomic, byte-reproducible, no pickle

        path = Path(folder) / FAMILIARITY_FILE
        meta = {
            "version": FAMILIARITY_VERSION,
            "config": asdict(self.config),
            "chunk": self.chunk,
            "zero_rest": self.zero_rest,
            "prior": asdict(self.prior),
            "epistemic": asdict(self.epistemic),
            "fitted": self.fitted,
        }
        arrays = {
            "reference": (self.reference * self.scale).astype(np.float32),
            "scale": self.scale.astype(np.float64),
            "typical": self.typical.astype(np.float64),
        }
        if self.size is not None:
            meta["size"] = {"features": self.size.features, "trained": list(self.size.trained), "unit": self.size_unit}
            arrays |= self.size.arrays()
        if self.size_variance is not None:
            meta["size_variance"] = {"neighbours": self.size_variance.neighbours, "form": self.size_variance.form}
            arrays |= self.size_variance.arrays()
        arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True))
        write_npz(path, arrays)
        return path

    @classmethod
    def load(cls, folder: Path) -> Familiarity | None:
        """The familiarity stored in a checkpoint folder, or None when it has none."""
        path = Path(folder) / FAMILIARITY_FILE
        if not path.exists():
            return None
        from percept.checkpoint import CheckpointError  # the checkpoint folder's error family

        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(str(arrays["metadata"]))
        except Exception as err:  # BadZipFile, EOFError, a pickle or text file, no metadata: all "not one"
            problem = f"not a familiarity file (npz with metadata): {type(err).__name__}: {err}"
            raise CheckpointError(path, problem) from None
        if not isinstance(meta, dict) or meta.get("version") not in READABLE_VERSIONS:
            found = meta.get("version") if isinstance(meta, dict) else type(meta).__name__
            raise CheckpointError(path, f"familiarity version {found!r}, expected one of {READABLE_VERSIONS}")
        try:
            prior = meta["prior"]
            size, unit = None, 1.0
            if "size" in meta:
                size = SizeReading.from_arrays(arrays, meta["size"]["features"], tuple(meta["size"]["trained"]))
                unit = float(meta["size"]["unit"])
            size_variance = None
            if "size_variance" in meta:
                sv = meta["size_variance"]
                size_variance = SizeVariance.from_arrays(arrays, sv["neighbours"], sv.get("form", "mixture"))
            return cls(
                FamiliarityConfig(**meta["config"]),
                meta["chunk"],
                meta["zero_rest"],
                arrays["reference"].astype(np.float64),
                arrays["scale"],
                arrays["typical"],
                Prior(prior["k_mean"], prior["k_var"], tuple(prior["shape_probs"])),
                EpistemicMap(**meta["epistemic"]),
                meta.get("fitted"),
                size,
                unit,
                size_variance,
            )
        except (KeyError, TypeError, ValueError) as err:
            problem = f"familiarity file with missing or bad entries: {type(err).__name__}: {err}"
            raise CheckpointError(path, problem) from None

    def check_model(self, chunk: int, zero_rest: int, folder: Path | str = "") -> None:
        """Refuse a familiarity built for another model's chunking or rest zeroing."""
        if (chunk, zero_rest) != (self.chunk, self.zero_rest):
            raise ValueError(
                f"{folder}: familiarity built for chunk {self.chunk}, zero_rest {self.zero_rest};"
                f" the model has chunk {chunk}, zero_rest {zero_rest}"
            )


class FamiliarityStream:
    """Chunk-by-chunk shift scores of one episode; :meth:`push` takes one (33,) observation.

    The push that completes a chunk is the latency a belief waits on, so it is left with as
    little as can be exact. The cross term ``-2 z.r`` with every reference is linear in the
    samples: one push early it is taken for all but the last sample, plus the last sample
    predicted as the one before it. The ``candidates`` references nearest with that
    prediction are set apart (their rows copied), and when the chunk completes only their
    distances are corrected for the residual ``e`` (the last sample less its prediction, a
    millisecond's change). Any other reference's distance moves by at most ``|e| |r|``
    (Cauchy-Schwarz), so if the nearest ``neighbours`` candidates all lie closer than the
    nearest other reference less ``|e| max |r|``, they are the nearest of all; otherwise
    every distance is corrected now. The remaining references' correction waits for the next
    push. The chunk's squared feature norm, the same for every reference, is kept as one
    running offset; it and the size reading are predicted one push early as well, their
    last-sample terms two more rows of the candidates' product. Every path gives the same
    numbers as :meth:`Familiarity.scores` (to rounding).
    """

    def __init__(self, fam: Familiarity, candidates: int = CANDIDATES) -> None:
        if not (isinstance(candidates, int) and candidates >= fam.config.neighbours):
            raise ValueError(f"candidates={candidates!r} must be an integer >= neighbours={fam.config.neighbours}")
        self.fam = fam
        self._channels = _CHANNELS[fam.config.features]
        # The noise term per chunk is noise_q c_q + noise_qdot c_qdot: sum keep / scale^2 over each group's channels.
        group = np.arange(SENSED_DIM)[self._channels] // _N_DOF
        per = np.asarray(fam.keep, dtype=float)[:, None] / np.asarray(fam.scale, dtype=float) ** 2
        self._noise_coef = np.stack([per[:, group == g].sum(1) for g in (0, 1)], 1).tolist()  # (chunks, 2)
        self._cross = 2.0 / (fam.chunk * fam.scale)  # (L, F): a sample's factor in -2 z.r
        self._to_z = 1.0 / (fam.chunk * fam.scale)  # (L, F): a chunk's sum -> its scaled mean z
        self._typical = np.asarray(fam.typical, dtype=float).tolist()
        self._ref_norm_max = np.sqrt(fam._ref_norm2.max(1)).tolist()  # (L,) max |r| per chunk
        self.candidates = min(candidates, len(fam.reference))
        # The size read-out's channels within the score's, if they are: then its reading's
        # last-sample term is one more row of the candidates' product (see _prepare).
        self._size_cols: slice | None = None
        if fam.size is not None:
            size_cols = fam.size.channels(np.arange(SENSED_DIM))
            if np.isin(size_cols, np.arange(SENSED_DIM)[self._channels]).all():
                first = self._channels.start or 0
                self._size_cols = slice(int(size_cols[0]) - first, int(size_cols[-1]) + 1 - first)
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self._sum = np.zeros(SENSED_DIM)
        self._rest = np.zeros(SENSED_DIM)
        self._rest_mean = np.zeros(SENSED_DIM)
        self._prev = None  # the previous sample at rest, for the noise estimate
        self._diff2 = np.zeros(SENSED_DIM)  # summed squared first differences at rest, per channel
        self._ndiff = 0
        self._noise = np.zeros(2)  # white-noise variance of q and of q_dot read so far
        self._noise_from = 0  # the differences it was read from
        self._noise_d2 = 0.0
        self._filled = 0
        self._steps = 0
        self._chunk = 0
        self._done: int | None = None  # a completed chunk whose mean is stored, and sum cleared, at the next push
        self._d2 = np.zeros(len(self.fam.reference))  # prefix distances less the running offset
        self._offset = 0.0  # the chunks' summed |z|^2, common to every reference
        self._predicted: np.ndarray | None = None  # the chunk's last sample as predicted one push early
        self._near: _Candidates | None = None  # set apart one push before a chunk completes
        self._pending: tuple[int, np.ndarray] | None = None  # (chunk, residual) not yet applied to every reference
        self.exact_by_candidates = 0  # chunks completed from the candidates alone
        self.exact_by_all = 0  # chunks whose bound did not hold: every distance corrected at once
        self._means = np.zeros((self.fam.n_chunks, SENSED_DIM))  # completed chunks' means, for the size reading
        self._size_partial: list[float] = []  # every read-out's reading of this chunk from the chunks before it
        self._size_choice: tuple[list[int], list[float]] | None = None  # per chunk: read-out, spread^2 at this noise
        self.read: float | None = None  # the last completed chunk's read scale (None without a size reading)

    def push(self, y: np.ndarray) -> float | None:
        """Add one observation; return the chunk's shift score when it completes one."""
        fam = self.fam
        if self._pending is not None:  # the last chunk's residual, for the references not among its candidates
            lo_done, e = self._pending
            self._d2 -= fam._ref_blocks[lo_done] @ e
            self._pending = None
        if self._done is not None:
            if fam.size is not None:
                np.multiply(self._sum, 1.0 / fam.chunk, out=self._means[self._done])
            self._sum[:] = 0.0
            self._done = None
        x = np.asarray(y, dtype=np.float64)[:SENSED_DIM]
        if self._steps < fam.config.noise_rest:
            if self._prev is not None:
                d = x - self._prev
                self._diff2 += d * d
                self._ndiff += 1
            self._prev = x.copy()  # not a view of the caller's buffer, which may be refilled
        if fam.zero_rest:
            if self._steps < fam.zero_rest:  # the rest mean so far; fixed after the rest
                self._rest += x
                self._rest_mean = self._rest / (self._steps + 1)
            x = x - self._rest_mean
        self._sum += x
        lo = self._chunk
        self._filled += 1
        self._steps += 1
        if self._filled == fam.chunk - 1 and lo < fam.n_chunks:
            self._prepare(lo, x)
        if self._filled < fam.chunk:
            return None
        if lo >= fam.n_chunks:
            raise ValueError(f"chunk {lo} is past the {fam.n_chunks} chunks of the familiarity reference")
        if self._predicted is None:  # a one-sample chunk has no early push
            self._d2 += fam._ref_norm2[lo]
            self._predicted = np.zeros(SENSED_DIM)
            self._near = None
        e = (x - self._predicted)[self._channels] * self._cross[lo]  # the last sample's residual term
        self._predicted = None
        ee = float(e @ e)
        near, self._near = self._near, None
        read = None
        if near is None:
            nearest = self._nearest_of_all(lo, e)
            z = self._sum[self._channels] * self._to_z[lo]
            z2 = float(z @ z)
        else:
            nearest, z2, read = self._nearest(lo, e, ee, near)
        self._offset += z2
        noise = self._noise
        if fam.config.noise_rest:
            if self._ndiff != self._noise_from:  # samples at rest came in: the noise level moved
                pooled = self._diff2.reshape(2, _N_DOF).sum(1)
                noise = self._noise = pooled / (2.0 * _N_DOF * max(self._ndiff, 1))
                self._noise_from = self._ndiff
                self._size_choice = None
            coef = self._noise_coef[lo]
            self._noise_d2 += float(noise[0]) * coef[0] + float(noise[1]) * coef[1]
        score = math.sqrt(max(nearest + self._offset - self._noise_d2, 0.0) / self._typical[lo])
        if fam.size is not None:
            if self._size_choice is None:
                self._size_choice = fam.size.choice_per_chunk(noise)
            if fam.chunk == 1:  # no early push
                self._size_partial = fam.size.partial_reads(self._means, lo).tolist()
            r, spread2 = self._size_choice[0][lo], self._size_choice[1][lo]
            if read is None or near.read_out != r:  # not predicted, or by another read-out
                read = fam.size.complete_read(self._size_partial[r], r, lo, self._sum * (1.0 / fam.chunk))
            self.read = read
            score = max(score, fam.size.excess_one(self.read) / math.sqrt(spread2) / fam.size_unit)
        self._done = lo
        self._filled = 0
        self._chunk += 1
        return score

    def _prepare(self, lo: int, x: np.ndarray) -> None:
        """One push before chunk ``lo`` completes: every distance with the last sample predicted as ``x``.

        The chunk's scaled mean z and the size reading are predicted too. Their last-sample
        terms are linear in the residual ``e`` as the distances' are (``z = z' + e / 2``, as
        the cross factor is twice z's scale), so they are two more rows of the candidates'
        product when the chunk completes.
        """
        fam = self.fam
        self._predicted = x.copy()
        self._d2 += fam._ref_norm2[lo]
        chunk_sum = (self._sum + x)[self._channels]
        self._d2 -= fam._ref_blocks[lo] @ (chunk_sum * self._cross[lo])
        k = self.candidates
        if k < len(self._d2):
            order = np.argpartition(self._d2, k)
            index, gap = order[:k], float(self._d2[order[k]])  # the nearest other reference's distance
        else:
            index, gap = np.arange(len(self._d2)), math.inf
        rows = np.zeros((len(index) + 2, self._cross.shape[1]))
        np.take(fam._ref_blocks[lo], index, axis=0, out=rows[:-2])
        z = rows[-2] = chunk_sum * self._to_z[lo]
        read, read_out = None, -1
        if fam.size is not None:
            self._size_partial = fam.size.partial_reads(self._means, lo).tolist()
            if self._size_choice is not None and self._size_cols is not None:
                read_out = self._size_choice[0][lo]
                mean = (self._sum + x) * (1.0 / fam.chunk)
                read = fam.size.complete_read(self._size_partial[read_out], read_out, lo, mean)
                cols = self._size_cols
                rows[-1, cols] = fam.size.weights[read_out, lo, lo] / (fam.chunk * self._cross[lo][cols])
        self._near = _Candidates(rows, self._d2[index], gap, float(z @ z), read, read_out)

    def _nearest(self, lo: int, e: np.ndarray, ee: float, near: _Candidates) -> tuple[float, float, float | None]:
        """(mean of the ``neighbours`` least prefix distances less the offset, |z|^2, size reading) given ``e``."""
        n = self.fam.config.neighbours
        corr = near.rows @ e
        z_term, read_term = corr[-2:].tolist()
        z2 = near.z2 + z_term + 0.25 * ee
        read = None if near.read is None else near.read + read_term
        least = np.sort(near.d2 - corr[:-2])[:n].tolist()
        if near.gap - math.sqrt(ee) * self._ref_norm_max[lo] >= least[-1]:
            self._pending = (lo, e)  # every distance's correction, at the next push
            self.exact_by_candidates += 1
            return sum(least) / n, z2, read
        return self._nearest_of_all(lo, e), z2, read

    def _nearest_of_all(self, lo: int, e: np.ndarray) -> float:
        """Every distance corrected for ``e`` now: the mean of the ``neighbours`` least (less the offset)."""
        n = self.fam.config.neighbours
        self._d2 -= self.fam._ref_blocks[lo] @ e
        self.exact_by_all += 1
        return float(np.partition(self._d2, n - 1)[:n].sum()) / n


@dataclass(frozen=True)
class _Candidates:
    """What :meth:`FamiliarityStream._prepare` sets apart for the push that completes a chunk.

    ``rows``: the candidate references' rows, then the predicted z and the size read-out's
    last-sample row (zeros without one); ``d2``: the candidates' predicted distances; ``gap``:
    the nearest other reference's; ``z2``: the predicted |z|^2; ``read``: the predicted size
    reading by read-out ``read_out`` (None, -1 where none is predicted).
    """

    rows: np.ndarray
    d2: np.ndarray
    gap: float
    z2: float
    read: float | None
    read_out: int


def epistemic_belief(
    mu: np.ndarray,
    var: np.ndarray,
    probs: np.ndarray,
    shift: np.ndarray,
    prior: Prior,
    emap: EpistemicMap,
    read: np.ndarray | None = None,
    size_variance: SizeVariance | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The moment-matched mixture of the network's belief and the prior (module docstring).

    With ``size_variance`` and the beliefs' read scales ``read`` (kept-mean maps only), the
    prior's term ``v0 + (mu - m0)^2`` gives way to ``V(mu, read)`` wherever that is defined
    (form ``mixture``), or a belief above the flag threshold gets the variance
    max(var, V(mu, read)) there (form ``floor``).
    """
    mu, var, shift = (np.asarray(a, dtype=float) for a in (mu, var, shift))
    probs = np.asarray(probs, dtype=float)
    w = EpistemicMap.weight(shift, emap.a, emap.s0, emap.s_min)
    wc = EpistemicMap.weight(shift, emap.a_shape, emap.s0_shape, emap.s_min)[..., None]
    m0, v0 = prior.k_mean, prior.k_var
    if emap.keep_mean:
        mu2 = mu
        spread = v0 + (mu - m0) ** 2
        local = None
        if size_variance is not None and read is not None:
            floor = size_variance.form == "floor"
            # V only matters where the map weighs in (mixture) or above the flag threshold (floor)
            flagged = np.broadcast_to((shift > emap.s_min) if floor else (w > 0.0), mu.shape)
            local = np.full(mu.shape, np.nan)
            local[flagged] = size_variance.second_moment(mu[flagged], np.broadcast_to(read, mu.shape)[flagged])
            if not floor:
                spread = np.where(np.isfinite(local), local, spread)
        var2 = (1.0 - w) * var + w * spread
        if local is not None and size_variance.form == "floor":
            var2 = np.where(np.isfinite(local), np.maximum(var, local), var2)
    else:
        mu2 = (1.0 - w) * mu + w * m0
        var2 = (1.0 - w) * var + w * v0 + w * (1.0 - w) * (mu - m0) ** 2
    probs2 = (1.0 - wc) * probs + wc * np.asarray(prior.shape_probs)
    return mu2, var2, probs2


def _weight_one(s: float, a: float, s0: float, s_min: float) -> float:
    """:meth:`EpistemicMap.weight` of one score, in plain floats (the streaming path)."""
    excess = s - s_min
    if a == 0.0 or excess <= 0.0:
        return 0.0
    return 0.5 * (1.0 + math.tanh(0.5 * a * (math.log(max(excess, 1e-300)) - math.log(s0))))


def epistemic_belief_one(
    mu: float,
    var: float,
    probs: Sequence[float],
    shift: float,
    prior: Prior,
    emap: EpistemicMap,
    read: float | None = None,
    size_variance: SizeVariance | None = None,
) -> tuple[float, float, tuple[float, ...]]:
    """:func:`epistemic_belief` of one belief in plain floats: the same numbers, without array overhead."""
    w = _weight_one(shift, emap.a, emap.s0, emap.s_min)
    wc = _weight_one(shift, emap.a_shape, emap.s0_shape, emap.s_min)
    m0, v0 = prior.k_mean, prior.k_var
    if emap.keep_mean:
        mu2 = mu
        spread = v0 + (mu - m0) ** 2
        local = math.nan
        floor = size_variance is not None and size_variance.form == "floor"
        if size_variance is not None and read is not None and ((shift > emap.s_min) if floor else (w > 0.0)):
            local = size_variance.second_moment_one(mu, read)
            if math.isfinite(local) and not floor:
                spread = local
        var2 = (1.0 - w) * var + w * spread
        if floor and math.isfinite(local):
            var2 = max(var, local)
    else:
        mu2 = (1.0 - w) * mu + w * m0
        var2 = (1.0 - w) * var + w * v0 + w * (1.0 - w) * (mu - m0) ** 2
    probs2 = tuple((1.0 - wc) * p + wc * q for p, q in zip(probs, prior.shape_probs, strict=True))
    return mu2, var2, probs2


def fit_epistemic_map(
    mu: np.ndarray,
    var: np.ndarray,
    probs: np.ndarray,
    k: np.ndarray,
    shape: np.ndarray,
    shift: np.ndarray,
    prior: Prior,
    keep_mean: bool = True,
    s_min: float = 0.0,
) -> tuple[EpistemicMap, dict]:
    """Maximum-likelihood (a, s0) and (a_shape, s0_shape) on final-chunk beliefs of N episodes.

    Each pair is fitted from several starts (L-BFGS over log a and log s0) and kept only if a
    likelihood-ratio test prefers it to the map turned off (two parameters, 5 % level: the
    summed log-likelihood must rise by more than :data:`LR_THRESHOLD`).
    """
    mu, var, k, shift = (np.asarray(a, dtype=float) for a in (mu, var, k, shift))
    probs, shape = np.asarray(probs, dtype=float), np.asarray(shape, dtype=int)
    n = len(mu)
    if not (mu.shape == var.shape == k.shape == shift.shape == (n,) and probs.shape[:1] == (n,) and n >= 4):
        raise ValueError(f"need matching (N,) beliefs, truths and scores of N >= 4 episodes, got {mu.shape}, {k.shape}")
    for name, arr in (("mu", mu), ("var", var), ("k", k), ("shift", shift), ("probs", probs)):
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} holds non-finite values")
    if (var <= 0).any() or (shift < 0).any():
        raise ValueError("variances must be > 0 and shift scores >= 0")
    above = shift > s_min
    log_s = np.log(shift[above] - s_min) if above.any() else np.zeros(1)  # where the fit's starts lie

    def k_nll(theta: np.ndarray | None) -> float:
        emap = EpistemicMap(keep_mean=keep_mean, s_min=s_min)
        if theta is not None:
            emap = EpistemicMap(a=math.exp(theta[0]), s0=math.exp(theta[1]), keep_mean=keep_mean, s_min=s_min)
        m2, v2, _ = epistemic_belief(mu, var, probs, shift, prior, emap)
        return float((0.5 * np.log(v2) + (k - m2) ** 2 / (2 * v2)).mean() + _NLL_CONST)

    def shape_nll(theta: np.ndarray | None) -> float:
        emap = EpistemicMap(s_min=s_min)
        if theta is not None:
            emap = EpistemicMap(a_shape=math.exp(theta[0]), s0_shape=math.exp(theta[1]), s_min=s_min)
        _, _, p2 = epistemic_belief(mu, var, probs, shift, prior, emap)
        return float(-np.log(np.clip(p2[np.arange(n), shape], 1e-12, 1.0)).mean())

    starts = [(math.log(a), q) for a in (1.0, 3.0, 8.0) for q in np.percentile(log_s, [50, 80, 95])]
    best = {}
    for name, fn in (("stiffness", k_nll), ("shape", shape_nll)):
        off = fn(None)  # the map turned off (w = 0)
        runs = [minimize(fn, np.array(s), method="L-BFGS-B", bounds=[(-3, 4), (-6, 8)]) for s in starts]
        run = min(runs, key=lambda r: r.fun)
        keep = n * (off - run.fun) > LR_THRESHOLD
        best[name] = {
            "a": float(math.exp(run.x[0])) if keep else 0.0,
            "s0": float(math.exp(run.x[1])) if keep else 1.0,
            "nll_off": off,
            "nll_fitted": float(run.fun) if keep else off,
        }
    emap = EpistemicMap(
        best["stiffness"]["a"], best["stiffness"]["s0"], best["shape"]["a"], best["shape"]["s0"], keep_mean, s_min
    )
    return emap, best | {"episodes": n}


def auroc(familiar: np.ndarray, shifted: np.ndarray) -> float:
    """Area under the ROC curve of a score separating ``shifted`` (positive) from ``familiar``.

    The Mann-Whitney statistic, ties counted half: the probability that a shifted episode
    scores above a familiar one.
    """
    a, b = np.asarray(familiar, dtype=float).ravel(), np.asarray(shifted, dtype=float).ravel()
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"need episodes of both kinds, got {len(a)} familiar and {len(b)} shifted")
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate([a, b]))
    return float((ranks[len(a) :].sum() - len(b) * (len(b) + 1) / 2) / (len(a) * len(b)))
