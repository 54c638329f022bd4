"""The reference estimator's fitted state: it round-trips, matches its checkpoint, spares the simulator."""

import json

import numpy as np
import pytest
import torch

import sim.dataset
from percept.checkpoint import load_checkpoint, save_checkpoint
from percept.evaluation import evaluate_on_split, fitted_reference, reference_cache_path, reference_variants
from percept.model import Estimator, EstimatorConfig
from percept.reference import REFERENCE_FILE, ReferenceState, ReferenceStateError
from percept.shipped import models_dir
from percept.train import fingerprint_arrays
from scenarios.cli import main
from tests.percept.test_reference import _episodes

NOISE = (-3.0, -1.0)


def _dataset(obs, k, shape, name):
    n = len(k)
    return sim.dataset.Dataset(
        obs=obs.astype(np.float32),
        stiffness=np.asarray(k, dtype=np.float64),
        shape=np.asarray(shape, dtype=np.int8),
        scale=np.ones(n),
        pose_dpos=np.zeros((n, 3)),
        pose_rotvec=np.zeros((n, 3)),
        seed=np.arange(n, dtype=np.uint64),
        index=np.arange(n, dtype=np.int32),
        metadata={"complete": True, "split": {"name": name}, "episodes": n, "profile": "table1"},
    )


@pytest.fixture(scope="module")
def sets():
    """A training set of 60 episodes ('standard') and a test set of 20 ('iid'), as the cache would hold them."""
    return {"standard": _dataset(*_episodes(60, 0), "standard"), "iid": _dataset(*_episodes(20, 1), "iid")}


def _checkpoint(folder, train_set):
    torch.manual_seed(0)
    fp = fingerprint_arrays(train_set.obs, train_set.stiffness, train_set.shape)
    meta = {
        "data": {"split": "standard", "episodes": len(train_set), "complete": False, "base_seed": 0},
        "data_fingerprint": fp,
        "train": {"aug_log10_sigma": list(NOISE)},
    }
    save_checkpoint(folder, Estimator(EstimatorConfig(hidden=8)), meta)
    return folder


def _loader(sets, allowed):
    """A load_split that serves the stand-in sets, and fails for a split not in ``allowed``."""
    asked = []

    def load_split(
        name, data_dir=None, limit=None, base_seed=0, *, generate_missing=False, workers=None, probe=0, profile=None
    ):
        asked.append(name)
        if name not in allowed:
            raise AssertionError(f"the {name!r} split was loaded")
        return sets[name]

    return load_split, asked


def _state(train_set, fitted_on=None, fingerprint=None):
    fitted_on = fitted_on or {"split": "standard", "episodes": len(train_set), "complete": False, "base_seed": 0}
    if fingerprint is None:
        fingerprint = fingerprint_arrays(train_set.obs, train_set.stiffness, train_set.shape)
    state = ReferenceState.from_episodes(train_set.obs, train_set.stiffness, train_set.shape, fitted_on, fingerprint)
    state.fit("reference", None, progress=False)
    state.fit("reference_augmented", NOISE, progress=False)
    return state


def test_a_fitted_state_round_trips_to_identical_predictions(tmp_path, sets):
    state = _state(sets["standard"])
    path = state.save(tmp_path / REFERENCE_FILE)
    loaded = ReferenceState.load(path)
    for name, noise in (("reference", None), ("reference_augmented", NOISE)):
        before, after = state.variant(name, noise), loaded.variant(name, noise)
        assert (after.length_scale, after.ridge, after.train_noise) == (before.length_scale, before.ridge, noise)
        for a, b in zip(before.predict(sets["iid"].obs), after.predict(sets["iid"].obs), strict=True):
            assert np.array_equal(a, b)
    assert loaded.variant("reference_augmented", (-4.0, -1.0)) is None  # another noise range is another variant
    # a plain npz, no pickle: the documented arrays and JSON metadata naming the data it was fitted on
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == [
            "alpha_reference",
            "alpha_reference_augmented",
            "features",
            "metadata",
            "shape",
            "stiffness",
        ]
        assert z["features"].shape == (60, 14 * 22) and z["alpha_reference_augmented"].shape == (4 * 60,)
        meta = json.loads(str(z["metadata"]))
    assert meta["fitted_on"]["split"] == "standard" and meta["fitted_on"]["episodes"] == 60
    assert meta["data_fingerprint"] == state.data_fingerprint and len(meta["data_fingerprint"]) == 64
    assert meta["variants"]["reference_augmented"]["train_noise_log10_sigma"] == list(NOISE)
    assert path.read_bytes() == state.save(tmp_path / "again.npz").read_bytes()  # byte-reproducible
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp files left


def test_a_state_of_other_data_or_no_state_at_all_is_refused(tmp_path, sets):
    state = _state(sets["standard"])
    right = {"split": "standard", "episodes": 60}
    state.check(tmp_path / "r.npz", right, state.data_fingerprint)
    with pytest.raises(ReferenceStateError, match=r"fitted on 'standard' \(60 episodes.*trained on 'world'"):
        state.check(tmp_path / "r.npz", {"split": "world", "episodes": 4500}, "ab" * 32)
    with pytest.raises(ReferenceStateError, match="remove the file to fit the reference"):
        state.check(tmp_path / "r.npz", right, "ab" * 32)
    (tmp_path / "text.npz").write_text("not a state")
    with pytest.raises(ReferenceStateError, match="text.npz: expected a reference-estimator state"):
        ReferenceState.load(tmp_path / "text.npz")
    np.savez(tmp_path / "other.npz", metadata=np.array(json.dumps({"kind": "something else"})))
    with pytest.raises(ReferenceStateError, match="not a reference-estimator state"):
        ReferenceState.load(tmp_path / "other.npz")


def test_evaluate_with_a_stored_state_never_loads_the_training_split(tmp_path, sets, monkeypatch, capsys):
    model = _checkpoint(tmp_path / "m", sets["standard"])
    state = _state(sets["standard"])
    state.save(model / REFERENCE_FILE)
    load_split, asked = _loader(sets, allowed={"iid"})
    monkeypatch.setattr(sim.dataset, "load_split", load_split)
    argv = ["evaluate", "--model", str(model), "--split", "iid", "--bootstrap", "5", "--data-dir", str(tmp_path)]
    assert main([*argv, "--out", str(tmp_path / "eval")]) == 0
    assert asked == ["iid"]
    result = json.loads((tmp_path / "eval" / "metrics_iid.json").read_text())
    assert result["reference"]["state"] == result["reference_augmented"]["state"] == str(model / REFERENCE_FILE)
    k_hat, _ = state.variant("reference_augmented", NOISE).predict(sets["iid"].obs)
    assert result["reference_augmented"]["mae"]["value"] == pytest.approx(np.abs(k_hat - sets["iid"].stiffness).mean())
    assert "no fitted reference" not in capsys.readouterr().err
    # A state fitted on other data next to the checkpoint is refused, naming the file.
    _state(sets["iid"], {"split": "iid", "episodes": 20}).save(model / REFERENCE_FILE)
    assert main([*argv, "--out", str(tmp_path / "eval")]) == 2
    err = capsys.readouterr().err
    assert f"{model / REFERENCE_FILE}: a reference estimator fitted on 'iid' (20 episodes" in err
    assert "was trained on 'standard' (60 episodes, the first ones" in err and "--no-reference" in err


def test_without_a_state_the_reference_is_fitted_once_announced_and_cached(tmp_path, sets, monkeypatch, capsys):
    model = _checkpoint(tmp_path / "m", sets["standard"])
    _, meta = load_checkpoint(model)
    load_split, asked = _loader(sets, allowed={"iid", "standard"})
    monkeypatch.setattr(sim.dataset, "load_split", load_split)
    first = evaluate_on_split(model, "iid", data_dir=tmp_path, augmented_reference=True, n_boot=5)
    assert asked == ["iid", "standard"]
    cache = reference_cache_path(tmp_path, "standard", 60, meta["data_fingerprint"])
    assert cache.exists() and first["reference"]["state"] == "fitted on the training split 'standard'"
    err = capsys.readouterr().err
    assert "m: no fitted reference estimator stored" in err and "evaluate --no-reference skips the reference" in err
    # the next run takes it from the cache, without the training split, with the same numbers
    load_split, asked = _loader(sets, allowed={"iid"})
    monkeypatch.setattr(sim.dataset, "load_split", load_split)
    again = evaluate_on_split(model, "iid", data_dir=tmp_path, augmented_reference=True, n_boot=5)
    assert asked == ["iid"] and again["reference"]["state"] == str(cache)
    for key in ("reference", "reference_augmented"):
        assert {k: v for k, v in again[key].items() if k != "state"} == {
            k: v for k, v in first[key].items() if k != "state"
        }
    # a state holding only the noise-free variant: the other is fitted on its features, not the simulator
    state = ReferenceState.load(cache)
    del state.estimators["reference_augmented"]
    state.save(model / REFERENCE_FILE)
    cache.unlink()
    got, source = fitted_reference(model, meta, reference_variants(meta), data_dir=tmp_path)
    assert source.endswith("(with variants fitted on its features)") and cache.exists()
    assert got.variant("reference_augmented", NOISE) is not None and asked == ["iid"]


@pytest.mark.parametrize("name", ["standard", "world"])
def test_the_shipped_models_ship_the_state_of_their_own_training_split(name):
    folder = models_dir() / name
    meta = json.loads((folder / "config.json").read_text())
    state = ReferenceState.load(folder / REFERENCE_FILE)
    state.check(folder / REFERENCE_FILE, meta["data"], meta["data_fingerprint"], str(folder))
    assert len(state) == meta["data"]["episodes"] and state.fitted_on["split"] == meta["data"]["split"]
    for variant, noise in reference_variants(meta).items():
        assert state.variant(variant, noise) is not None, variant


def test_a_state_read_over_another_profiles_window_keeps_it_and_is_refused_for_table1(tmp_path, sets, monkeypatch):
    from sim.profiles import STAIR

    train = sets["standard"]
    state = ReferenceState.from_episodes(
        train.obs, train.stiffness, train.shape, {"split": "standard", "episodes": 60}, None, window=STAIR.sense_window
    )
    assert state.features.shape == (60, 18 * 22) and state.window == STAIR.sense_window
    state.fit("reference")
    loaded = ReferenceState.load(state.save(tmp_path / "stair.npz"))
    assert loaded.window == STAIR.sense_window and loaded.estimators["reference"].window == STAIR.sense_window
    a, b = (
        state.estimators["reference"].predict(sets["iid"].obs),
        loaded.estimators["reference"].predict(sets["iid"].obs),
    )
    assert np.array_equal(a[0], b[0])
    # a table1 checkpoint next to a stair-window state: refused, naming both windows
    folder = _checkpoint(tmp_path / "model", train)
    fitted = _state(train)
    fitted.window = STAIR.sense_window
    fitted.features = state.features
    fitted.save(folder / REFERENCE_FILE)
    load_split, _ = _loader(sets, allowed={"iid"})
    monkeypatch.setattr(sim.dataset, "load_split", load_split)
    with pytest.raises(
        ReferenceStateError, match=r"read over \[0.4, 2.2\] s, but .* 'table1' presses over \[0.4, 1.8\]"
    ):
        evaluate_on_split(folder, "iid", n_boot=10)


def test_a_checkpoint_refuses_grasps_of_another_profile(tmp_path, sets, monkeypatch):
    from percept.checkpoint import CheckpointError, check_profile, checkpoint_profile

    assert checkpoint_profile({"data": {"split": "standard"}}) == "table1"  # checkpoints before profiles
    assert checkpoint_profile({"data": {"profile": "stair"}}) == "stair"
    with pytest.raises(CheckpointError, match="probe profile 'stair'; the data were made with 'table1'"):
        check_profile({"data": {"profile": "stair"}}, "table1", tmp_path)
    folder = _checkpoint(tmp_path / "model", sets["standard"])
    other = dict(vars(sets["iid"]))
    other["metadata"] = other["metadata"] | {"profile": "squeeze"}
    monkeypatch.setattr(sim.dataset, "load_split", lambda *a, **k: sim.dataset.Dataset(**other))
    with pytest.raises(CheckpointError, match="'table1'; the data were made with 'squeeze'"):
        evaluate_on_split(folder, "iid", reference=False, n_boot=10)
