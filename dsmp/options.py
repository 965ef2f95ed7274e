"""Command-line value types: every number an option takes is finite and in a stated range.

A value outside it is a usage error (one ``error:`` line naming the option and the range)
before any file is read.  The ranges are wide — anything a real task could use — and exist so
that no option can make dsmp allocate without bound, loop forever or compute with inf/NaN.
"""

from __future__ import annotations

import math
from typing import Any

import click

SEED_MAX = 2**32 - 1  # numpy's and scikit-learn's seeds are 32-bit
MAX_STARTS = 100_000  # rollouts of one sweep or region study
MAX_JOBS = 1024  # parallel processes
MAX_COMPONENTS = 200  # Gaussians of one DS
MAX_LYAPUNOV_TERMS = 32  # asymmetric terms of a wsaqf Lyapunov function
MAX_SAMPLES_PER_DEMO = 1_000_000


class Number(click.ParamType):
    """A finite float in ``[low, high]`` (an end excluded when ``open_low``/``open_high``)."""

    name = "float"

    def __init__(self, low: float | None = None, high: float | None = None,
                 open_low: bool = False, open_high: bool = False, unit: str = "") -> None:
        self.low, self.high = low, high
        self.open_low, self.open_high = open_low, open_high
        self.unit = f" {unit}" if unit else ""

    def describe(self) -> str:
        """The range in words, e.g. ``> 0 and <= 10 s``."""
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.open_low else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.open_high else '<='} {self.high:g}")
        return " and ".join(parts) + self.unit if parts else "finite"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> float:
        if isinstance(value, float) and math.isfinite(value):
            number = value
        else:
            try:
                number = float(str(value).strip())
            except ValueError:
                self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value} is not a finite number; give one {self.describe()}", param, ctx)
        below = self.low is not None and (number <= self.low if self.open_low
                                          else number < self.low)
        above = self.high is not None and (number >= self.high if self.open_high
                                           else number > self.high)
        if below or above:
            self.fail(f"{value} is out of range; give a number {self.describe()}", param, ctx)
        return number


def positive(high: float, unit: str = "") -> Number:
    """A finite number in ``(0, high]``."""
    return Number(0.0, high, open_low=True, unit=unit)


def non_negative(high: float, unit: str = "") -> Number:
    """A finite number in ``[0, high]``."""
    return Number(0.0, high, unit=unit)


def count(low: int, high: int) -> click.IntRange:
    """An integer in ``[low, high]``."""
    return click.IntRange(low, high)


SEED = count(0, SEED_MAX)
