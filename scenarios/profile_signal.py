"""What each probe profile's signal carries, measured with the non-neural reference.

Before any estimator is trained for a new probe profile, the kernel-ridge reference
(``percept.reference``) is fitted on that profile's grasps of the standard training grid and
read on validation objects probed the same way (``val_log``: eight stiffnesses, log-spaced, so
the soft end is sampled as densely as the stiff one). Its relative stiffness error per band
of k, side by side with Table 1's, says where a profile adds information. The reference sees
only the profile's pressing interval (``CommandProfile.sense_window``), as window means.

Two readings per profile: noise-free (features of the simulated grasps), and with sensor
noise at the large-noise level of the paper's test split (sigma^2 = 8e-4 on q and q_dot), the
reference then fitted on noisy replicas with the estimator's augmentation range (the
like-for-like reference for a noise-robust estimator).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from percept.defaults import AUG_LOG10_SIGMA
from percept.reference import ReferenceEstimator, features, noisy_features
from scenarios.probes import model_label
from sim.dataset import load_split
from sim.episode import Noise, add_noise
from sim.files import save_figure_atomic, write_text_atomic
from sim.profiles import PROFILES, TABLE1, get_profile
from sim.splits import LARGE_NOISE_VAR

BANDS = ((0.0, 5.0), (5.0, 30.0), (30.0, 110.0), (110.0, math.inf))
"""Bands of k (N/m): the soft end where single-shot grips drop objects, two middle bands, the
stiff end where Table 1's signal saturates (port notes: little change above about 50 N/m)."""
TRAIN_SPLIT = "standard"
READ_SPLIT = "val_log"  # validation objects: choosing profiles never looks at a test split
NOISY_LOG10_SIGMA = 0.5 * math.log10(LARGE_NOISE_VAR)
BOOT = 2000


@dataclass(frozen=True)
class ProfileSignal:
    """The reference's relative stiffness error |k_hat - k| / k on one profile's grasps."""

    profile: str
    duration_s: float
    train_episodes: int
    read_episodes: int
    per_k: dict[str, dict[str, float]]  # reading -> {k: mean relative error}
    bands: dict[str, list[dict]]  # reading -> per band: low, high, mean, lo, hi, objects
    mae: dict[str, float]  # reading -> MAE (N/m)
    model: str | None = None  # the trained estimator read beside the reference, if any


def _band_stats(rel: np.ndarray, k: np.ndarray, objects: np.ndarray, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for lo, hi in BANDS:
        m = (k > lo) & (k <= hi)
        ids = np.unique(objects[m])
        per_obj = np.array([rel[m & (objects == o)].mean() for o in ids])
        boot = per_obj[rng.integers(0, len(per_obj), (BOOT, len(per_obj)))].mean(1) if len(per_obj) else np.array([])
        rows.append(
            {
                "low": lo,
                "high": None if math.isinf(hi) else hi,
                "mean": float(per_obj.mean()) if len(per_obj) else None,
                "lo": float(np.quantile(boot, 0.025)) if len(boot) else None,
                "hi": float(np.quantile(boot, 0.975)) if len(boot) else None,
                "objects": len(per_obj),
            }
        )
    return rows


def measure_profile(
    name: str,
    *,
    train_limit: int | None = None,
    data_dir: Path | None = None,
    generate_missing: bool = True,
    workers: int | None = None,
    seed: int = 0,
    model: Path | None = None,
) -> ProfileSignal:
    """Fit the reference on ``name``'s training grasps and read it on its validation grasps.

    With ``model`` (a checkpoint trained on this profile's grasps) its final-chunk mean is read
    on the same grasps too: noise-free, and with white noise of the large-noise level added to
    q and q_dot of every sample (what the ``large_noise`` split does to ``iid``).
    """
    profile = get_profile(name)
    train = load_split(
        TRAIN_SPLIT, data_dir, train_limit, generate_missing=generate_missing, workers=workers, profile=profile
    )
    read = load_split(READ_SPLIT, data_dir, generate_missing=generate_missing, workers=workers, profile=profile)
    window = profile.sense_window
    x_tr, x_rd = features(train.obs, window=window), features(read.obs, window=window)
    k_tr, k_rd = train.stiffness.astype(float), read.stiffness.astype(float)
    objects = np.unique(np.stack([read.shape.astype(float), k_rd], axis=1), axis=0, return_inverse=True)[1].ravel()
    readings = {
        "noise-free": (None, x_rd),
        "large noise": (
            AUG_LOG10_SIGMA,
            noisy_features(x_rd, (NOISY_LOG10_SIGMA,) * 2, 1, np.random.default_rng([seed, 3])),
        ),
    }
    estimates = {}
    for reading, (train_noise, x) in readings.items():
        est = ReferenceEstimator.tuned_features(x_tr, k_tr, train.shape, seed=seed, train_noise=train_noise)
        estimates[reading] = est.predict_features(x)[0]
    if model is not None:
        for reading, k_hat in _estimator_readings(model, name, read.obs, seed).items():
            estimates[reading] = k_hat
    per_k, bands, mae = {}, {}, {}
    for reading, k_hat in estimates.items():
        rel = np.abs(k_hat - k_rd) / k_rd
        per_k[reading] = {f"{k:g}": float(rel[k_rd == k].mean()) for k in np.unique(k_rd)}
        bands[reading] = _band_stats(rel, k_rd, objects, seed)
        mae[reading] = float(np.abs(k_hat - k_rd).mean())
    return ProfileSignal(
        name, profile.duration, len(train), len(read), per_k, bands, mae, None if model is None else model_label(model)
    )


def _estimator_readings(model_dir: Path, profile: str, obs: np.ndarray, seed: int) -> dict[str, np.ndarray]:
    """The checkpoint's final-chunk stiffness mean on ``obs``, noise-free and at the large noise."""
    from percept.checkpoint import check_profile, load_checkpoint
    from percept.evaluation import predict

    net, meta = load_checkpoint(model_dir)
    check_profile(meta, profile, model_dir)
    rng = np.random.default_rng([seed, 5])
    noisy = np.stack([add_noise(o.astype(np.float64), Noise("iid", LARGE_NOISE_VAR), rng) for o in obs])
    return {
        "estimator, noise-free": predict(net, obs)[0][:, -1],
        "estimator, large noise": predict(net, noisy.astype(np.float32))[0][:, -1],
    }


def _fmt_band(row: dict) -> str:
    if row["mean"] is None:
        return "-"
    return f"{row['mean']:.3f} [{row['lo']:.3f}, {row['hi']:.3f}]"


def _band_name(row: dict) -> str:
    return f"k > {row['low']:g}" if row["high"] is None else f"{row['low']:g} < k <= {row['high']:g}"


def adds_information(result: ProfileSignal, baseline: ProfileSignal) -> list[str]:
    """The bands (and readings) where ``result``'s interval lies wholly below the baseline's mean."""
    out = []
    for reading, rows in result.bands.items():
        if reading not in baseline.bands:
            continue
        for row, base in zip(rows, baseline.bands[reading], strict=True):
            if row["hi"] is not None and base["mean"] is not None and row["hi"] < base["mean"]:
                out.append(f"{_band_name(row)} ({reading})")
    return out


def format_report(results: list[ProfileSignal]) -> str:
    """A markdown table per reading: relative error per band, every profile side by side."""
    base = next((r for r in results if r.profile == TABLE1.name), None)
    lines = [
        "# What each probe profile's signal carries",
        "",
        f"Kernel-ridge reference (`percept/reference.py`) fitted on each profile's grasps of `{TRAIN_SPLIT}`,"
        f" read on the same profile's grasps of the validation split `{READ_SPLIT}`; mean relative stiffness"
        " error |k_hat - k| / k per band of k, 95 % bootstrap interval over objects (shape x k).",
        "",
    ]
    for reading in _readings(results):
        lines += [f"## {reading}", ""]
        header = "| profile | duration (s) | train / read episodes | MAE (N/m) | " + " | ".join(
            _band_name(row) for row in results[0].bands["noise-free"]
        )
        lines += [header + " |", "|" + " --- |" * (4 + len(BANDS))]
        for r in (r for r in results if reading in r.bands):
            cells = " | ".join(_fmt_band(row) for row in r.bands[reading])
            lines.append(
                f"| {r.profile} | {r.duration_s:.1f} | {r.train_episodes} / {r.read_episodes} | {r.mae[reading]:.1f}"
                f" | {cells} |"
            )
        lines.append("")
    if base is not None:
        lines += ["## Where a profile adds information (interval below Table 1's mean)", ""]
        for r in results:
            if r.profile != TABLE1.name:
                lines.append(f"- {r.profile}: {', '.join(adds_information(r, base)) or 'nowhere'}")
        lines.append("")
    return "\n".join(lines)


def plot(results: list[ProfileSignal], path: Path) -> Path:
    """Relative error against k, one line per profile, one panel per reading (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    readings = _readings(results)
    fig, axes = plt.subplots(1, len(readings), figsize=(5.5 * len(readings), 4), sharey=True, squeeze=False)
    for ax, reading in zip(axes[0], readings, strict=True):
        for r in (r for r in results if reading in r.per_k):
            ks = [float(k) for k in r.per_k[reading]]
            ax.plot(ks, list(r.per_k[reading].values()), "o-", label=f"{r.profile} ({r.duration_s:.1f} s)")
        ax.set_xscale("log")
        ax.set_xlabel("true stiffness k (N/m)")
        ax.set_title(reading if reading.startswith("estimator") else f"reference, {reading}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean |k_hat - k| / k")
    axes[0][0].legend()
    fig.tight_layout()
    save_figure_atomic(fig, path, format="png", dpi=120)
    plt.close(fig)
    return path


def write_report(results: list[ProfileSignal], out_dir: Path) -> list[Path]:
    """``profile_signal.json``, ``README.md`` and ``profile_signal.png`` under ``out_dir``, atomically."""
    paths = [
        write_text_atomic(out_dir / "profile_signal.json", json.dumps([asdict(r) for r in results], indent=2) + "\n"),
        write_text_atomic(out_dir / "README.md", format_report(results) + "\n"),
    ]
    paths.append(plot(results, out_dir / "profile_signal.png"))
    return paths


def _readings(results: list[ProfileSignal]) -> list[str]:
    """Every reading any profile has, in first-seen order (the reference's two come first)."""
    return list(dict.fromkeys(reading for r in results for reading in r.bands))


def check_profiles(names: list[str]) -> list[str]:
    """The names, each a registered profile (a clear error otherwise), with Table 1's first."""
    for name in names:
        get_profile(name)
    return sorted(dict.fromkeys([TABLE1.name, *names]), key=list(PROFILES).index)


__all__ = ["BANDS", "ProfileSignal", "adds_information", "check_profiles", "format_report", "measure_profile", "plot"]
