"""The estimator (paper Fig. 5, Table 2): chunked observations -> LSTM -> belief heads.

``mu = MU_SCALE (mu_tilde + 1) / 2`` (eq. 11); ``log sigma^2`` and three shape logits come
from linear heads after dropout. Input normalisation lives in the module as buffers, so a
checkpoint carries it:

- ``"time"`` (default): subtract the training episodes' mean trajectory at the same time
  step, divide by the per-channel standard deviation of what is left. Every episode follows
  the same command profile, so the raw channels are dominated by the profile itself (about
  0.25 rad of spread) while stiffness moves a joint by a few hundredths of a radian; the
  residual exposes that signal. A pilot on 210 standard episodes (hidden 64, 540 steps)
  reached a stiffness MAE of 20 N/m with it and stayed at the prior (53 N/m) without.
- ``"channel"``: one mean and standard deviation per channel (the simplest reading of the
  paper).

``pool`` (default 1, the paper) averages each chunk's normalised samples in groups of
``pool`` before the LSTM, so a chunk of K samples enters as K / pool averaged samples: a
33 K / pool input (10x fewer input weights at pool = 10) that also averages out sensor noise.
It is a linear map with tied weights, so :meth:`Estimator.input_weight` gives the equivalent
(4 H, 33 K) matrix that streaming uses sample by sample.

``stiffness_space="log"`` (beyond the paper) reads eq. 11 in log k: the heads give the mean
``m = log(MU_SCALE) (mu_tilde + 1) / 2`` and the log-variance of log k, a lognormal belief,
and the model returns its mean and variance in N/m (:func:`stiffness_moments`), so everything
downstream sees the same Gaussian belief; training then takes eq. 10's NLL in log k
(:func:`percept.losses.nll_ce` with ``space="log"``). The grip window is a factor of k, and a
head in log k spends its resolution on relative error.

``zero_rest = R > 0`` (beyond the paper) zeroes the sensors causally before anything else:
for every sample t the running mean of q and q_dot over samples ``0 .. min(t, R - 1)`` is
subtracted, so after the first R samples every sample is read relative to the hand's own
rest posture. Table 1 commands 0 for the first 0.2 s (R = 200 samples, before any touch), so
a constant per-episode sensor offset (a joint calibration error) is removed up to the noise
of a 200-sample mean, and a noise-free episode changes by the rest posture's own drift only.
It is a per-sample causal filter, so streaming applies the same filter sample by sample.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from percept.chunking import DEFAULT_CHUNK
from percept.defaults import HIDDEN, POOL
from sim.constants import OBS_DIM, SENSED_SLICE

SENSED_DIM = SENSED_SLICE.stop  # q and q_dot lead each sample (y = [q, q_dot, q_cmd]); q_cmd is known exactly
REST_SAMPLES = 200  # Table 1: q_cmd = 0 for tau < 0.2 s, the hand at rest before the pre-touch
N_SHAPES = 3
MU_SCALE = 200.0  # eq. 11
MAX_CHUNKS = 44  # 2200 steps / K = 50: the episode length the time normalisation covers
NORMALISATIONS = ("time", "channel")
STIFFNESS_SPACES = ("linear", "log")  # what the mean head is linear in: k (eq. 11) or log k


@dataclass(frozen=True)
class EstimatorConfig:
    """Architecture of the estimator; stored as JSON beside the weights."""

    chunk: int = DEFAULT_CHUNK
    obs_dim: int = OBS_DIM
    hidden: int = HIDDEN
    layers: int = 1
    dropout: float = 0.5
    n_shapes: int = N_SHAPES
    variance_head: bool = True  # False for the eq. 13 baseline
    mu_scale: float = MU_SCALE
    normalisation: str = "time"
    max_chunks: int = MAX_CHUNKS
    pool: int = POOL  # samples averaged into one LSTM input sample within a chunk (1: the paper's 33 K input)
    stiffness_space: str = "linear"  # "log": eq. 11 in log k, a lognormal belief returned as its moments
    # Knots (N/m) of a piecewise-linear log-variance correction in the predicted mean, fitted
    # after training (percept.calibration); () for none.
    variance_knots: tuple[float, ...] = ()
    # Knots (N/m) of a piecewise-linear shift of the predicted mean, mu += b(mu), fitted after
    # training on held-out episodes (percept.calibration); () for none.
    mean_knots: tuple[float, ...] = ()
    # Samples at rest whose running mean of q and q_dot is subtracted from every sample (causal
    # sensor zeroing; REST_SAMPLES for Table 1); 0 reads the sensors as they are (the paper).
    zero_rest: int = 0

    def __post_init__(self) -> None:
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"unknown normalisation {self.normalisation!r}; expected one of {NORMALISATIONS}")
        if self.stiffness_space not in STIFFNESS_SPACES:
            raise ValueError(f"unknown stiffness_space {self.stiffness_space!r}; expected one of {STIFFNESS_SPACES}")
        if self.stiffness_space == "log" and not self.variance_head:
            raise ValueError("stiffness_space='log' needs the variance head (the eq. 13 baseline is linear in k)")
        for name in ("chunk", "obs_dim", "hidden", "layers", "n_shapes", "max_chunks", "pool"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"EstimatorConfig.{name}={v!r} must be an integer >= 1")
        if isinstance(self.zero_rest, bool) or not isinstance(self.zero_rest, int) or self.zero_rest < 0:
            raise ValueError(f"EstimatorConfig.zero_rest={self.zero_rest!r} must be an integer >= 0 (samples)")
        if self.chunk % self.pool:
            raise ValueError(f"EstimatorConfig.pool={self.pool} must divide the chunk length {self.chunk}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"EstimatorConfig.dropout={self.dropout} must lie in [0, 1)")
        if not (math.isfinite(self.mu_scale) and self.mu_scale > 0):
            raise ValueError(f"EstimatorConfig.mu_scale={self.mu_scale} must be finite and > 0")
        for name in ("variance_knots", "mean_knots"):
            knots = tuple(float(x) for x in getattr(self, name))
            object.__setattr__(self, name, knots)  # JSON gives a list
            if knots and (
                len(knots) < 2 or not all(math.isfinite(x) for x in knots) or list(knots) != sorted(set(knots))
            ):
                raise ValueError(f"EstimatorConfig.{name}={knots} must be >= 2 finite, strictly increasing values")

    @property
    def input_dim(self) -> int:
        """Length of one chunk vector, 33 K."""
        return self.chunk * self.obs_dim

    @property
    def lstm_input_dim(self) -> int:
        """Length of the LSTM's input per chunk, 33 K / pool."""
        return self.input_dim // self.pool

    def to_dict(self) -> dict:
        """Plain data for JSON."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EstimatorConfig:
        """Inverse of to_dict; unknown keys are refused."""
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown EstimatorConfig keys {sorted(unknown)}")
        return cls(**d)


class Estimator(nn.Module):
    """LSTM over chunks with Gaussian-stiffness and categorical-shape heads."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig()) -> None:
        super().__init__()
        self.config = config
        rows = config.max_chunks if config.normalisation == "time" else 1
        self.register_buffer("obs_mean", torch.zeros(rows, config.input_dim))
        self.register_buffer("obs_std", torch.ones(config.obs_dim))
        # log of a per-chunk variance scale fitted after training on held-out objects
        # (percept.calibration); 0 = the network's own variance.
        self.register_buffer("log_var_offset", torch.zeros(config.max_chunks))
        if config.variance_knots:
            # log-variance correction at each knot of the predicted mean (linear between, flat outside)
            self.register_buffer("variance_knots", torch.tensor(config.variance_knots, dtype=torch.float32))
            self.register_buffer("log_var_at_knots", torch.zeros(len(config.variance_knots)))
        if config.mean_knots:
            # shift of the predicted mean at each knot of the network's own mean (linear between, flat outside)
            self.register_buffer("mean_knots", torch.tensor(config.mean_knots, dtype=torch.float32))
            self.register_buffer("mean_shift_at_knots", torch.zeros(len(config.mean_knots)))
        self.lstm = nn.LSTM(config.lstm_input_dim, config.hidden, num_layers=config.layers, batch_first=True)
        self.dropout = nn.Dropout(config.dropout)
        self.mu_head = nn.Linear(config.hidden, 1)
        self.log_var_head = nn.Linear(config.hidden, 1) if config.variance_head else None
        self.shape_head = nn.Linear(config.hidden, config.n_shapes)

    def set_normalisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Set the statistics of the training chunks.

        ``mean`` is (max_chunks, 33 K) for ``"time"`` normalisation or (33,) for
        ``"channel"``; ``std`` is (33,), floored at 1e-6.
        """
        cfg = self.config
        mean, std = torch.as_tensor(mean, dtype=torch.float32), torch.as_tensor(std, dtype=torch.float32)
        want = (cfg.max_chunks, cfg.input_dim) if cfg.normalisation == "time" else (cfg.obs_dim,)
        if mean.shape != want or std.shape != (cfg.obs_dim,):
            raise ValueError(
                f"normalisation must have shapes {want} and ({cfg.obs_dim},), got {tuple(mean.shape)}"
                f" and {tuple(std.shape)}"
            )
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all()):
            raise ValueError("normalisation statistics must be finite")
        self.obs_mean.copy_(
            mean.reshape(self.obs_mean.shape) if cfg.normalisation == "time" else mean.repeat(cfg.chunk)[None]
        )
        self.obs_std.copy_(std.clamp_min(1e-6))

    def normalise(self, chunks: torch.Tensor, start: int = 0) -> torch.Tensor:
        """Standardise (B, L, 33 K) chunks whose first chunk is chunk ``start`` of its episode."""
        cfg = self.config
        mean = self.obs_mean
        if cfg.normalisation == "time":
            stop = start + chunks.shape[-2]
            if stop > cfg.max_chunks:
                raise ValueError(f"chunk {stop - 1} is past the {cfg.max_chunks} chunks of the training episodes")
            mean = mean[start:stop]
        return (chunks - mean) / self.obs_std.repeat(cfg.chunk)

    def pooled(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, 33 K) normalised chunks -> (B, L, 33 K / pool): means of ``pool`` consecutive samples."""
        cfg = self.config
        if cfg.pool == 1:
            return x
        return x.reshape(*x.shape[:-1], cfg.chunk // cfg.pool, cfg.pool, cfg.obs_dim).mean(-2).flatten(-2)

    def input_weight(self) -> torch.Tensor:
        """The (4 H, 33 K) matrix W with ``W x = W_ih pooled(x)`` for a normalised chunk ``x``."""
        cfg = self.config
        w = self.lstm.weight_ih_l0
        if cfg.pool == 1:
            return w
        groups = w.reshape(w.shape[0], cfg.chunk // cfg.pool, 1, cfg.obs_dim) / cfg.pool
        return groups.expand(-1, -1, cfg.pool, -1).reshape(w.shape[0], cfg.input_dim)

    def forward(
        self,
        chunks: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor] | None = None,
        start: int = 0,
        rest_zeroed: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Map raw chunks (B, L, 33 K) to (mu, log_var, logits, state).

        mu and log_var are (B, L) in N/m and log (N/m)^2, logits (B, L, C); log_var is None
        without a variance head. ``state`` carries the LSTM across calls (streaming), with
        ``start`` the episode index of the first chunk given. A model with ``zero_rest`` zeroes
        its sensors here, from the episode's first chunk; a caller that streams later chunks
        applies :func:`zero_at_rest`'s filter itself and passes ``rest_zeroed=True``.
        """
        if chunks.ndim != 3 or chunks.shape[-1] != self.config.input_dim:
            raise ValueError(
                f"chunks must have shape (batch, chunks, {self.config.input_dim}), got {tuple(chunks.shape)}"
            )
        if self.config.zero_rest and not rest_zeroed:
            if start != 0:
                raise ValueError("a model that zeroes its sensors at rest needs its episode from chunk 0")
            chunks = zero_rest_chunks(chunks, self.config)
        h, state = self.lstm(self.pooled(self.normalise(chunks, start)), state)
        h = self.dropout(h)
        raw_log_var = self.log_var_head(h).squeeze(-1) if self.log_var_head is not None else None
        mu, log_var = stiffness_moments(self.mu_head(h).squeeze(-1), raw_log_var, self.config, torch)
        if self.config.mean_knots:
            mu = mu + interp_knots(mu, self.mean_knots, self.mean_shift_at_knots)
        if log_var is not None:
            idx = torch.arange(start, start + chunks.shape[1], device=chunks.device)
            log_var = log_var + self.log_var_offset[idx.clamp_max(self.config.max_chunks - 1)]
            if self.config.variance_knots:
                log_var = log_var + self.mean_correction(mu)
        return mu, log_var, self.shape_head(h), state

    def mean_correction(self, mu: torch.Tensor) -> torch.Tensor:
        """The calibrated log-variance term at predicted means ``mu`` (np.interp semantics)."""
        return interp_knots(mu, self.variance_knots, self.log_var_at_knots)


def zero_at_rest(samples: torch.Tensor, rest: int) -> torch.Tensor:
    """(..., T, 33) samples with q and q_dot read relative to their running mean at rest.

    Sample t has the mean of samples ``0 .. min(t, rest - 1)`` subtracted from its sensed
    channels (a causal filter; summed in float64, as streaming sums).
    """
    if rest <= 0:
        return samples
    steps = samples.shape[-2]
    n = min(rest, steps)
    head = samples[..., :n, :SENSED_DIM].double()
    counts = torch.arange(1, n + 1, dtype=torch.float64, device=samples.device)[:, None]
    mean = torch.cumsum(head, dim=-2) / counts
    offset = torch.cat([mean, mean[..., -1:, :].expand(*mean.shape[:-2], steps - n, SENSED_DIM)], dim=-2)
    out = samples.clone()
    out[..., :SENSED_DIM] = (samples[..., :SENSED_DIM].double() - offset).to(samples.dtype)
    return out


def zero_rest_chunks(chunks: torch.Tensor, config: EstimatorConfig) -> torch.Tensor:
    """:func:`zero_at_rest` on raw chunks (B, L, 33 K) of whole episodes (from chunk 0)."""
    if not config.zero_rest:
        return chunks
    b, lam, _ = chunks.shape
    samples = chunks.reshape(b, lam * config.chunk, config.obs_dim)
    return zero_at_rest(samples, config.zero_rest).reshape(b, lam, config.input_dim)


def stiffness_moments(mu_tilde, raw_log_var, config: EstimatorConfig, xp):
    """The heads' outputs -> (mean in N/m, log variance in (N/m)^2), before any calibration.

    ``xp`` is ``torch`` or ``numpy`` (the batch pass and the NumPy streaming step share this).
    Linear (eq. 11): ``mu = MU_SCALE (mu_tilde + 1) / 2`` and the variance head as it is. Log:
    ``m = log(MU_SCALE) (mu_tilde + 1) / 2`` and ``s^2 = exp(raw)`` describe log k; the
    lognormal's mean is ``exp(m + s^2 / 2)`` and its variance ``(exp(s^2) - 1) exp(2 m + s^2)``.
    """
    if config.stiffness_space == "linear":
        return config.mu_scale * (mu_tilde + 1.0) / 2.0, raw_log_var
    m = math.log(config.mu_scale) * (mu_tilde + 1.0) / 2.0
    s2 = xp.exp(raw_log_var)
    return xp.exp(m + 0.5 * s2), xp.log(xp.expm1(s2)) + 2.0 * m + s2


def log_space_moments(mu, log_var, xp):
    """Inverse of the lognormal moments: (mean of log k, variance of log k) from N/m moments."""
    s2 = xp.log1p(xp.exp(log_var) / mu**2)
    return xp.log(mu) - 0.5 * s2, s2


def interp_knots(x: torch.Tensor, knots: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Piecewise-linear interpolation of ``values`` at ``x`` (np.interp semantics: flat outside)."""
    x = x.clamp(knots[0], knots[-1])
    i = torch.searchsorted(knots, x.contiguous(), right=True).clamp(1, len(knots) - 1)
    x0, x1 = knots[i - 1], knots[i]
    w = (x - x0) / (x1 - x0)
    return values[i - 1] * (1.0 - w) + values[i] * w
