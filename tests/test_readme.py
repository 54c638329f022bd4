"""The README stays true: its Python example runs, its commands and links exist, it names no work periods."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The README and the docs pages beside it (not the lab log and report folders below docs/).
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
FRESH_MACHINE = (
    "bash scripts/setup.sh && .venv/bin/grasp-belief closed-loop",
    "bash scripts/setup.sh && .venv/bin/python -m pytest -q",
)


def readme() -> str:
    return README.read_text(encoding="utf-8")


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def test_the_readme_example_runs_from_any_folder(tmp_path):
    blocks = python_blocks(readme())
    assert len(blocks) == 1, "the README holds one Python example"
    script = tmp_path / "readme_example.py"
    script.write_text(blocks[0], encoding="utf-8")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env, check=False
    )
    assert done.returncode == 0, done.stderr
    # estimate -> fuse -> decide: one line naming the object, the fused belief and the planner's action
    assert re.fullmatch(
        r"(cylinder|box|sphere), k = [\d.]+ N/m: fused [\d.]+ \+- [\d.]+; (Reprobe|Grip|Abstain)\(.*\)\n", done.stdout
    ), done.stdout


def test_the_decisions_page_example_runs():
    blocks = python_blocks((ROOT / "docs" / "decisions.md").read_text(encoding="utf-8"))
    assert len(blocks) == 1
    space: dict = {}
    exec(compile(blocks[0], "docs/decisions.md", "exec"), space)  # the page's own example
    assert 0.0 < space["p_success"] <= 1.0 and type(space["action"]).__name__ in ("Reprobe", "Grip", "Abstain")


def test_the_fresh_machine_commands_are_there_verbatim():
    lines = [line.strip() for line in readme().splitlines()]
    for command in FRESH_MACHINE:
        assert command in lines


def test_the_command_table_lists_every_subcommand_once():
    parser = build_parser()
    subcommands = next(a for a in parser._actions if a.dest == "command").choices
    section = readme().split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    table = re.findall(r"^\| `([a-z-]+)` \|", section, flags=re.MULTILINE)
    assert sorted(table) == sorted(subcommands)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.MULTILINE | re.DOTALL)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{page.name} links to {target}, which does not exist"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_pages_describe_the_software_not_numbered_work_periods(page):
    hits = re.findall(r"(?i)session [0-9]|sessions?.s (?:table|figures)", page.read_text(encoding="utf-8"))
    assert not hits, f"{page.name}: {hits}"
