"""Size-aware epistemic variance: the squared error that validation episodes of like reading had.

A model trained on one size does not just lose precision on another size, its reading
saturates: a smaller object reads a fraction of its stiffness, a bigger one reads stiff
whatever it is (``docs/experiments/2026-12-17-size-aware-variance.md``). The error of a
flagged belief is then a function of what the model can see, its own mean ``mu`` and the
object's read scale ``s_hat`` (:class:`percept.size_reading.SizeReading`), and a variance
that ranks errors must follow that function. The prior's spread about the network's mean
(:func:`percept.familiarity.epistemic_belief`) grows away from the prior mean on both sides,
the wrong way where small objects read soft.

So for flagged beliefs whose read scale lies inside the range the reference covers::

    V(mu, s_hat) = mean over the K nearest reference episodes j of (k_j - mu_j)^2

nearest in (mu, s_hat), each coordinate divided by its standard deviation over the
reference. The reference is the final-chunk beliefs of flagged validation episodes (the
caller's constructed shifted ones, never a test split), their truths known. Outside the
reference's read scales (an offset makes the read-out read scales in the hundreds) ``V`` is
undefined and the caller keeps the prior's term. Everything is NumPy; K nearest of a few
hundred points per belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NEIGHBOURS = 5
"""K: the least cross-fitted validation NLL among 3, 5, 10 and 20 (the experiment log)."""
MIN_REFERENCE = 10  # fewer flagged validation episodes than this make no local estimate
FORMS = ("mixture", "floor")
"""How V enters a flagged belief: ``mixture`` replaces the prior's spread inside the epistemic
mixture (a model whose map hands flagged beliefs to the prior, ``standard``); ``floor`` sets the
variance to max(network variance, V) above the flag threshold (a model whose map only widens
them a little, ``world``). Both chosen by cross-fitted validation NLL (the experiment log)."""


@dataclass(frozen=True)
class SizeVariance:
    """Reference beliefs of flagged validation episodes: means, read scales, squared errors.

    Build with :meth:`fit`; :meth:`second_moment` gives ``V`` (NaN outside the reference's
    read scales).
    """

    mu: np.ndarray
    read: np.ndarray
    err2: np.ndarray
    neighbours: int = NEIGHBOURS
    form: str = "mixture"

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ValueError(f"size variance form {self.form!r} unknown; expected one of {FORMS}")
        arrays = [np.asarray(a, dtype=np.float64) for a in (self.mu, self.read, self.err2)]
        if not (arrays[0].ndim == 1 and arrays[0].shape == arrays[1].shape == arrays[2].shape):
            shapes = [a.shape for a in arrays]
            raise ValueError(f"size variance reference needs matching 1-D mu, read, err2, got {shapes}")
        if not all(np.isfinite(a).all() for a in arrays) or (arrays[2] < 0).any():
            raise ValueError("size variance reference must be finite, its squared errors >= 0")
        if not (isinstance(self.neighbours, int) and 1 <= self.neighbours <= len(arrays[0])):
            raise ValueError(f"neighbours={self.neighbours!r} must be an integer in [1, {len(arrays[0])}]")
        spread = np.array([arrays[0].std(), arrays[1].std()])
        if not (spread > 0).all():
            raise ValueError(f"size variance reference without spread in mu or read scale: {spread.tolist()}")
        for name, a in zip(("mu", "read", "err2"), arrays, strict=True):
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_spread", spread)
        object.__setattr__(self, "_range", (float(arrays[1].min()), float(arrays[1].max())))
        object.__setattr__(self, "_scaled", np.stack([arrays[0], arrays[1]], -1) / spread)  # (M, 2)
        # the same columns apart and the spreads as floats, for the one-belief path
        object.__setattr__(self, "_scaled_mu", np.ascontiguousarray(arrays[0] / spread[0]))
        object.__setattr__(self, "_scaled_read", np.ascontiguousarray(arrays[1] / spread[1]))
        object.__setattr__(self, "_spread_mu", float(spread[0]))
        object.__setattr__(self, "_spread_read", float(spread[1]))

    @classmethod
    def fit(
        cls,
        mu: np.ndarray,
        read: np.ndarray,
        k: np.ndarray,
        weight: np.ndarray,
        scales: tuple[float, float],
        neighbours: int = NEIGHBOURS,
        form: str = "mixture",
    ) -> SizeVariance:
        """The reference from final-chunk validation beliefs: flagged episodes whose read is a size they had.

        Kept: ``weight`` > 1/2 (the map's weight for ``mixture``; 1 above the flag threshold,
        else 0, for ``floor``) and a read scale inside ``scales``, the true scales of the
        validation objects (a joint offset makes the read-out read scales in the hundreds,
        which no object had: such beliefs keep the prior's term).

        Args:
            mu: (N,) network means.
            read: (N,) read scales.
            k: (N,) true stiffnesses.
            weight: (N,) epistemic weights ``w`` of the episodes.
            scales: (lowest, highest) true scale of the validation objects.
            neighbours: K.
            form: One of :data:`FORMS`.

        Raises:
            ValueError: For fewer than :data:`MIN_REFERENCE` such episodes, or mismatched inputs.
        """
        mu, read, k, weight = (np.asarray(a, dtype=np.float64) for a in (mu, read, k, weight))
        if not (mu.ndim == 1 and mu.shape == read.shape == k.shape == weight.shape):
            raise ValueError(f"need matching (N,) mu, read, k, weight, got {mu.shape}, {read.shape}, {k.shape}")
        lo, hi = (float(x) for x in scales)
        if not (np.isfinite([lo, hi]).all() and 0 < lo < hi):
            raise ValueError(f"scales={scales!r} must be two finite scales, 0 < lowest < highest")
        with np.errstate(invalid="ignore"):
            keep = (weight > 0.5) & (read >= lo) & (read <= hi) & np.isfinite(mu) & np.isfinite(k)
        if keep.sum() < max(MIN_REFERENCE, neighbours):
            raise ValueError(
                f"{int(keep.sum())} flagged validation episodes (w > 1/2) read inside scales {lo:g}-{hi:g};"
                f" a size-aware variance needs at least {max(MIN_REFERENCE, neighbours)}:"
                " add shifted validation splits of other sizes"
            )
        return cls(mu[keep], read[keep], (k[keep] - mu[keep]) ** 2, neighbours, form)

    @property
    def read_range(self) -> tuple[float, float]:
        """The read scales the reference covers; ``V`` is defined inside."""
        return self._range

    def second_moment(self, mu: np.ndarray, read: np.ndarray) -> np.ndarray:
        """``V(mu, s_hat)`` for beliefs of any shape (NaN where the read lies outside :attr:`read_range`)."""
        mu, read = np.broadcast_arrays(np.asarray(mu, dtype=np.float64), np.asarray(read, dtype=np.float64))
        lo, hi = self.read_range
        flat_mu, flat_read = mu.ravel(), read.ravel()
        out = np.full(flat_mu.shape, np.nan)
        inside = np.isfinite(flat_read) & (flat_read >= lo) & (flat_read <= hi)
        if inside.any():
            q = np.stack([flat_mu[inside], flat_read[inside]], -1) / self._spread
            d2 = ((q[:, None, :] - self._scaled[None]) ** 2).sum(-1)
            nearest = np.argpartition(d2, self.neighbours - 1, axis=1)[:, : self.neighbours]
            out[inside] = self.err2[nearest].mean(1)
        return out.reshape(mu.shape)

    def second_moment_one(self, mu: float, read: float) -> float:
        """:meth:`second_moment` of one belief (NaN outside the reference's read scales)."""
        lo, hi = self.read_range
        if not (math.isfinite(read) and lo <= read <= hi):
            return math.nan
        d_mu = self._scaled_mu - mu / self._spread_mu
        d_read = self._scaled_read - read / self._spread_read
        d_mu *= d_mu
        d_read *= d_read
        d_mu += d_read
        nearest = np.argpartition(d_mu, self.neighbours - 1)[: self.neighbours]
        return float(self.err2[nearest].sum()) / self.neighbours

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays to store (``size_variance_*`` entries of ``familiarity.npz``)."""
        return {"size_variance_mu": self.mu, "size_variance_read": self.read, "size_variance_err2": self.err2}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], neighbours: int, form: str = "mixture") -> SizeVariance:
        """Inverse of :meth:`arrays` (KeyError where one is missing)."""
        a = (arrays["size_variance_mu"], arrays["size_variance_read"], arrays["size_variance_err2"])
        return cls(*a, int(neighbours), form)
