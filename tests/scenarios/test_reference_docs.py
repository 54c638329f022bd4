"""docs/cli.md and docs/api.md are generated, current and the same on every machine."""

import argparse
import difflib
import os
from pathlib import Path

import pytest

from scenarios import reference_docs
from scenarios.cli import build_parser
from scenarios.reference_docs import API_DOC, CLI_DOC, COMMAND, REPO, main, render_api, render_cli

STALE = f"is stale: regenerate it with `{COMMAND}` from the repository root"


@pytest.mark.parametrize(("path", "render"), [(CLI_DOC, render_cli), (API_DOC, render_api)], ids=["cli", "api"])
def test_the_committed_reference_is_current(path, render):
    if not (REPO / path).is_file():
        pytest.fail(f"{path} is missing: write it with `{COMMAND}` from the repository root")
    committed, fresh = (REPO / path).read_text(encoding="utf-8").splitlines(), render().splitlines()
    if committed != fresh:
        diff = list(difflib.unified_diff(committed, fresh, "committed", "rendered now", n=0, lineterm=""))
        pytest.fail(f"{path} {STALE}; first differences:\n" + "\n".join(diff[2:12]), pytrace=False)


def test_the_cli_reference_has_every_subcommand_and_option():
    text = render_cli()
    parser = build_parser()
    subs = next(a for a in parser._actions if a.dest == "command")
    for name, sub in subs.choices.items():
        assert f"\n## grasp-belief {name}\n" in text
        for action in sub._actions:
            if action.help != argparse.SUPPRESS and action.option_strings and action.option_strings[-1] != "--help":
                assert f"`{action.option_strings[-1]}" in text, (name, action.option_strings)


def test_the_api_reference_has_every_public_name():
    import decide

    text = render_api()
    for name in decide.__all__:
        assert f"### `{name}`" in text, name
    for modules in reference_docs.ENTRY_POINTS.values():
        for module, names in modules.items():
            assert f"### `{module}`" in text
            for name in names:
                assert f"#### `{name}`" in text, (module, name)


def test_the_references_do_not_depend_on_the_machine(monkeypatch, tmp_path):
    cli, api = render_cli(), render_api()
    home = str(Path.home())
    for text in (cli, api):
        assert str(REPO) not in text and " at 0x" not in text
        assert not home.strip("/") or f"{home}/" not in text
    assert "$GRASP_BELIEF_DATA or ~/.cache/grasp-belief" in cli
    # another terminal width, data cache and home folder render the same text
    monkeypatch.setenv("COLUMNS", "40")
    monkeypatch.setenv("GRASP_BELIEF_DATA", str(tmp_path / "cache"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert render_cli() == cli
    monkeypatch.setenv("GRASP_BELIEF_DATA", "data")  # a relative cache: a word of the help texts
    assert render_cli() == cli
    monkeypatch.delenv("GRASP_BELIEF_DATA")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert render_cli() == cli
    monkeypatch.setenv("HOME", "/")
    assert render_cli() == cli and render_api() == api
    assert "GRASP_BELIEF_DATA" not in os.environ  # rendering leaves the environment as it found it


def test_the_command_writes_both_files_and_check_names_the_stale_ones(tmp_path, capsys):
    assert main(["--check", "--root", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert f"{CLI_DOC} is stale: run {COMMAND}" in err and f"{API_DOC} is stale" in err
    assert main(["--root", str(tmp_path)]) == 0
    assert (tmp_path / CLI_DOC).read_text(encoding="utf-8") == render_cli()
    assert main(["--check", "--root", str(tmp_path)]) == 0
