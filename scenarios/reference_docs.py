"""The generated references: ``docs/cli.md`` from the argparse parsers, ``docs/api.md`` from the public docstrings.

Run from the repository root after changing a command's options or a public docstring::

    python -m scenarios.reference_docs            # write both files
    python -m scenarios.reference_docs --check    # exit 1, naming the stale files

``tests/scenarios/test_reference_docs.py`` regenerates both in memory and fails when a
committed file differs. The output does not depend on the machine: options are rendered from
the parsers' actions (not from argparse's terminal-width help), and the data-set cache, the
home folder and the repository's own path are written the same everywhere.

The API reference covers ``decide`` (its ``__all__``) and the entry points of ``percept`` and
``sim`` listed in :data:`ENTRY_POINTS` (their packages export nothing themselves).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import enum
import importlib
import importlib.util
import inspect
import os
import re
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI_DOC = Path("docs/cli.md")
API_DOC = Path("docs/api.md")
COMMAND = "python -m scenarios.reference_docs"
WIDTH = 100  # usage lines are wrapped here, whatever the terminal

ENTRY_POINTS: dict[str, dict[str, tuple[str, ...]]] = {
    "percept": {
        "percept.shipped": ("shipped_model", "shipped_names", "resolve_model"),
        "percept.checkpoint": ("load_checkpoint", "save_checkpoint", "CheckpointError"),
        "percept.streaming": ("StreamingEstimator", "ChunkBelief", "batch_beliefs"),
        "percept.familiarity": ("Familiarity",),
        "percept.size_reading": ("SizeReading",),
        "percept.evaluation": ("predict", "predict_with_familiarity", "evaluate_on_split"),
        "percept.user_data": ("read_log", "write_beliefs_csv"),
        "percept.model": ("Estimator", "EstimatorConfig"),
        "percept.ensemble": ("Ensemble",),
        "percept.train": ("TrainConfig", "train_on_split"),
        "percept.metrics": ("Predictions", "evaluate"),
        "percept.reference": ("ReferenceEstimator",),
    },
    "sim": {
        "sim.splits": ("SPLITS", "get_split", "episode_labels", "grasp_spec", "SplitDef", "EpisodeLabel"),
        "sim.episode": ("run_episode", "run_episodes", "EpisodeSpec", "EpisodeResult", "Noise"),
        "sim.dataset": ("load_split", "read_dataset", "generate", "Dataset", "default_data_dir"),
        "sim.constants": ("CHANNELS", "SHAPES", "OBS_DIM", "EPISODE_STEPS", "TIMESTEP", "SCALE_RANGE"),
        "sim.profiles": ("TABLE1", "STAIR", "SQUEEZE", "PROFILES", "get_profile", "CommandProfile"),
        "sim.scene": ("build_scene",),
        "sim.render": ("write_snapshots",),
    },
}
"""The public entry points of ``percept`` and ``sim``, by module, in the order api.md lists them."""

PACKAGES = (
    ("sim", "the Allegro Hand and soft objects in MuJoCo (built in code), command profiles, splits, data sets"),
    ("percept", "the LSTM estimator: chunking, training, calibration, ensembles, streaming, metrics, familiarity"),
    ("decide", "beliefs, Bayesian fusion, grip rule, planners, probe banks, Gymnasium environments (no torch)"),
    ("scenarios", "the `grasp-belief` command line ([cli.md](cli.md)) and the evaluations that compose the rest"),
)


# ---------------------------------------------------------------------------- portability


_DATA_SENTINEL = "/GRASP_BELIEF_DATA_SENTINEL"  # the data cache while the parser is built for rendering


def _portable(text: str) -> str:
    """``text`` with this machine's paths written as on every machine."""
    text = text.replace(_DATA_SENTINEL, "~/.cache/grasp-belief")
    text = text.replace(f"{REPO}/", "").replace(str(REPO), ".")
    home = str(Path.home())
    return text.replace(f"{home}/", "~/") if home.strip("/") else text


@contextlib.contextmanager
def _data_dir_sentinel() -> Iterator[None]:
    """Build parsers with a data cache that :func:`_portable` writes as the default one, whatever this machine's."""
    from sim.dataset import DATA_ENV

    old = os.environ.get(DATA_ENV)
    os.environ[DATA_ENV] = _DATA_SENTINEL
    try:
        yield
    finally:
        if old is None:
            del os.environ[DATA_ENV]
        else:
            os.environ[DATA_ENV] = old


def _cell(text: str) -> str:
    """One Markdown table cell: no line breaks, no bare pipes."""
    return " ".join(text.split()).replace("|", "\\|")


# ---------------------------------------------------------------------------- cli.md


def _metavar(action: argparse.Action) -> str:
    if action.metavar is not None:
        return action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar)
    if action.choices is not None:
        return "{" + ",".join(str(c) for c in action.choices) + "}"
    return action.dest.upper()


def _invocation(action: argparse.Action) -> str:
    """``--split NAME``, ``--members MEMBERS [MEMBERS ...]``, ``--force``."""
    name = action.option_strings[-1] if action.option_strings else _metavar(action)
    if action.nargs == 0:
        return name
    meta = _metavar(action)
    value = {
        None: meta,
        "?": f"[{meta}]",
        "*": f"[{meta} ...]",
        "+": f"{meta} [{meta} ...]",
    }.get(action.nargs, " ".join([meta] * action.nargs) if isinstance(action.nargs, int) else meta)
    return value if not action.option_strings else f"{name} {value}"


def _help(action: argparse.Action, prog: str) -> str:
    """The help text as argparse expands it (``%(default)s`` and the like)."""
    if not action.help:
        return ""
    params = {k: v for k, v in {**vars(action), "prog": prog}.items() if v is not argparse.SUPPRESS}
    params = {k: getattr(v, "__name__", v) for k, v in params.items()}
    if params.get("choices") is not None:
        params["choices"] = ", ".join(str(c) for c in params["choices"])
    return action.help % params


def _default(action: argparse.Action) -> str:
    if action.required:
        return "required"
    value = action.default
    if value is None or value is argparse.SUPPRESS or isinstance(value, bool) or value == []:
        return ""
    return f"`{value}`"


def _shown(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The actions a user sees (not ``--help``, not suppressed ones, not the subcommands)."""
    return [
        a
        for a in parser._actions  # argparse has no public walk over its actions
        if a.help is not argparse.SUPPRESS and not isinstance(a, argparse._HelpAction | argparse._SubParsersAction)
    ]


def _usage(prog: str, actions: Sequence[argparse.Action], tail: str = "") -> str:
    words = [_invocation(a) if a.required or not a.option_strings else f"[{_invocation(a)}]" for a in actions]
    words = ["[-h]", *words, *([tail] if tail else [])]
    lines, line = [], prog
    for word in words:
        if len(line) + 1 + len(word) > WIDTH and line.strip():
            lines.append(line)
            line = " " * (len(prog) + 1) + word
        else:
            line = f"{line} {word}"
    lines.append(line)
    return "\n".join(lines)


def _options_table(actions: Sequence[argparse.Action], prog: str) -> list[str]:
    rows = ["| option | default | description |", "| --- | --- | --- |"]
    for a in actions:
        rows.append(
            f"| `{_cell(_invocation(a))}` | {_cell(_portable(_default(a)))} | {_cell(_portable(_help(a, prog)))} |"
        )
    return rows


def _text(text: str | None, prog: str) -> list[str]:
    if not text:
        return []
    text = inspect.cleandoc(text)
    if "%(prog)" in text:
        text = text % {"prog": prog}
    return ["```text", _portable(text), "```", ""] if "\n" in text else [_inline(_portable(text)), ""]


def render_cli(parser: argparse.ArgumentParser | None = None) -> str:
    """docs/cli.md: the usage and every option of ``grasp-belief`` and each of its subcommands."""
    if parser is None:
        from scenarios.cli import build_parser

        with _data_dir_sentinel():
            parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in subs._choices_actions}
    prog = parser.prog
    out = [
        f"# `{prog}` command reference",
        "",
        f"Generated from the argparse parsers by `{COMMAND}`; do not edit by hand. The same text, "
        f"wrapped to the terminal, is `{prog} COMMAND --help`.",
        "",
        "```text",
        _usage(prog, _shown(parser), "COMMAND ..."),
        "```",
        "",
        *_text(parser.description, prog),
        *_options_table(_shown(parser), prog),
        "",
        "| command | what it does |",
        "| --- | --- |",
        *(f"| [`{name}`](#{prog}-{name}) | {_cell(helps.get(name) or '')} |" for name in subs.choices),
        "",
    ]
    for name, sub in subs.choices.items():
        actions = _shown(sub)
        out += [f"## {prog} {name}", "", *_text(helps.get(name), sub.prog), *_text(sub.description, sub.prog)]
        out += ["```text", _usage(sub.prog, actions), "```", ""]
        if actions:
            out += [*_options_table(actions, sub.prog), ""]
        out += _text(sub.epilog, sub.prog)
    return "\n".join(out).rstrip() + "\n"


# ---------------------------------------------------------------------------- api.md


class _Shown(str):
    """A string that inspect prints as it is (annotations and defaults in a signature)."""

    def __repr__(self) -> str:
        return str(self)


_ROLE = re.compile(r":(?:class|func|meth|data|attr|mod|exc|obj):`~?([^`]+)`")


def _inline(text: str) -> str:
    """Inline reST markup as Markdown: roles and double backticks become code spans."""
    text = _ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    return text.replace("``", "`")


_SECTION = re.compile(r"^(Args|Arguments|Returns|Raises|Yields|Attributes|Note|Notes|Example|Examples):\s*$")
_ITEM = re.compile(r"^([*\w][\w.*]*(?: \([^)]*\))?):\s*(.*)$")


def _markdown(doc: str | None) -> list[str]:
    """A Google-style docstring as Markdown: sections as bold labels and lists, ``::`` blocks as code."""
    if not doc:
        return ["(no docstring)", ""]
    lines = inspect.cleandoc(doc).splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        section = _SECTION.match(line)
        if line.rstrip().endswith("::"):  # a literal block follows
            head = line.rstrip()[:-2].rstrip()
            if head:
                out.append(_inline(head) + ":")
            i += 1
            block = []
            while i < len(lines) and (not lines[i].strip() or lines[i].startswith(" ")):
                block.append(lines[i])
                i += 1
            while block and not block[-1].strip():
                block.pop()
            while block and not block[0].strip():
                block.pop(0)
            out += ["", "```text", *inspect.cleandoc("\n".join(block)).splitlines(), "```", ""]
            continue
        if section:
            out += ["", f"**{section.group(1)}:**", ""]
            i += 1
            items: list[str] = []
            base = None
            while i < len(lines) and (not lines[i].strip() or lines[i].startswith(" ")):
                body = lines[i]
                if body.strip():
                    indent = len(body) - len(body.lstrip())
                    base = indent if base is None else base
                    item = _ITEM.match(body.strip())
                    if indent == base and (item or not items):
                        if item:
                            items.append(f"- `{item.group(1)}`: {item.group(2)}")
                        else:
                            items.append(f"- {body.strip()}")
                    else:
                        items[-1] += " " + body.strip()
                i += 1
            out += [_inline(item) for item in items] + [""]
            continue
        out.append(_inline(line.strip()) if line.startswith(" ") else _inline(line))
        i += 1
    text = "\n".join(out)
    text = re.sub(r"\n{3,}", "\n\n", text).strip()
    return [_portable(text), ""]


def _globals_of(obj: object) -> dict:
    module = sys.modules.get(getattr(obj, "__module__", "") or "")
    return vars(module) if module is not None else {}


def _default_text(value: object, names: dict) -> str:
    if not _simple(value):  # a module constant reads better by its name
        for name, candidate in names.items():
            if candidate is value and not name.startswith("_") and (name.isupper() or not callable(value)):
                return name
    text = repr(value)
    if " at 0x" in text or len(text) > 60:
        return f"{type(value).__name__}(...)"
    return _portable(text)


def _signature(obj: object, name: str, returns: bool = True) -> str | None:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    names = _globals_of(obj)
    params = []
    for i, p in enumerate(sig.parameters.values()):
        if i == 0 and p.name == "self":  # a method read from its class
            continue
        changes = {}
        if p.annotation is not inspect.Parameter.empty:
            changes["annotation"] = _Shown(
                p.annotation if isinstance(p.annotation, str) else inspect.formatannotation(p.annotation)
            )
        if p.default is not inspect.Parameter.empty:
            changes["default"] = _Shown(_default_text(p.default, names))
        params.append(p.replace(**changes))
    ret = sig.return_annotation if returns else inspect.Signature.empty
    if ret is not inspect.Signature.empty:
        ret = _Shown(ret if isinstance(ret, str) else inspect.formatannotation(ret))
    return f"{name}{sig.replace(parameters=params, return_annotation=ret)}"


def _assignment(module: str, name: str) -> tuple[str | None, str | None]:
    """The source of a module constant's value and the docstring under it, read from its module's AST."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return None, None
    source = Path(spec.origin).read_text(encoding="utf-8")
    body = ast.parse(source).body
    for i, node in enumerate(body):
        if isinstance(node, ast.ImportFrom) and node.module and any(a.name == name for a in node.names):
            if not any(a.asname not in (None, name) for a in node.names if a.name == name):
                return _assignment(node.module, name)
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        )
        if any(isinstance(t, ast.Name) and t.id == name for t in targets) and node.value is not None:
            doc = None
            after = body[i + 1] if i + 1 < len(body) else None
            if (
                isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                doc = after.value.value
            return ast.get_source_segment(source, node.value), doc
    return None, None


def _simple(value: object) -> bool:
    if isinstance(value, bool | int | float | str) or value is None:
        return True
    if isinstance(value, tuple | list | frozenset):
        return all(_simple(v) for v in value)
    return False


def _constant(module: str, name: str, value: object, heading: str = "###") -> list[str]:
    source, doc = _assignment(module, name)
    if _simple(value) and len(repr(value)) <= WIDTH:
        shown = f"{name} = {value!r}"
    elif isinstance(value, dict):
        shown = f"{name}: dict with keys {', '.join(repr(k) for k in value)}"
    elif source is not None and "\n" not in source and len(source) <= WIDTH:
        shown = f"{name} = {source}"
    else:
        shown = f"{name}: {type(value).__name__}"
    return [f"{heading} `{name}`", "", "```python", _portable(shown), "```", "", *(_markdown(doc) if doc else [])]


def _members(cls: type, level: int) -> list[str]:
    """A class's own public properties (one line each) and methods (a heading each, one level below)."""
    props, methods = [], []
    for name, raw in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(raw, property):
            props.append(f"- `{name}`: {_first_paragraph(raw.fget.__doc__) or '(no docstring)'}")
            continue
        func = raw.__func__ if isinstance(raw, classmethod | staticmethod) else raw
        if not inspect.isfunction(func):
            continue
        kind = (
            "@classmethod\n"
            if isinstance(raw, classmethod)
            else "@staticmethod\n"
            if isinstance(raw, staticmethod)
            else ""
        )
        sig = _signature(getattr(cls, name), name) or name
        heading = "#" * (level + 1)
        methods += [f"{heading} `{cls.__name__}.{name}`", "", "```python", f"{kind}{sig}", "```", ""]
        methods += _markdown(func.__doc__)
    return (["**Properties:**", "", *props, ""] if props else []) + methods


def _first_paragraph(doc: str | None) -> str:
    return _inline(" ".join(inspect.cleandoc(doc or "").split("\n\n")[0].split()))


def _entry(module: str, name: str, obj: object, level: int = 3) -> list[str]:
    heading = "#" * level
    if inspect.isclass(obj):
        out = [f"{heading} `{name}`", ""]
        if issubclass(obj, enum.Enum):
            out += [
                "```python",
                f"class {name}({obj.__mro__[1].__name__}): {', '.join(m.name for m in obj)}",
                "```",
                "",
            ]
        elif not getattr(obj, "_is_protocol", False) and (sig := _signature(obj, name, returns=False)) is not None:
            out += ["```python", f"class {sig}", "```", ""]
        else:
            out += ["```python", f"class {name}(Protocol)", "```", ""]
        return out + _markdown(obj.__doc__) + _members(obj, level)
    if inspect.isfunction(obj):
        return [
            f"{heading} `{name}`",
            "",
            "```python",
            _signature(obj, name) or name,
            "```",
            "",
            *_markdown(obj.__doc__),
        ]
    return _constant(module, name, obj, heading)


def _module_doc(module: str) -> list[str]:
    doc = importlib.import_module(module).__doc__
    return [_first_paragraph(doc), ""] if doc else []


def _order(names: Sequence[str], space: dict) -> list[str]:
    """Functions, then classes, then constants; each alphabetically."""

    def key(name: str) -> tuple[int, str]:
        obj = space[name]
        kind = 0 if inspect.isfunction(obj) else 1 if inspect.isclass(obj) else 2
        return kind, name.lower()

    return sorted(names, key=key)


def render_api() -> str:
    """docs/api.md: the signature and docstring of every public name of ``decide``, ``percept`` and ``sim``."""
    import decide

    out = [
        "# Python API reference",
        "",
        f"Generated from the docstrings by `{COMMAND}`; do not edit by hand. Data flows one way: "
        "`sim -> percept -> decide -> scenarios`.",
        "",
        "| package | holds |",
        "| --- | --- |",
        *(
            f"| [`{pkg}`](#{pkg}) | {text} |" if pkg != "scenarios" else f"| `{pkg}` | {text} |"
            for pkg, text in PACKAGES
        ),
        "",
        "## decide",
        "",
        f"`import decide` gives every name below (`decide.__all__`). {_first_paragraph(decide.__doc__)}",
        "",
    ]
    space = {name: getattr(decide, name) for name in decide.__all__}
    for name in _order(decide.__all__, space):
        out += _entry("decide", name, space[name])
    for package, modules in ENTRY_POINTS.items():
        out += [f"## {package}", "", f"The entry points of `{package}`, by module.", ""]
        for module, names in modules.items():
            out += [f"### `{module}`", "", *_module_doc(module)]
            mod = importlib.import_module(module)
            for name in names:
                out += _entry(module, name, getattr(mod, name), level=4)  # one level below its module
    text = "\n".join(out)
    return re.sub(r"\n{3,}", "\n\n", text).rstrip() + "\n"


# ---------------------------------------------------------------------------- command


def rendered() -> dict[Path, str]:
    """Each reference file (relative to the repository root) and the text it should hold."""
    return {CLI_DOC: render_cli(), API_DOC: render_api()}


def stale(root: Path = REPO) -> list[Path]:
    """The reference files under ``root`` that differ from what the code renders now."""
    return [
        path
        for path, text in rendered().items()
        if not (root / path).is_file() or (root / path).read_text(encoding="utf-8") != text
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Write docs/cli.md and docs/api.md, or with ``--check`` say which are stale (exit 1)."""
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name if __spec__ else 'scenarios.reference_docs'}")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file is stale")
    parser.add_argument("--root", type=Path, default=REPO, help="repository root (default: this checkout)")
    args = parser.parse_args(argv)
    if args.check:
        old = stale(args.root)
        for path in old:
            print(f"{path} is stale: run {COMMAND}", file=sys.stderr)
        return 1 if old else 0
    for path, text in rendered().items():
        target = args.root / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text, encoding="utf-8")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
