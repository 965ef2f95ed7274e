"""Fuzzing the command line: no input makes ``dsmp`` crash with a traceback or hang.

Every command is called in-process through :func:`dsmp.cli.main` (with byte-corrupted HDF5
files: in a forked child, see :func:`run_isolated`) on inputs that hypothesis
derives from valid files (made here once per module: a demonstration CSV, its dataset, a model
fitted with ``--components 2``, a short rollout on the ideal end effector and a scenario):

* demonstration CSVs for ``dsmp ingest`` (garbage cells, cut, removed or repeated lines, BOM,
  CR/LF mixes, NUL and invalid UTF-8 bytes, very long lines, random text and bytes);
* dataset, model and rollout files for every command that loads them (``inspect``,
  ``inspect --json``, ``validate``, ``fit``, ``reproduce``, ``evaluate``, ``evaluate --model``,
  ``plot``), corrupted byte by byte (truncated, overwritten, flipped, appended to, random) and
  structurally through h5py (objects and attributes deleted, datasets replaced by others of
  another shape or dtype, NaN and infinities, attributes of the wrong type, JSON attributes
  edited);
* scenario TOML files for ``dsmp reproduce --scenario`` and ``dsmp validate`` (random text and
  bytes, edited sample scenarios, well-formed documents with random field values).

The contract checked for every run (:func:`check_outcome`): ``main`` returns normally (or
exits 0) and what it wrote is valid, or it raises ``SystemExit`` with a non-zero code after
printing exactly one stderr line beginning ``error:`` that names the input file, with nothing
on stdout, no output file and no ``.NAME.*.tmp`` temporary left behind.  Any other exception
escaping ``main`` is a bug (hypothesis reports it with its traceback and the smallest input it
found).  A run longer than :data:`MAX_SECONDS` is a hang: an alarm interrupts it (a child
process is killed after :data:`CHILD_SECONDS`: libhdf5 can spin inside C, out of a signal's
reach).  The notes of a failing example show its command line and its input bytes.

Hypothesis runs derandomized (the same examples every time) without an example database.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import select
import shutil
import signal
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from conftest import valid_demo_rows
from hypothesis import (
    HealthCheck,
    Phase,
    currently_in_test_context,
    event,
    given,
    note,
    settings,
)
from hypothesis import strategies as st

from dsmp.cli import main

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_SCENARIOS = sorted((ROOT / "sample_data" / "scenarios").glob("*.toml"))

MAX_SECONDS = 20.0  # one command on these small inputs takes well under a second
CHILD_SECONDS = 10.0  # the same for a command run in a child process (corrupted HDF5 bytes)


def fuzz(max_examples: int) -> settings:
    """Deterministic hypothesis settings with a per-test example budget."""
    return settings(
        max_examples=max_examples,
        deadline=None,
        derandomize=True,
        database=None,
        phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                               HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# --------------------------------------------------------------------------------------------
# running the CLI and checking the contract
# --------------------------------------------------------------------------------------------


class Hang(Exception):
    """A command ran for more than :data:`MAX_SECONDS`."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Interrupt the block with :class:`Hang` after ``seconds`` (where SIGALRM exists)."""
    if not hasattr(signal, "SIGALRM"):  # pragma: no cover - not on Windows
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang(f"the command ran for more than {seconds:g} s (a hang)")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@dataclass
class Outcome:
    argv: list[str]
    code: int
    out: str
    err: str


def run(argv: list[str | Path], capsys: pytest.CaptureFixture[str]) -> Outcome:
    """Run ``dsmp`` in-process; only ``SystemExit`` may leave ``main`` (anything else fails
    the example with its traceback)."""
    args = [str(a) for a in argv]
    in_example = currently_in_test_context()
    if in_example:
        note(f"dsmp {' '.join(args)}")
    capsys.readouterr()  # drop what building the inputs printed
    code = 0
    start = time.monotonic()
    with time_limit(MAX_SECONDS):
        try:
            main(args)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1
    elapsed = time.monotonic() - start
    captured = capsys.readouterr()
    assert elapsed < MAX_SECONDS, f"dsmp {' '.join(args)} took {elapsed:.1f} s (a hang)"
    if in_example:
        event(f"dsmp {args[0]}: {'success' if code == 0 else 'error'}")
    return Outcome(args, code, captured.out, captured.err)


_CRASH_TYPES: dict[str, type[Exception]] = {}


def _crash_type(name: str) -> type[Exception]:
    """One exception class per escaped exception type, so hypothesis tells the bugs apart."""
    if name not in _CRASH_TYPES:
        _CRASH_TYPES[name] = type(f"EscapedFromMain_{name}", (Exception,), {})
    return _CRASH_TYPES[name]


def run_isolated(argv: list[str | Path], capsys: pytest.CaptureFixture[str],
                 seconds: float = CHILD_SECONDS) -> Outcome:
    """Like :func:`run`, but ``main`` runs in a forked child process: libhdf5 can loop forever
    inside C on a corrupted file, where no signal reaches Python, so only killing a process
    ends such a hang.  An exception that escapes ``main`` in the child is raised here with
    the child's traceback as its message."""
    if not hasattr(os, "fork"):  # pragma: no cover - not on Windows
        return run(argv, capsys)
    args = [str(a) for a in argv]
    if currently_in_test_context():
        note(f"dsmp {' '.join(args)}")
    capsys.readouterr()
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: run, send [code, out, err, crash], never return into pytest
        try:
            os.close(read_end)
            code, out, err, crash = 0, io.StringIO(), io.StringIO(), None
            try:
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                    try:
                        main(args)
                    except SystemExit as exc:
                        code = exc.code if isinstance(exc.code, int) else \
                            0 if exc.code is None else 1
            except BaseException as exc:  # reported to the parent
                crash = [type(exc).__name__, "".join(traceback.format_exception(exc))]
            payload = json.dumps([code, out.getvalue(), err.getvalue(), crash]).encode()
            with os.fdopen(write_end, "wb") as pipe:
                pipe.write(payload)
        finally:
            os._exit(0)
    os.close(write_end)
    chunks = []
    deadline = time.monotonic() + seconds
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([read_end], [], [], left)[0]:
                os.kill(pid, signal.SIGKILL)
                raise Hang(f"dsmp {' '.join(args)} ran for more than {seconds:g} s (a hang)")
            chunk = os.read(read_end, 1 << 16)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(read_end)
        os.waitpid(pid, 0)
    if not chunks:
        raise _crash_type("ChildDied")(f"dsmp {' '.join(args)}: the child process died")
    code, out, err, crash = json.loads(b"".join(chunks))
    if crash is not None:
        raise _crash_type(crash[0])(f"dsmp {' '.join(args)}\n{crash[1]}")
    if currently_in_test_context():
        event(f"dsmp {args[0]}: {'success' if code == 0 else 'error'}")
    return Outcome(args, code, out, err)


def safe_note(text: str) -> None:
    if currently_in_test_context():
        note(text)


def leftover_temporaries(output: Path) -> list[Path]:
    if not output.parent.is_dir():
        return []
    return sorted(output.parent.glob(f".{output.name}.*.tmp"))


def check_outcome(result: Outcome, inputs: list[Path], outputs: list[Path]) -> bool:
    """The error contract; returns whether the command succeeded.

    On failure: non-zero code, exactly one stderr line ``error: ...`` naming one of the
    ``inputs`` (by file name), nothing on stdout, no output (file or folder) and no temporary.
    On success: no ``error:`` line and no temporary.
    """
    for out in outputs:
        assert leftover_temporaries(out) == [], f"temporaries left: {leftover_temporaries(out)}"
    if result.code == 0:
        assert "Traceback" not in result.err, result.err
        assert not any(line.startswith("error:") for line in result.err.splitlines()), \
            f"exit 0 with an error line: {result.err!r}"
        return True
    lines = result.err.splitlines()
    assert len(lines) == 1, f"expected exactly one stderr line, got {len(lines)}: {result.err!r}"
    line = lines[0]
    assert line.startswith("error: "), f"not an error line: {line!r}"
    assert result.err == line + "\n", repr(result.err)
    names = [p.name for p in inputs]
    assert any(name in line for name in names), f"{line!r} names none of {names}"
    assert result.out == "", f"stdout should be empty on error, got {result.out!r}"
    for out in outputs:
        assert not out.exists(), f"{out} left behind after an error"
    return False


def assert_valid(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``dsmp validate path`` succeeds: what a successful command wrote is valid."""
    assert path.is_file(), f"success but {path} was not written"
    result = run(["validate", path], capsys)
    assert result.code == 0, f"success, but its output {path.name} is invalid: {result.err!r}"
    assert result.out.startswith(f"{path}: valid"), result.out


@contextlib.contextmanager
def workdir(tmp_path: Path) -> Iterator[Path]:
    """A fresh folder per hypothesis example (the function-scoped ``tmp_path`` is shared)."""
    with tempfile.TemporaryDirectory(dir=tmp_path) as d:
        yield Path(d)


# --------------------------------------------------------------------------------------------
# valid inputs
# --------------------------------------------------------------------------------------------

QUAT_HEADER = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
AXIS_HEADER = ("t", "x", "y", "z", "sx", "sy", "sz", "phi")
CSV_VARIANTS = ("quaternion", "axis-angle", "demo-column")


def demo_table(variant: str) -> list[list[str]]:
    """Header row, then samples: one demonstration, or three in one file (``demo`` column)."""
    if variant == "demo-column":
        rows = [["t", "demo", *QUAT_HEADER[1:]]]
        for demo in ("a", "b", "c"):
            rows += [[r[0], demo, *r[1:]] for r in valid_demo_rows(10)]
        return rows
    header = AXIS_HEADER if variant == "axis-angle" else QUAT_HEADER
    return [list(header), *valid_demo_rows(30, orientation=variant)]


def csv_text(variant: str, newline: str = "\n") -> str:
    return "".join(",".join(r) + newline for r in demo_table(variant))


BASE_SCENARIO = """\
name = "fuzz base"
description = "every event type within a 0.5 s rollout"

[[event]]
type = "sensor_noise"
time = 0.0
duration = 0.4
position_std = 0.001
angle_std = 0.01

[[event]]
type = "push"
time = 0.1
displacement = [0.02, 0.0, -0.01]
rotation = [0.0, 0.0, 0.2]

[[event]]
type = "hold"
time = 0.15
duration = 0.05

[[event]]
type = "target_shift"
time = 0.25
displacement = [0.01, 0.01, 0.0]
rotation = [0.0, 0.0, 0.1]

[[event]]
type = "target_motion"
time = 0.3
duration = 0.1
velocity = [0.02, 0.0, 0.0]
angular_velocity = [0.0, 0.0, 0.1]
"""


@dataclass(frozen=True)
class Bases:
    csv: Path
    dataset: Path
    model: Path
    rollout: Path
    scenario: Path


def run_ok(argv: list[str | Path]) -> None:
    main([str(a) for a in argv])


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> Bases:
    root = tmp_path_factory.mktemp("fuzz-bases")
    csv = root / "demo.csv"
    csv.write_text(csv_text("quaternion"), encoding="utf-8")
    scenario = root / "base-scenario.toml"
    scenario.write_text(BASE_SCENARIO, encoding="utf-8")
    b = Bases(csv, root / "dataset.h5", root / "model.h5", root / "rollout.h5", scenario)
    run_ok(["ingest", b.csv, "-o", b.dataset])
    run_ok(["fit", b.dataset, "-o", b.model, "--components", "2"])
    run_ok(["reproduce", b.model, "--robot", "none", "-o", b.rollout, "--duration", "0.5",
            "--dt", "0.005", "--scenario", b.scenario])
    return b


# --------------------------------------------------------------------------------------------
# 1. demonstration CSVs into dsmp ingest
# --------------------------------------------------------------------------------------------

ODD_CELLS = (
    "", " ", "abc", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308",
    "1e309", "-1e309", "1.7976931348623157e308", "5e-324", "1e-400", "-0", "-0.0", "+0",
    "0x10", "0x1p3", "1,5", "1;5", "1_000", "1__0", "１２", "٣", "½", "∞", ".", "-", "+", "e5",
    "1e", '""', '"0.1"', "'0.1'", '"', "0.1 0.2", "\t0.1", "0.1\t", "true", "None", "\x00",
    "0\x00", "\ufeff0.1", "\u20000.1", "0.1\u00a0", "1" * 400, "0." + "0" * 400 + "1",
    "9" * 5000, "-" * 50, "#0.1", "0.1#", "demo", "t",
)
LINE_BREAKS = ("\n", "\r\n", "\r")
CHUNKS = (b"\x00", b"\xff", b"\xfe\xff", b"\xc3", b"\x80", b"\xed\xa0\x80", b"\xef\xbb\xbf",
          b"\xf4\x90\x80\x80", b"\xc0\xaf", b"\r", b"\n", b"\r\n", b"\x0b", b"\x0c", b"\x1c",
          b"\xc2\x85", b"\xe2\x80\xa8", b",", b'"', b"\t")

index = st.integers(min_value=0, max_value=10_000)
cells = st.one_of(st.sampled_from(ODD_CELLS), st.text(max_size=12), st.floats().map(repr),
                  st.integers(min_value=-(10**30), max_value=10**30).map(str))
table_ops = st.one_of(
    st.tuples(st.just("cell"), index, index, cells),  # a body cell
    st.tuples(st.just("header"), index, cells),  # a header cell
    st.tuples(st.just("delete"), index),
    st.tuples(st.just("duplicate"), index),
    st.tuples(st.just("swap"), index, index),
    st.tuples(st.just("cut"), index, index),  # line i cut after j characters
    st.tuples(st.just("insert"), index, st.text(max_size=40)),
    st.tuples(st.just("long"), index, st.sampled_from(["fields", "digits", "spaces", "text"])),
)
byte_ops = st.one_of(
    st.tuples(st.just("bom")),
    st.tuples(st.just("truncate"), index),
    st.tuples(st.just("insert"), index, st.sampled_from(CHUNKS) | st.binary(min_size=1,
                                                                            max_size=8)),
    st.tuples(st.just("overwrite"), index, st.binary(min_size=1, max_size=8)),
)
line_breaks = st.one_of(st.sampled_from(LINE_BREAKS),
                        st.lists(st.sampled_from(LINE_BREAKS), min_size=2, max_size=6))


def apply_table_op(lines: list[str], op: tuple[Any, ...]) -> list[str]:
    lines = list(lines)
    kind = op[0]
    if not lines:
        return [op[2]] if kind == "insert" else lines
    i = op[1] % len(lines)
    if kind in ("cell", "header"):
        row = 0 if kind == "header" else 1 + op[1] % max(len(lines) - 1, 1)
        row = min(row, len(lines) - 1)
        fields = lines[row].split(",")
        fields[(op[2] if kind == "cell" else op[1]) % len(fields)] = op[-1]
        lines[row] = ",".join(fields)
    elif kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = op[2] % len(lines)
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "cut":
        lines[i] = lines[i][: op[2] % (len(lines[i]) + 1)]
    elif kind == "insert":
        lines.insert(i, op[2])
    elif kind == "long":
        filler = {"fields": ",0.1" * 20_000, "digits": "1" * 100_000,
                  "spaces": " " * 100_000, "text": "é漢" * 30_000}[op[2]]
        lines[i] = lines[i] + filler if op[2] == "fields" else filler + lines[i]
    return lines


def join_lines(lines: list[str], breaks: str | list[str], final_newline: bool) -> str:
    seps = [breaks] if isinstance(breaks, str) else breaks
    out = []
    for k, line in enumerate(lines):
        last = k == len(lines) - 1
        out.append(line + ("" if last and not final_newline else seps[k % len(seps)]))
    return "".join(out)


def apply_byte_op(data: bytes, op: tuple[Any, ...]) -> bytes:
    kind = op[0]
    if kind == "bom":
        return b"\xef\xbb\xbf" + data
    at = op[1] % (len(data) + 1)
    if kind == "truncate":
        return data[:at]
    if kind == "insert":
        return data[:at] + op[2] + data[at:]
    return data[:at] + op[2] + data[at + len(op[2]):]  # overwrite


def check_ingest(data: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                 extra: tuple[str, ...] = ()) -> None:
    safe_note(f"CSV bytes ({len(data)}): {data[:600]!r}{'...' if len(data) > 600 else ''}")
    with workdir(tmp_path) as work:
        csv = work / "fuzzed.csv"
        csv.write_bytes(data)
        out = work / "out" / "dataset.h5"
        out.parent.mkdir()
        result = run(["ingest", csv, "-o", out, *extra], capsys)
        if check_outcome(result, [csv], [out]):
            assert_valid(out, capsys)
        assert csv.read_bytes() == data, "ingest changed its input"


@fuzz(160)
@given(variant=st.sampled_from(CSV_VARIANTS), ops=st.lists(table_ops, max_size=4),
       breaks=line_breaks, final_newline=st.booleans(), raw_ops=st.lists(byte_ops, max_size=2),
       trim=st.sampled_from(["head", "none"]))
def test_fuzz_ingest_mutated_csv(variant: str, ops: list[tuple[Any, ...]], breaks: str | list[str],
                                 final_newline: bool, raw_ops: list[tuple[Any, ...]], trim: str,
                                 tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A valid table (three layouts) with garbage cells, cut, removed, repeated, swapped or
    inserted lines, very long lines, mixed line breaks, a BOM, NUL and invalid UTF-8 bytes."""
    lines = [",".join(r) for r in demo_table(variant)]
    for op in ops:
        lines = apply_table_op(lines, op)
    data = join_lines(lines, breaks, final_newline).encode("utf-8")
    for op in raw_ops:
        data = apply_byte_op(data, op)
    check_ingest(data, tmp_path, capsys, ("--trim", trim))


EXTREME_NUMBERS = (
    "1e308", "-1e308", "1.7976931348623157e308", "-1.7976931348623157e308", "1e300", "-1e300",
    "1e200", "1e154", "1e100", "1e20", "1e15", "-1e15", "1e-300", "-1e-300", "5e-324",
    "-5e-324", "2.2250738585072014e-308", "0", "-0", "0.0000001", "-0.3", "1", "-1", "2", "10",
)
numeric_cells = st.one_of(st.sampled_from(EXTREME_NUMBERS), st.floats(allow_nan=False).map(repr),
                          st.floats(min_value=-10.0, max_value=10.0).map(repr))


@fuzz(120)
@given(variant=st.sampled_from(CSV_VARIANTS),
       changes=st.lists(st.tuples(index, index, numeric_cells), min_size=1, max_size=3),
       trim=st.sampled_from(["head", "none", "both"]))
def test_fuzz_ingest_extreme_numbers(variant: str, changes: list[tuple[int, int, str]],
                                     trim: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A valid table with one to three cells set to huge, tiny, signed or random numbers
    (every cell still a number: the errors, if any, come from the numerics)."""
    lines = [",".join(r) for r in demo_table(variant)]
    for row, col, value in changes:
        lines = apply_table_op(lines, ("cell", row, col, value))
    check_ingest("\n".join([*lines, ""]).encode("utf-8"), tmp_path, capsys, ("--trim", trim))


@fuzz(60)
@given(data=st.one_of(st.binary(max_size=2000),
                      st.tuples(st.sampled_from([",".join(QUAT_HEADER), ",".join(AXIS_HEADER)]),
                                st.sampled_from(["\n", "\r\n", ""]), st.binary(max_size=1000))
                      .map(lambda t: (t[0] + t[1]).encode() + t[2])))
def test_fuzz_ingest_random_bytes(data: bytes, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    """Random bytes, alone or after a valid header."""
    check_ingest(data, tmp_path, capsys)


@fuzz(60)
@given(text=st.one_of(
    st.text(max_size=500),
    st.tuples(st.sampled_from([",".join(QUAT_HEADER), ",".join(AXIS_HEADER),
                               "t,demo,x,y,z,qw,qx,qy,qz", "t,x,y"]),
              st.lists(st.text(alphabet="0123456789.,-+eE \tnaif\r\n", max_size=60),
                       max_size=12))
    .map(lambda t: "\n".join([t[0], *t[1]]) + "\n"),
))
def test_fuzz_ingest_random_text(text: str, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Random Unicode text, and a valid header over rows of number-like text."""
    check_ingest(text.encode("utf-8"), tmp_path, capsys)


def dataset_arrays(path: Path) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: arrays.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return arrays


def dataset_attrs(path: Path) -> dict[str, Any]:
    """Root and group attributes, without the ones that differ between runs or inputs."""
    attrs: dict[str, Any] = {}
    with h5py.File(path, "r") as f:
        for name in ["", *_names(f)]:
            for key, value in f[name or "/"].attrs.items():
                if key not in ("created", "provenance"):
                    attrs[f"{name}@{key}"] = value.tolist() if hasattr(value, "tolist") else value
    return attrs


def _names(f: h5py.File) -> list[str]:
    names: list[str] = []
    f.visit(names.append)
    return names


@pytest.mark.parametrize(
    ("newline", "bom"),
    [pytest.param("\r\n", False, id="crlf"), pytest.param("\n", True, id="bom"),
     pytest.param("\r\n", True, id="bom-crlf")],
)
@pytest.mark.parametrize("variant", CSV_VARIANTS)
def test_ingest_accepts_bom_and_crlf(variant: str, newline: str, bom: bool, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A CSV saved by a spreadsheet (UTF-8 BOM, CRLF line endings) ingests to the same data
    set as the plain file."""
    (tmp_path / "plain").mkdir()
    (tmp_path / "odd").mkdir()
    plain = tmp_path / "plain" / "demo.csv"  # one name: the data sets record it
    plain.write_bytes(csv_text(variant).encode("utf-8"))
    odd = tmp_path / "odd" / "demo.csv"
    odd.write_bytes((b"\xef\xbb\xbf" if bom else b"") + csv_text(variant, newline).encode())
    plain_out, odd_out = tmp_path / "plain" / "dataset.h5", tmp_path / "odd" / "dataset.h5"
    for csv, out in ((plain, plain_out), (odd, odd_out)):
        result = run(["ingest", csv, "-o", out], capsys)
        assert result.code == 0, result.err
        assert result.err.startswith(f"wrote {out}"), result.err
        assert_valid(out, capsys)
    expected, actual = dataset_arrays(plain_out), dataset_arrays(odd_out)
    assert actual.keys() == expected.keys()
    for name, value in expected.items():
        np.testing.assert_array_equal(actual[name], value, err_msg=name)
    assert dataset_attrs(odd_out) == dataset_attrs(plain_out)


# --------------------------------------------------------------------------------------------
# 2. dataset, model and rollout files into every command that loads them
# --------------------------------------------------------------------------------------------


@dataclass
class Command:
    argv: list[str | Path]
    inputs: list[Path]  # the error line must name one of these (the fuzzed file first)
    outputs: list[Path] = field(default_factory=list)
    on_success: Callable[[Outcome], None] | None = None


def loader_command(name: str, bad: Path, work: Path, b: Bases,
                   capsys: pytest.CaptureFixture[str]) -> Command:
    """The command ``name`` with the fuzzed file ``bad`` as its input."""
    if name == "inspect":
        def shown(r: Outcome) -> None:
            assert r.out.startswith(f"{bad}: dsmp-"), r.out
        return Command(["inspect", bad], [bad], on_success=shown)
    if name == "inspect-json":
        def summary(r: Outcome) -> None:
            assert json.loads(r.out)["format"].startswith("dsmp-"), r.out
        return Command(["inspect", "--json", bad], [bad], on_success=summary)
    if name == "validate":
        def valid(r: Outcome) -> None:
            assert r.out.startswith(f"{bad}: valid dsmp-"), r.out
        return Command(["validate", bad], [bad], on_success=valid)
    if name == "fit":
        model = work / "model.h5"
        return Command(["fit", bad, "-o", model, "--components", "2"], [bad], [model],
                       lambda r: assert_valid(model, capsys))
    if name == "reproduce":
        rollout = work / "rollout.h5"
        return Command(["reproduce", bad, "--robot", "none", "-o", rollout, "--duration", "0.5",
                        "--dt", "0.005"], [bad], [rollout],
                       lambda r: assert_valid(rollout, capsys))
    if name == "evaluate-model":
        report = work / "region.json"

        def region(r: Outcome) -> None:
            assert "region" in json.loads(report.read_text(encoding="utf-8"))
        return Command(["evaluate", "--model", bad, "--starts", "2", "--time-budget", "0.5",
                        "-o", report], [bad], [report], region)
    if name in ("evaluate", "evaluate-with-dataset", "evaluate-dataset"):
        metrics = work / "metrics.json"
        argv: list[str | Path] = ["evaluate", bad if name != "evaluate-dataset" else b.rollout]
        if name == "evaluate-with-dataset":
            argv += ["--dataset", b.dataset]
        if name == "evaluate-dataset":
            argv += ["--dataset", bad]
        return Command([*argv, "-o", metrics], [bad], [metrics],
                       lambda r: assert_valid(metrics, capsys))
    if name.startswith("plot"):
        figures = work / "figures"
        option = {"plot": [], "plot-dataset": ["--dataset"], "plot-model": ["--model"]}[name]

        def drawn(r: Outcome) -> None:
            assert figures.is_dir() and r.err.startswith("wrote "), r.err
            assert sorted(figures.glob(".*.tmp")) == [], sorted(figures.glob(".*.tmp"))
        return Command(["plot", *option, bad, "-o", figures], [bad], [figures], drawn)
    raise AssertionError(name)


LOADERS = {
    "dataset": ("inspect", "inspect-json", "validate", "fit", "evaluate-dataset",
                "plot-dataset"),
    "model": ("inspect", "inspect-json", "validate", "reproduce", "evaluate-model",
              "plot-model"),
    "rollout": ("inspect", "inspect-json", "validate", "evaluate", "evaluate-with-dataset",
                "plot"),
}
LOADER_CASES = [pytest.param(kind, name, id=f"{kind}-{name}")
                for kind, names in LOADERS.items() for name in names]
SLOW = {"plot-model": 4, "plot-dataset": 6, "plot": 8, "reproduce": 20, "evaluate-model": 20}


def examples(name: str, default: int) -> int:
    return SLOW.get(name, default)


def check_loader(kind: str, name: str, bad: Path, work: Path, b: Bases,
                 capsys: pytest.CaptureFixture[str], isolated: bool = False) -> None:
    before = bad.read_bytes()
    command = loader_command(name, bad, work, b, capsys)
    result = (run_isolated if isolated else run)(command.argv, capsys)
    if check_outcome(result, command.inputs, command.outputs) and command.on_success:
        command.on_success(result)
    assert bad.read_bytes() == before, f"dsmp {name} changed its input"


def base_of(b: Bases, kind: str) -> Path:
    return {"dataset": b.dataset, "model": b.model, "rollout": b.rollout}[kind]


# ---- byte-level corruption ------------------------------------------------------------------

offsets = st.one_of(st.integers(min_value=0, max_value=4095),  # the superblock and headers
                    st.integers(min_value=0, max_value=10**7))  # anywhere (taken mod the size)
corruptions = st.one_of(
    st.tuples(st.just("truncate"), offsets),
    st.tuples(st.just("overwrite"), offsets, st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("flip"), offsets, st.integers(min_value=0, max_value=7)),
    st.tuples(st.just("zero"), offsets, st.integers(min_value=1, max_value=2048)),
    st.tuples(st.just("append"), st.binary(min_size=1, max_size=256)),
)


def corrupt(data: bytes, op: tuple[Any, ...]) -> bytes:
    kind = op[0]
    if kind == "append":
        return data + op[1]
    at = op[1] % max(len(data), 1)
    if kind == "truncate":
        return data[:at]
    if kind == "overwrite":
        return data[:at] + op[2] + data[at + len(op[2]):]
    if kind == "flip":
        if not data:
            return data
        return data[:at] + bytes([data[at] ^ (1 << op[2])]) + data[at + 1:]
    return data[:at] + bytes(min(op[2], len(data) - at)) + data[at + op[2]:]  # zero


@pytest.mark.parametrize(("kind", "name"), LOADER_CASES)
def test_fuzz_hdf5_bytes(kind: str, name: str, bases: Bases, tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    """Truncated, overwritten, bit-flipped, zeroed, appended-to or random files (each command
    in a child process: see :func:`run_isolated`)."""
    original = base_of(bases, kind).read_bytes()

    @fuzz(examples(name, 30))
    @given(ops=st.lists(corruptions, min_size=1, max_size=3),
           whole=st.integers(min_value=0, max_value=4), noise=st.binary(max_size=4096))
    def fuzz_bytes(ops: list[tuple[Any, ...]], whole: int, noise: bytes) -> None:
        data = noise if whole == 0 else original  # one in five: a file of random bytes
        for op in ops:
            data = corrupt(data, op)
        with workdir(tmp_path) as work:
            bad = work / f"fuzzed-{kind}.h5"
            bad.write_bytes(data)
            check_loader(kind, name, bad, work, bases, capsys, isolated=True)

    fuzz_bytes()


# A corruption the fuzzing above found: zeroing 17 bytes -- the end of a string attribute
# ``"global"`` (``stability``, ``mode``) and the header of the message after it -- makes libhdf5
# spin forever inside ``f.attrs.get("format")``; a fixed test, so the hang does not depend on
# where the fuzzer's offsets land in a file whose layout may change.
GLOBAL_ATTRIBUTE = b"\x06\x00\x00\x00\x00\x00\x00\x00global\x00\x00"


@pytest.mark.parametrize("name", ["inspect", "validate", "reproduce"])
def test_zeroed_attribute_message_does_not_hang(name: str, bases: Bases, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray(bases.model.read_bytes())
    at = data.find(GLOBAL_ATTRIBUTE)
    if at < 0:
        pytest.skip("the model file no longer stores a 'global' attribute this way")
    data[at:at + 17] = bytes(17)
    bad = tmp_path / "fuzzed-model.h5"
    bad.write_bytes(bytes(data))
    check_loader("model", name, bad, tmp_path, bases, capsys, isolated=True)


# ---- structured corruption through h5py -----------------------------------------------------


@dataclass(frozen=True)
class Inventory:
    """What a file holds: every object and attribute a mutation can target."""

    groups: tuple[str, ...]
    datasets: tuple[str, ...]
    attrs: tuple[tuple[str, str], ...]  # (owner, name)
    json_attrs: tuple[tuple[str, str], ...]


def inventory(path: Path) -> Inventory:
    groups, datasets, attrs, json_attrs = [], [], [], []
    with h5py.File(path, "r") as f:
        names = ["/", *(f"/{n}" for n in _names(f))]
        for name in names:
            obj = f[name]
            if name != "/":
                (groups if isinstance(obj, h5py.Group) else datasets).append(name)
            for key, value in obj.attrs.items():
                attrs.append((name, key))
                text = value.decode() if isinstance(value, bytes) else value
                if isinstance(text, str) and text[:1] in "[{n" and _is_json(text):
                    json_attrs.append((name, key))
    return Inventory(tuple(groups), tuple(datasets), tuple(attrs), tuple(json_attrs))


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
    except ValueError:
        return False
    return True


NO_NUL = st.characters(exclude_characters="\x00")
attr_values = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1).map(np.int64),
    st.floats(),
    st.booleans(),
    st.text(alphabet=NO_NUL, max_size=30),
    st.sampled_from(["", "dsmp-dataset", "dsmp-model", "dsmp-rollout", "dsmp-", "[", "{", "[]",
                     "{}", "null", "1", "NaN", '"x"', "[1, 2]", "[1, 2, 3]", "none", "local",
                     "global", "rotvec", "cartesian", "axis-angle", "quadratic", "wsaqf",
                     "identity", "true", "-1", "1e400"]),
    st.binary(min_size=1, max_size=10).filter(lambda b: b"\x00" not in b).map(np.bytes_),
    st.lists(st.floats(), min_size=1, max_size=4).map(lambda v: np.asarray(v, dtype=float)),
    st.integers(min_value=-3, max_value=5).map(np.int8),
)
json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(min_value=-(10**20), max_value=10**20)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=6,
)
REPLACEMENTS = ("string", "numeric-bytes", "int", "bool", "complex", "transpose", "scalar",
                "extra-row", "missing-row", "extra-column", "empty", "reversed")
replacements = st.one_of(
    st.tuples(st.sampled_from(REPLACEMENTS)),
    st.tuples(st.just("full"), st.lists(st.integers(min_value=0, max_value=8), max_size=3),
              st.floats()),
)


def mutations(inv: Inventory) -> st.SearchStrategy[tuple[Any, ...]]:
    """One mutation: its kind first (attribute edits weighted up: they reach the most code),
    then its target and value."""
    objects = st.sampled_from(inv.groups + inv.datasets)
    datasets = st.sampled_from(inv.datasets)
    options = {
        "delete": st.tuples(st.just("delete"), objects),
        "delete-attr": st.tuples(st.just("delete-attr"), st.sampled_from(inv.attrs)),
        "set-attr": st.tuples(st.just("set-attr"), st.sampled_from(inv.attrs), attr_values),
        "replace": st.tuples(st.just("replace"), datasets, replacements),
        "non-finite": st.tuples(st.just("non-finite"), datasets, index,
                                st.sampled_from([math.nan, math.inf, -math.inf])),
        "scale": st.tuples(st.just("scale"), datasets,
                           st.sampled_from([0.0, -1.0, 1e300, 1e-300, 1e6])),
        "to-group": st.tuples(st.just("to-group"), datasets),
    }
    weights = {"set-attr": 3}
    if inv.groups:
        options["to-dataset"] = st.tuples(st.just("to-dataset"), st.sampled_from(inv.groups))
    if inv.json_attrs:
        options["json"] = st.tuples(st.just("json"), st.sampled_from(inv.json_attrs),
                                    st.lists(index, max_size=4),
                                    st.sampled_from(["replace", "delete"]), json_values)
        weights["json"] = 3
    kinds = [k for k in options for _ in range(weights.get(k, 1))]
    return st.sampled_from(kinds).flatmap(options.__getitem__)


def replacement(old: np.ndarray, spec: tuple[Any, ...]) -> Any:
    kind = spec[0]
    if kind == "full":
        return np.full(tuple(spec[1]), spec[2])
    if kind == "string":
        return "not numbers"
    if kind == "numeric-bytes":
        return np.asarray(old).astype("S12") if old.size else np.bytes_(b"1.5")
    if kind == "int":
        return np.nan_to_num(np.asarray(old, dtype=float)).astype(np.int64)
    if kind == "bool":
        return np.asarray(old) != 0
    if kind == "complex":
        return np.asarray(old, dtype=complex) + 1j
    if kind == "transpose":
        return np.asarray(old).T.copy()
    if kind == "scalar":
        return np.float64(0.5)
    if old.ndim == 0:
        return np.asarray([old, old])
    if kind == "extra-row":
        return np.concatenate([old, old[:1]])
    if kind == "missing-row":
        return old[:-1]
    if kind == "extra-column":
        return np.concatenate([old, old[..., :1]], axis=-1)
    if kind == "empty":
        return np.empty((0, *old.shape[1:]))
    return old[::-1].copy()  # reversed


def _json_edit(doc: Any, steps: list[int], action: str, value: Any) -> Any:
    """Replace (or delete) the node reached by ``steps`` (child index mod the size)."""
    if not steps or not isinstance(doc, dict | list) or not doc:
        return value if action == "replace" else None
    keys = sorted(doc) if isinstance(doc, dict) else list(range(len(doc)))
    key = keys[steps[0] % len(keys)]
    if len(steps) == 1 and action == "delete":
        del doc[key]
        return doc
    doc[key] = _json_edit(doc[key], steps[1:], action, value)
    return doc


def apply_mutation(f: h5py.File, op: tuple[Any, ...]) -> None:
    kind = op[0]
    target = op[1][0] if kind in ("delete-attr", "set-attr", "json") else op[1]
    if target not in f:  # removed by an earlier mutation
        return
    if kind == "delete":
        del f[target]
    elif kind == "delete-attr":
        f[target].attrs.pop(op[1][1], None)
    elif kind == "set-attr":
        f[target].attrs[op[1][1]] = op[2]
    elif kind == "json":
        owner, key = op[1]
        if key not in f[owner].attrs:
            return
        raw = f[owner].attrs[key]
        doc = json.loads(raw.decode() if isinstance(raw, bytes) else raw)
        f[owner].attrs[key] = json.dumps(_json_edit(doc, op[2], op[3], op[4]))
    elif kind == "to-dataset":
        del f[target]
        f.create_dataset(target, data=np.zeros(3))
    elif isinstance(f[target], h5py.Dataset):
        old = f[target][()]
        if kind == "replace":
            new = replacement(np.asarray(old), op[2])
            del f[target]
            f.create_dataset(target, data=new)
        elif kind == "to-group":
            del f[target]
            f.create_group(target)
        elif kind in ("non-finite", "scale") and np.asarray(old).size:
            arr = np.array(old)
            if arr.dtype.kind == "f":
                if kind == "scale":
                    with np.errstate(all="ignore"):
                        arr = arr * op[2]
                else:
                    arr.reshape(-1)[op[2] % arr.size] = op[3]
            elif arr.dtype.kind in "iu":
                limits = np.iinfo(arr.dtype)
                arr.reshape(-1)[op[2] % arr.size if kind == "non-finite" else 0] = limits.min
            f[target][...] = arr


@pytest.mark.parametrize(("kind", "name"), LOADER_CASES)
def test_fuzz_hdf5_structure(kind: str, name: str, bases: Bases, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    """Deleted objects and attributes, datasets of another shape or dtype, NaN and infinities,
    attributes of the wrong type, edited JSON attributes (1-3 mutations of a valid file)."""
    base = base_of(bases, kind)
    inv = inventory(base)

    @fuzz(examples(name, 40))
    @given(ops=st.lists(mutations(inv), min_size=1, max_size=3))
    def fuzz_structure(ops: list[tuple[Any, ...]]) -> None:
        with workdir(tmp_path) as work:
            bad = work / f"fuzzed-{kind}.h5"
            shutil.copyfile(base, bad)
            with h5py.File(bad, "a") as f:
                for op in ops:
                    try:
                        apply_mutation(f, op)
                    except (TypeError, ValueError) as exc:  # h5py cannot store this one
                        note(f"mutation {op!r} not applied: {exc}")
            check_loader(kind, name, bad, work, bases, capsys)

    fuzz_structure()


# --------------------------------------------------------------------------------------------
# 3. scenario TOML files into dsmp reproduce --scenario (and dsmp validate)
# --------------------------------------------------------------------------------------------


def check_scenario(data: bytes, command: str, b: Bases, tmp_path: Path,
                   capsys: pytest.CaptureFixture[str]) -> None:
    safe_note(f"scenario bytes ({len(data)}): {data[:1500]!r}")
    with workdir(tmp_path) as work:
        scenario = work / "fuzzed-scenario.toml"
        scenario.write_bytes(data)
        if command == "validate":
            result = run(["validate", scenario], capsys)
            if check_outcome(result, [scenario], []):
                assert result.out == f"{scenario}: valid scenario\n", result.out
        else:
            rollout = work / "rollout.h5"
            result = run(["reproduce", b.model, "--robot", "none", "--scenario", scenario,
                          "-o", rollout, "--duration", "0.5", "--dt", "0.005"], capsys)
            if check_outcome(result, [scenario], [rollout]):
                assert_valid(rollout, capsys)
        assert scenario.read_bytes() == data, "the scenario file was changed"


SCENARIO_COMMANDS = ["reproduce", "validate"]


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@fuzz(40)
@given(data=st.one_of(st.text(max_size=400).map(lambda s: s.encode("utf-8")),
                      st.binary(max_size=400),
                      st.text(alphabet='[]{}=".,#\n ' + "eventyp_0123456789abcdxz-+:", max_size=200)
                      .map(lambda s: s.encode("utf-8"))))
def test_fuzz_scenario_random(command: str, data: bytes, bases: Bases, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    """Random text, random bytes, and random text of TOML punctuation and key letters."""
    check_scenario(data, command, bases, tmp_path, capsys)


SAMPLE_TEXTS = [BASE_SCENARIO, *(p.read_text(encoding="utf-8") for p in SAMPLE_SCENARIOS)]
text_edits = st.one_of(
    st.tuples(st.just("delete"), index, st.integers(min_value=1, max_value=40)),
    st.tuples(st.just("insert"), index, st.text(max_size=12)
              | st.sampled_from(["[[event]]\n", "\n[[event]]\ntype = \"hold\"\n", "-", "1e400",
                                 "nan", "inf", "\"", "[", "]", "=", "\n", "0x10", "1979-05-27",
                                 "true", "{}", "[[]]", "\x00", "\ufeff", "\r"])),
    st.tuples(st.just("duplicate-line"), index),
    st.tuples(st.just("delete-line"), index),
)


def edit_text(text: str, op: tuple[Any, ...]) -> str:
    kind = op[0]
    if kind in ("duplicate-line", "delete-line"):
        lines = text.splitlines(keepends=True)
        if not lines:
            return text
        i = op[1] % len(lines)
        return "".join(lines[: i + 1] + lines[i:] if kind == "duplicate-line"
                       else lines[:i] + lines[i + 1:])
    at = op[1] % (len(text) + 1)
    if kind == "delete":
        return text[:at] + text[at + op[2]:]
    return text[:at] + op[2] + text[at:]


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@fuzz(40)
@given(which=st.integers(min_value=0, max_value=len(SAMPLE_TEXTS) - 1),
       edits=st.lists(text_edits, min_size=1, max_size=4))
def test_fuzz_scenario_edited_samples(command: str, which: int, edits: list[tuple[Any, ...]],
                                      bases: Bases, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The sample scenarios (and this file's base scenario) with characters and lines
    deleted, inserted or repeated."""
    text = SAMPLE_TEXTS[which]
    for op in edits:
        text = edit_text(text, op)
    check_scenario(text.encode("utf-8"), command, bases, tmp_path, capsys)


# ---- well-formed TOML documents with random field values ------------------------------------


class Raw(str):
    """A TOML literal written as is (dates and times, which JSON-like values cannot hold)."""


def toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else toml_string(key)


def toml_value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_document(doc: dict[str, Any]) -> str:
    """``doc`` as TOML: top-level values, then ``event`` as [[event]] tables when it is a
    list of tables (else inline)."""
    events = doc.get("event")
    tables = isinstance(events, list) and all(isinstance(e, dict) for e in events)
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items()
             if not (k == "event" and tables)]
    if tables:
        for e in events:  # type: ignore[union-attr]
            lines += ["", "[[event]]", *(f"{toml_key(k)} = {toml_value(v)}" for k, v in e.items())]
    return "\n".join(lines) + "\n"


EVENT_FIELDS = {
    "push": ("time", "displacement", "rotation"),
    "joint_push": ("time", "joint", "delta"),
    "target_shift": ("time", "displacement", "rotation"),
    "target_motion": ("time", "duration", "velocity", "angular_velocity"),
    "hold": ("time", "duration"),
    "sensor_noise": ("time", "duration", "position_std", "angle_std"),
}
small = st.floats(min_value=-0.05, max_value=0.05)
numbers = st.one_of(
    st.floats(), st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e308, -1e308, 5e-324]),
    st.integers(min_value=-(10**30), max_value=10**30), st.integers(min_value=-3, max_value=8),
)
toml_leaves = st.one_of(
    numbers, st.booleans(), st.text(max_size=10),
    st.sampled_from([Raw("1979-05-27T07:32:00Z"), Raw("1979-05-27"), Raw("07:32:00"),
                     Raw("1979-05-27T00:32:00.999999"), "0.5", "x", "", "push", "hold"]),
)
toml_values = st.recursive(
    toml_leaves,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=2),
    max_leaves=5,
)
GOOD = {  # plausible values, so that the odd ones meet valid neighbours
    "time": st.floats(min_value=0.0, max_value=0.6) | st.integers(min_value=0, max_value=1),
    "duration": st.floats(min_value=0.001, max_value=0.6),
    "displacement": st.lists(small, min_size=3, max_size=3),
    "rotation": st.lists(small, min_size=3, max_size=3),
    "velocity": st.lists(small, min_size=3, max_size=3),
    "angular_velocity": st.lists(small, min_size=3, max_size=3),
    "position_std": st.floats(min_value=0.0, max_value=0.01),
    "angle_std": st.floats(min_value=0.0, max_value=0.1),
    "joint": st.integers(min_value=0, max_value=8)
    | st.sampled_from(["x", "wz", "joint1", "shoulder", " x"]),
    "delta": st.floats(min_value=-0.3, max_value=0.3),
}
EDGE_NUMBERS = (math.nan, math.inf, -math.inf, -0.0, -1e-300, -1.0, 1e-300, 5e-324, 0.5, 1e9,
                1e300, 1.7976931348623157e308, -(2**63), 2**63, 10**30, 0)
edge_numbers = st.sampled_from(EDGE_NUMBERS)
EDGE = {  # limits: negative, huge, NaN and infinite numbers, vectors of the wrong length
    "vector": st.one_of(st.lists(edge_numbers | small, min_size=3, max_size=3),
                        st.lists(small, max_size=5), st.lists(st.lists(small), min_size=3,
                                                              max_size=3)),
    "number": edge_numbers | st.sampled_from(["0.1", "1e400", "nan", True]),
    "joint": st.sampled_from([-1, 6, 7, 2**31, 2**63, 10**30, "", " ", "X", True, 1.0, [0]]),
}


def edge_of(key: str) -> st.SearchStrategy[Any]:
    if key == "joint":
        return EDGE["joint"]
    return EDGE["vector" if key in ("displacement", "rotation", "velocity",
                                    "angular_velocity") else "number"]


def field_value(draw: st.DrawFn, key: str, plausible: bool) -> Any:
    """Mostly (or, if ``plausible``, only) plausible, else an edge case or any TOML value."""
    dice = 9 if plausible else draw(st.integers(min_value=0, max_value=9))
    return draw(edge_of(key) if dice == 0 else toml_values if dice == 1 else GOOD[key])


@st.composite
def scenario_events(draw: st.DrawFn, plausible: bool = False) -> dict[str, Any]:
    """One event table; ``plausible``: a known type and every field of the right kind (the
    values may still be out of range, e.g. a joint the robot does not have)."""
    odd_kind = st.text(max_size=12) | toml_values | st.sampled_from(["Push", "push ", "wait"])
    odd = not plausible and not draw(st.integers(min_value=0, max_value=9))
    kind = draw(odd_kind if odd else st.sampled_from(sorted(EVENT_FIELDS)))
    known = EVENT_FIELDS.get(kind, ("time", "duration")) if isinstance(kind, str) else ("time",)
    event: dict[str, Any] = {}
    if plausible or draw(st.integers(min_value=0, max_value=19)):  # mostly with a type
        event["type"] = kind
    for key in known:
        if plausible or draw(st.integers(min_value=0, max_value=11)):  # else missing
            event[key] = field_value(draw, key, plausible)
    if not plausible and not draw(st.integers(min_value=0, max_value=11)):  # unknown field
        event[draw(st.sampled_from(["times", "Time", "displacment", "extra", "axis"])
                   | st.text(min_size=1, max_size=6))] = draw(toml_values)
    return event


@st.composite
def scenario_documents(draw: st.DrawFn) -> dict[str, Any]:
    doc: dict[str, Any] = {}
    odd = not draw(st.integers(min_value=0, max_value=9))  # one in ten: a wrong top level
    if draw(st.booleans()):
        doc["name"] = draw(toml_values if odd else st.text(max_size=20))
    if draw(st.booleans()):
        doc["description"] = draw(toml_values if odd else st.text(max_size=20))
    if odd and draw(st.booleans()):
        doc[draw(st.sampled_from(["events", "Event", "perturbation", "nme"]))] = draw(toml_values)
    if odd and draw(st.booleans()):
        doc["event"] = draw(toml_values)  # not (always) an array of tables
    else:
        doc["event"] = draw(st.lists(scenario_events(), max_size=4))
    return doc


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@fuzz(40)
@given(events=st.lists(scenario_events(plausible=True), min_size=1, max_size=3))
def test_fuzz_scenario_plausible_events(command: str, events: list[dict[str, Any]],
                                        bases: Bases, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """One to three events of known types with every field present and of the right kind:
    the simulator's side (joints the ideal end effector lacks, events at the end)."""
    doc = {"name": "plausible", "event": events}
    check_scenario(toml_document(doc).encode("utf-8"), command, bases, tmp_path, capsys)


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@fuzz(60)
@given(doc=scenario_documents())
def test_fuzz_scenario_documents(command: str, doc: dict[str, Any], bases: Bases,
                                 tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Valid TOML of the scenario's shape with random values: negative, huge, NaN and
    infinite times, unknown event types, wrong types, missing and unknown fields."""
    check_scenario(toml_document(doc).encode("utf-8"), command, bases, tmp_path, capsys)
