"""argparse types for the numeric options of ``grasp-belief``: each names its allowed range.

A bad value ends at parse time in argparse's usual exit 2, naming the option and the range
(``argument --rho: expected a number in [0, 1), got '2'``), before any work starts;
:func:`add_ranges` appends each option's range to its ``--help`` line. :data:`model_arg`
types the checkpoint options: a folder, or the name of a shipped model.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from percept.shipped import UnknownModelError, models_dir, resolve_model, shipped_model, shipped_names


@dataclass(frozen=True)
class Number:
    """An argparse type: an int or a finite float within optional bounds (open or closed)."""

    kind: type = int
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    @property
    def __name__(self) -> str:  # argparse names a type by it in some messages
        return "integer" if self.kind is int else "number"

    @property
    def range_text(self) -> str:
        """The allowed values in words: ``an integer >= 1``, ``a number in [0, 1)``."""
        what = "an integer" if self.kind is int else "a number"
        if self.low is not None and self.high is not None:
            return (
                f"{what} in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"
            )
        if self.low is not None:
            return f"{what} {'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            return f"{what} {'<' if self.high_open else '<='} {self.high:g}"
        return what if self.kind is int else "a finite number"

    def __call__(self, text: str) -> int | float:
        """Parse ``text``; ArgumentTypeError (argparse's exit 2) if it is not in range."""
        try:
            value = int(text) if self.kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.range_text}, got {text!r}") from None
        if not math.isfinite(value) or not self._inside(value):
            raise argparse.ArgumentTypeError(f"expected {self.range_text}, got {text!r}")
        return value

    def _inside(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return not (self.high is not None and (value >= self.high if self.high_open else value > self.high))


positive_int = Number(int, low=1)
"""An integer >= 1 (counts: episodes, resamples, epochs, workers)."""
non_negative_int = Number(int, low=0)
"""An integer >= 0 (seeds, re-grasp indices, sample counts that may be 0)."""
positive_float = Number(float, low=0.0, low_open=True)
"""A finite number > 0 (rates, budgets, spreads)."""
non_negative_float = Number(float, low=0.0)
"""A finite number >= 0."""
finite_float = Number(float)
"""Any finite number (its range is checked where it depends on other options)."""
unit_interval = Number(float, low=0.0, high=1.0, high_open=True)
"""A number in [0, 1) (an equicorrelation rho)."""
open_unit_interval = Number(float, low=0.0, high=1.0, low_open=True, high_open=True)
"""A number in (0, 1) (a moving-average decay)."""
closed_unit_interval = Number(float, low=0.0, high=1.0)
"""A number in [0, 1] (a weight)."""
grip_window = Number(float, low=1.0, low_open=True)
"""A grip's success window W (crush-to-hold force ratio): > 1."""


class ShippedName(str):
    """A ``--model`` default: the shipped model of this name, even where the working folder has a folder so named."""


class ModelArg:
    """An argparse type: a checkpoint folder (kept as given), or a shipped model's name (``world``).

    See :func:`percept.shipped.resolve_model`; a bare name that is neither an existing path
    nor shipped ends in argparse's exit 2, naming the value and the shipped names.
    """

    __name__ = "model"  # argparse names a type by it in some messages

    @property
    def range_text(self) -> str:
        """The allowed values in words, with the shipped names of this install."""
        return f"a folder or the name of a shipped model ({', '.join(shipped_names()) or 'none shipped'})"

    def __call__(self, text: str) -> Path:
        """The checkpoint folder ``text`` names."""
        try:
            return shipped_model(text) if isinstance(text, ShippedName) else resolve_model(text)
        except UnknownModelError as err:
            if isinstance(text, ShippedName):
                shipped = ", ".join(err.shipped) or "none"
                raise argparse.ArgumentTypeError(
                    f"the default model {text!r} is not shipped in {models_dir()} (shipped: {shipped}); give --model"
                ) from None
            raise argparse.ArgumentTypeError(str(err)) from None


model_arg = ModelArg()
"""A checkpoint folder, or the name of a shipped model (``--model world``)."""


def add_ranges(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Append ``allowed: RANGE`` to the help of every option of ``parser`` (and its subcommands) typed by a Number.

    Also to the checkpoint options typed by :data:`model_arg`, with the shipped default's name.
    """
    for action in parser._actions:  # argparse has no public walk over its actions
        if isinstance(action.type, Number | ModelArg) and action.help not in (None, argparse.SUPPRESS):
            if "allowed:" not in action.help:
                action.help = f"{action.help}; allowed: {action.type.range_text}"
                if isinstance(action.default, ShippedName):
                    action.help += f"; default: the shipped {action.default}"
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                add_ranges(sub)
    return parser
