"""A user's own proprioceptive log in, beliefs over time out (CSV and PNG).

Input: a (T, 33) log of ``[q, q_dot, q_cmd]`` of the 11 flexion joints at 1 kHz, recorded
with the Table 1 profile from its start, as

- ``.npz`` with an array ``obs`` of shape (T, 33) (read with ``allow_pickle=False``), or
- ``.csv`` with a header row naming the 33 channels (``sim.constants.CHANNELS``, e.g.
  ``q_ffj1``, ``qdot_ffj1``, ``qcmd_ffj1``), in any column order; other columns are ignored.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from percept.streaming import ChunkBelief  # noqa: E402
from sim.constants import CHANNELS, SHAPES  # noqa: E402
from sim.files import DataFileError, check_file, read_npz  # noqa: E402


def read_log(path: Path) -> np.ndarray:
    """Read a (T, 33) float32 log from .npz or .csv; refuse anything else clearly.

    Every problem with the file raises :class:`sim.files.DataFileError` naming it (a
    ``ValueError``); a missing file, FileNotFoundError.
    """
    path = Path(path)
    if path.suffix not in (".npz", ".csv"):
        raise DataFileError(path, f"unknown log format {path.suffix!r}; expected .npz or .csv")
    check_file(path, what="a log file (.npz or .csv)")
    if path.suffix == ".npz":
        arrays = read_npz(path, what="a log (.npz with an array 'obs')")
        if "obs" not in arrays:
            raise DataFileError(path, f"no array 'obs' (found {sorted(arrays)})")
        if arrays["obs"].dtype.kind not in "iuf":
            raise DataFileError(path, f"'obs' must hold numbers, found dtype {arrays['obs'].dtype}")
        obs = np.asarray(arrays["obs"], dtype=np.float32)
    else:
        obs = _read_csv(path)
    if obs.ndim != 2 or obs.shape[1] != len(CHANNELS) or obs.shape[0] == 0:
        raise DataFileError(path, f"log must have shape (T, {len(CHANNELS)}), got {obs.shape}")
    if not np.isfinite(obs).all():
        t, c = np.argwhere(~np.isfinite(obs))[0]
        raise DataFileError(path, f"value at step {t}, channel {CHANNELS[c]} is not finite")
    return obs


def _read_csv(path: Path) -> np.ndarray:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            missing = [c for c in CHANNELS if c not in header]
            if missing:
                raise DataFileError(
                    path,
                    f"missing columns {missing[:5]}{' ...' if len(missing) > 5 else ''};"
                    f" expected the 33 channels {CHANNELS[0]} .. {CHANNELS[-1]}",
                )
            cols = [header.index(c) for c in CHANNELS]
            rows = []
            for n, row in enumerate(reader, start=2):
                try:
                    rows.append([float(row[c]) for c in cols])
                except (ValueError, IndexError):
                    raise DataFileError(path, f"line {n} is not a row of numbers for the 33 channels") from None
    except UnicodeDecodeError as err:
        raise DataFileError(
            path, f"expected a UTF-8 CSV log, found bytes that are not text (at byte {err.start})"
        ) from None
    except csv.Error as err:
        raise DataFileError(path, f"expected a CSV log, found a malformed CSV ({err})") from None
    return np.asarray(rows, dtype=np.float32).reshape(-1, len(CHANNELS))


def write_beliefs_csv(beliefs: Sequence[ChunkBelief], path: Path) -> Path:
    """One row per chunk: time, stiffness mean / variance / std, shape probabilities, entropy.

    Beliefs that carry a shift score (a checkpoint with a familiarity) add a ``shift`` column.
    """
    with_shift = any(b.shift is not None for b in beliefs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "chunk",
                "time_s",
                "stiffness_mean",
                "stiffness_var",
                "stiffness_std",
                *[f"p_{s}" for s in SHAPES],
                "entropy",
                *(["shift"] if with_shift else []),
            ]
        )
        for b in beliefs:
            w.writerow(
                [
                    b.chunk,
                    f"{b.time:.4f}",
                    f"{b.stiffness_mean:.6g}",
                    f"{b.stiffness_var:.6g}",
                    f"{np.sqrt(b.stiffness_var):.6g}",
                    *[f"{p:.6g}" for p in b.shape_probs],
                    f"{b.entropy:.6g}",
                    *([f"{b.shift:.6g}"] if with_shift else []),
                ]
            )
    return path


def plot_beliefs(
    beliefs: Sequence[ChunkBelief], path: Path, true_k: float | None = None, true_shape: str | None = None
) -> Path:
    """Stiffness mean +- sigma over time, and shape probabilities over time."""
    t = np.array([b.time for b in beliefs])
    mu = np.array([b.stiffness_mean for b in beliefs])
    sd = np.sqrt([b.stiffness_var for b in beliefs])
    probs = np.array([b.shape_probs for b in beliefs])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    a1.fill_between(t, mu - sd, mu + sd, alpha=0.3, label="mu +- sigma")
    a1.plot(t, mu, label="mu")
    if true_k is not None:
        a1.axhline(true_k, color="k", ls="--", lw=1, label=f"true k = {true_k:g}")
    a1.set_ylabel("stiffness (N/m)")
    a1.legend(fontsize=8)
    for i, s in enumerate(SHAPES):
        a2.plot(t, probs[:, i], label=s, lw=2.5 if s == true_shape else 1.2)
    a2.set_ylim(-0.02, 1.02)
    a2.set_ylabel("p(shape)")
    a2.set_xlabel("time (s)")
    a2.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
