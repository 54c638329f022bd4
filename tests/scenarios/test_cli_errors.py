"""The CLI on damaged files and bad option values: exit 2, one line naming the file or option, no traceback."""

import json
import os
import shutil

import numpy as np
import pytest
import torch

from decide.bank import BankError
from percept.checkpoint import CONFIG, WEIGHTS, save_checkpoint
from percept.model import Estimator, EstimatorConfig
from scenarios.cli import build_parser, main
from scenarios.cli_args import Number
from tests.damage import byte_damage, npz_damage
from tests.decide.banks import synthetic_bank


def _no_traceback(err: str) -> None:
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


# --- bad option values: refused as they are parsed -------------------------------------------

BAD_OPTIONS = [
    (["generate", "--split", "iid", "--limit"], "--limit", ["0", "-1", "x"]),
    (["generate", "--split", "iid", "--probe"], "--probe", ["-1", "1.5"]),
    (["generate", "--split", "iid", "--seed"], "--seed", ["-1", "x"]),
    (["generate", "--split", "iid", "--workers"], "--workers", ["0", "-2"]),
    (["train", "--epochs"], "--epochs", ["0"]),
    (["train", "--lr"], "--lr", ["0", "-0.001", "nan", "inf"]),
    (["train", "--alpha"], "--alpha", ["0"]),
    (["train", "--beta"], "--beta", ["1.5", "-0.1"]),
    (["train", "--ema"], "--ema", ["0", "1"]),
    (["train", "--hidden"], "--hidden", ["0"]),
    (["train", "--pool"], "--pool", ["0"]),
    (["train", "--time-budget"], "--time-budget", ["0"]),
    (["train", "--augment-max-sigma"], "--augment-max-sigma", ["0", "nan"]),
    (["train", "--augment-offset"], "--augment-offset", ["-0.01"]),
    (["train", "--zero-rest"], "--zero-rest", ["-1"]),
    (["train", "--split-seed"], "--split-seed", ["-1"]),
    (["train", "--limit"], "--limit", ["0"]),
    (["evaluate", "--bootstrap"], "--bootstrap", ["0", "-5"]),
    (["evaluate", "--limit"], "--limit", ["0"]),
    (["calibrate", "--probes"], "--probes", ["0"]),
    (["probe-bank", "--rho"], "--rho", ["2", "1", "-0.1", "nan"]),
    (["probe-bank", "--probes"], "--probes", ["0"]),
    (["closed-loop", "--live"], "--live", ["0", "-3"]),
    (["closed-loop", "--bootstrap"], "--bootstrap", ["0"]),
    (["closed-loop", "--workers"], "--workers", ["0"]),
    (["closed-loop", "--mix-objects"], "--mix-objects", ["0"]),
    (["closed-loop", "--c-abstain"], "--c-abstain", ["inf", "x"]),
    (["closed-loop", "--max-failure"], "--max-failure", ["0", "1", "1.5", "nan", "x"]),
    (["paper", "--sweep-budget"], "--sweep-budget", ["0"]),
    (["familiarity", "--neighbours"], "--neighbours", ["0"]),
    (["familiarity", "--std-floor"], "--std-floor", ["0"]),
    (["shift", "--bootstrap"], "--bootstrap", ["0"]),
    (["demo", "--limit"], "--limit", ["0"]),
]
CASES = [(argv, option, value) for argv, option, values in BAD_OPTIONS for value in values]


@pytest.mark.parametrize(("argv", "option", "value"), CASES, ids=[f"{a[0]} {o} {v}" for a, o, v in CASES])
def test_a_bad_option_value_exits_2_naming_the_option_and_its_range(argv, option, value, capsys):
    with pytest.raises(SystemExit) as info:
        main([*argv, value])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}: expected " in err and repr(value) in err and "Traceback" not in err


def test_a_limit_beyond_the_split_is_still_named_with_the_splits_range(tmp_path, capsys):
    assert main(["generate", "--split", "iid", "--limit", "211", "--out", str(tmp_path)]) == 2
    assert "--limit 211 must be in 1..210" in capsys.readouterr().err


def test_every_numeric_option_shows_its_range_in_help():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.choices and "closed-loop" in a.choices).choices
    typed = [
        (name, action)
        for name, sub in commands.items()
        for action in sub._actions
        if action.type in (int, float) or isinstance(action.type, Number)
    ]
    assert len(typed) >= 30
    for name, action in typed:
        assert isinstance(action.type, Number), f"{name} {action.option_strings} is an unchecked {action.type}"
        assert f"allowed: {action.type.range_text}" in action.help
    assert "allowed: a number in [0, 1)" in commands["probe-bank"].format_help()


# --- damaged files: one line, exit 2, the file named ----------------------------------------


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("m") / "model"
    torch.manual_seed(0)
    return save_checkpoint(folder, Estimator(EstimatorConfig(hidden=4)))


@pytest.fixture(scope="module")
def valid_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "log.npz"
    np.savez(path, obs=np.zeros((100, 33), np.float32))
    return path


@pytest.fixture(scope="module")
def valid_bank(tmp_path_factory):
    return synthetic_bank(n=6, probes=3, seed=2).save(tmp_path_factory.mktemp("bank") / "bank.npz")


LOG_CASES = sorted(npz_damage(b"x" * 200))


@pytest.mark.parametrize("kind", LOG_CASES)
def test_estimate_on_a_damaged_log_exits_2_naming_it(kind, tiny_model, valid_log, tmp_path, capsys):
    log = tmp_path / "log.npz"
    log.write_bytes(npz_damage(valid_log.read_bytes())[kind])
    out = tmp_path / "out"
    assert main(["estimate", "--model", str(tiny_model), "--input", str(log), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert str(log) in err and not out.exists()


MODEL_CASES = [(WEIGHTS, k) for k in sorted(byte_damage(b"x" * 200))] + [
    (CONFIG, k) for k in ("empty", "truncated to half", "text", "first byte flipped")
]


@pytest.mark.parametrize(("name", "kind"), MODEL_CASES, ids=[f"{n} {k}" for n, k in MODEL_CASES])
def test_estimate_with_a_damaged_model_exits_2_naming_the_file(name, kind, tiny_model, valid_log, tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(tiny_model, model)
    (model / name).write_bytes(byte_damage((tiny_model / name).read_bytes())[kind])
    out = tmp_path / "out"
    assert main(["estimate", "--model", str(model), "--input", str(valid_log), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert str(model / name) in err and not out.exists() and "PAYLOAD RAN" not in capsys.readouterr().out


def test_a_config_without_its_model_key_is_named(tiny_model, valid_log, tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(tiny_model, model)
    (model / CONFIG).write_text(json.dumps({"format_version": 1}))
    assert main(["estimate", "--model", str(model), "--input", str(valid_log), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert f"{model / CONFIG}: expected a 'model' object" in err and "KeyError" not in err


BANK_CASES = sorted(npz_damage(b"x" * 200))


@pytest.mark.parametrize("kind", BANK_CASES)
def test_closed_loop_on_a_damaged_bank_exits_2_naming_it(kind, valid_bank, tmp_path, capsys):
    bank = tmp_path / "bank.npz"
    bank.write_bytes(npz_damage(valid_bank.read_bytes())[kind])
    out = tmp_path / "out"
    argv = ["closed-loop", "--bank", str(bank), "--val-bank", str(valid_bank), "--bootstrap", "1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert str(bank) in err and not out.exists()


JSON_BANKS = {
    "seed -1": lambda doc: doc | {"seed": [[-1] * 3] * 6},
    "rho out of range": lambda doc: doc | {"metadata": doc["metadata"] | {"rho": 1.5}},
    "1-D mean": lambda doc: doc | {"mean": [1.0] * 6},
    "not an object": lambda doc: [doc],
}


@pytest.mark.parametrize("kind", sorted(JSON_BANKS))
def test_a_json_bank_with_odd_values_is_named_with_the_value(kind, valid_bank, tmp_path, capsys):
    good = synthetic_bank(n=6, probes=3, seed=2).save(tmp_path / "good.json")
    bank = tmp_path / "val.json"
    bank.write_text(json.dumps(JSON_BANKS[kind](json.loads(good.read_text()))))
    argv = ["closed-loop", "--bank", str(valid_bank), "--val-bank", str(bank), "--bootstrap", "1"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert str(bank) in err and "got None" not in err and "OverflowError" not in err


def test_probe_bank_rho_from_a_damaged_bank_exits_2_before_any_simulation(tmp_path, capsys):
    bad = tmp_path / "val.npz"
    bad.write_bytes(b"")
    argv = ["probe-bank", "--split", "iid", "--rho-from", str(bad), "--out", str(tmp_path / "b.npz")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert f"{bad}: expected a probe bank" in err and "found an empty file" in err


def test_debug_shows_the_traceback(valid_bank, tmp_path):
    bad = tmp_path / "bank.npz"
    bad.write_bytes(b"text")
    argv = ["closed-loop", "--bank", str(bad), "--val-bank", str(valid_bank), "--out", str(tmp_path)]
    with pytest.raises(BankError, match="bank.npz"):
        main(["--debug", *argv])
    with pytest.raises(BankError, match="bank.npz"):
        main([*argv, "--debug"])


# --- arguments of the wrong kind are refused before any work ---------------------------------


def test_estimate_refuses_a_folder_as_input_before_loading_the_model(tmp_path, capsys):
    (tmp_path / "logs").mkdir()
    argv = ["estimate", "--model", str(tmp_path / "no-model"), "--input", str(tmp_path / "logs")]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert f"--input {tmp_path / 'logs'} is a folder" in err


def test_estimate_refuses_an_existing_file_as_out_before_any_work(tmp_path, capsys):
    (tmp_path / "out").write_text("mine")
    argv = ["estimate", "--model", str(tmp_path / "no-model"), "--input", str(tmp_path / "no-log.npz")]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    _no_traceback(err)
    assert f"--out {tmp_path / 'out'} is an existing file" in err
    assert (tmp_path / "out").read_text() == "mine"


def test_a_missing_input_is_named(tiny_model, tmp_path, capsys):
    argv = ["estimate", "--model", str(tiny_model), "--input", str(tmp_path / "none.csv")]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    assert f"--input {tmp_path / 'none.csv'} does not exist" in capsys.readouterr().err


def test_a_log_longer_than_one_grasp_uses_its_first_grasp_and_says_so(tiny_model, tmp_path, capsys):
    log = tmp_path / "long.npz"
    np.savez(log, obs=np.zeros((20_000, 33), np.float32))
    assert main(["estimate", "--model", str(tiny_model), "--input", str(log), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "20000 samples; using the first 2200 (2.2 s at 1 kHz)" in out and "44 beliefs" in out


def test_probe_bank_refuses_a_folder_as_its_out_file(tmp_path, capsys):
    argv = ["probe-bank", "--split", "val_log", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert f"--out {tmp_path} is a folder" in capsys.readouterr().err


def test_a_report_written_into_a_folder_removes_the_temps_killed_writes_left_there(valid_bank, tmp_path, capsys):
    from tests.sim.test_dataset_errors import _age, _dead_pid

    out = tmp_path / "out"
    out.mkdir()
    dead = _dead_pid()
    left = [out / f".closed_loop_W2.25.json.tmp{dead}", out / f".closed_loop_W2.25.tmp{dead}.png"]
    live = out / f".closed_loop_W4.json.tmp{os.getpid()}"  # a concurrent writer's: kept
    for p in [*left, live]:
        p.write_bytes(b"partial")
        _age(p, 600)
    argv = ["closed-loop", "--bank", str(valid_bank), "--val-bank", str(valid_bank), "--policies", "single-shot"]
    assert main([*argv, "--orders", "1", "--bootstrap", "1", "--out", str(out)]) == 0
    assert not any(p.exists() for p in left) and live.exists()
    assert (out / "closed_loop_W2.25.json").exists()
