"""An ensemble of estimators: an equal-weight mixture, moment-matched to one belief.

Each member is a trained (and calibrated) :class:`~percept.model.Estimator`. Per chunk the
mixture of their beliefs becomes one Gaussian and one categorical (Lakshminarayanan et al.
2017, eq. 6)::

    mu = mean_i mu_i
    var = s h(mu) (mean_i var_i + mean_i (mu_i - mu)^2)   # spread between members adds variance
    p = mean_i p_i

``s = exp(log_var_scale)`` is one variance factor fitted on episodes that no member trained
on (:func:`fit_variance_factor`): members that each match their own held-out errors are
jointly under-confident once their disagreement is added (measured in docs/experiments).
``log h`` is piecewise linear in the mixture's mean between ``variance_knots`` (1 without
knots), fitted with ``s`` on the same episodes by likelihood
(:func:`percept.calibration.fit_ensemble_variance`): how much the disagreement overstates
the error depends on the stiffness (soft objects are read better than the members' spread
says).
The ensemble has the estimator's interface (``config.chunk``, ``forward`` returning mu,
log_var, logits and a state), so evaluation, streaming and checkpoints take either.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from percept.model import Estimator, EstimatorConfig, interp_knots

# Fields every member must share: they fix the input and the output of a chunk step.
SHARED_FIELDS = ("chunk", "obs_dim", "n_shapes", "max_chunks", "variance_head", "zero_rest")


@dataclass(frozen=True)
class EnsembleConfig:
    """The members' architectures; stored as JSON beside the weights."""

    members: tuple[EstimatorConfig, ...]
    variance_knots: tuple[float, ...] = ()  # N/m; the mixture's log-variance term h is linear between them

    def __post_init__(self) -> None:
        members = tuple(self.members)
        object.__setattr__(self, "members", members)
        knots = tuple(float(x) for x in self.variance_knots)
        object.__setattr__(self, "variance_knots", knots)
        if knots and (len(knots) < 2 or not all(np.isfinite(knots)) or bool(np.any(np.diff(knots) <= 0))):
            raise ValueError(f"variance_knots={knots!r} must be two or more finite, increasing stiffnesses (N/m)")
        if len(members) < 1 or not all(isinstance(m, EstimatorConfig) for m in members):
            raise ValueError(f"an ensemble needs >= 1 EstimatorConfig members, got {members!r}")
        for name in SHARED_FIELDS:
            values = {getattr(m, name) for m in members}
            if len(values) > 1:
                raise ValueError(f"ensemble members disagree on {name}: {sorted(values, key=str)}")
        if not members[0].variance_head:
            raise ValueError("ensemble members need a variance head (not the eq. 13 baseline)")

    # What every member shares (checked above), for code that takes either kind of model.
    @property
    def chunk(self) -> int:
        """Samples per chunk, K."""
        return self.members[0].chunk

    @property
    def obs_dim(self) -> int:
        """Values per observation, 33."""
        return self.members[0].obs_dim

    @property
    def input_dim(self) -> int:
        """Length of one chunk vector, 33 K."""
        return self.members[0].input_dim

    @property
    def n_shapes(self) -> int:
        """Shape classes."""
        return self.members[0].n_shapes

    @property
    def max_chunks(self) -> int:
        """Chunks the time normalisation covers."""
        return self.members[0].max_chunks

    @property
    def zero_rest(self) -> int:
        """Samples of the members' causal sensor zeroing (0: none)."""
        return self.members[0].zero_rest

    @property
    def variance_head(self) -> bool:
        """Always True (checked above)."""
        return self.members[0].variance_head

    def to_dict(self) -> dict:
        """Plain data for JSON (``variance_knots`` only where there are knots)."""
        out = {"ensemble": [m.to_dict() for m in self.members]}
        return out | {"variance_knots": list(self.variance_knots)} if self.variance_knots else out

    @classmethod
    def from_dict(cls, d: dict) -> EnsembleConfig:
        """Inverse of to_dict."""
        if "ensemble" not in d or not set(d) <= {"ensemble", "variance_knots"}:
            raise ValueError(
                f"an ensemble config holds 'ensemble' and optionally 'variance_knots', got keys {sorted(d)}"
            )
        members = tuple(EstimatorConfig.from_dict(m) for m in d["ensemble"])
        return cls(members, tuple(d.get("variance_knots", ())))


def is_ensemble_config(d: dict) -> bool:
    """Whether a checkpoint's ``model`` entry describes an ensemble."""
    return "ensemble" in d


class Ensemble(nn.Module):
    """Equal-weight mixture of estimators (see the module docstring)."""

    def __init__(self, config: EnsembleConfig) -> None:
        super().__init__()
        self.config = config
        self.members = nn.ModuleList(Estimator(c) for c in config.members)
        self.register_buffer("log_var_scale", torch.zeros(()))
        if config.variance_knots:
            self.register_buffer("variance_knots", torch.tensor(config.variance_knots, dtype=torch.float32))
            self.register_buffer("log_var_at_knots", torch.zeros(len(config.variance_knots)))

    @classmethod
    def of(cls, members: Sequence[Estimator], variance_knots: Sequence[float] = ()) -> Ensemble:
        """An ensemble holding copies of trained ``members`` (scale 1, h = 1 at every knot)."""
        ens = cls(EnsembleConfig(tuple(m.config for m in members), tuple(variance_knots)))
        for mine, theirs in zip(ens.members, members, strict=True):
            mine.load_state_dict(theirs.state_dict())
        return ens.to(next(members[0].parameters()).device).eval()

    @property
    def log_var_head(self) -> nn.Module:
        """Every member has one (checked by the config); streaming asks."""
        return self.members[0].log_var_head

    def forward(
        self, chunks: torch.Tensor, state: tuple | None = None, start: int = 0, rest_zeroed: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple]:
        """Map raw chunks (B, L, 33 K) to the mixture's (mu, log_var, logits, state).

        ``state`` is one LSTM state per member (as returned), for streaming; ``rest_zeroed`` as
        in :meth:`percept.model.Estimator.forward`.
        """
        states = state if state is not None else (None,) * len(self.members)
        outs = [m(chunks, s, start, rest_zeroed) for m, s in zip(self.members, states, strict=True)]
        mu, log_var, logits = mixture(
            torch.stack([o[0] for o in outs]),
            torch.stack([o[1] for o in outs]),
            torch.stack([o[2] for o in outs]),
            self.log_var_scale,
        )
        if self.config.variance_knots:
            log_var = log_var + interp_knots(mu, self.variance_knots, self.log_var_at_knots)
        return mu, log_var, logits, tuple(o[3] for o in outs)

    def mean_correction_np(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(knots, log h at the knots) as float64 arrays for NumPy callers (None without knots)."""
        if not self.config.variance_knots:
            return None
        return self.variance_knots.double().cpu().numpy(), self.log_var_at_knots.double().cpu().numpy()


def mixture(mu: torch.Tensor, log_var: torch.Tensor, logits: torch.Tensor, log_scale: torch.Tensor | float = 0.0):
    """Moment-matched mixture over the leading (member) axis: (mu, log_var, log p)."""
    m = mu.mean(0)
    var = log_var.exp().mean(0) + ((mu - m) ** 2).mean(0)
    log_p = torch.logsumexp(torch.log_softmax(logits, -1), 0) - np.log(len(mu))
    return m, var.log() + log_scale, log_p


def fit_variance_factor(mu: np.ndarray, var: np.ndarray, k: np.ndarray) -> float:
    """The log variance factor, log s, that gives final-chunk mean z^2 = 1 on these episodes.

    ``mu`` and ``var`` are the unscaled outputs (N,) of the final chunk (a mixture's, or one
    estimator's), ``k`` the truth; s is the maximum-likelihood factor, their mean z^2.
    """
    mu, var, k = (np.asarray(a, float) for a in (mu, var, k))
    if not (mu.shape == var.shape == k.shape and mu.ndim == 1 and len(mu) >= 2):
        raise ValueError(f"need matching 1-D mu, var, k of >= 2 episodes, got {mu.shape}, {var.shape}, {k.shape}")
    if not (np.isfinite(mu).all() and np.isfinite(var).all() and np.isfinite(k).all() and (var > 0).all()):
        raise ValueError("mu, var and k must be finite and var > 0")
    return float(np.log(np.mean((k - mu) ** 2 / var)))
