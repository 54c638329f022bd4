"""Training: Adam, mini-batch 64, online noise augmentation, episode-wise 70/30 split.

Recipe (the paper's 50,000 epochs at lr 1e-4 would take about 39 h on 2 CPU cores):
Adam with weight decay 1e-3 (Table 2), a one-cycle schedule (linear warm-up over the first
``warmup`` of the run to ``lr``, cosine decay to ``lr * final_lr_ratio``) over a fixed
number of epochs, and the weights of the epoch with the lowest validation loss (eq. 10,
noise-free validation episodes) are kept. With ``time_budget_min`` the number of epochs is
fixed before the first epoch from the measured duration of a few training steps and
stored, so a resumed run follows the same schedule (use ``epochs`` for a run that must
give the same bytes when repeated; a different number of CPU threads sums in another order
and parts from it by float rounding). Gradients are clipped to norm ``clip_norm``; the
variance head starts at the training prior's log variance and the mean head at the prior
mean, so the first NLL gradients are those of a calibrated guess.

With ``ema_decay`` an exponential moving average of the weights (Polyak averaging, torch's
``AveragedModel``) is updated after every optimiser step; validation, the choice of the best
epoch and the checkpoint then use the averaged weights, which smooths out the step-to-step
noise that dropout, augmentation and the peak learning rate put into a single iterate.

Augmentation (Sec. 2.4): for each mini-batch draw log10 sigma ~ U(-4, -1) and add
N(0, sigma^2) to the raw q and q_dot channels (never q_cmd), before normalisation; with
``aug_per="episode"`` each episode of the batch draws its own sigma instead, so every batch
mixes near-clean and noisy episodes. The range
is ``aug_log10_sigma`` (the paper's by default); the test splits' largest noise is
sigma = 0.028 (variance 8e-4), so an upper end of about -1.5 still covers every test split.

With ``aug_offset_std`` > 0 (beyond the paper) each episode of every batch also gets one
constant offset per q and q_dot channel, N(0, aug_offset_std^2), a per-episode sensor
calibration error (the ``offset_noise`` test split's kind); drawn after the white noise, from
the same generator.

Every epoch the full training state (weights, optimiser, schedule, random generator,
history) is written atomically; ``resume=True`` continues from it to the same result.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm.auto import tqdm

from percept.checkpoint import save_checkpoint
from percept.chunking import chunk
from percept.defaults import ALPHA, AUG_LOG10_SIGMA, BETA, LR
from percept.losses import LOSSES, baseline_loss, beta_nll_ce, nll_ce
from percept.model import Estimator, EstimatorConfig, log_space_moments, zero_rest_chunks
from sim.files import atomic_write, write_text_atomic
from sim.profiles import TABLE1, get_profile
from sim.progress import TRAIN_S_PER_EPISODE_EPOCH, announce

SENSED_CHANNELS = 22  # q and q_dot of 11 joints come first in each 33-value sample (sim.constants)
AUG_PER = ("batch", "episode")  # one noise level per mini-batch (Sec. 2.4) or per episode
STATE_FILE = "training_state.pt"
CONSTANT_CHANNEL_STD = 1e-6  # below this a training channel counts as constant (not scaled)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (stored in the checkpoint)."""

    loss: str = "nll"
    alpha: float = ALPHA  # baseline (eq. 13) only
    beta: float = BETA  # beta-nll only
    lr: float = LR
    final_lr_ratio: float = 0.01
    warmup: float = 0.05
    clip_norm: float = 5.0
    weight_decay: float = 1e-3  # Table 2
    batch_size: int = 64  # Table 2
    epochs: int | None = 1000
    time_budget_min: float | None = None
    val_fraction: float = 0.3  # Sec. 2.4: 70 % / 30 %
    seed: int = 0
    # Seed of the 70/30 split alone (None: ``seed``). Members of an ensemble that share it hold
    # out the same episodes, so the ensemble can be calibrated on episodes none of them saw.
    split_seed: int | None = None
    augment: bool = True
    ema_decay: float | None = None  # weight averaging per step; None trains and keeps the raw iterate
    aug_log10_sigma: tuple[float, float] = AUG_LOG10_SIGMA  # range of log10 sigma (rad, rad/s)
    aug_per: str = "batch"  # what shares one noise level: "batch" (the paper) or "episode"
    aug_offset_std: float = 0.0  # per-episode constant offset on q and q_dot (rad, rad/s); 0: none
    model: EstimatorConfig = field(default_factory=EstimatorConfig)

    @property
    def episode_split_seed(self) -> int:
        """The seed of the train/validation split by episode."""
        return episode_split_seed(self.to_dict())

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r}; expected one of {LOSSES}")
        if self.epochs is None and self.time_budget_min is None:
            raise ValueError("give epochs or time_budget_min")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs={self.epochs} must be >= 1")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction={self.val_fraction} must lie in (0, 1)")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta={self.beta} must lie in [0, 1]")
        if self.aug_per not in AUG_PER:
            raise ValueError(f"unknown aug_per {self.aug_per!r}; expected one of {AUG_PER}")
        if not (math.isfinite(self.aug_offset_std) and self.aug_offset_std >= 0.0):
            raise ValueError(f"aug_offset_std={self.aug_offset_std} must be finite and >= 0")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"ema_decay={self.ema_decay} must lie in (0, 1) or be None")
        lo, hi = (float(x) for x in self.aug_log10_sigma)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"aug_log10_sigma={self.aug_log10_sigma} must be two finite values, low <= high")
        object.__setattr__(self, "aug_log10_sigma", (lo, hi))  # JSON gives a list
        if (self.loss == "baseline") == self.model.variance_head:
            raise ValueError("the baseline loss needs model.variance_head=False and the others True")

    def to_dict(self) -> dict:
        """Plain data for JSON."""
        return asdict(self)


@dataclass
class TrainingData:
    """Chunked episodes and labels as tensors."""

    chunks: torch.Tensor  # (N, L, 33 K) float32, raw (not normalised)
    stiffness: torch.Tensor  # (N,) float32
    shape: torch.Tensor  # (N,) int64
    fingerprint: str


def fingerprint_arrays(*arrays: np.ndarray) -> str:
    """SHA-256 over the bytes of the given arrays (identifies a data set's content)."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def prepare(obs: np.ndarray, stiffness: np.ndarray, shape: np.ndarray, k: int) -> TrainingData:
    """Chunk observations (N, T, 33) and wrap the labels."""
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 3 or obs.shape[2] != 33:
        raise ValueError(f"obs must have shape (N, T, 33), got {obs.shape}")
    if len(stiffness) != len(obs) or len(shape) != len(obs):
        raise ValueError(f"{len(obs)} episodes but {len(stiffness)} stiffness and {len(shape)} shape labels")
    if not np.isfinite(obs).all():
        raise ValueError("obs holds non-finite values")
    return TrainingData(
        chunks=torch.from_numpy(chunk(obs, k)),
        stiffness=torch.as_tensor(np.asarray(stiffness), dtype=torch.float32),
        shape=torch.as_tensor(np.asarray(shape), dtype=torch.int64),
        fingerprint=fingerprint_arrays(obs, np.asarray(stiffness), np.asarray(shape)),
    )


def episode_split_seed(train: dict) -> int:
    """The split seed of a training config as plain data (a checkpoint's ``train`` entry)."""
    return train["seed"] if train.get("split_seed") is None else train["split_seed"]


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode-wise train/validation split (never by chunk: that leaks episodes)."""
    perm = np.random.default_rng([seed, 7]).permutation(n)
    n_val = max(1, round(n * val_fraction))
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def training_prior(stiffness: np.ndarray, shape: np.ndarray, n_shapes: int) -> dict:
    """Mean and variance of k and class frequencies of the training episodes."""
    freq = np.bincount(np.asarray(shape), minlength=n_shapes) / len(shape)
    return {
        "k_mean": float(np.mean(stiffness)),
        "k_var": float(np.var(stiffness)),
        "shape_probs": [float(p) for p in freq],
    }


def normalisation_stats(chunks: torch.Tensor, cfg: EstimatorConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and per-channel std of training chunks (N, L, 33 K) for the model's normalisation.

    Taken after the model's own rest zeroing (``cfg.zero_rest``): the statistics of what the
    network is fed.
    """
    chunks = zero_rest_chunks(chunks, cfg)
    if cfg.normalisation == "channel":
        flat = chunks.reshape(-1, cfg.obs_dim)
        return flat.mean(0), _floor_constant(flat.std(0))
    if chunks.shape[1] != cfg.max_chunks:
        raise ValueError(f"time normalisation needs episodes of {cfg.max_chunks} chunks, got {chunks.shape[1]}")
    mean = chunks.mean(0)
    return mean, _floor_constant((chunks - mean).reshape(-1, cfg.obs_dim).std(0))


def _floor_constant(std: torch.Tensor) -> torch.Tensor:
    # A channel without variation in training (the commands: every episode follows Table 1)
    # is only centred: dividing by a near-zero std would turn a user's slightly different
    # command into a huge input.
    return torch.where(std < CONSTANT_CHANNEL_STD, torch.ones_like(std), std)


def start_at_prior(model: Estimator, prior: dict) -> None:
    """Set the head biases so that an untrained model's belief is the training prior.

    The inverse of eq. 11 (in log k: of the lognormal with the prior's mean and variance).
    """
    cfg = model.config
    k_var = max(prior["k_var"], 1e-6)
    with torch.no_grad():
        if cfg.stiffness_space == "log":
            m, s2 = log_space_moments(prior["k_mean"], math.log(k_var), math)
            model.mu_head.bias.fill_(2.0 * m / math.log(cfg.mu_scale) - 1.0)
            model.log_var_head.bias.fill_(math.log(s2))
        else:
            model.mu_head.bias.fill_(2.0 * prior["k_mean"] / cfg.mu_scale - 1.0)
            if model.log_var_head is not None:
                model.log_var_head.bias.fill_(math.log(k_var))


def _loss(cfg: TrainConfig, out, k, s) -> torch.Tensor:
    mu, log_var, logits, _ = out
    kk, ss = k[:, None].expand_as(mu), s[:, None].expand_as(mu)
    space = cfg.model.stiffness_space
    if cfg.loss == "nll":
        return nll_ce(kk, ss, mu, log_var, logits, space)
    if cfg.loss == "beta-nll":
        return beta_nll_ce(kk, ss, mu, log_var, logits, cfg.beta, space)
    return baseline_loss(kk, ss, mu, logits, cfg.alpha)


def _noise_mask(model_cfg: EstimatorConfig) -> torch.Tensor:
    per_sample = torch.zeros(model_cfg.obs_dim)
    per_sample[:SENSED_CHANNELS] = 1.0
    return per_sample.repeat(model_cfg.chunk)


def augment(x: torch.Tensor, cfg: TrainConfig, gen: torch.Generator, mask: torch.Tensor) -> torch.Tensor:
    """Chunks (B, L, 33 K) plus the online sensor noise of Sec. 2.4 on the masked channels.

    log10 sigma ~ U(cfg.aug_log10_sigma), one draw per batch or per episode (``cfg.aug_per``);
    the draws come from ``gen`` so a seeded run adds the same noise every time.
    """
    if cfg.aug_per == "batch":
        sigma = 10.0 ** torch.empty(1).uniform_(*cfg.aug_log10_sigma, generator=gen).item()
    else:
        log_sigma = torch.empty(len(x), 1, 1, dtype=torch.float64).uniform_(*cfg.aug_log10_sigma, generator=gen)
        sigma = (10.0**log_sigma).float().to(x.device)
    noise = torch.randn(x.shape, generator=gen).to(x.device)
    out = x + sigma * noise * mask
    if cfg.aug_offset_std > 0.0:
        d = cfg.model.obs_dim
        offset = torch.randn((len(x), 1, d), generator=gen).to(x.device) * cfg.aug_offset_std
        out = out + offset.repeat(1, 1, cfg.model.chunk) * mask
    return out


def lr_factor(step: int, total: int, warmup: float, final_ratio: float) -> float:
    """One-cycle factor: linear warm-up, then cosine from 1 to ``final_ratio``."""
    w = max(1, round(warmup * total))
    if step < w:
        return (step + 1) / w
    frac = min(1.0, (step - w) / max(1, total - w))
    return final_ratio + (1 - final_ratio) * 0.5 * (1 + math.cos(math.pi * frac))


@torch.no_grad()
def evaluate_loss(
    model: Estimator, cfg: TrainConfig, data: TrainingData, idx: np.ndarray, device: torch.device, batch: int = 256
) -> float:
    """Mean loss over the episodes ``idx`` (no augmentation, dropout off)."""
    model.eval()
    total, count = 0.0, 0
    for a in range(0, len(idx), batch):
        b = torch.as_tensor(idx[a : a + batch])
        x = data.chunks[b].to(device)
        loss = _loss(cfg, model(x), data.stiffness[b].to(device), data.shape[b].to(device))
        total += loss.item() * len(b)
        count += len(b)
    return total / count


def _epochs_for_budget(
    model: Estimator,
    cfg: TrainConfig,
    data: TrainingData,
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    dev: torch.device,
    probe_steps: int = 3,
) -> int:
    """Epochs that fit ``cfg.time_budget_min``, from timing a few steps on a copy of the model."""
    import copy

    probe = copy.deepcopy(model).train()
    opt = torch.optim.Adam(probe.parameters(), lr=0.0)
    b = torch.as_tensor(train_idx[: cfg.batch_size])
    x, k, s = data.chunks[b].to(dev), data.stiffness[b].to(dev), data.shape[b].to(dev)
    t0 = time.perf_counter()
    for _ in range(probe_steps):
        loss = _loss(cfg, probe(x), k, s)
        opt.zero_grad()
        loss.backward()
        opt.step()
    step_s = (time.perf_counter() - t0) / probe_steps
    steps = math.ceil(len(train_idx) / cfg.batch_size)
    epoch_s = step_s * (steps + len(val_idx) / cfg.batch_size / 3)  # validation: forward only
    return max(1, int(cfg.time_budget_min * 60 / epoch_s))


def _announce(cfg: TrainConfig, st: dict, n_train: int, n_val: int, dev: torch.device) -> None:
    """Say how many epochs are about to run and for about how long, if that is long."""
    left = st["epochs"] - st["epoch"]
    if cfg.epochs is None:  # the schedule was fitted into the budget
        seconds, how = cfg.time_budget_min * 60 * left / st["epochs"], "the --time-budget"
    else:
        seconds = left * n_train * TRAIN_S_PER_EPISODE_EPOCH
        how = f"{TRAIN_S_PER_EPISODE_EPOCH * 1e3:g} ms per training episode and epoch, measured on 2 CPU cores"
        if dev.type != "cpu":
            how += f"; on {dev.type} it is much faster"
    announce(
        f"training {left} epoch{'s' * (left != 1)} ({cfg.loss} loss) on {n_train} episodes,"
        f" validating on {n_val}, on {dev.type}",
        seconds,
        how,
        "Every epoch is saved: --resume continues an interrupted run; --epochs N or --time-budget MIN shortens it.",
    )


def train(
    data: TrainingData,
    cfg: TrainConfig,
    out_dir: Path,
    *,
    resume: bool = False,
    device: str | None = None,
    progress: bool = True,
    meta: dict | None = None,
) -> dict:
    """Train an estimator; write the best-validation checkpoint to ``out_dir``; return its summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    train_idx, val_idx = split_episodes(len(data.stiffness), cfg.val_fraction, cfg.episode_split_seed)

    torch.manual_seed(cfg.seed)
    model = Estimator(cfg.model)
    model.set_normalisation(*normalisation_stats(data.chunks[torch.as_tensor(train_idx)], cfg.model))
    prior = training_prior(data.stiffness[train_idx].numpy(), data.shape[train_idx].numpy(), cfg.model.n_shapes)
    start_at_prior(model, prior)
    model.to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ema = (
        AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema_decay), use_buffers=True)
        if cfg.ema_decay is not None
        else None
    )
    kept = model if ema is None else ema.module  # the weights validated and checkpointed
    gen = torch.Generator().manual_seed(cfg.seed)
    mask = _noise_mask(cfg.model).to(dev)
    steps_per_epoch = math.ceil(len(train_idx) / cfg.batch_size)
    st = {"epoch": 0, "epochs": cfg.epochs, "best_val": math.inf, "best_epoch": -1, "history": [], "elapsed_s": 0.0}
    best_state = None

    state_path = out_dir / STATE_FILE
    if resume and state_path.exists():
        saved = torch.load(state_path, map_location="cpu", weights_only=True)
        if saved["config"] != json.dumps(cfg.to_dict(), sort_keys=True) or saved["fingerprint"] != data.fingerprint:
            raise ValueError(f"{state_path}: saved run has another config or data set; not resuming")
        model.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optimizer"])
        gen.set_state(saved["generator"])
        torch.set_rng_state(saved["torch_rng"])  # dropout draws from the global generator
        if dev.type == "cuda" and "cuda_rng" in saved:
            torch.cuda.set_rng_state(saved["cuda_rng"], dev)
        if ema is not None:
            ema.load_state_dict(saved["ema"])
        best_state = saved["best_model"]
        st = json.loads(saved["progress"])

    def save_state() -> None:
        blob = {
            "config": json.dumps(cfg.to_dict(), sort_keys=True),
            "fingerprint": data.fingerprint,
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "generator": gen.get_state(),
            "best_model": best_state if best_state is not None else kept.state_dict(),
            "progress": json.dumps(st),
            "torch_rng": torch.get_rng_state(),
        }
        if ema is not None:
            blob["ema"] = ema.state_dict()
        if dev.type == "cuda":
            blob["cuda_rng"] = torch.cuda.get_rng_state(dev)
        atomic_write(state_path, lambda p: torch.save(blob, p))

    if st["epochs"] is None:
        st["epochs"] = _epochs_for_budget(model, cfg, data, train_idx, val_idx, dev)
        save_state()
    if progress:
        _announce(cfg, st, len(train_idx), len(val_idx), dev)
    bar = tqdm(total=st["epochs"], initial=st["epoch"], unit="epoch", desc=f"train {cfg.loss}", disable=not progress)
    while st["epochs"] is None or st["epoch"] < st["epochs"]:
        t0 = time.perf_counter()
        model.train()
        perm = torch.as_tensor(train_idx)[torch.randperm(len(train_idx), generator=gen)]
        total = st["epochs"]
        running = 0.0
        for i in range(steps_per_epoch):
            b = perm[i * cfg.batch_size : (i + 1) * cfg.batch_size]
            x = data.chunks[b].to(dev)
            if cfg.augment:
                x = augment(x, cfg, gen, mask)
            for g in opt.param_groups:
                g["lr"] = cfg.lr * lr_factor(
                    st["epoch"] * steps_per_epoch + i, total * steps_per_epoch, cfg.warmup, cfg.final_lr_ratio
                )
            loss = _loss(cfg, model(x), data.stiffness[b].to(dev), data.shape[b].to(dev))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip_norm)
            opt.step()
            if ema is not None:
                ema.update_parameters(model)
            running += loss.item()
        val = evaluate_loss(kept, cfg, data, val_idx, dev)
        st["elapsed_s"] += time.perf_counter() - t0
        st["history"].append({"epoch": st["epoch"], "train_loss": running / steps_per_epoch, "val_loss": val})
        if val < st["best_val"]:
            st["best_val"], st["best_epoch"] = val, st["epoch"]
            best_state = {k: v.detach().clone().cpu() for k, v in kept.state_dict().items()}
        st["epoch"] += 1
        save_state()
        bar.set_postfix(train=f"{running / steps_per_epoch:.3f}", val=f"{val:.3f}", best=f"{st['best_val']:.3f}")
        bar.update(1)
    bar.close()

    model.load_state_dict(best_state)
    summary = {
        "train": cfg.to_dict()
        | {
            "epochs_run": st["epoch"],
            "best_epoch": st["best_epoch"],
            "best_val_loss": st["best_val"],
            "elapsed_s": st["elapsed_s"],
            "device": str(dev),
            "train_episodes": len(train_idx),
            "val_episodes": len(val_idx),
        },
        "prior": prior,
        "data_fingerprint": data.fingerprint,
        **(meta or {}),
    }
    save_checkpoint(out_dir, model.cpu(), summary)
    write_text_atomic(out_dir / "history.json", json.dumps(st["history"]) + "\n")
    return summary


def train_on_split(
    split: str,
    out_dir: Path,
    cfg: TrainConfig,
    *,
    data_dir: Path | None = None,
    limit: int | None = None,
    resume: bool = False,
    device: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    profile: str = TABLE1.name,
) -> dict:
    """Train on a simulated split from the data-set cache (generated first if missing).

    ``profile`` names the probe command profile of the grasps (``sim.profiles``); the
    checkpoint records it and is refused data of another.
    """
    from sim.dataset import load_split

    ds = load_split(split, data_dir, limit, generate_missing=True, workers=workers, profile=get_profile(profile))
    data = prepare(ds.obs, ds.stiffness, ds.shape, cfg.model.chunk)
    # The time normalisation covers the episodes' own length: Table 1's 44 chunks, a shorter
    # probe profile's fewer (press: 26).
    cfg = replace(cfg, model=replace(cfg.model, max_chunks=int(data.chunks.shape[1])))
    meta = {
        "data": {
            "split": split,
            "episodes": len(ds),
            "complete": ds.metadata["complete"],
            "schema_version": ds.metadata["schema_version"],
            "mujoco_version": ds.metadata["mujoco_version"],
            "object_model": ds.metadata["object_model"],
            "base_seed": ds.metadata["base_seed"],
            "profile": ds.metadata["profile"],
        }
    }
    return train(data, cfg, out_dir, resume=resume, device=device, progress=progress, meta=meta)
