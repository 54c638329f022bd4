"""Synthetic probe banks with a known error structure (test doubles)."""

import dataclasses

import numpy as np

from decide import SHAPES, ProbeBank

PRIOR = {"k_mean": 99.0, "k_var": 3332.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}


def synthetic_bank(n=300, probes=5, rho=0.3, rel_sd=0.25, seed=0) -> ProbeBank:
    """Grasp beliefs whose standardised errors are equicorrelated at ``rho`` within an object."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(5, 195, n)
    shape = rng.integers(0, len(SHAPES), n)
    sd = rel_sd * k[:, None] * np.ones((n, probes))
    z = np.sqrt(rho) * rng.normal(size=(n, 1)) + np.sqrt(1 - rho) * rng.normal(size=(n, probes))
    mean = k[:, None] + sd * z
    return _bank(k, shape, mean, sd**2, 0.9, {"split": "synthetic", "prior": PRIOR, "rho": rho})


def _bank(k, shape, mean, var, p_true, metadata) -> ProbeBank:
    """A bank whose every grasp puts probability ``p_true`` on the true shape."""
    n, probes = mean.shape
    probs = np.full((n, probes, 3), (1 - p_true) / 2)
    probs[np.arange(n), :, shape] = p_true
    return ProbeBank(
        stiffness=k,
        shape=shape.astype(np.int8),
        mean=mean,
        var=np.broadcast_to(var, mean.shape).copy(),
        probs=probs,
        seed=np.arange(n * probes, dtype=np.uint64).reshape(n, probes),
        metadata=metadata | {"probes": probes},
    )


def bayesian_bank(n=1000, probes=2, rho=0.0, noise_sd=40.0, seed=0) -> ProbeBank:
    """Beliefs that are exact posteriors: k from the prior, one Gaussian likelihood per grasp.

    k ~ N(100, 25^2) (the mass below 0 is 3e-5, so a Gaussian over k is the right posterior),
    grasp j measures k + e_ij with e_ij = noise_sd (sqrt(rho) u_i + sqrt(1 - rho) v_ij), and
    its belief is the prior times that grasp's likelihood; the shape is known (p = 0.998).
    """
    rng = np.random.default_rng(seed)
    k_mean, k_var = 100.0, 625.0
    k = np.maximum(rng.normal(k_mean, np.sqrt(k_var), n), 1.0)
    shape = rng.integers(0, len(SHAPES), n)
    e = noise_sd * (np.sqrt(rho) * rng.normal(size=(n, 1)) + np.sqrt(1 - rho) * rng.normal(size=(n, probes)))
    var = 1.0 / (1.0 / k_var + 1.0 / noise_sd**2)
    mean = var * (k_mean / k_var + (k[:, None] + e) / noise_sd**2)
    prior = {"k_mean": k_mean, "k_var": k_var, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}
    return _bank(k, shape, mean, var, 0.998, {"split": "synthetic-bayesian", "prior": prior, "rho": rho})


def with_shift(bank: ProbeBank, level=1.0, spread=0.1, seed=0) -> ProbeBank:
    """The bank with shift scores: each object's own level (about ``level``) plus per-grasp noise."""
    rng = np.random.default_rng(seed)
    n, probes = bank.mean.shape
    own = level * np.exp(spread * rng.normal(size=(n, 1)))
    shift = own * np.exp(0.5 * spread * rng.normal(size=(n, probes)))
    return dataclasses.replace(bank, shift=shift)


def shifted_bank(n=120, probes=5, rho=0.3, scale=1.8, rel_sd=0.08, level=3.0, seed=0) -> ProbeBank:
    """Objects the estimator does not know: confident beliefs ``scale`` times off, and high shift scores.

    The means are ``scale`` k (a bigger object read stiffer) with a narrow relative spread, so
    a grip at the grip rule's depth fails although the belief claims success; the shift
    scores sit around ``level`` (familiar data: about 1). Same prior as :func:`synthetic_bank`.
    """
    rng = np.random.default_rng(seed)
    k = rng.uniform(5, 195, n)
    shape = rng.integers(0, len(SHAPES), n)
    sd = rel_sd * scale * k[:, None] * np.ones((n, probes))
    z = np.sqrt(rho) * rng.normal(size=(n, 1)) + np.sqrt(1 - rho) * rng.normal(size=(n, probes))
    mean = scale * k[:, None] + sd * z
    bank = _bank(k, shape, mean, sd**2, 0.9, {"split": "synthetic-shifted", "prior": PRIOR, "rho": rho})
    return with_shift(bank, level=level, spread=0.1, seed=seed + 1)
