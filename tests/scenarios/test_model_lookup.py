"""Which folder a ``--model`` value names: a path as given, a bare shipped name, or a clear error."""

import argparse
from pathlib import Path

import pytest

from decide.env import DEFAULT_MODEL_NAME
from percept.shipped import REPO_MODELS, UnknownModelError, models_dir, resolve_model, shipped_model, shipped_names
from scenarios.cli import build_parser
from scenarios.cli_args import ShippedName, model_arg

SHIPPED = ("easeoff", "full", "press", "quickstair", "stair", "standard", "tap", "world")


def test_the_shipped_models_are_found():
    # In this checkout: through the installed package, or next to the packages if not installed.
    assert models_dir().resolve() == REPO_MODELS.resolve()
    assert set(SHIPPED) <= set(shipped_names())
    for name in SHIPPED:
        assert (shipped_model(name) / "config.json").is_file() and (shipped_model(name) / "weights.pt").is_file()


def test_an_existing_path_is_itself_even_with_a_shipped_name(tmp_path, monkeypatch):
    (tmp_path / "world").mkdir()
    monkeypatch.chdir(tmp_path)
    assert resolve_model("world") == Path("world")
    assert resolve_model(tmp_path / "world") == tmp_path / "world"


def test_a_bare_shipped_name_is_the_shipped_model(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no folder of that name here
    for name in SHIPPED:
        assert resolve_model(name) == models_dir() / name


def test_a_missing_path_is_kept_for_the_loader_to_report(tmp_path):
    assert resolve_model(tmp_path / "none") == tmp_path / "none"
    assert resolve_model("results/none") == Path("results/none")


def test_an_unknown_bare_name_names_the_value_and_the_shipped_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UnknownModelError) as err:
        resolve_model("wrold")
    assert "'wrold'" in str(err.value) and ", ".join(SHIPPED) in str(err.value)


def test_the_cli_default_is_the_shipped_model_from_any_folder(tmp_path, monkeypatch):
    (tmp_path / DEFAULT_MODEL_NAME).mkdir()  # a user's own folder of that name does not replace the default
    monkeypatch.chdir(tmp_path)
    parser = build_parser()
    for argv in (["estimate", "--input", "log.npz"], ["demo"], ["evaluate"], ["shift", "--split", "bigger"]):
        assert parser.parse_args(argv).model == models_dir() / DEFAULT_MODEL_NAME, argv
    assert parser.parse_args(["demo", "--model", "standard"]).model == models_dir() / "standard"
    assert parser.parse_args(["demo", "--model", DEFAULT_MODEL_NAME]).model == Path(DEFAULT_MODEL_NAME)
    assert parser.parse_args(["paper", "--models", "standard", "full"]).models == [
        models_dir() / "standard",
        models_dir() / "full",
    ]


def test_the_cli_refuses_an_unknown_model_name_at_parse_time(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["estimate", "--model", "wrold", "--input", "log.npz"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --model: 'wrold' is neither a checkpoint folder nor a shipped model" in err
    assert ", ".join(SHIPPED) in err


def test_a_default_that_is_not_shipped_says_so():
    with pytest.raises(argparse.ArgumentTypeError, match="the default model .nothing. is not shipped in "):
        model_arg(ShippedName("nothing"))


def test_help_lists_the_shipped_models_and_the_default(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["estimate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"a shipped model ({', '.join(SHIPPED)})" in out
    assert f"default: the shipped {DEFAULT_MODEL_NAME}" in out
