"""argparse types for the numeric options of ``grasp-belief``: each names its allowed range.

A bad value ends at parse time in argparse's usual exit 2, naming the option and the range
(``argument --rho: expected a number in [0, 1), got '2'``), before any work starts;
:func:`add_ranges` appends each option's range to its ``--help`` line.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass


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


def add_ranges(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Append ``allowed: RANGE`` to the help of every option of ``parser`` (and its subcommands) typed by a Number."""
    for action in parser._actions:  # argparse has no public walk over its actions
        if isinstance(action.type, Number) and action.help not in (None, argparse.SUPPRESS):
            if "allowed:" not in action.help:
                action.help = f"{action.help}; allowed: {action.type.range_text}"
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                add_ranges(sub)
    return parser
