"""Argument checks shared by the command line and the Python API (scikit-learn style).

Each ``check_*`` helper returns the value, converted, or raises :class:`InvalidArgument`
naming the argument as its caller spells it (``--window`` on the command line, ``window`` in
the API).  :class:`InvalidArgument` is both a :class:`~dsmp.errors.DsmpError` (one
``error:`` line in the CLI) and a :class:`ValueError` (what a Python caller expects).  The
click option types of :mod:`dsmp.options` call the same helpers, so the rules are one.
"""

from __future__ import annotations

import functools
import math
import os
import re
import unicodedata
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from dsmp.errors import DsmpError

SEED_MAX = 2**32 - 1  # numpy's and scikit-learn's seeds are 32-bit
MAX_COMPONENTS = 200  # Gaussians of one DS
MAX_SAMPLES_PER_DEMO = 1_000_000
MAX_POSITION = 100.0  # m: |position| of a pose given by a user (beyond it: a unit mistake)
MAX_STATE = 1e6  # m: |position| of an end effector a policy is asked about
MAX_SPEED = 1e3  # m/s or rad/s: a target's velocity
NAME_MAX = 255  # bytes of one path component on the usual file systems
PATH_MAX = 4095  # bytes of a whole path the kernel takes (Linux's 4096 with its NUL)
LINE_MAX = 2000  # characters of one error or warning line; beyond, its middle is cut

TRIMS = ("none", "head", "tail", "both")
STABILITY_MODES = ("auto", "diffeo", "global", "lpv", "local", "none")
COUPLINGS = ("progress", "hybrid", "position", "none")  # dsmp.learn.coupling.KINDS
IK_KINDS = ("qp", "clip", "pinv")  # dsmp.control.ik.make_ik


# A number as text (a CSV cell, an option): a plain decimal, optional sign, digits with an
# optional '.', optional exponent; or a non-finite word (refused by the checks that follow,
# with their own message).  Python's float() and int() also read '1_000' and full-width or
# Arabic-Indic digits, which no one types as a number.
DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
WHOLE = re.compile(r"[+-]?[0-9]+")


def decimal(text: str) -> float:
    """``text`` (white space aside) as a float if it is a plain decimal (:data:`DECIMAL`) or a
    non-finite word; ``ValueError`` otherwise."""
    stripped = text.strip()
    if DECIMAL.fullmatch(stripped) is None and NON_FINITE.fullmatch(stripped) is None:
        raise ValueError(f"not a plain decimal number: {text!r}")
    return float(stripped)


def whole(text: str) -> int:
    """``text`` (white space aside) as an int if it is plain digits (:data:`WHOLE`);
    ``ValueError`` otherwise."""
    if WHOLE.fullmatch(text.strip()) is None:
        raise ValueError(f"not a whole number: {text!r}")
    return int(text)


class InvalidArgument(DsmpError, ValueError):
    """A bad argument: an ``error:`` line in the CLI, a :class:`ValueError` in Python."""


# the command line's words for what the Python API calls arguments, in messages that the
# library's loaders and checks word for the CLI (longest first); then every option with a
# value as the argument set to it (--time-unit ms: time_unit='ms'), every switch as the
# argument set to True (--force: force=True), any other option by its argument's name
CLI_TO_API = (("--ee-frame FRAME", "ee_frame='FRAME'"), ("dsmp robots",
                                                         "dsmp.robots.list_robots()"))
_VALUE_OPTION = re.compile(r"(?<![\w-])--((?:length|angle|time)-unit) ([a-z]+)")
SWITCHES = ("force", "allow-implausible", "position-only")  # options without a value
_SWITCH = re.compile(r"(?<![\w-])--(" + "|".join(SWITCHES) + r")(?![\w-])")


# while the command line speaks (:func:`cli_words`): its spelling of each argument
_FLAGS: ContextVar[Mapping[str, str] | None] = ContextVar("dsmp_cli_flags", default=None)


def arg(name: str) -> str:
    """How the caller spells argument ``name``: ``min_components`` from Python,
    ``--min-components`` while the command line runs (:func:`cli_words`)."""
    flags = _FLAGS.get()
    if flags is None:
        return name
    return flags.get(name, "--" + name.replace("_", "-"))


@contextmanager
def cli_words(flags: Mapping[str, str]) -> Iterator[None]:
    """Messages name arguments by their command-line ``flags`` (argument name -> flag;
    unlisted names are spelt ``--name-with-dashes``) within the block."""
    token = _FLAGS.set(flags)
    try:
        yield
    finally:
        _FLAGS.reset(token)


def in_api_words(message: str) -> str:
    """``message`` with the CLI's options as the Python API's arguments: ``--time-unit ms``
    as ``time_unit='ms'``, ``--force`` as ``force=True``, ``--min-components`` as
    ``min_components``."""
    for flag, argument in CLI_TO_API:
        message = message.replace(flag, argument)
    message = _VALUE_OPTION.sub(lambda m: f"{m[1].replace('-', '_')}='{m[2]}'", message)
    message = _SWITCH.sub(lambda m: f"{m[1].replace('-', '_')}=True", message)
    return _FLAG.sub(lambda m: _RENAMED.get(m[1], m[1].replace("-", "_")), message)


_FLAG = re.compile(r"(?<![\w-])--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)")
_RENAMED = {"select": "selection"}  # flags whose argument is named otherwise
F = TypeVar("F", bound=Callable[..., Any])


def python_words(fn: F) -> F:
    """``fn`` with the messages of its errors in the Python API's words when called from
    Python (``--min-components`` -> ``min_components``); the command line's own, in its."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except DsmpError as exc:
            if _FLAGS.get() is not None:
                raise
            words = in_api_words(exc.message)
            if words == exc.message and isinstance(exc, ValueError):
                raise
            # a ValueError too, as Python callers expect of bad input (still a DsmpError)
            kind = type(exc) if isinstance(exc, ValueError) else InvalidArgument
            raise kind(words, exc.path) from None
    return wrapper  # type: ignore[return-value]


@dataclass(frozen=True)
class Interval:
    """Finite numbers in ``[low, high]`` (an end excluded when ``open_low``/``open_high``)."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    unit: str = ""

    def describe(self) -> str:
        """The range in words, e.g. ``> 0 and <= 10 s``."""
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.open_low else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.open_high else '<='} {self.high:g}")
        unit = f" {self.unit}" if self.unit else ""
        return " and ".join(parts) + unit if parts else "finite"

    def problem(self, value: Any) -> tuple[float, str | None]:
        """``value`` as a float and what is wrong with it (``None``: nothing)."""
        if isinstance(value, bool):
            return math.nan, f"{value!r} is not a number"
        if isinstance(value, float | int | np.floating | np.integer):
            number = float(value)
        else:
            try:
                number = decimal(str(value))
            except ValueError:
                return math.nan, f"{value!r} is not a number"
        if not math.isfinite(number):
            return number, f"{value} is not a finite number; give one {self.describe()}"
        below = self.low is not None and (number <= self.low if self.open_low
                                          else number < self.low)
        above = self.high is not None and (number >= self.high if self.open_high
                                           else number > self.high)
        if below or above:
            return number, f"{value} is out of range; give a number {self.describe()}"
        return number, None


AUTO = "auto"  # the one spelling of a value dsmp chooses (components, duration)


def refuse_text(value: Any, name: str, expected: str) -> None:
    """The one rule of number arguments: a number is given as a Python number; text (what the
    command line's option types convert before any check) is refused, saying ``expected``."""
    if isinstance(value, str | bytes):
        raise InvalidArgument(f"{name}: {value!r} is text, not a number; give {expected}")


def check_auto(value: Any, name: str, expected: str) -> bool:
    """Whether ``value`` is :data:`AUTO`, spelt exactly so ('AUTO' is no more auto than
    'Auto' is a number); other text from Python is refused by :func:`refuse_text` (the
    command line's text goes on to its own parsing)."""
    if value == AUTO and isinstance(value, str):
        return True
    if _FLAGS.get() is None:
        refuse_text(value, name, f"{AUTO!r} or {expected}")
    return False


def check_number(value: Any, name: str, interval: Interval = Interval()) -> float:
    """``value`` as a finite float within ``interval`` (a Python number: text is the command
    line's, which its option types convert)."""
    refuse_text(value, name, f"one {interval.describe()}")
    number, problem = interval.problem(value)
    if problem is not None:
        raise InvalidArgument(f"{name}: {problem}")
    return number


def check_int(value: Any, name: str, low: int, high: int) -> int:
    """``value`` as an integer in ``[low, high]`` (a bool, text or a fractional number
    refused)."""
    refuse_text(value, name, f"an integer from {low} to {high}")
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float | np.floating) and float(value).is_integer():
            value = int(value)
        else:
            raise InvalidArgument(f"{name}: {value!r} is not an integer; give one from {low} "
                                  f"to {high}")
    if not low <= int(value) <= high:
        raise InvalidArgument(f"{name}: {value} is not from {low} to {high}")
    return int(value)


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise InvalidArgument(f"{name}: {value!r} is not one of {', '.join(choices)}")
    return value


_FLOAT64 = np.dtype(np.float64)  # native byte order: numpy keeps one such object


def check_vector(value: Any, name: str, size: int, limit: float | None = None,
                 what: str = "numbers") -> np.ndarray:
    """``value`` as ``size`` finite floats, their norm at most ``limit``."""
    if type(value) is np.ndarray and value.dtype is _FLOAT64:  # a control loop's own arrays
        array = value
    else:
        try:
            if np.iscomplexobj(value):
                raise TypeError("complex")
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InvalidArgument(f"{name}: not an array of {size} {what}") from None
    if array.shape != (size,):
        raise InvalidArgument(f"{name}: has shape {array.shape}; give {size} {what}")
    entries = array.tolist()  # a few floats: Python's math is faster than numpy's calls
    if not all(map(math.isfinite, entries)):
        raise InvalidArgument(f"{name}: holds NaN or infinite values; give {size} finite "
                              f"{what}")
    if limit is not None:
        norm = math.hypot(*entries)  # no overflow for 1e300
        if norm > limit:
            raise InvalidArgument(f"{name}: its norm is {norm:g}, more than {limit:g} (a unit "
                                  "mistake?)")
    return array


# |norm - 1| of a quaternion or a continuous joint's (cos, sin) pair given by a user (an
# option, an argument): within it the values are normalised (typed with few digits), beyond it
# refused (a zero or a non-unit rotation is no rotation)
UNIT_TOLERANCE = 0.01


def unit_norm(values: list[float]) -> float | None:
    """The norm of a few numbers if it is within :data:`UNIT_TOLERANCE` of 1, else None (the
    one rule for quaternions and (cos, sin) pairs; cheap: Python's math on a list)."""
    norm = math.hypot(*values)
    return norm if abs(norm - 1.0) <= UNIT_TOLERANCE else None


def check_quaternion(value: Any, name: str) -> np.ndarray:
    """A finite quaternion ``[w, x, y, z]`` of unit norm within :data:`UNIT_TOLERANCE`
    (the command line's rule for ``--target-pose``), normalised."""
    q = check_vector(value, name, 4, what="numbers [w, x, y, z]")
    entries = q.tolist()
    norm = unit_norm(entries)
    if norm is None:
        shown = ", ".join(f"{v:g}" for v in entries)
        raise InvalidArgument(f"{name}: the quaternion [{shown}] has norm "
                              f"{math.hypot(*entries):.4g}, not 1 (within {UNIT_TOLERANCE:g}); "
                              "give a unit quaternion [w, x, y, z], e.g. [1, 0, 0, 0]")
    return q / norm


# the derivative and trimming settings of ingest (and MotionLearner): rule, what, default
_INGEST_RULES: dict[str, tuple[Any, str, str]] = {
    "window": (lambda v: v > 0, "a positive number of seconds", "0.15"),
    "still_speed": (lambda v: v >= 0, "a speed >= 0 (m/s)", "0.01"),
    "still_angular_speed": (lambda v: v >= 0, "an angular speed >= 0 (rad/s)", "0.2"),
    "axis_hold_angle": (lambda v: 0 <= v < 180, "an angle from 0 to 180 degrees", "5"),
}


def check_ingest_setting(key: str, value: Any, name: str) -> float:
    """One of ingest's numeric settings (``window``, ``still_speed``, ...), named ``name``."""
    rule, what, default = _INGEST_RULES[key]
    refuse_text(value, name, f"{what}, such as {default} (the default)")
    number, problem = Interval().problem(value)
    shown = repr(value) if problem and "not a number" in problem else f"{number:g}"
    if not (math.isfinite(number) and rule(number)):
        raise InvalidArgument(f"{name}: {shown} is not {what}; give one such as {default} "
                              "(the default)")
    return number


DERIVATIVE_ORDERS = range(1, 6)  # the local polynomial's degrees ingest fits


def check_order(value: Any, name: str) -> int:
    """The local polynomial's degree, 1 to 5 (:data:`DERIVATIVE_ORDERS`)."""
    refuse_text(value, name, "an integer from 1 to 5, such as 2 (the default)")
    if isinstance(value, bool) or not (isinstance(value, int | np.integer) or (
            isinstance(value, float) and value.is_integer())) or value not in DERIVATIVE_ORDERS:
        raise InvalidArgument(f"{name}: {value!r} is not from 1 to 5; give one such as 2 (the "
                              "default)")
    return int(value)


def check_text(value: Any, name: str) -> str:
    """A non-empty string (a name, a path), given as such."""
    if not isinstance(value, str) or not value.strip():
        raise InvalidArgument(f"{name}: {'is empty' if isinstance(value, str) else 'not text'}"
                              "; give a value")
    return value


def check_paths(value: Any, name: str) -> list[str]:
    """One path or a sequence of paths, as strings."""
    if isinstance(value, str | os.PathLike):
        return [os.fspath(value)]
    if isinstance(value, list | tuple) and all(isinstance(v, str | os.PathLike) for v in value):
        return [os.fspath(v) for v in value]
    raise InvalidArgument(f"{name}: {type(value).__name__}; give a path or a list of paths")


def check_file_name(path: str, name: str) -> str:
    """A path the file system can hold: not empty, at most :data:`PATH_MAX` bytes, each part
    at most :data:`NAME_MAX` bytes."""
    check_text(path, name)
    total = len(os.fsencode(path))
    if total > PATH_MAX:
        raise InvalidArgument(f"{name}: a path of {total} bytes, more than the {PATH_MAX} a "
                              "file system allows; give a shorter path")
    for part in str(path).split(os.sep):
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            raise InvalidArgument(f"{name}: a file name of {size} bytes, more than the "
                                  f"{NAME_MAX} a file system allows; give a shorter name")
    return path


_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def printable(text: str) -> str:
    """``text`` safe for one terminal line: control and line-breaking characters escaped
    (``\\n``, ``\\x1b``), bytes that were not UTF-8 (surrogate-escaped) shown as ``\\xff``."""
    if text.isprintable():
        return text
    out = []
    for ch in text:
        if ch.isprintable() or ch == " ":
            out.append(ch)
        elif ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif 0xDC80 <= ord(ch) <= 0xDCFF:  # a byte of a non-UTF-8 name (surrogateescape)
            out.append(f"\\x{ord(ch) - 0xDC00:02x}")
        elif unicodedata.category(ch) in ("Zs",):
            out.append(ch)
        else:
            out.append(repr(ch)[1:-1] if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}")
    return "".join(out)


def counted(n: int, noun: str) -> str:
    """``n`` and the noun, plural unless one: ``1 demonstration``, ``3 figures``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def shortened(text: str, limit: int = LINE_MAX) -> str:
    """``text`` cut in the middle to at most about ``limit`` characters (a name of megabytes
    in a message still makes a line a person can read)."""
    if len(text) <= limit:
        return text
    keep = limit // 2
    return f"{text[:keep]}...({len(text) - 2 * keep:,} characters)...{text[-keep:]}"


def printable_strings(value: Any) -> Any:
    """A copy of ``value`` (dicts, lists, strings) with every string :func:`printable`: the
    data of a table for a terminal, so no name in it can add lines or control the terminal."""
    if isinstance(value, str):
        return printable(value)
    if isinstance(value, dict):
        return {k: printable_strings(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [printable_strings(v) for v in value]
    return value


def decoded(text: str) -> str:
    """``text`` with bytes of a non-UTF-8 argument (surrogate-escaped) as U+FFFD."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
