"""Command-line value types: every number an option takes is finite and in a stated range.

A value outside it is a usage error (one ``error:`` line naming the option and the range)
before any file is read.  The ranges are wide — anything a real task could use — and exist so
that no option can make dsmp allocate without bound, loop forever or compute with inf/NaN.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import click

from dsmp.pipeline import parameters as spec
from dsmp.validation import MAX_COMPONENTS as MAX_COMPONENTS
from dsmp.validation import MAX_SAMPLES_PER_DEMO as MAX_SAMPLES_PER_DEMO
from dsmp.validation import SEED_MAX as SEED_MAX
from dsmp.validation import Interval, check_file_name, decimal, decoded, whole

MAX_STARTS = 100_000  # rollouts of one sweep or region study
MAX_JOBS = 1024  # parallel processes
MAX_LYAPUNOV_TERMS = 32  # asymmetric terms of a wsaqf Lyapunov function


class Number(click.ParamType):
    """A finite float in ``[low, high]`` (an end excluded when ``open_low``/``open_high``);
    the rule is :class:`dsmp.validation.Interval`'s, as in the API."""

    name = "float"

    def __init__(self, low: float | None = None, high: float | None = None,
                 open_low: bool = False, open_high: bool = False, unit: str = "") -> None:
        self.interval = Interval(low, high, open_low, open_high, unit)

    def describe(self) -> str:
        """The range in words, e.g. ``> 0 and <= 10 s``."""
        return self.interval.describe()

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> float:
        number, problem = self.interval.problem(value)
        if problem is not None:
            self.fail(problem, param, ctx)
        return number


class Output(click.Path):
    """An output path (click's checks too): ``-`` (stdout) only where the command streams
    (``stream``); a name the file system can hold (no part over 255 bytes); never empty."""

    def __init__(self, stream: bool = False, file_okay: bool = True,
                 dir_okay: bool = False) -> None:
        super().__init__(file_okay=file_okay, dir_okay=dir_okay, allow_dash=stream)
        self.stream = stream

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> str:
        text = str(value)
        if not text.strip():
            self.fail("empty; give a path", param, ctx)
        if text == "-":
            if self.stream:
                return text
            what = "a file" if not self.dir_okay else "a folder" if not self.file_okay \
                else "files"
            self.fail(f"'-' (standard output) is not a place for {what}; give a path (only "
                      "evaluate streams its report with -o -)", param, ctx)
        try:
            check_file_name(text, "the path")
        except ValueError as exc:
            self.fail(str(exc).removeprefix("the path: "), param, ctx)
        if not self.dir_okay and text.endswith(("/", os.sep)):
            self.fail(f"'{text}' ends with '/', so it names a folder; give a file name",
                      param, ctx)
        return str(super().convert(value, param, ctx))


class Text(click.ParamType):
    """Free text (a title): bytes that are not UTF-8 become U+FFFD instead of failing."""

    name = "text"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> str:
        return decoded(str(value))


class Given(click.ParamType):
    """A string option that, when given, is not empty (``--scenario ''`` is refused)."""

    name = "text"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> str:
        text = str(value)
        if not text.strip():
            self.fail("empty; give a value (or leave the option out)", param, ctx)
        return text


def positive(high: float, unit: str = "") -> Number:
    """A finite number in ``(0, high]``."""
    return Number(0.0, high, open_low=True, unit=unit)


def non_negative(high: float, unit: str = "") -> Number:
    """A finite number in ``[0, high]``."""
    return Number(0.0, high, unit=unit)


class Plain(click.ParamType):
    """A number as a person types it (``parse``: :func:`dsmp.validation.decimal` or
    :func:`~dsmp.validation.whole`); its range is the library's to check."""

    def __init__(self, parse: Callable[[str], float | int]) -> None:
        self.parse = parse
        self.name = "integer" if parse is whole else "float"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> float | int:
        try:
            return self.parse(str(value))
        except ValueError:
            self.fail(f"{value!r} is not a number", param, ctx)


class Count(click.IntRange):
    """An integer in ``[low, high]``, written in plain digits (:func:`dsmp.validation.whole`:
    not ``1_0`` or full-width digits, which ``int()`` takes)."""

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        if isinstance(value, str):
            try:
                whole(value)
            except ValueError:
                self.fail(f"{value!r} is not a whole number (digits 0-9)", param, ctx)
        return super().convert(value, param, ctx)


def count(low: int, high: int) -> Count:
    """An integer in ``[low, high]``."""
    return Count(low, high)


SEED = count(0, SEED_MAX)


def click_type(rule: spec.Rule) -> Any:
    """The click type of a declared rule (the same check, so the same refusals)."""
    if isinstance(rule, spec.Real):
        i = rule.interval
        return Number(i.low, i.high, i.open_low, i.open_high, i.unit)
    if isinstance(rule, spec.Whole):
        return Count(rule.low, rule.high)
    if isinstance(rule, spec.OneOf):
        return click.Choice(list(rule.choices))
    # the library checks these itself (its message, not click's, for a bad value)
    return {spec.Setting: Plain(decimal), spec.Degree: Plain(whole), spec.Components: str}.get(
        type(rule), Given())


def declared(s: spec.Spec, *skip: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The options of a declared step (all but ``skip``), in order."""
    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        for p in reversed([p for p in s.params if p.name not in skip]):
            help_text = p.help
            if isinstance(p.rule, spec.Flag):
                fn = click.option(p.option, p.name, is_flag=True, help=help_text)(fn)
                continue
            fn = click.option(p.option, p.name, default=p.default, type=click_type(p.rule),
                              show_default=p.show_default and p.default is not None,
                              required=p.required, metavar=p.metavar, help=help_text)(fn)
        return fn
    return decorate
