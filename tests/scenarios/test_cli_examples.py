"""Every subcommand's --help ends with an example, and the example is a valid command line."""

import shlex

import pytest

from scenarios.cli import EXAMPLES, build_parser

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def test_every_subcommand_has_one_example():
    assert sorted(EXAMPLES) == COMMANDS


@pytest.mark.parametrize("command", COMMANDS)
def test_the_example_ends_the_help_and_parses(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for folder in ("runs/mine", "runs/m0", "runs/m1", "runs/m2"):  # the user's own checkpoints the examples name
        (tmp_path / folder).mkdir(parents=True)
    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args([command, "--help"])
    help_text = capsys.readouterr().out
    assert help_text.rstrip().endswith(f"example:\n  {EXAMPLES[command]}")
    words = shlex.split(EXAMPLES[command])
    assert words[:2] == ["grasp-belief", command]
    args = parser.parse_args(words[1:])
    assert args.func.__name__ == f"_cmd_{command.replace('-', '_')}"
