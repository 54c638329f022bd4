import json
import math

import pytest
import torch

from scenarios.cli import main


def test_train_then_evaluate_on_a_few_episodes(tmp_path, capsys, monkeypatch):
    data, model = tmp_path / "data", tmp_path / "model"
    argv = [
        "train",
        "--split",
        "standard",
        "--limit",
        "6",
        "--epochs",
        "2",
        "--hidden",
        "8",
        "--out",
        str(model),
        "--data-dir",
        str(data),
        "--device",
        "cpu",
    ]
    assert main(argv) == 0
    assert "trained 2 epochs" in capsys.readouterr().out
    meta = json.loads((model / "config.json").read_text())
    assert meta["data"] == meta["data"] | {"split": "standard", "episodes": 6, "complete": False}
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(model),
                "--split",
                "iid",
                "--limit",
                "3",
                "--bootstrap",
                "20",
                "--data-dir",
                str(data),
                "--out",
                str(tmp_path / "eval"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "iid: 3 episodes (first episodes only)" in out and "reference (kernel ridge" in out
    result = json.loads((tmp_path / "eval" / "metrics_iid.json").read_text())
    assert set(result["metrics"]) >= {"mae", "r", "r_ref", "coverage_90", "mean_z2", "ence", "by_stiffness"}
    assert 0.0 <= result["metrics"]["coverage_90"]["value"] <= 1.0
    # the second reference is fitted with the noise range this model's own training used
    trained = json.loads((model / "config.json").read_text())["train"]["aug_log10_sigma"]
    assert result["reference_augmented"]["train_noise_log10_sigma"] == trained
    assert result["reference"]["train_noise_log10_sigma"] is None and "with noise, log10 sigma" in out
    # Recalibrate on the episodes training held out (2 of the 6), then refuse a test split.
    assert main(["calibrate", "--model", str(model), "--data-dir", str(data)]) == 0
    assert "fitted on 2 held-out episodes of standard" in capsys.readouterr().out
    meta = json.loads((model / "config.json").read_text())
    assert meta["model"]["variance_knots"] and meta["calibration"]["split"] == "held-out"
    assert meta["data"]["episodes"] == 6 and meta["train"]["epochs_run"] == 2  # the rest of the meta is kept
    assert main(["calibrate", "--model", str(model), "--split", "iid", "--data-dir", str(data)]) == 2
    assert "not the test split 'iid'" in capsys.readouterr().err
    # One variance factor on the held-out episodes keeps the calibration; a second one is 1.
    knots = meta["model"]["variance_knots"]
    assert main(["calibrate", "--model", str(model), "--rescale", "--data-dir", str(data)]) == 0
    assert "fitted on 2 held-out episodes of standard (their final-chunk mean z^2" in capsys.readouterr().out
    first = json.loads((model / "config.json").read_text())["calibration"]["rescale"]
    assert main(["calibrate", "--model", str(model), "--rescale", "--data-dir", str(data)]) == 0
    assert "variance factor 1.000 fitted on 2 held-out episodes" in capsys.readouterr().out
    meta = json.loads((model / "config.json").read_text())
    assert meta["model"]["variance_knots"] == knots and meta["calibration"]["split"] == "held-out"
    assert meta["calibration"]["rescale"]["previous_rescale"] == first
    assert main(["calibrate", "--model", str(model), "--probes", "3", "--data-dir", str(data)]) == 2
    assert "held-out episodes have no re-grasps" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # refused as it is parsed, before the model is read
        main(["calibrate", "--model", str(model), "--split", "val", "--probes", "0", "--data-dir", str(data)])
    assert info.value.code == 2 and "argument --probes: expected an integer >= 1, got '0'" in capsys.readouterr().err
    # A validation split and its re-grasps: every grasp asked for is loaded and fitted on
    # (stand-ins of 3 episodes per grasp, so that no 240-episode split is simulated here).
    import sim.dataset

    standard, asked = sim.dataset.load_split("standard", data, 6), []

    def fake_load_split(
        name, data_dir=None, limit=None, base_seed=0, *, generate_missing=False, workers=None, probe=0, profile=None
    ):
        asked.append((name, probe))
        return sim.dataset.first_episodes(standard, 3)

    monkeypatch.setattr(sim.dataset, "load_split", fake_load_split)
    argv = ["calibrate", "--model", str(model), "--split", "val", "--probes", "2", "--rescale", "--data-dir", str(data)]
    assert main(argv) == 0
    assert asked == [("val", 0), ("val", 1)]
    assert "fitted on 6 val, 2 grasps per object" in capsys.readouterr().out
    rescale = json.loads((model / "config.json").read_text())["calibration"]["rescale"]
    assert rescale["episodes"] == 6 and rescale["split"] == "val"


def test_evaluate_refuses_a_missing_checkpoint(tmp_path, capsys):
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(tmp_path / "none"),
                "--split",
                "iid",
                "--limit",
                "1",
                "--data-dir",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "not a grasp-belief checkpoint" in capsys.readouterr().err


def test_estimate_runs_on_a_users_log(tmp_path, capsys):
    import numpy as np
    import torch

    from percept.checkpoint import save_checkpoint
    from percept.model import Estimator, EstimatorConfig

    torch.manual_seed(0)
    save_checkpoint(tmp_path / "m", Estimator(EstimatorConfig(hidden=8)))
    np.savez(tmp_path / "log.npz", obs=np.random.default_rng(0).normal(size=(2200, 33)).astype(np.float32))
    assert (
        main(
            [
                "estimate",
                "--model",
                str(tmp_path / "m"),
                "--input",
                str(tmp_path / "log.npz"),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    assert "44 beliefs; at t = 2.20 s" in capsys.readouterr().out
    assert len((tmp_path / "out" / "beliefs.csv").read_text().splitlines()) == 45
    assert (tmp_path / "out" / "beliefs.png").exists()


def test_an_ensemble_is_built_from_members_that_share_their_held_out_episodes(tmp_path, capsys):
    from percept.checkpoint import load_checkpoint
    from percept.ensemble import Ensemble

    data = tmp_path / "data"
    common = ["--limit", "6", "--epochs", "1", "--hidden", "8", "--data-dir", str(data), "--device", "cpu"]
    for name, seeds in (("a", ["--seed", "1", "--split-seed", "0"]), ("b", ["--seed", "2", "--split-seed", "0"])):
        assert (
            main(["train", "--split", "standard", *common, *seeds, "--pool", "5", "--out", str(tmp_path / name)]) == 0
        )
    assert main(["train", "--split", "standard", *common, "--seed", "3", "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    ens = tmp_path / "ens"
    argv = ["ensemble", "--members", str(tmp_path / "a"), str(tmp_path / "b"), "--data-dir", str(data)]
    assert main([*argv, "--out", str(ens)]) == 0
    assert "ensemble of 2 on 2 held-out episodes of standard" in capsys.readouterr().out
    model, meta = load_checkpoint(ens)
    assert isinstance(model, Ensemble) and len(meta["members"]) == 2
    assert meta["calibration"]["log_var_scale"] == pytest.approx(float(model.log_var_scale)) and meta["prior"]
    evaluate = ["evaluate", "--model", str(ens), "--split", "iid", "--limit", "3", "--bootstrap", "1", "--no-reference"]
    assert main([*evaluate, "--data-dir", str(data), "--out", str(tmp_path / "eval")]) == 0
    assert "iid: 3 episodes" in capsys.readouterr().out
    # a member that held out other episodes is refused
    bad = ["ensemble", "--members", str(tmp_path / "a"), str(tmp_path / "c"), "--data-dir", str(data)]
    assert main([*bad, "--out", str(tmp_path / "bad")]) == 2
    assert "differ in their held-out episodes" in capsys.readouterr().err
    # recalibrating the ensemble refits its own variance (one factor here) and keeps its members
    before = {k: v.clone() for k, v in model.state_dict().items() if k.startswith("members.")}
    assert meta["calibration"]["variance_knots"]  # by mean by default
    assert main(["calibrate", "--model", str(ens), "--data-dir", str(data), "--no-mean-correction"]) == 0
    assert "ensemble variance fitted on 2 held-out episodes of standard" in capsys.readouterr().out
    model2, meta2 = load_checkpoint(ens)
    assert model2.config.variance_knots == () and meta2["calibration"]["variance_knots"] == []
    assert float(model2.log_var_scale) == pytest.approx(meta2["calibration"]["log_var_scale"])
    assert all(torch.equal(v, model2.state_dict()[k]) for k, v in before.items())
    # --rescale multiplies the ensemble's variance by one factor (mean z^2 = 1 on the same episodes)
    assert main(["calibrate", "--model", str(ens), "--data-dir", str(data), "--rescale"]) == 0
    assert "variance factor" in capsys.readouterr().out
    model3, meta3 = load_checkpoint(ens)
    factor = meta3["calibration"]["rescale"]["variance_factor"]
    assert float(model3.log_var_scale) == pytest.approx(float(model2.log_var_scale) + math.log(factor), rel=1e-6)
    assert main(["calibrate", "--model", str(ens), "--data-dir", str(data), "--rescale"]) == 0
    capsys.readouterr()
    assert load_checkpoint(ens)[1]["calibration"]["rescale"]["variance_factor"] == pytest.approx(1.0, rel=1e-4)


def test_train_refuses_an_unknown_stiffness_space(tmp_path, capsys):
    out = tmp_path / "m"
    args = ["train", "--split", "standard", "--out", str(out), "--stiffness-space", "cubic"]
    assert main([*args, "--data-dir", str(tmp_path / "data"), "--epochs", "1"]) == 2
    assert "unknown stiffness_space 'cubic'; expected one of ('linear', 'log')" in capsys.readouterr().err
    assert not out.exists()


def test_estimate_with_the_shipped_model_reports_its_shift_score(tmp_path, capsys):
    import csv

    import numpy as np

    from tests.percept.test_shipped_model import MODEL

    log = np.zeros((2200, 33), np.float32)
    log[:, :22] = np.random.default_rng(0).normal(0.0, 0.3, (2200, 22))  # nothing like a grasp
    np.savez(tmp_path / "log.npz", obs=log)
    argv = ["estimate", "--model", str(MODEL), "--input", str(tmp_path / "log.npz"), "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "shift score" in out
    rows = list(csv.DictReader((tmp_path / "out" / "beliefs.csv").open()))
    assert len(rows) == 44 and float(rows[-1]["shift"]) > 2.0  # flagged as unfamiliar


def test_the_command_lines_defaults_are_the_codes_defaults():
    from percept.familiarity import FamiliarityConfig
    from percept.model import EstimatorConfig
    from percept.train import TrainConfig
    from scenarios.cli import build_parser

    parser = build_parser()
    train = parser.parse_args(["train"])
    cfg, model = TrainConfig(), EstimatorConfig()
    assert (train.lr, train.alpha, train.beta) == (cfg.lr, cfg.alpha, cfg.beta)
    assert (train.hidden, train.pool) == (model.hidden, model.pool)
    assert train.augment_max_sigma == pytest.approx(10.0 ** cfg.aug_log10_sigma[1])
    fam = parser.parse_args(["familiarity", "--model", "standard", "--val", "val"])
    assert (fam.neighbours, fam.std_floor) == (FamiliarityConfig().neighbours, FamiliarityConfig().std_floor)
