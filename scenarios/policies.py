"""Policies of a closed-loop comparison named on the command line: built-in names and ``module:Class`` plug-ins.

``--policies`` takes a comma list of built-in names (:data:`decide.PLANNERS`; ``all`` stands
for the whole built-in comparison) and ``module:Class`` specs, built by
:func:`decide.make_planner`. ``--policy-arg SPEC.key=JSON`` (repeatable) gives a plug-in's
constructor a keyword argument; the value is parsed as JSON, so strings need double quotes.
A plug-in gets only these arguments: the comparison's window and costs are not passed to it.
The current folder is put on the import path while the plug-ins are imported, so a user's
module beside them imports the way ``python -m`` would.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import sys
from collections.abc import Iterator, Mapping, Sequence

from decide import PLANNERS, Planner, make_planner

ALL = "all"
"""The ``--policies`` entry that stands for every built-in policy of the comparison."""

POLICY_ARG_FORM = "module:Class.key=JSON"


def is_plugin(name: str) -> bool:
    """Whether a policy name is a ``module:Class`` spec rather than a built-in name."""
    return name not in PLANNERS and ":" in name


def parse_policies(text: str, builtin: Sequence[str]) -> tuple[str, ...]:
    """The policies of ``--policies``: built-in names and ``module:Class`` specs, in order.

    Args:
        text: A comma list; the entry ``all`` expands to ``builtin``.
        builtin: The built-in policies ``all`` stands for, in report order.

    Raises:
        ValueError: For an empty entry or a policy listed twice (names are checked by
            :func:`check_policies`).
    """
    names: list[str] = []
    for entry in (part.strip() for part in text.split(",")):
        if not entry:
            raise ValueError(f"--policies {text!r}: an empty entry (a doubled comma, or one at an end)")
        for name in builtin if entry == ALL else (entry,):
            if name in names:
                raise ValueError(f"--policies {text!r}: {name!r} is listed twice")
            names.append(name)
    return tuple(names)


def parse_policy_args(items: Sequence[str], policies: Sequence[str]) -> dict[str, dict[str, object]]:
    """Keyword arguments of the plug-in policies, from ``--policy-arg SPEC.key=JSON`` items.

    Args:
        items: The ``--policy-arg`` values, e.g. ``"mypkg.mod:MyPlanner.max_probes=3"``; the
            key is what follows the last dot before ``=``, the value is parsed as JSON
            (``3``, ``0.5``, ``true``, ``null``, ``[1, 2]``, ``"text"`` with its quotes).
        policies: The policies of the comparison; each item must name one of its plug-ins.

    Returns:
        ``{spec: {key: value}}`` for every plug-in with arguments.

    Raises:
        ValueError: One line naming the item, for a malformed item, a value that is not
            JSON, a built-in or unlisted policy, or a key given twice.
    """
    out: dict[str, dict[str, object]] = {}
    for item in items:
        target, eq, text = item.partition("=")
        spec, dot, key = target.rpartition(".")
        if spec in PLANNERS:
            raise ValueError(
                f"--policy-arg {item!r}: arguments are for module:Class policies; the built-in {spec!r}"
                " is built by the comparison itself"
            )
        if not eq or not dot or ":" not in spec or not key.isidentifier():
            raise ValueError(
                f"--policy-arg {item!r}: expected {POLICY_ARG_FORM}, e.g. mypkg.mod:MyPlanner.max_probes=3"
            )
        if spec not in policies:
            raise ValueError(f"--policy-arg {item!r}: policy {spec!r} is not in --policies")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise ValueError(
                f"--policy-arg {item!r}: the value {text!r} is not JSON (numbers, true, false, null, lists;"
                f" a string in double quotes: {key}='\"{text}\"')"
            ) from None
        kwargs = out.setdefault(spec, {})
        if key in kwargs:
            raise ValueError(f"--policy-arg {item!r}: {spec!r} already has {key}={json.dumps(kwargs[key])}")
        kwargs[key] = value
    return out


@contextlib.contextmanager
def cwd_importable() -> Iterator[None]:
    """Put the current folder first on the import path for the duration, as ``python -m`` does.

    The ``grasp-belief`` console script's import path starts at its own folder, so a user's
    ``mypkg/mod.py`` beside them would not import without it.
    """
    cwd = os.getcwd()
    added = cwd not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, cwd)
    importlib.invalidate_caches()  # a module written since the last import must be found
    try:
        yield
    finally:
        if added and cwd in sys.path:
            sys.path.remove(cwd)


def plugin_planner(spec: str, kwargs: Mapping[str, object] | None = None) -> Planner:
    """``make_planner(spec, **kwargs)``, whatever fails turned into one ValueError naming the spec.

    Raises:
        ValueError: For make_planner's own refusals (unknown name, module or class; not a
            planner), and for anything the user's module or constructor raises.
    """
    kwargs = dict(kwargs or {})
    try:
        return make_planner(spec, **kwargs)
    except Exception as exc:  # the user's import and constructor may raise anything: report it as a bad value
        message = " ".join(str(exc).split()) or type(exc).__name__
        if repr(spec) not in message:
            built = ", ".join(f"{k}={v!r}" for k, v in kwargs.items()) or "no arguments"
            message = f"planner {spec!r} (built with {built}): {type(exc).__name__}: {message}"
        raise ValueError(message) from exc


def check_policies(policies: Sequence[str], policy_args: Mapping[str, Mapping[str, object]]) -> None:
    """Build every plug-in once, with the current folder importable, so that errors come before any work.

    Built-in names pass; a name without a colon that is not one of them is refused as
    :func:`scenarios.closed_loop.compare` refuses it; a ``module:Class`` goes to
    :func:`plugin_planner`. The modules imported stay imported for the comparison.

    Raises:
        ValueError: One line naming the first policy that cannot be built.
    """
    unknown = [name for name in policies if name not in PLANNERS and not is_plugin(name)]
    if unknown:
        raise ValueError(f"unknown policies {unknown}; expected any of {list(PLANNERS)} or 'module:Class'")
    with cwd_importable():
        for name in policies:
            if name not in PLANNERS:
                plugin_planner(name, policy_args.get(name))
