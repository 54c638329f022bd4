"""Streaming inference: one 33-value observation at a time, a belief per completed chunk.

The estimator's LSTM state is carried between chunks, so a stream of T samples gives the
same beliefs as the batch forward pass over the chunked episode, and a belief never
depends on a later sample. With a :class:`~percept.familiarity.Familiarity` each belief
also carries its chunk's shift score and includes the epistemic term (the same numbers as
the batch pass given the same familiarity).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from percept.chunking import chunk
from percept.ensemble import Ensemble
from percept.familiarity import Familiarity
from percept.model import SENSED_DIM, Estimator, stiffness_moments


@dataclass(frozen=True)
class ChunkBelief:
    """The estimate after one chunk: Gaussian stiffness and categorical shape.

    ``time`` (s) is when the chunk's last sample was taken; ``entropy`` is eq. 12 (log base
    C, in [0, 1]); ``shift`` the shift score (about 1: familiar; higher: less familiar), None
    without a familiarity.
    """

    chunk: int
    time: float
    stiffness_mean: float
    stiffness_var: float
    shape_probs: tuple[float, ...]
    entropy: float
    shift: float | None = None


def shape_entropy(probs: np.ndarray) -> np.ndarray:
    """Eq. 12: H = -sum_c p_c log_C p_c over the last axis."""
    p = np.clip(np.asarray(probs, dtype=float), 1e-300, 1.0)
    return -(p * np.log(p)).sum(-1) / math.log(p.shape[-1])


def _check_obs(obs: np.ndarray, dim: int) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 2 or obs.shape[1] != dim or obs.shape[0] < 1:
        raise ValueError(f"observations must have shape (T, {dim}) with T >= 1, got {obs.shape}")
    if not np.isfinite(obs).all():
        bad = np.argwhere(~np.isfinite(obs))[0]
        raise ValueError(f"observation at step {bad[0]}, channel {bad[1]} is {obs[tuple(bad)]}; expected finite")
    return obs


class _NumpyStep:
    """One LSTM + heads step in NumPy for a 1-layer model on the CPU.

    Batch-1 steps are dominated by per-call overhead in torch; here a step is the explicit
    normalisation and two matrix-vector products. (Folding 1/std into the weights is not
    safe: channels that never vary in training, the commands, have std floored at 1e-6 and
    the folded float32 products cancel catastrophically.)

    The input product W_ih x can also be accumulated as the samples arrive (:meth:`accumulate`),
    and the recurrent product W_hh h of the previous state taken when the chunk's first sample
    arrives (:meth:`start`), so the step that completes a chunk is left with the last sample's
    product, the gates and the heads: the same arithmetic, spread over the 50 ms the chunk
    spans. The normalised samples of a pooling group are summed first and enter through one
    (4H, 33) block per group (``pool`` times fewer products, and a 0.67 MB matrix per member
    instead of the 6.7 MB of one block per sample, which had streamed through the caches).
    """

    def __init__(self, model: Estimator) -> None:
        cfg = model.config
        f = lambda t: t.detach().cpu().double().numpy()  # noqa: E731
        self.inv_std = (1.0 / np.tile(f(model.obs_std), cfg.chunk)).astype(np.float32)
        self.mean = f(model.obs_mean).astype(np.float32)  # (rows, 33 K)
        self.w_ih = f(model.input_weight()).astype(np.float32)  # (4H, 33 K), pooling folded in
        self.bias = (f(model.lstm.bias_ih_l0) + f(model.lstm.bias_hh_l0)).astype(np.float32)
        self.w_hh = f(model.lstm.weight_hh_l0).astype(np.float32)
        # The cell input's rows doubled (exact: a power of two), so that its tanh is one logistic
        # with the three sigmoid gates (:func:`_lstm_gates`).
        cell = slice(2 * cfg.hidden, 3 * cfg.hidden)
        for w in (self.w_ih, self.bias, self.w_hh):
            w[cell] *= 2.0
        heads = [model.mu_head, model.log_var_head, model.shape_head]
        self.w_out = np.concatenate([f(h.weight) for h in heads]).astype(np.float32)
        self.b_out = np.concatenate([f(h.bias) for h in heads]).astype(np.float32)
        self.log_var_offset = f(model.log_var_offset).astype(np.float32)
        self.knots = f(model.variance_knots) if cfg.variance_knots else None
        self.knot_values = f(model.log_var_at_knots) if cfg.variance_knots else None
        self.mean_knots = f(model.mean_knots) if cfg.mean_knots else None
        self.mean_shift = f(model.mean_shift_at_knots) if cfg.mean_knots else None
        self.config = cfg
        self.hidden, self.time_rows = cfg.hidden, cfg.normalisation == "time"
        self.max_chunks = cfg.max_chunks
        self.obs_dim = cfg.obs_dim
        # W_ih as one contiguous (4H, 33) block per pooling group of a chunk, the group's 1 / pool folded in
        self.pool, self.chunk = cfg.pool, cfg.chunk
        groups = self.w_ih.reshape(-1, cfg.chunk // cfg.pool, cfg.pool, cfg.obs_dim)[:, :, 0]
        self.w_ih_blocks = np.ascontiguousarray(groups.transpose(1, 0, 2), dtype=np.float32)
        self.inv_std_sample = self.inv_std[: cfg.obs_dim].copy()
        self.logistic = _Logistic()

    def _row(self, index: int) -> int:
        if self.time_rows and index >= self.max_chunks:
            raise ValueError(f"chunk {index} is past the {self.max_chunks} chunks of the training episodes")
        return index if self.time_rows else 0

    def accumulate(self, acc: np.ndarray, group: np.ndarray, y: np.ndarray, slot: int, index: int) -> None:
        """Add sample ``slot`` of chunk ``index`` to the input product ``acc`` (4H,) in place.

        ``group`` (33,) holds the normalised samples of the pooling group so far; see
        :func:`_flushes` for when they enter ``acc``.
        """
        d = self.obs_dim
        mean = self.mean[self._row(index), slot * d : (slot + 1) * d]
        group += (y - mean) * self.inv_std_sample
        if _flushes(slot, self.pool, self.chunk):
            acc += self.w_ih_blocks[slot // self.pool] @ group
            group[:] = 0.0

    def start(self, acc: np.ndarray, h: np.ndarray) -> None:
        """Begin a chunk's input product with the recurrent term: ``acc = W_hh h + b``."""
        np.matmul(self.w_hh, h, out=acc)
        acc += self.bias

    def finish(self, acc: np.ndarray, h: np.ndarray, c: np.ndarray, index: int):
        """The chunk step once ``acc`` holds W_hh h + b + W_ih x of the whole chunk (``h`` unused)."""
        return self._cell(acc, c, index)

    def __call__(self, x: np.ndarray, h: np.ndarray, c: np.ndarray, index: int):
        xn = (x - self.mean[self._row(index)]) * self.inv_std
        return self._cell(self.w_ih @ xn + self.w_hh @ h + self.bias, c, index)

    def _cell(self, g: np.ndarray, c: np.ndarray, index: int):
        h, c = _lstm_gates(g.reshape(4, self.hidden), c, self.logistic)
        mu, log_var, logits = self.heads(self.w_out @ h + self.b_out, index)
        return mu, log_var, logits, h, c

    def heads(self, out: np.ndarray, index: int):
        """(mu, log_var, logits) of chunk ``index`` from the heads' raw outputs, calibration applied."""
        mu, log_var = stiffness_moments(out[0], out[1], self.config, np)
        log_var = log_var + self.log_var_offset[min(index, self.max_chunks - 1)]
        if self.mean_knots is not None:
            mu = mu + np.float32(np.interp(mu, self.mean_knots, self.mean_shift))
        if self.knots is not None:
            log_var = log_var + np.interp(mu, self.knots, self.knot_values)
        return mu, log_var, out[2:]


def _flushes(slot: int, pool: int, chunk: int) -> bool:
    """Whether the pooling group's summed samples enter the input product after sample ``slot``.

    At each group's end, and also one sample before the chunk's end: the last group's block is
    then read into the cache just before the push that completes the chunk, which is left with
    the last sample's product alone.
    """
    return (slot + 1) % pool == 0 or slot == chunk - 2


def _lstm_gates(g: np.ndarray, c: np.ndarray, logistic: _Logistic) -> tuple[np.ndarray, np.ndarray]:
    """New (h, c) from the gate pre-activations g (4, *c.shape), gate-major in torch's i, f, g, o order.

    Gate-major, each gate's pre-activations are one contiguous block (a single step's (4H,)
    reshaped to (4, H); a stack's (4, M, H)). The cell input's comes doubled
    (:class:`_NumpyStep` doubles its rows of the weights), so the four gates are one logistic:
    ``tanh(x) = 2 sigmoid(2 x) - 1``. ``g`` is overwritten (its callers' scratch).
    """
    logistic(g)
    i, f_, cell_in, o = g
    cell_in *= 2.0
    cell_in -= 1.0  # tanh of the cell input
    c = f_ * c
    c += i * cell_in
    t = logistic.scratch(c.shape)
    np.copyto(t, c)
    logistic.tanh(t)
    return o * t, c


class _Logistic:
    """The logistic (and tanh) in place on float32 NumPy buffers, by torch through a tensor view made once per buffer.

    Torch's vectorised float32 sigmoid and tanh are several times faster here than NumPy's
    tanh and exp, and making a tensor view costs as much as the sigmoid itself where the push that
    completes a chunk waits on it; so views of the buffers that recur (an estimator's
    accumulators, its scratch) are kept, with their arrays, so an address never outlives them.
    One per step or stack: not shared between estimators (or threads).
    """

    _KEEP = 8  # views kept; a stream's recurring buffers are two or three

    def __init__(self) -> None:
        self._views: dict[int, tuple[np.ndarray, torch.Tensor]] = {}
        self._scratch: dict[tuple[int, ...], np.ndarray] = {}

    def __call__(self, a: np.ndarray) -> None:
        """The logistic in place on ``a`` (float32)."""
        torch.sigmoid_(self._view(a))  # saturates to 0 or 1, never overflows

    def tanh(self, a: np.ndarray) -> None:
        """The hyperbolic tangent in place on ``a`` (float32), as :meth:`__call__`."""
        torch.tanh_(self._view(a))

    def _view(self, a: np.ndarray) -> torch.Tensor:
        entry = self._views.get(id(a))
        if entry is None or entry[0] is not a:
            if len(self._views) >= self._KEEP:
                self._views.clear()
            entry = self._views[id(a)] = (a, torch.from_numpy(a))
        return entry[1]

    def scratch(self, shape: tuple[int, ...]) -> np.ndarray:
        """A float32 buffer of ``shape``, the same one at every call (overwritten by the next)."""
        buf = self._scratch.get(shape)
        if buf is None:
            buf = self._scratch[shape] = np.empty(shape, np.float32)
        return buf


class _NumpyStack:
    """The chunk steps of an ensemble's members at once: each matrix product batched over members.

    The same arithmetic as one :class:`_NumpyStep` per member, with one call per product
    instead of one per member (members must share their hidden size and chunking). The gate
    pre-activations are kept gate-major, (4, M, H), so each gate of every member is one
    contiguous block for the cell's arithmetic. Members that share their input normalisation
    (an ensemble trained on one data set) share each normalised sample too, and their input
    weights are one (33, 4 M H) block per pooling group: one product per group for all.
    """

    def __init__(self, steps: list[_NumpyStep]) -> None:
        self.steps = steps
        m, n, d = len(steps), steps[0].hidden, steps[0].obs_dim
        self.members, self.hidden, self.obs_dim = m, n, d
        self.pool, self.chunk = steps[0].pool, steps[0].chunk
        first = steps[0]
        self.shared = all(
            np.array_equal(s.mean, first.mean) and np.array_equal(s.inv_std_sample, first.inv_std_sample) for s in steps
        )
        blocks = np.stack([s.w_ih_blocks for s in steps], 1)  # (K / pool, M, 4H, 33)
        groups = len(blocks)
        if self.shared:  # (K / pool, 33, 4 M H), columns gate-major: x @ W is the (4, M, H) increment
            gate_major = blocks.reshape(groups, m, 4, n, d).transpose(0, 4, 2, 1, 3)
            self.w_ih_blocks = np.ascontiguousarray(gate_major.reshape(groups, d, 4 * m * n))
            self.mean, self.inv_std_sample = first.mean, first.inv_std_sample  # (rows, 33 K), (33,)
        else:
            self.w_ih_blocks = np.ascontiguousarray(blocks)
            self.mean = np.stack([s.mean for s in steps])  # (M, rows, 33 K)
            self.inv_std_sample = np.stack([s.inv_std_sample for s in steps])  # (M, 33)
        self.w_hh = np.stack([s.w_hh for s in steps])  # (M, 4H, H)
        self.bias = np.ascontiguousarray(_gate_major(np.stack([s.bias for s in steps]), n))  # (4, M, H)
        self.w_out = np.stack([s.w_out for s in steps])  # (M, 5, H)
        self.b_out = np.stack([s.b_out for s in steps])  # (M, 5)
        self._heads = _StackedHeads.of(steps)
        self.logistic = _Logistic()

    @staticmethod
    def fits(steps: list[_NumpyStep]) -> bool:
        """Whether the members can be stacked (one hidden size, one chunk, one normalisation)."""
        first = steps[0]
        return len(steps) > 1 and all(
            s.hidden == first.hidden
            and s.w_ih_blocks.shape == first.w_ih_blocks.shape
            and s.mean.shape == first.mean.shape
            and s.time_rows == first.time_rows
            and s.pool == first.pool
            for s in steps
        )

    def buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """Zeroed (input product (4, M, H), pooling group's normalised samples) for one stream."""
        group = (self.obs_dim,) if self.shared else (self.members, self.obs_dim)
        return np.zeros((4, self.members, self.hidden), np.float32), np.zeros(group, np.float32)

    def accumulate(self, acc: np.ndarray, group: np.ndarray, y: np.ndarray, slot: int, index: int) -> None:
        """Add sample ``slot`` of chunk ``index`` to every member's input product ``acc`` (4, M, H).

        ``group`` holds the normalised samples of the pooling group so far ((33,) shared, else
        (M, 33)); see :func:`_flushes` for when they enter ``acc``.
        """
        d = self.obs_dim
        row = self.steps[0]._row(index)
        if self.shared:
            group += (y - self.mean[row, slot * d : (slot + 1) * d]) * self.inv_std_sample
            if _flushes(slot, self.pool, self.chunk):
                flat = acc.reshape(-1)  # a view: acc is contiguous
                flat += group @ self.w_ih_blocks[slot // self.pool]
                group[:] = 0.0
            return
        group += (y[None, :] - self.mean[:, row, slot * d : (slot + 1) * d]) * self.inv_std_sample
        if _flushes(slot, self.pool, self.chunk):
            acc += _gate_major(np.matmul(self.w_ih_blocks[slot // self.pool], group[:, :, None])[:, :, 0], self.hidden)
            group[:] = 0.0

    def start(self, acc: np.ndarray, h: np.ndarray) -> None:
        """Begin every member's input product with its recurrent term, W_hh h + b."""
        np.add(_gate_major(np.matmul(self.w_hh, h[:, :, None])[:, :, 0], self.hidden), self.bias, out=acc)

    def finish(self, acc: np.ndarray, h: np.ndarray, c: np.ndarray, index: int):
        """Every member's chunk step: (mu (M,), log_var (M,), logits (M, C), h, c); ``h`` unused."""
        h, c = _lstm_gates(acc, c, self.logistic)
        out = np.matmul(self.w_out, h[:, :, None])[:, :, 0] + self.b_out
        if self._heads is not None:
            return (*self._heads(out, index), h, c)
        heads = [s.heads(o, index) for s, o in zip(self.steps, out, strict=True)]
        mu, log_var, logits = (np.array(x) for x in zip(*heads, strict=True))
        return mu, log_var, logits, h, c


def _gate_major(a: np.ndarray, n: int) -> np.ndarray:
    """Members' gate rows (M, 4 n) as the stack's gate-major (4, M, n) (a strided view)."""
    return a.reshape(len(a), 4, n).transpose(1, 0, 2)


class _StackedHeads:
    """:meth:`_NumpyStep.heads` of every member at once, for members that share their knots and head form."""

    def __init__(self, steps: list[_NumpyStep]) -> None:
        first = steps[0]
        self.config, self.max_chunks = first.config, first.max_chunks
        # plain lists, for the per-member float arithmetic of __call__
        self._offsets = [s.log_var_offset.tolist() for s in steps]  # (M, max_chunks)
        self._mean_knots = None if first.mean_knots is None else first.mean_knots.tolist()
        self._mean_shift = None if first.mean_knots is None else [s.mean_shift.tolist() for s in steps]
        self._knots = None if first.knots is None else first.knots.tolist()
        self._knot_values = None if first.knots is None else [s.knot_values.tolist() for s in steps]

    @classmethod
    def of(cls, steps: list[_NumpyStep]) -> _StackedHeads | None:
        """The stacked heads, or None where the members' head forms or knots differ."""
        first = steps[0]

        def same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
            return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))

        ok = all(
            s.config.stiffness_space == first.config.stiffness_space
            and s.config.mu_scale == first.config.mu_scale
            and same(s.mean_knots, first.mean_knots)
            and same(s.knots, first.knots)
            for s in steps
        )
        return cls(steps) if ok else None

    def __call__(self, out: np.ndarray, index: int) -> tuple[list[float], list[float], np.ndarray]:
        """(mu (M,), log_var (M,), logits (M, C)) from the heads' raw outputs (M, 2 + C).

        Means and log variances come back as lists of floats: a handful of members, where
        NumPy's per-call cost would outweigh the arithmetic (the same numbers as
        :meth:`_NumpyStep.heads`, in double precision).
        """
        col = min(index, self.max_chunks - 1)
        mus, log_vars = [], []
        for m, (raw_mu, raw_log_var) in enumerate(out[:, :2].tolist()):
            mu, log_var = stiffness_moments(raw_mu, raw_log_var, self.config, math)
            log_var += self._offsets[m][col]
            if self._mean_knots is not None:
                mu += _interp_one(mu, self._mean_knots, self._mean_shift[m])
            if self._knots is not None:
                log_var += _interp_one(mu, self._knots, self._knot_values[m])
            mus.append(mu)
            log_vars.append(log_var)
        return mus, log_vars, out[:, 2:]


def _interp_one(x: float, knots: list[float], values: list[float]) -> float:
    """``np.interp(x, knots, values)`` of one float (flat outside the knots)."""
    if x <= knots[0]:
        return values[0]
    if x >= knots[-1]:
        return values[-1]
    i = bisect.bisect_right(knots, x)
    x0, x1 = knots[i - 1], knots[i]
    w = (x - x0) / (x1 - x0)
    return values[i - 1] * (1.0 - w) + values[i] * w


def _mixture_moments(
    mu: Sequence[float], log_var: Sequence[float], logits: Sequence[Sequence[float]]
) -> tuple[float, float, list[float]]:
    """:func:`percept.ensemble.mixture` for one chunk (one entry per member), in plain floats.

    Returns (mean, variance before the ensemble's scale, shape probabilities); a handful of
    members and shapes, where NumPy's per-call cost would outweigh the arithmetic.
    """
    mus = [float(x) for x in mu]
    n = len(mus)
    m = sum(mus) / n
    var = (sum([math.exp(float(v)) for v in log_var]) + sum([(x - m) ** 2 for x in mus])) / n
    p = None
    for row in logits:
        top = max(row)
        e = [math.exp(v - top) for v in row]
        total = sum(e) * n
        p = [v / total for v in e] if p is None else [a + v / total for a, v in zip(p, e, strict=True)]
    return m, var, p


class StreamingEstimator:
    """Feed ``push(y)`` one observation per step; it returns a belief when a chunk completes.

    A 1-layer model on the CPU runs its chunk steps in NumPy (:class:`_NumpyStep`, the same
    function in float32, its input product accumulated as the samples arrive); anything else
    runs the torch module with its state carried. An :class:`~percept.ensemble.Ensemble`
    steps every member (members of one size at once, :class:`_NumpyStack`) and mixes their
    beliefs per chunk.
    """

    def __init__(self, model: Estimator | Ensemble, dt: float = 1e-3, familiarity: Familiarity | None = None) -> None:
        if model.log_var_head is None:
            raise ValueError("streaming needs a model with a variance head (not the eq. 13 baseline)")
        if familiarity is not None:
            familiarity.check_model(model.config.chunk, model.config.zero_rest)
        self.familiarity = familiarity
        self._fam_stream = familiarity.stream() if familiarity is not None else None
        self.model = model.eval()
        self.dt = dt
        self._device = next(model.parameters()).device
        self._ensemble = isinstance(model, Ensemble)
        members = list(model.members) if self._ensemble else [model]
        numpy_ok = all(m.config.layers == 1 for m in members) and self._device.type == "cpu"
        self._numpy = [_NumpyStep(m) for m in members] if numpy_ok else None
        self._stack = _NumpyStack(self._numpy) if numpy_ok and _NumpyStack.fits(self._numpy) else None
        self._log_scale = float(model.log_var_scale) if self._ensemble else 0.0
        knots = model.mean_correction_np() if self._ensemble else None  # the mixture's h(mu)
        self._knots = None if knots is None else tuple(a.tolist() for a in knots)  # as lists, for _interp_one
        self.reset()

    @classmethod
    def load(cls, model: str | Path, dt: float = 1e-3) -> StreamingEstimator:
        """The checkpoint folder or shipped model name ``model``, streamed with its familiarity if it has one."""
        from percept.checkpoint import load_checkpoint
        from percept.shipped import resolve_model

        folder = resolve_model(model)
        net, _ = load_checkpoint(folder)
        return cls(net, dt, familiarity=Familiarity.load(folder))

    def reset(self) -> None:
        """Start a new episode."""
        self._buffer = np.empty((self.model.config.chunk, self.model.config.obs_dim), np.float32)
        self._filled = 0
        self._state = None
        if self._stack is not None:
            m, n = len(self._numpy), self._stack.hidden
            self._state = (np.zeros((m, n), np.float32), np.zeros((m, n), np.float32))
            self._acc, self._group = self._stack.buffers()
        elif self._numpy is not None:
            self._state = [(np.zeros(s.hidden, np.float32),) * 2 for s in self._numpy]
            self._acc = [np.zeros(4 * s.hidden, np.float32) for s in self._numpy]
            self._group = [np.zeros(s.obs_dim, np.float32) for s in self._numpy]
        self._steps = 0
        self._chunks = 0
        self._rest_sum = np.zeros(SENSED_DIM, np.float64)
        self._rest_mean = np.zeros(self.model.config.obs_dim, np.float64)  # 0 on the commands, never zeroed
        if self._fam_stream is not None:
            self._fam_stream.reset()

    def push(self, y: np.ndarray) -> ChunkBelief | None:
        """Add one (33,) observation; return the new belief if it completes a chunk."""
        y = np.asarray(y, dtype=np.float32)
        if y.shape != (self.model.config.obs_dim,) or not math.isfinite(y.sum()):  # the sum: one call, not two
            y = _check_obs(y.reshape(1, -1), self.model.config.obs_dim)[0]  # raises with the reason (if any)
        shift = self._fam_stream.push(y) if self._fam_stream is not None else None  # zeroes on its own
        rest = self.model.config.zero_rest
        if rest:  # the model's causal sensor zeroing (percept.model.zero_at_rest), sample by sample
            if self._steps < rest:  # the rest mean so far; fixed after the rest
                self._rest_sum += y[:SENSED_DIM]
                self._rest_mean[:SENSED_DIM] = self._rest_sum / (self._steps + 1)
            y = (y - self._rest_mean).astype(np.float32)  # in float64, stored as float32
        # The recurrent product W_hh h of the chunk that ends now was taken at its first sample
        # and its input product as the samples came, so the push that completes a chunk is left
        # with the last sample's product, the gates and the heads.
        if self._stack is not None:
            if self._filled == 0:
                self._stack.start(self._acc, self._state[0])
            self._stack.accumulate(self._acc, self._group, y, self._filled, self._chunks)
        elif self._numpy is not None:
            for i, (step, acc) in enumerate(zip(self._numpy, self._acc, strict=True)):
                if self._filled == 0:
                    step.start(acc, self._state[i][0])
                step.accumulate(acc, self._group[i], y, self._filled, self._chunks)
        else:
            self._buffer[self._filled] = y
        self._filled += 1
        self._steps += 1
        if self._filled < self.model.config.chunk:
            return None
        self._filled = 0
        shift_read = None if shift is None else (shift, self._fam_stream.read)
        if self._stack is not None:
            mu, log_var, logits, h, c = self._stack.finish(self._acc, *self._state, self._chunks)
            self._state = (h, c)
            mu, var, probs = _mixture_moments(mu, log_var, logits.tolist())
            return self._emit_moments(mu, var * math.exp(self._log_scale + self._correction(mu)), probs, shift_read)
        if self._numpy is not None:
            outs = []
            for i, (step, acc) in enumerate(zip(self._numpy, self._acc, strict=True)):
                mu, log_var, logits, h, c = step.finish(acc, *self._state[i], self._chunks)
                self._state[i] = (h, c)
                outs.append((float(mu), float(log_var), np.asarray(logits, float).tolist()))
            if self._ensemble:
                mu, var, probs = _mixture_moments(*zip(*outs, strict=True))
                return self._emit_moments(mu, var * math.exp(self._log_scale + self._correction(mu)), probs, shift_read)
            mu, log_var, logits = outs[0]
            return self._emit(mu, log_var, logits, shift_read)
        x = self._buffer.reshape(-1)
        with torch.no_grad():
            out = self.model(
                torch.from_numpy(x)[None, None].to(self._device), self._state, start=self._chunks, rest_zeroed=True
            )
        self._state = out[3]
        mu, log_var, logits = (t[0, 0].double().cpu().numpy() for t in out[:3])
        return self._emit(float(mu), float(log_var), logits.tolist(), shift_read)

    def _emit(
        self, mu: float, log_var: float, logits: list[float], shift_read: tuple[float, float | None] | None
    ) -> ChunkBelief:
        """:meth:`_emit_moments` of a belief given by its log variance and shape logits (one network's)."""
        top = max(logits)
        e = [math.exp(v - top) for v in logits]
        total = sum(e)
        return self._emit_moments(mu, math.exp(log_var), [v / total for v in e], shift_read)

    def _emit_moments(
        self, mu: float, var: float, probs: list[float], shift_read: tuple[float, float | None] | None
    ) -> ChunkBelief:
        """The belief of the chunk just completed (:func:`_belief_of`), and on to the next chunk."""
        shift, read = shift_read if shift_read is not None else (None, None)
        index = self._chunks
        self._chunks += 1
        return _belief_of(mu, var, probs, self._steps * self.dt, index, shift, self.familiarity, read)

    def _correction(self, mu: float) -> float:
        """The ensemble's log-variance term at its mean (0 without knots)."""
        return 0.0 if self._knots is None else _interp_one(mu, *self._knots)

    def run(self, obs: np.ndarray) -> list[ChunkBelief]:
        """Stream a whole (T, 33) episode from a fresh state; a last partial chunk is dropped."""
        obs = _check_obs(obs, self.model.config.obs_dim)
        self.reset()
        return [b for y in obs if (b := self.push(y)) is not None]


def batch_beliefs(
    model: Estimator, obs: np.ndarray, dt: float = 1e-3, familiarity: Familiarity | None = None
) -> list[list[ChunkBelief]]:
    """Beliefs of every chunk of a batch (B, T, 33) in one forward pass.

    A last partial chunk is padded with its last sample (see :func:`percept.chunking.chunk`);
    with a familiarity it is dropped, as streaming drops it.
    """
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 3:
        raise ValueError(f"observations must have shape (B, T, {model.config.obs_dim}), got {obs.shape}")
    for o in obs:
        _check_obs(o, model.config.obs_dim)
    k, steps = model.config.chunk, obs.shape[1]
    device = next(model.parameters()).device
    with torch.no_grad():
        out = model.eval()(torch.from_numpy(chunk(obs, k)).to(device))
    mu, log_var, logits = (t.double().cpu().numpy() for t in out[:3])
    times = [min((i + 1) * k, steps) * dt for i in range(mu.shape[1])]
    if familiarity is None:
        return [_beliefs(mu[b], log_var[b], logits[b], times) for b in range(obs.shape[0])]
    familiarity.check_model(k, model.config.zero_rest)
    shift, read = familiarity.scores_and_reads(obs)
    lam = shift.shape[1]
    return [
        _beliefs(
            mu[b, :lam],
            log_var[b, :lam],
            logits[b, :lam],
            times[:lam],
            0,
            shift[b],
            familiarity,
            None if read is None else read[b],
        )  # fmt: skip
        for b in range(obs.shape[0])
    ]


def _belief_of(
    mu: float,
    var: float,
    probs: Sequence[float],
    time: float,
    index: int,
    shift: float | None = None,
    familiarity: Familiarity | None = None,
    read: float | None = None,
) -> ChunkBelief:
    """One chunk's belief in plain floats with the epistemic term (streaming; the numbers of :func:`_beliefs`)."""
    if familiarity is not None:
        mu, var, probs = familiarity.apply_one(mu, var, probs, shift, read)
    probs = tuple([float(p) for p in probs])
    if not (math.isfinite(mu) and math.isfinite(var) and var > 0 and math.isfinite(sum(probs))):
        raise FloatingPointError(
            f"estimator produced a non-finite belief at chunk {index}: mu={mu}, var={var}, probs={probs}"
        )
    ent = -sum([p * math.log(max(p, 1e-300)) for p in probs]) / math.log(len(probs))
    return ChunkBelief(index, float(time), float(mu), float(var), probs, ent, shift)


def _beliefs(
    mu: np.ndarray,
    log_var: np.ndarray,
    logits: np.ndarray,
    times: list[float],
    first: int = 0,
    shift: np.ndarray | None = None,
    familiarity: Familiarity | None = None,
    read: np.ndarray | None = None,
) -> list[ChunkBelief]:
    var = np.exp(log_var)
    z = np.exp(logits - logits.max(-1, keepdims=True))  # softmax in float64
    probs = z / z.sum(-1, keepdims=True)
    if familiarity is not None:
        mu, var, probs = familiarity.apply(mu, var, probs, shift, read)
    ent = shape_entropy(probs)
    out = []
    for i, t in enumerate(times):
        if not (np.isfinite(mu[i]) and np.isfinite(var[i]) and var[i] > 0 and np.isfinite(probs[i]).all()):
            raise FloatingPointError(
                f"estimator produced a non-finite belief at chunk {first + i}:"
                f" mu={mu[i]}, var={var[i]}, probs={probs[i]}"
            )
        out.append(
            ChunkBelief(
                first + i,
                float(t),
                float(mu[i]),
                float(var[i]),
                tuple(float(p) for p in probs[i]),
                float(ent[i]),
                None if shift is None else float(shift[i]),
            )
        )
    return out
