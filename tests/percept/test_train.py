import json

import numpy as np
import pytest
import torch

import percept.train as train_mod
from percept.checkpoint import load_checkpoint
from percept.model import Estimator, EstimatorConfig
from percept.train import TrainConfig, lr_factor, prepare, split_episodes, start_at_prior, train


def _synthetic(n=24, steps=40, seed=0):
    """Episodes whose q channels drift at a rate set by k and whose shape sets an offset."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(1, 197, n)
    shape = np.arange(n) % 3
    t = np.linspace(0, 1, steps)[None, :, None]
    obs = np.zeros((n, steps, 33), np.float32)
    obs[:, :, :11] = (1.0 - k[:, None, None] / 200) * t + 0.2 * shape[:, None, None]
    obs[:, :, 11:22] = 1.0 - k[:, None, None] / 200
    obs[:, :, 22:] = t
    obs += rng.normal(0, 0.01, obs.shape).astype(np.float32)
    return prepare(obs, k, shape, k=10)


def _cfg(**kw):
    return TrainConfig(
        **(
            {
                "epochs": 6,
                "batch_size": 8,
                "lr": 3e-3,
                "model": EstimatorConfig(chunk=10, hidden=16, max_chunks=4),
                "seed": 3,
            }
            | kw
        )
    )


def test_training_lowers_the_loss_and_writes_a_loadable_checkpoint(tmp_path):
    data = _synthetic()
    summary = train(data, _cfg(epochs=25), tmp_path / "m", progress=False)
    hist = json.loads((tmp_path / "m" / "history.json").read_text())
    assert hist[-1]["train_loss"] < 0.8 * hist[0]["train_loss"]
    assert summary["train"]["best_val_loss"] < hist[0]["val_loss"]
    model, meta = load_checkpoint(tmp_path / "m")
    assert meta["data_fingerprint"] == data.fingerprint
    assert meta["prior"]["k_var"] > 0 and sum(meta["prior"]["shape_probs"]) == pytest.approx(1.0)
    assert meta["train"]["train_episodes"] + meta["train"]["val_episodes"] == 24


def _interrupted_then_resumed(data, cfg, out, monkeypatch, at_epoch):
    """Train, kill the run at the validation of ``at_epoch``, resume it; return its weights."""
    real, calls = train_mod.evaluate_loss, []

    def interrupt(*args, **kwargs):
        calls.append(1)
        if len(calls) == at_epoch:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_mod, "evaluate_loss", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(data, cfg, out, progress=False)
    monkeypatch.setattr(train_mod, "evaluate_loss", real)
    train(data, cfg, out, resume=True, progress=False)
    return torch.load(out / "weights.pt", weights_only=True)


def test_resume_after_an_interruption_gives_the_same_result(tmp_path, monkeypatch):
    data = _synthetic()
    train(data, _cfg(), tmp_path / "straight", progress=False)
    b = _interrupted_then_resumed(data, _cfg(), tmp_path / "resumed", monkeypatch, at_epoch=4)
    a = torch.load(tmp_path / "straight" / "weights.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_resume_refuses_another_config(tmp_path):
    data = _synthetic()
    train(data, _cfg(epochs=1), tmp_path / "m", progress=False)
    with pytest.raises(ValueError, match="another config"):
        train(data, _cfg(epochs=2, lr=1e-2), tmp_path / "m", resume=True, progress=False)


def test_split_is_by_episode_and_seeded():
    tr, va = split_episodes(100, 0.3, seed=1)
    assert len(va) == 30 and len(tr) == 70 and not set(tr) & set(va)
    assert np.array_equal(split_episodes(100, 0.3, seed=1)[1], va)


def test_lr_schedule_warms_up_then_decays():
    f = [lr_factor(s, 100, 0.1, 0.01) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[9:], f[10:], strict=False)) and f[-1] == pytest.approx(0.01, abs=2e-3)


def test_bad_configs_and_data_are_refused():
    with pytest.raises(ValueError, match="unknown loss"):
        TrainConfig(loss="mse")
    with pytest.raises(ValueError, match="variance_head"):
        TrainConfig(loss="baseline")
    with pytest.raises(ValueError, match=r"beta=1.5 must lie in \[0, 1\]"):
        TrainConfig(loss="beta-nll", beta=1.5)
    with pytest.raises(ValueError, match="aug_log10_sigma"):
        TrainConfig(aug_log10_sigma=(-1.0, -2.0))
    with pytest.raises(ValueError, match=r"\(N, T, 33\)"):
        prepare(np.zeros((2, 10, 30)), [1, 2], [0, 1], k=5)
    with pytest.raises(ValueError, match="non-finite"):
        prepare(np.full((2, 10, 33), np.nan), [1, 2], [0, 1], k=5)


@pytest.mark.parametrize("normalisation", ["time", "channel"])
def test_constant_channels_are_centred_not_scaled(normalisation):
    cfg = EstimatorConfig(chunk=2, max_chunks=3, normalisation=normalisation)
    g = torch.Generator().manual_seed(0)
    chunks = torch.randn(8, 3, cfg.input_dim, generator=g)
    const = torch.zeros(cfg.obs_dim, dtype=torch.bool)
    const[-11:] = True  # the commands: identical in every training episode
    chunks = torch.where(const.repeat(cfg.chunk), torch.full_like(chunks, 0.3), chunks)
    _, std = train_mod.normalisation_stats(chunks, cfg)
    assert torch.all(std[const] == 1.0) and torch.all((std[~const] > 0.5) & (std[~const] < 2.0))


def test_the_augmentation_range_sets_the_training_noise(tmp_path):
    # Noise far above the signal (sigma = 3 rad) must cost training loss; a range of 1e-4 rad must not.
    data = _synthetic()
    losses = {}
    for name, rng in (("quiet", (-4.0, -4.0)), ("loud", (0.5, 0.5))):
        train(data, _cfg(epochs=12, aug_log10_sigma=rng), tmp_path / name, progress=False)
        losses[name] = json.loads((tmp_path / name / "history.json").read_text())[-1]["train_loss"]
    assert losses["loud"] > losses["quiet"] + 0.5


def test_weight_averaging_keeps_the_average_and_resumes_to_the_same_bytes(tmp_path, monkeypatch):
    data = _synthetic()
    raw = train(data, _cfg(), tmp_path / "raw", progress=False)
    avg = train(data, _cfg(ema_decay=0.9), tmp_path / "avg", progress=False)
    a = torch.load(tmp_path / "raw" / "weights.pt", weights_only=True)
    b = torch.load(tmp_path / "avg" / "weights.pt", weights_only=True)
    assert a.keys() == b.keys() and not torch.equal(a["mu_head.weight"], b["mu_head.weight"])
    assert avg["train"]["ema_decay"] == 0.9 and raw["train"]["ema_decay"] is None
    # the normalisation buffers are constants: averaging leaves them as they were
    assert all(torch.equal(a[k], b[k]) for k in ("obs_mean", "obs_std"))

    c = _interrupted_then_resumed(data, _cfg(ema_decay=0.9), tmp_path / "resumed", monkeypatch, at_epoch=3)
    assert all(torch.equal(b[k], c[k]) for k in b)
    with pytest.raises(ValueError, match=r"ema_decay=1.0 must lie in \(0, 1\)"):
        TrainConfig(ema_decay=1.0)


@pytest.mark.parametrize("per", ["batch", "episode"])
def test_the_noise_level_is_shared_by_the_batch_or_drawn_per_episode(per):
    cfg = _cfg(aug_per=per, aug_log10_sigma=(-3.0, 0.0))
    mask = train_mod._noise_mask(cfg.model)
    x = torch.zeros(32, cfg.model.max_chunks, cfg.model.input_dim)
    noisy = train_mod.augment(x, cfg, torch.Generator().manual_seed(1), mask)
    sensed = noisy[..., mask.bool()].reshape(32, -1)
    assert torch.all(noisy[..., ~mask.bool()] == 0)  # the commands are never noised
    spread = (sensed.std(1).max() / sensed.std(1).min()).item()
    if per == "batch":
        assert spread < 1.3  # one sigma: the episodes differ by sampling only
    else:
        assert spread > 10.0  # sigmas from 1e-3 to 1 rad
    again = train_mod.augment(x, cfg, torch.Generator().manual_seed(1), mask)
    assert torch.equal(noisy, again)
    with pytest.raises(ValueError, match="unknown aug_per 'chunk'"):
        TrainConfig(aug_per="chunk")


def test_ensemble_members_can_share_the_held_out_episodes(tmp_path, monkeypatch):
    real, seen = train_mod.split_episodes, []

    def record(n, fraction, seed):
        seen.append(seed)
        return real(n, fraction, seed)

    monkeypatch.setattr(train_mod, "split_episodes", record)
    data = _synthetic()
    weights = []
    for i, cfg in enumerate((_cfg(epochs=1, seed=3), _cfg(epochs=1, seed=4, split_seed=3), _cfg(epochs=1, seed=4))):
        train(data, cfg, tmp_path / str(i), progress=False)
        weights.append(torch.load(tmp_path / str(i) / "weights.pt", weights_only=True))
    assert seen == [3, 3, 4]  # the split follows split_seed, else seed
    assert not torch.equal(weights[0]["lstm.weight_ih_l0"], weights[1]["lstm.weight_ih_l0"])  # own initialisation


def test_a_log_space_model_trains_and_lowers_its_loss(tmp_path):
    data = _synthetic()
    model_cfg = EstimatorConfig(chunk=10, hidden=16, max_chunks=4, stiffness_space="log")
    summary = train(data, _cfg(epochs=25, model=model_cfg), tmp_path / "m", progress=False)
    hist = json.loads((tmp_path / "m" / "history.json").read_text())
    assert hist[-1]["train_loss"] < 0.8 * hist[0]["train_loss"]
    assert summary["train"]["best_val_loss"] < hist[0]["val_loss"]
    model, _ = load_checkpoint(tmp_path / "m")
    assert model.config.stiffness_space == "log"


@pytest.mark.parametrize("space", ["linear", "log"])
def test_an_untrained_model_starts_at_the_training_prior(space):
    model = Estimator(EstimatorConfig(chunk=10, hidden=8, max_chunks=4, stiffness_space=space)).eval()
    prior = {"k_mean": 80.0, "k_var": 900.0}
    start_at_prior(model, prior)
    with torch.no_grad():
        model.mu_head.weight.zero_()  # what the heads give before the LSTM has learnt anything
        model.log_var_head.weight.zero_()
        mu, log_var, _, _ = model(torch.randn(2, 3, 330))
    torch.testing.assert_close(mu, torch.full_like(mu, 80.0))
    torch.testing.assert_close(log_var.exp(), torch.full_like(mu, 900.0), rtol=1e-4, atol=0.0)


def test_offset_augmentation_adds_one_constant_per_episode_and_sensed_channel():
    cfg = _cfg(aug_offset_std=0.5, aug_log10_sigma=(-9.0, -9.0))
    mask = train_mod._noise_mask(cfg.model)
    x = torch.zeros(3, 4, 330)
    out = train_mod.augment(x, cfg, torch.Generator().manual_seed(0), mask).reshape(3, 40, 33)
    assert torch.allclose(out, out[:, :1].expand_as(out), atol=1e-6)  # constant over time
    assert torch.all(out[..., 22:] == 0) and out[..., :22].std() > 0.2  # sensors only, at the std asked
    assert not torch.allclose(out[0], out[1])  # its own draw per episode
    with pytest.raises(ValueError, match="aug_offset_std"):
        _cfg(aug_offset_std=-1.0)


def test_normalisation_statistics_are_taken_after_the_rest_zeroing():
    model_cfg = EstimatorConfig(chunk=10, hidden=16, max_chunks=4, zero_rest=10)
    chunks = torch.randn(5, 4, 330) + 3.0
    mean, _ = train_mod.normalisation_stats(chunks, model_cfg)
    plain, _ = train_mod.normalisation_stats(chunks, EstimatorConfig(chunk=10, hidden=16, max_chunks=4))
    sensed = torch.arange(330) % 33 < 22
    assert plain[:, sensed].mean() > 2.5 and mean[:, sensed].abs().mean() < 0.5  # q, q_dot read from rest
    torch.testing.assert_close(mean[:, ~sensed], plain[:, ~sensed])  # the commands as they are


def test_a_shorter_probe_profile_trains_with_its_own_number_of_chunks(tmp_path, monkeypatch):
    # press episodes are 1.3 s (26 chunks), Table 1's 2.2 s (44): the time normalisation
    # covers the episodes' own length, whatever the config's default.
    import sim.dataset

    n, steps = 24, 30
    rng = np.random.default_rng(0)

    class FakeSplit:
        obs = rng.normal(0, 1, (n, steps, 33)).astype(np.float32)
        stiffness = rng.uniform(1, 197, n)
        shape = np.arange(n) % 3
        metadata = {
            "complete": True,
            "schema_version": 1,
            "mujoco_version": "test",
            "object_model": "shell",
            "base_seed": 0,
            "profile": "press",
        }

        def __len__(self):
            return n

    monkeypatch.setattr(sim.dataset, "load_split", lambda *a, **k: FakeSplit())
    cfg = _cfg(epochs=2)  # max_chunks=4 in the config; the episodes have 3
    train_mod.train_on_split("standard", tmp_path / "m", cfg, progress=False, profile="press")
    model, meta = load_checkpoint(tmp_path / "m")
    assert model.config.max_chunks == steps // 10
    assert meta["data"]["profile"] == "press"
