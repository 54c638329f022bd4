"""Synthetic probe banks with a known error structure (test doubles)."""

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
    probs = np.full((n, probes, 3), 0.05)
    probs[np.arange(n), :, shape] = 0.9
    return ProbeBank(
        stiffness=k,
        shape=shape.astype(np.int8),
        mean=mean,
        var=sd**2,
        probs=probs,
        seed=np.arange(n * probes, dtype=np.uint64).reshape(n, probes),
        metadata={"split": "synthetic", "prior": PRIOR, "rho": rho, "probes": probes},
    )
