r"""Fusion of grasps made with different probe profiles: a correlation matrix instead of one rho.

:func:`decide.fuse` assumes every pair of an object's grasps has the same error correlation
rho: right for repeated grasps with one profile, which share the estimator's bias on that
object. Grasps made with different profiles (``sim.profiles``: ``table1``, ``stair``, ...)
are read by different estimators from different signals, so the bias they share is smaller
and a pair's correlation depends on which two profiles it mixes. Here a grasp is a
``(profile, belief)`` pair, and the errors of grasps i and j of one object correlate at

    R_ij = 1                    (i = j)
    R_ij = C[p_i, p_j]          (i != j; C[p, p] is profile p's own re-grasp rho)

for a symmetric matrix C over the profiles (:class:`ProfileCorrelation`). With the same terms
as :mod:`decide.fusion` (precision gains ``g_i``, informations ``eta_i``, ``a_i = sqrt(g_i)``,
``b_i = eta_i / a_i``, over the grasps sharper than the prior), generalised least squares with
``Sigma = D^(1/2) R D^(1/2)``, ``D = diag(1 / g_i)``, gives

    Lambda = a^T R^-1 a,    H = b^T R^-1 a,    precision = 1/v_0 + Lambda,   mean = (m_0/v_0 + H) / precision

and the shape posterior weighs each informative grasp's log-ratio to the prior by
``w = R^-1 1`` (the GLS weights of equally precise measurements; for equicorrelation every
``w_i = 1 / (1 + (m - 1) rho)``, :mod:`decide.fusion`'s tau). With one profile this is
:func:`decide.fuse` at ``rho = C[p, p]``, and :func:`fuse_profiles` then calls it, so the two
agree to the last bit. The shift score is the mean over the grasps that carry one, as there.

R is positive definite for any number of grasps per profile when C (with its diagonal) is
positive semidefinite and every ``C[p, p] < 1``: R is then a block matrix
``diag(1 - C[p_i, p_i]) + E C E^T`` (E the profile indicator). :class:`ProfileCorrelation`
checks exactly that.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from decide.bank import ProbeBank, estimate_rho
from decide.beliefs import Belief
from decide.fusion import (
    _check_beliefs,
    _normalised,
    _prior_terms,
    _shape_ratios,
    _shift_mean,
    _stiffness_terms,
    fuse,
)

PSD_TOL = 1e-12
"""How far below 0 the smallest eigenvalue of C may lie and C still count as semidefinite."""

MAX_ESTIMATED = 0.95
"""Estimated correlations are clipped to [-0.95, 0.95], as :func:`decide.estimate_rho` clips."""


@dataclass(frozen=True)
class ProfileCorrelation:
    """Within-object error correlations between grasps of each pair of probe profiles.

    Attributes:
        profiles: The profile names, in the order of ``matrix``'s rows.
        matrix: Symmetric, one row per profile; ``matrix[p][p]`` is profile p's re-grasp
            rho (in [0, 1)), ``matrix[p][q]`` the correlation of a p grasp's and a q grasp's
            errors on one object (in (-1, 1)); positive semidefinite as a whole.

    Raises:
        ValueError: On construction, for a matrix that is not that (named entry or eigenvalue).
    """

    profiles: tuple[str, ...]
    matrix: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        names = checked_profile_names(self.profiles)
        rows = tuple(tuple(row) for row in self.matrix)
        if len(rows) != len(names) or any(len(row) != len(names) for row in rows):
            raise ValueError(f"matrix must be {len(names)} x {len(names)} (one row per profile), got {self.matrix!r}")
        values = []
        for i, row in enumerate(rows):
            for j, v in enumerate(row):
                if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                    raise ValueError(f"matrix[{names[i]}][{names[j]}] must be a finite number, got {v!r}")
            values.append([float(v) for v in row])
        c = np.array(values)
        for i, p in enumerate(names):
            if not 0.0 <= c[i, i] < 1.0:
                raise ValueError(f"matrix[{p}][{p}] (profile {p!r}'s re-grasp rho) must be in [0, 1), got {c[i, i]!r}")
            for j in range(i + 1, len(names)):
                if c[i, j] != c[j, i]:
                    raise ValueError(
                        f"matrix must be symmetric: [{p}][{names[j]}] = {c[i, j]!r}, the other {c[j, i]!r}"
                    )
                if not -1.0 < c[i, j] < 1.0:
                    raise ValueError(f"matrix[{p}][{names[j]}] must be in (-1, 1), got {c[i, j]!r}")
        low = float(np.linalg.eigvalsh(c).min())
        if low < -PSD_TOL:
            raise ValueError(
                f"matrix must be positive semidefinite (else some number of grasps has no valid joint error"
                f" covariance); its smallest eigenvalue is {low:.3g}"
            )
        object.__setattr__(self, "profiles", names)
        object.__setattr__(self, "matrix", tuple(tuple(row) for row in values))

    @classmethod
    def single(cls, profile: str, rho: float) -> ProfileCorrelation:
        """One profile with re-grasp correlation ``rho``: :func:`decide.fuse`'s model."""
        return cls((profile,), ((rho,),))

    def rho(self, p: str, q: str) -> float:
        """The correlation of a ``p`` grasp's and a ``q`` grasp's errors on one object."""
        return self.matrix[self.index(p)][self.index(q)]

    def index(self, profile: str) -> int:
        """The row of ``profile`` (a clear error for a profile the matrix does not hold)."""
        try:
            return self.profiles.index(profile)
        except ValueError:
            raise ValueError(f"unknown profile {profile!r}; this correlation holds {list(self.profiles)}") from None

    def subset(self, profiles: Sequence[str]) -> ProfileCorrelation:
        """The block of ``profiles`` (in that order): the correlations among them are unchanged."""
        rows = [self.index(p) for p in profiles]
        return ProfileCorrelation(tuple(profiles), tuple(tuple(self.matrix[i][j] for j in rows) for i in rows))

    def to_dict(self) -> dict:
        """Plain data (JSON)."""
        return {"profiles": list(self.profiles), "matrix": [list(row) for row in self.matrix]}

    @classmethod
    def from_dict(cls, data: Mapping) -> ProfileCorrelation:
        """The inverse of :meth:`to_dict` (every value checked)."""
        if not isinstance(data, Mapping) or set(data) != {"profiles", "matrix"}:
            raise ValueError(f"expected a mapping with 'profiles' and 'matrix', got {data!r}")
        return cls(tuple(data["profiles"]), tuple(tuple(row) for row in data["matrix"]))


def checked_profile_names(profiles: Sequence[str]) -> tuple[str, ...]:
    """``profiles`` as a tuple of distinct non-empty names (a plain string is refused, not split)."""
    if isinstance(profiles, str):
        raise ValueError(f"profiles must be a sequence of names, got the string {profiles!r}")
    names = tuple(profiles)
    if not names or len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"profiles must be distinct non-empty names, got {profiles!r}")
    return names


def fuse_profiles(
    grasps: Sequence[tuple[str, Belief]], prior: Belief | None = None, *, correlation: ProfileCorrelation
) -> Belief:
    """Posterior over one object after grasps made with several probe profiles.

    Args:
        grasps: ``(profile, belief)`` per grasp, at least one, in any order.
        prior: The estimators' common training prior (divided out as :func:`decide.fuse` does);
            None: the beliefs are independent likelihoods.
        correlation: The error correlations between and within the profiles.

    Returns:
        The fused belief (closed forms in the module docstring); with one profile, exactly
        ``fuse(beliefs, prior, rho=correlation.rho(p, p))``.

    Raises:
        TypeError: For grasps that are not ``(str, Belief)`` pairs.
        ValueError: For no grasps, or a profile the correlation does not hold.
    """
    if isinstance(grasps, tuple) and len(grasps) == 2 and isinstance(grasps[1], Belief):
        raise TypeError("grasps must be a sequence of (profile, Belief) pairs, got one pair; wrap it in a list")
    pairs = list(grasps)
    for i, pair in enumerate(pairs):
        if not (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], str)):
            raise TypeError(f"grasps[{i}] must be a (profile name, Belief) pair, got {pair!r}")
    beliefs = _check_beliefs(b for _, b in pairs)
    rows = [correlation.index(p) for p, _ in pairs]
    if len(set(rows)) == 1:
        return fuse(beliefs, prior, rho=correlation.matrix[rows[0]][rows[0]])
    if prior is not None and not isinstance(prior, Belief):
        raise TypeError(f"prior must be a Belief or None, got {type(prior).__name__}")
    c = np.array(correlation.matrix)
    lam0, eta0, ref = _prior_terms(prior)

    keep = [i for i, b in enumerate(beliefs) if 1.0 / b.stiffness_var - lam0 > 0.0]
    gains, infos = _stiffness_terms(tuple(beliefs[i] for i in keep), lam0, eta0)
    if not gains:  # every grasp at or above the prior's variance: only possible with a prior
        mean, var = prior.stiffness_mean, prior.stiffness_var
    else:
        a = np.sqrt(gains)
        x = np.linalg.solve(_correlation(c, [rows[i] for i in keep]), a)
        lam_l = float(a @ x)
        info_l = float((np.asarray(infos) / a) @ x)
        precision = lam0 + lam_l
        mean, var = (eta0 + info_l) / precision, 1.0 / precision

    informative = [i for i, b in enumerate(beliefs) if _shape_ratios((b,), ref)]
    ratios = _shape_ratios(tuple(beliefs[i] for i in informative), ref)
    if ratios:
        w = np.linalg.solve(_correlation(c, [rows[i] for i in informative]), np.ones(len(ratios)))
        logs = [r + math.fsum(wi * lr[s] for wi, lr in zip(w, ratios, strict=True)) for s, r in enumerate(ref)]
    else:
        logs = list(ref)
    probs = _normalised(logs)
    return Belief(mean, var, probs, _shift_mean([b.shift for b in beliefs if b.shift is not None]))


def _correlation(c: np.ndarray, rows: list[int]) -> np.ndarray:
    """R for grasps of the profiles ``rows``: C's entries off the diagonal, ones on it."""
    r = c[np.ix_(rows, rows)].copy()
    np.fill_diagonal(r, 1.0)
    return r


def estimate_profile_correlation(banks: Mapping[str, ProbeBank]) -> ProfileCorrelation:
    """The correlation matrix from validation banks of the same objects, one bank per profile.

    The diagonal is each bank's own re-grasp rho (:func:`decide.estimate_rho`). Off the
    diagonal, with the standardised errors ``z = (mean - k) / sqrt(var)`` of every grasp: the
    covariance over objects of the two profiles' per-object mean z (their grasp noises are
    independent, so this estimates the shared bias's covariance), over the square root of the
    product of the two profiles' total variances of z; clipped to [-0.95, 0.95]. If the
    estimate is not positive semidefinite, the off-diagonal part is shrunk towards 0 by the
    smallest factor that makes it so.

    Raises:
        ValueError: For fewer than one bank, or banks of different objects (stiffness, shape,
            or number of objects differ).
    """
    names = tuple(banks)
    if not names:
        raise ValueError("estimating a profile correlation needs at least one bank")
    first = banks[names[0]]
    for name in names[1:]:
        bank = banks[name]
        same = bank.n_objects == first.n_objects and np.array_equal(bank.stiffness, first.stiffness)
        if not same or not np.array_equal(bank.shape, first.shape):
            raise ValueError(
                f"the banks of {names[0]!r} and {name!r} hold different objects; a cross-profile correlation needs"
                " banks of one split's objects, probed with each profile"
            )
    z = {n: (banks[n].mean - banks[n].stiffness[:, None]) / np.sqrt(banks[n].var) for n in names}
    c = np.eye(len(names))
    for i, p in enumerate(names):
        c[i, i] = estimate_rho(banks[p])
        for j in range(i):
            q = names[j]
            cov = np.cov(z[p].mean(1), z[q].mean(1))[0, 1]
            value = cov / math.sqrt(z[p].var() * z[q].var())
            c[i, j] = c[j, i] = float(np.clip(value, -MAX_ESTIMATED, MAX_ESTIMATED)) if math.isfinite(value) else 0.0
    c = shrunk_to_semidefinite(c)
    return ProfileCorrelation(names, tuple(tuple(float(v) for v in row) for row in c))


def shrunk_to_semidefinite(c: np.ndarray, step: float = 0.05) -> np.ndarray:
    """``c`` with its off-diagonal part scaled by the largest of 1, 1 - step, ... that leaves it PSD.

    The diagonal (each profile's own rho, >= 0) is kept; at scale 0 the matrix is diagonal and
    semidefinite, so this always ends.
    """
    diag = np.diag(np.diag(c))
    off = c - diag
    for scale in np.arange(1.0, -step / 2, -step):
        candidate = diag + max(float(scale), 0.0) * off
        if float(np.linalg.eigvalsh(candidate).min()) >= -PSD_TOL:
            return candidate
    return diag


__all__ = ["ProfileCorrelation", "estimate_profile_correlation", "fuse_profiles", "shrunk_to_semidefinite"]
