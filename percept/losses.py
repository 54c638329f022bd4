"""Training losses, averaged over samples and chunks.

- :func:`nll_ce`: the paper's hyperparameter-free loss (eq. 10),
  ``(k - mu)^2 / (2 exp(s)) + s / 2 + CE(shape, z)`` with ``s = log sigma^2``.
- :func:`baseline_loss`: eq. 13, ``alpha (k - mu)^2 + CE``, no variance head.
- :func:`beta_nll_ce`: beta-NLL (Seitzer et al., ICLR 2022): the Gaussian NLL term of each
  sample weighted by ``stop_gradient(sigma^(2 beta))``, which keeps plain NLL from
  under-fitting the mean where sigma is large; beta = 0 is eq. 10, beta = 1 gives the mean
  the gradient of a squared error.

The constant ``log(2 pi) / 2`` of the Gaussian NLL is left out, as in eq. 10. With
``space="log"`` (a model whose head is in log k) the NLL terms are taken in log k.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from percept.model import STIFFNESS_SPACES, log_space_moments

LOSSES = ("nll", "baseline", "beta-nll")
DEFAULT_BETA = 0.5  # Seitzer et al. recommend 0.5


def _ce(logits: torch.Tensor, shape: torch.Tensor) -> torch.Tensor:
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), shape.reshape(-1), reduction="none")


def gaussian_nll(k: torch.Tensor, mu: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """Per-element ``(k - mu)^2 / (2 sigma^2) + log(sigma^2) / 2``."""
    return 0.5 * (k - mu) ** 2 * torch.exp(-log_var) + 0.5 * log_var


def in_space(
    k: torch.Tensor, mu: torch.Tensor, log_var: torch.Tensor, space: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(target, mean, log variance) in the space the NLL is taken in.

    ``"linear"``: k and the Gaussian belief as they are. ``"log"``: log k, and the mean and
    log-variance of log k under the lognormal whose moments are (mu, exp(log_var)).
    """
    if space == "linear":
        return k, mu, log_var
    if space == "log":
        m, s2 = log_space_moments(mu, log_var, torch)
        return torch.log(k), m, torch.log(s2)
    raise ValueError(f"unknown stiffness space {space!r}; expected one of {STIFFNESS_SPACES}")


def nll_ce(
    k: torch.Tensor,
    shape: torch.Tensor,
    mu: torch.Tensor,
    log_var: torch.Tensor,
    logits: torch.Tensor,
    space: str = "linear",
) -> torch.Tensor:
    """Eq. 10: mean over all (sample, chunk) pairs of Gaussian NLL + cross-entropy.

    Args:
        k: true stiffness, broadcast to ``mu``'s shape (N/m).
        shape: true class indices, same shape as ``mu``.
        mu: predicted mean (N/m), (batch, chunks).
        log_var: predicted log sigma^2, (batch, chunks).
        logits: shape logits, (batch, chunks, C).
        space: ``"log"`` takes the NLL of log k under the lognormal with these moments (a model
            with ``stiffness_space="log"``); the Jacobian term log k is dropped (no parameters).
    """
    k, mu, log_var = in_space(k, mu, log_var, space)
    return (gaussian_nll(k, mu, log_var).reshape(-1) + _ce(logits, shape)).mean()


def beta_nll_ce(
    k: torch.Tensor,
    shape: torch.Tensor,
    mu: torch.Tensor,
    log_var: torch.Tensor,
    logits: torch.Tensor,
    beta: float = DEFAULT_BETA,
    space: str = "linear",
) -> torch.Tensor:
    """Beta-NLL + cross-entropy; ``beta`` in [0, 1]; ``space`` as in :func:`nll_ce`."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta={beta} must lie in [0, 1]")
    k, mu, log_var = in_space(k, mu, log_var, space)
    weight = torch.exp(beta * log_var).detach()
    return (weight * gaussian_nll(k, mu, log_var)).reshape(-1).add(_ce(logits, shape)).mean()


def baseline_loss(
    k: torch.Tensor, shape: torch.Tensor, mu: torch.Tensor, logits: torch.Tensor, alpha: float
) -> torch.Tensor:
    """Eq. 13: mean of ``alpha (k - mu)^2 + CE``."""
    if not alpha > 0.0:
        raise ValueError(f"alpha={alpha} must be > 0")
    return (alpha * (k - mu) ** 2).reshape(-1).add(_ce(logits, shape)).mean()
