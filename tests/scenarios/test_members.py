import json

import pytest

from percept.calibration import held_out_split
from percept.checkpoint import load_checkpoint
from percept.ensemble import Ensemble
from percept.train import TrainConfig
from scenarios import members
from scenarios.cli import main
from scenarios.members import member_runs


def test_members_differ_in_seed_and_share_the_held_out_episodes(tmp_path):
    runs = member_runs("standard", tmp_path, TrainConfig(seed=4), 3, limit=10, profile="stair")
    assert [r.cfg.seed for r in runs] == [4, 5, 6] and {r.cfg.split_seed for r in runs} == {4}
    assert [r.out_dir.name for r in runs] == ["member0", "member1", "member2"]
    assert {r.profile for r in runs} == {"stair"} and {r.limit for r in runs} == {10}
    assert {r.cfg.split_seed for r in member_runs("standard", tmp_path, TrainConfig(split_seed=9), 2)} == {9}
    with pytest.raises(ValueError, match="members >= 2, got 1"):
        member_runs("standard", tmp_path, TrainConfig(), 1)


def test_train_members_trains_calibrates_and_mixes_them(tmp_path, capsys):
    out, data = tmp_path / "ens", tmp_path / "data"
    argv = ["train", "--split", "standard", "--limit", "10", "--epochs", "2", "--hidden", "8", "--members", "2"]
    assert main([*argv, "--out", str(out), "--data-dir", str(data), "--device", "cpu"]) == 0
    assert "ensemble of 2 members" in capsys.readouterr().out
    model, meta = load_checkpoint(out)
    assert isinstance(model, Ensemble) and len(meta["members"]) == 2
    assert [m["train"]["seed"] for m in meta["members"]] == [0, 1]
    held = {json.dumps(held_out_split(load_checkpoint(out / "members" / f"member{i}")[1])) for i in (0, 1)}
    assert len(held) == 1  # one shared held-out set, on which the ensemble is calibrated
    for i in (0, 1):  # each member was calibrated on it before the mix
        assert "calibration" in load_checkpoint(out / "members" / f"member{i}")[1]
    before = [(out / "members" / f"member{i}" / "config.json").read_bytes() for i in (0, 1)]
    assert main([*argv, "--out", str(out), "--data-dir", str(data), "--device", "cpu", "--resume"]) == 0
    after = [(out / "members" / f"member{i}" / "config.json").read_bytes() for i in (0, 1)]
    assert after == before  # a finished run resumed: no second calibration stacked on the first


def test_members_go_to_ray_tune_with_backend_ray_and_a_single_run_stays_local(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_train_on_ray(runs, storage, name):
        seen.update(runs=runs, storage=storage, name=name)
        raise RuntimeError("stop after the hand-over")

    monkeypatch.setattr("scenarios.tune_runs.train_on_ray", fake_train_on_ray)
    runs = member_runs("standard", tmp_path, TrainConfig(epochs=1), 2, data_dir=tmp_path / "data", limit=4)
    with pytest.raises(RuntimeError, match="stop after the hand-over"):
        members.train_ensemble(runs, tmp_path, backend="ray")
    assert seen["runs"] == runs and seen["name"] == "members" and seen["storage"] == tmp_path / "members" / "tune"
    argv = ["train", "--split", "standard", "--limit", "4", "--epochs", "1", "--backend", "ray"]
    assert main([*argv, "--out", str(tmp_path / "one"), "--data-dir", str(tmp_path / "data")]) == 2
    assert "--backend ray trains ensemble members" in capsys.readouterr().err
