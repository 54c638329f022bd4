"""The shipped checkpoints: where they are, and which folder a ``--model`` value names.

The repository keeps them in ``models/`` at its root; ``pyproject.toml`` maps the package
name :data:`PACKAGE` onto that folder, so a wheel or an editable install carries them as
package data, found through the import system from any working folder. A source checkout
that is not installed (or was installed before the mapping) finds them next to its
packages (:data:`REPO_MODELS`). Nothing here imports torch.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

PACKAGE = "grasp_belief_models"
"""The import name of the shipped models folder (``models/`` in the repository)."""
REPO_MODELS = Path(__file__).resolve().parents[1] / "models"
"""Where a source checkout keeps them: the fallback when :data:`PACKAGE` is not installed."""
_CONFIG = "config.json"  # percept.checkpoint.CONFIG, without importing torch


class UnknownModelError(ValueError):
    """A model name that is neither an existing path nor a shipped model; names both."""

    def __init__(self, value: str, shipped: list[str]) -> None:
        self.value = value
        self.shipped = shipped
        names = ", ".join(shipped) if shipped else f"none found in {models_dir()}"
        super().__init__(f"{value!r} is neither a checkpoint folder nor a shipped model (shipped: {names})")


def models_dir() -> Path:
    """The folder that holds the shipped models (it may be missing in a broken install).

    It is where the import system finds :data:`PACKAGE`: ``models/`` has no ``__init__.py``,
    so that is a namespace package, and the first folder on its path that holds a model wins
    (an uninstalled wheel can leave an empty folder of that name in site-packages).
    ``importlib.resources.files`` is not asked: on an editable install's namespace package it
    raises (Python 3.11 and 3.12: NotADirectoryError, 3.13: ValueError) over the placeholder
    entry setuptools puts on its path.
    """
    try:
        spec = importlib.util.find_spec(PACKAGE)
    except (ImportError, ValueError):
        spec = None
    folders = [Path(p) for p in (spec.submodule_search_locations or []) if os.path.isdir(p)] if spec else []
    for folder in folders:
        if any((p / _CONFIG).is_file() for p in folder.iterdir()):
            return folder
    return folders[0] if folders else REPO_MODELS


def shipped_names() -> list[str]:
    """The names of the shipped models (folders with a ``config.json``), sorted."""
    root = models_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / _CONFIG).is_file())


def shipped_model(name: str) -> Path:
    """The folder of the shipped model ``name``; :class:`UnknownModelError` if there is none."""
    names = shipped_names()
    if name not in names:
        raise UnknownModelError(name, names)
    return models_dir() / name


def resolve_model(value: str | os.PathLike) -> Path:
    """The checkpoint folder a user's ``--model`` value names.

    An existing path is itself; a bare name (no path separator) that is not one is the shipped
    model of that name; any other path is kept as given, for the loader to report what is
    missing. A bare name that is neither raises :class:`UnknownModelError`.
    """
    path = Path(value)
    text = os.fspath(value)
    if path.exists() or os.sep in text or (os.altsep is not None and os.altsep in text):
        return path
    return shipped_model(text)
