"""Demonstration CSV reader and validator (format: ``schemas/demo-csv.schema.json``).

One header row, then one row per sample.  Columns (any order):

* ``t`` — time, strictly increasing within a demonstration;
* ``x,y,z`` or ``x,y`` (planar task) — end-effector position in the world frame;
* ``qw,qx,qy,qz`` (unit quaternion, scalar first) or ``sx,sy,sz,phi`` (unit axis and angle) —
  end-effector orientation in the world frame; not both;
* ``demo`` — optional demonstration id when several demonstrations share a file (rows of one
  demonstration contiguous);
* ``target_x,target_y[,target_z]`` and optionally ``target_qw,target_qx,target_qy,target_qz``
  — the target's (object's) pose in the world frame.  Without them the final sample of each
  demonstration is the target.

Every cell but the demo id is a plain decimal number (optional sign, digits with an optional
'.', optional exponent; :data:`DECIMAL`), finite, possibly padded with white space and double
quotes.  Lengths are converted to metres, angles to radians and times to seconds by the
caller's units.  Large files are read in vectorised blocks of lines (numpy), and the block with
the first defect line by line, so every error names the exact line and column.
"""

from __future__ import annotations

import hashlib
import io
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.files import (
    STDIN_NAME,
    read_input_bytes,
    read_stdin_bytes,
    size_text,
)
from dsmp.rotations import Array, axis_angle_to_quat
from dsmp.validation import DECIMAL, NON_FINITE

TIME = "t"
DEMO = "demo"
POSITION_3D = ("x", "y", "z")
POSITION_2D = ("x", "y")
QUATERNION = ("qw", "qx", "qy", "qz")
AXIS_ANGLE = ("sx", "sy", "sz", "phi")
TARGET_POSITION_3D = ("target_x", "target_y", "target_z")
TARGET_POSITION_2D = ("target_x", "target_y")
TARGET_QUATERNION = ("target_qw", "target_qx", "target_qy", "target_qz")
KNOWN_COLUMNS = (
    TIME, DEMO, *POSITION_3D, *QUATERNION, *AXIS_ANGLE, *TARGET_POSITION_3D, *TARGET_QUATERNION
)

LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
TIME_UNITS = {"s": 1.0, "ms": 0.001}

SCHEMA_HINT = "see schemas/demo-csv.schema.json"
MIN_SAMPLES = 5
# the largest CSV read, from a file or standard input alike (about 15 million samples; the
# parse needs a few times the file's size in memory, so a larger file is split by the user)
MAX_CSV_BYTES = 2**30
TOO_LARGE = (f"is larger than {size_text(MAX_CSV_BYTES)}, the most dsmp reads of one CSV; "
             "split its demonstrations into several files (dsmp ingest reads several)")

ARRAYS = "arrays"  # the source of demonstrations given as arrays (dsmp.MotionLearner)


@dataclass
class RawDemonstration:
    """One demonstration as recorded, in SI units and the world frame."""

    source: str
    demo_id: str
    rows: tuple[int, int]  # first and last line number in the file (header = line 1)
    t: Array
    position: Array | None  # (N, 2|3) metres
    quaternion: Array | None  # (N, 4) unit, scalar first
    target_position: Array | None
    target_quaternion: Array | None
    orientation_columns: str | None  # "quaternion" | "axis-angle" | None
    columns: tuple[str, ...] = field(default=())
    phi: Array | None = None  # (N,) the 'phi' column in rad, for the plausibility checks
    line_numbers: Array | None = None  # (N,) the line of each sample in the file


@dataclass
class CsvFile:
    """A parsed demonstration file and its fingerprint."""

    path: str
    sha256: str
    columns: tuple[str, ...]
    demonstrations: list[RawDemonstration]


def _layout(header: list[str], path: str) -> dict[str, tuple[str, ...] | None]:
    """Check the header and say which column groups it holds."""
    seen: set[str] = set()
    for name in header:
        if name == "":
            raise DsmpError(f"empty column name in the header; {SCHEMA_HINT}", path)
        if name in seen:
            raise DsmpError(f"column '{name}' appears twice in the header", path)
        seen.add(name)
        if name not in KNOWN_COLUMNS:
            raise DsmpError(
                f"unknown column '{name}'; known columns are {', '.join(KNOWN_COLUMNS)}", path
            )
    cols = set(header)

    def group(*options: tuple[str, ...], label: str) -> tuple[str, ...] | None:
        for option in options:  # longest first
            if set(option) <= cols:
                return option
        present = sorted(cols & set(options[0]), key=options[0].index)
        if present:
            want = " or ".join(",".join(o) for o in options)
            raise DsmpError(
                f"incomplete {label} columns: found {','.join(present)}, need {want}", path
            )
        return None

    if TIME not in cols:
        raise DsmpError(f"missing column 't' (time in seconds); {SCHEMA_HINT}", path)
    position = group(POSITION_3D, POSITION_2D, label="position")
    if position is None and "z" in cols:
        raise DsmpError("incomplete position columns: found z, need x,y,z or x,y", path)
    has_quat = bool(cols & set(QUATERNION))
    has_axis = bool(cols & set(AXIS_ANGLE))
    if has_quat and has_axis:
        raise DsmpError(
            "both orientation formats in one file (qw,qx,qy,qz and sx,sy,sz,phi); keep one", path
        )
    orientation = group(QUATERNION, label="quaternion") if has_quat else None
    if has_axis:
        orientation = group(AXIS_ANGLE, label="axis-angle")
    target_position = group(TARGET_POSITION_3D, TARGET_POSITION_2D, label="target position")
    if target_position is None and "target_z" in cols:
        raise DsmpError(
            "incomplete target position columns: found target_z, need target_x,target_y,target_z",
            path,
        )
    target_quaternion = group(TARGET_QUATERNION, label="target orientation")
    if position is None and orientation is None:
        raise DsmpError(
            f"no pose columns: need position (x,y,z or x,y) and/or orientation "
            f"(qw,qx,qy,qz or sx,sy,sz,phi); {SCHEMA_HINT}",
            path,
        )
    if position == POSITION_2D and orientation is not None:
        raise DsmpError("a planar task (x,y) has no orientation columns; add z or drop them", path)
    if target_position is not None and position is not None and len(target_position) != len(
        position
    ):
        raise DsmpError(
            f"target position has {len(target_position)} columns but position has "
            f"{len(position)}",
            path,
        )
    if target_position is not None and position is None:
        raise DsmpError("target position columns without position columns", path)
    if target_quaternion is not None and orientation is None and position is None:
        raise DsmpError("target orientation columns without pose columns", path)
    if target_quaternion is not None and position == POSITION_2D:
        raise DsmpError("a planar task (x,y) has no target orientation columns", path)
    return {
        "position": position,
        "orientation": orientation,
        "target_position": target_position,
        "target_quaternion": target_quaternion,
    }


def _decode(raw: bytes, path: str) -> str:
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DsmpError(
            f"not UTF-8 text (byte {exc.start}); save the CSV as UTF-8", path
        ) from None


_BINARY_SIGNATURES = {b"PK\x03\x04": "a zip archive (an .xlsx or .ods spreadsheet?)",
                      b"\xd0\xcf\x11\xe0": "an old Excel (.xls) workbook",
                      b"\x89HDF": "an HDF5 file", b"%PDF": "a PDF document"}


def _check_text_table(raw: bytes, header: str, path: str) -> None:
    """Refuse binary files and tables with another separator, saying what they look like."""
    for signature, what in _BINARY_SIGNATURES.items():
        if raw.startswith(signature):
            raise DsmpError(f"is {what}, not CSV text; export the data as a .csv file", path)
    if any(not (ch.isprintable() or ch == "\t") for ch in header):
        raise DsmpError("the header holds control characters: a binary file, not CSV text; "
                        "export the data as a .csv file", path)
    if "," not in header:
        for separator, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
            if separator in header:
                raise DsmpError(f"the columns are separated by {name}; dsmp reads comma-"
                                "separated files with '.' decimals (save or export as such)",
                                path)


def header_columns(line: str) -> list[str]:
    """Column names of a header line, as the reader matches them (trimmed, unquoted, lower)."""
    return [c.strip().strip('"').lower() for c in line.split(",")]


def read_header(path: str | Path) -> list[str]:
    """The header row of a demonstration CSV (empty if the file has no non-blank line)."""
    path = str(path)
    found = _find_header(_text_bytes(_read_csv_bytes(path), path))
    return [] if found is None else header_columns(found[1])


def _read_csv_bytes(path: str) -> bytes:
    """The bytes of a CSV file, or of standard input for ``-`` (at most :data:`MAX_CSV_BYTES`
    either way, read in bounded chunks)."""
    if path == "-":
        return read_stdin_bytes("a CSV file", MAX_CSV_BYTES, TOO_LARGE)
    return read_input_bytes(path, "a CSV file", MAX_CSV_BYTES, TOO_LARGE)


def read_demo_csv(
    path: str | Path,
    length_unit: str = "m",
    angle_unit: str = "rad",
    time_unit: str = "s",
) -> CsvFile:
    """Parse and validate one demonstration CSV; raise :class:`DsmpError` on any defect.

    Every defect is reported as it is met in file order (the first bad line, and in it the
    first bad column).  Large files are parsed in vectorised blocks of lines; a block with
    anything unusual is re-read line by line, which finds and words the first defect.
    """
    path = str(path)
    for unit, table, option in (
        (length_unit, LENGTH_UNITS, "--length-unit"),
        (angle_unit, ANGLE_UNITS, "--angle-unit"),
        (time_unit, TIME_UNITS, "--time-unit"),
    ):
        if unit not in table:
            raise DsmpError(f"unknown unit '{unit}' for {option}; use one of {', '.join(table)}")
    raw = _read_csv_bytes(path)  # read once
    if path == "-":  # the explicit stream: a CSV piped in
        path = STDIN_NAME
    sha256 = hashlib.sha256(raw).hexdigest()
    data = _text_bytes(raw, path)
    found = _find_header(data)
    if found is None:
        raise DsmpError(f"empty file; expected a header row and samples; {SCHEMA_HINT}", path)
    header_line, header_text, body_start = found
    _check_text_table(raw, header_text, path)
    del raw
    header = header_columns(header_text)
    layout = _layout(header, path)
    table = _parse_body(data, body_start, header_line, header, path)
    del data
    if table.values.shape[0] == 0:
        raise DsmpError("header only, no samples; add one row per sample below it", path)
    columns = _poses(table, layout, length_unit, angle_unit, time_unit, path)
    demos = _demonstrations(table, columns, tuple(header), path)
    return CsvFile(path=path, sha256=sha256, columns=tuple(header), demonstrations=demos)


def _poses(table: _Table, layout: dict[str, tuple[str, ...] | None], length_unit: str,
           angle_unit: str, time_unit: str, path: str) -> dict[str, Any]:
    """The table's columns in SI units: ``t``, ``position``, ``quaternion`` (from the
    quaternion or the axis-angle columns, ``phi`` kept), the target's, and which
    orientation columns the file has."""
    values, line_numbers = table.values, table.line_numbers
    index = {name: j for j, name in enumerate(table.numeric)}

    def cols(names: tuple[str, ...] | None) -> Array | None:
        if names is None:
            return None
        return values[:, [index[n] for n in names]]  # a copy (fancy indexing)

    out: dict[str, Any] = {"t": values[:, index[TIME]] * TIME_UNITS[time_unit],
                           "position": cols(layout["position"]),
                           "target_position": cols(layout["target_position"]),
                           "orientation_kind": None, "quaternion": None, "phi": None,
                           "target_quaternion": None}
    for key in ("position", "target_position"):
        if out[key] is not None:
            out[key] *= LENGTH_UNITS[length_unit]
    if layout["orientation"] == QUATERNION:
        out["orientation_kind"] = "quaternion"
        out["quaternion"] = _unit_quaternions(cols(QUATERNION), line_numbers, "qw,qx,qy,qz",
                                              path)
    elif layout["orientation"] == AXIS_ANGLE:
        out["orientation_kind"] = "axis-angle"
        aa = cols(AXIS_ANGLE)
        assert aa is not None
        axes = _unit_rows(aa[:, :3], line_numbers, path,
                          zero=("zero-norm rotation axis (sx,sy,sz); give any unit axis when "
                                "phi = 0"),
                          far=("rotation axis (sx,sy,sz) has norm {norm}, expected 1; give "
                               "a unit axis (the angle is the 'phi' column)"))
        out["phi"] = aa[:, 3] * ANGLE_UNITS[angle_unit]
        out["quaternion"] = axis_angle_to_quat(axes, out["phi"])
    if layout["target_quaternion"] is not None:
        out["target_quaternion"] = _unit_quaternions(
            cols(TARGET_QUATERNION), line_numbers, "target_qw,...,target_qz", path
        )
    return out


def _demonstrations(table: _Table, columns: dict[str, Any], header: tuple[str, ...],
                    path: str) -> list[RawDemonstration]:
    """The table split into demonstrations (contiguous runs of one id), each with strictly
    increasing times and at least :data:`MIN_SAMPLES` samples."""
    line_numbers, t = table.line_numbers, columns["t"]
    seen: set[str] = set()
    for start, demo_id in table.runs:
        if demo_id in seen:
            raise DsmpError(
                f"line {line_numbers[start]}: rows of demo '{demo_id}' are not contiguous; "
                "sort the file by demo",
                path,
            )
        seen.add(demo_id)
    bounds = [start for start, _ in table.runs] + [len(t)]
    demos = []
    for (start, demo_id), stop in zip(table.runs, bounds[1:], strict=True):
        ix = slice(start, stop)
        tt = t[ix]
        steps = np.diff(tt)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            ln = line_numbers[start + bad[0] + 1]
            raise DsmpError(
                f"line {ln}, column 't': time {tt[bad[0] + 1]:g} does not increase "
                f"(previous {tt[bad[0]]:g}); times must be strictly increasing",
                path,
            )
        if stop - start < MIN_SAMPLES:
            raise DsmpError(
                f"demo '{demo_id}' has {stop - start} samples; at least {MIN_SAMPLES} are needed",
                path,
            )

        def take(key: str, ix: slice = ix) -> Array | None:
            return None if columns[key] is None else columns[key][ix]

        demos.append(
            RawDemonstration(
                source=path,
                demo_id=demo_id,
                rows=(int(line_numbers[start]), int(line_numbers[stop - 1])),
                t=tt,
                position=take("position"),
                quaternion=take("quaternion"),
                target_position=take("target_position"),
                target_quaternion=take("target_quaternion"),
                orientation_columns=columns["orientation_kind"],
                columns=header,
                phi=take("phi"),
                line_numbers=line_numbers[ix],
            )
        )
    return demos


# ---- reading the body ------------------------------------------------------------------------
# A number is a plain decimal: optional sign, digits with an optional '.', optional exponent
# (no '_' separators, hex, 'inf'/'nan' words, non-ASCII digits or inner spaces).  A cell may be
# padded with white space and wrapped in double quotes.
_NON_FINITE = NON_FINITE
# line breaks of str.splitlines other than "\n" and "\r\n" (in UTF-8; a lone "\r" is one too)
_ODD_ASCII_BREAKS = (b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e")
_ODD_UTF8_BREAKS = (b"\xc2\x85", b"\xe2\x80\xa8", b"\xe2\x80\xa9")
_BOM = b"\xef\xbb\xbf"
BLOCK_LINES = 1 << 15  # lines parsed at once, and at most BLOCK_BYTES (bound the temporaries)
BLOCK_BYTES = 1 << 24
# a sample line holds at most 17 numbers and a demo id: a longer line below the header is no
# sample (padding, binary data) and is refused before it is decoded or split
MAX_LINE_BYTES = 1 << 20
_SCAN_BYTES = 1 << 24  # line breaks are found this many bytes at a time
_MAX_FAST_ID = 64  # longer demo ids are read line by line


def _byte_set(chars: bytes) -> np.ndarray:
    table = np.zeros(256, dtype=bool)
    table[np.frombuffer(chars, dtype=np.uint8)] = True
    return table


_NUMERIC_BYTES = _byte_set(b"0123456789+-.eE \t\r\n,")  # what the vectorised path reads
_ID_BYTES = _byte_set(bytes(c for c in range(0x21, 0x7F) if c not in b'",'))


def _text_bytes(raw: bytes, path: str) -> bytes:
    """The file's UTF-8 text (checked, BOM dropped) with every line ending made ``\\n`` or
    ``\\r\\n``, so that lines split at ``\\n`` are numbered as ``str.splitlines`` numbers them."""
    data = raw[len(_BOM):] if raw.startswith(_BOM) else raw
    text = None if data.isascii() else _decode(raw, path)
    odd = any(b in data for b in _ODD_ASCII_BREAKS)
    odd = odd or (text is not None and any(b in data for b in _ODD_UTF8_BREAKS))
    odd = odd or (b"\r" in data and data.count(b"\r") != data.count(b"\r\n"))
    if odd:
        if text is None:
            text = data.decode("ascii")
        data = "\n".join(text.splitlines()).encode("utf-8")
    return data


def _line_breaks(buf: np.ndarray) -> np.ndarray:
    """Offsets of the ``\n`` bytes of ``buf``, found in slices (bounded temporaries)."""
    parts = [np.flatnonzero(buf[i:i + _SCAN_BYTES] == 0x0A) + i
             for i in range(0, len(buf), _SCAN_BYTES)]
    return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)


def _long_line(line_no: int, length: int, path: str) -> DsmpError:
    return DsmpError(f"line {line_no}: {size_text(length)} long, more than any sample line "
                     f"(at most {size_text(MAX_LINE_BYTES)}): binary data or padding, not "
                     "samples; export the demonstrations as CSV again", path)


def _line(data: bytes, start: int, end: int) -> str:
    """Line ``data[start:end]`` as text, without its carriage return."""
    if end > start and data[end - 1] == 0x0D:
        end -= 1
    return data[start:end].decode("utf-8")


def _find_header(data: bytes) -> tuple[int, str, int] | None:
    """The first non-blank line: its number, its text and where the next line starts."""
    pos, number = 0, 0
    while pos < len(data) or number == 0:
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        number += 1
        text = _line(data, pos, end)
        if text.strip():
            return number, text, end + 1
        pos = end + 1
    return None


@dataclass
class _Table:
    """The body as numbers: one row per sample (blank lines dropped)."""

    numeric: tuple[str, ...]  # column names of ``values`` (all but 'demo')
    values: Array  # (N, len(numeric))
    line_numbers: np.ndarray  # (N,) line of each sample in the file
    runs: list[tuple[int, str]]  # (first row, demo id) of each run of one id


def _parse_body(data: bytes, start: int, header_line: int, header: list[str],
                path: str) -> _Table:
    """Every sample line below the header, in blocks of :data:`BLOCK_LINES` lines."""
    demo_col = header.index(DEMO) if DEMO in header else None
    numeric = tuple(name for name in header if name != DEMO)
    buf = np.frombuffer(data, dtype=np.uint8)[start:]
    breaks = _line_breaks(buf)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(buf)]])
    if buf.size:  # drop the carriage return of "\r\n"
        ends -= (ends > starts) & (buf[np.maximum(ends - 1, 0)] == 0x0D)
    del breaks
    too_long = np.flatnonzero(ends - starts > MAX_LINE_BYTES)
    first_long = int(too_long[0]) if too_long.size else len(starts)
    values = np.empty((first_long, len(numeric)))
    line_numbers = np.empty(first_long, dtype=np.int64)
    runs: list[tuple[int, str]] = []
    count = 0
    a = 0
    while a < len(starts):
        if a == first_long:  # every line before it is read (their defects come first)
            raise _long_line(header_line + 1 + a, int(ends[a] - starts[a]), path)
        by_size = int(np.searchsorted(starts, starts[a] + BLOCK_BYTES, side="left"))
        b = min(a + BLOCK_LINES, max(by_size, a + 1), first_long)
        block = _fast_block(buf, starts[a:b], ends[a:b], len(header), demo_col)
        if block is None:
            block = _slow_block(data, start, starts[a:b], ends[a:b], header_line + 1 + a,
                                header, path)
        rows, numbers, ids = block
        n = len(rows)
        values[count:count + n] = rows
        line_numbers[count:count + n] = header_line + 1 + a + numbers
        for first, demo_id in ids:
            if not runs or runs[-1][1] != demo_id:
                runs.append((count + first, demo_id))
        count += n
        a = b
    return _Table(numeric, values[:count], line_numbers[:count], runs)


_Block = tuple[Array, np.ndarray, list[tuple[int, str]]]  # rows, line offsets, id runs


def _fast_block(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, ncol: int,
                demo_col: int | None) -> _Block | None:
    """Lines ``buf[starts[i]:ends[i]]`` parsed with numpy, or None when anything is unusual
    (then :func:`_slow_block` reads them).  Accepted: ASCII lines of ``ncol`` fields, numbers
    that ``DECIMAL`` matches (padded with spaces or tabs, unquoted), finite, and demo ids
    of printable characters without spaces or quotes; empty lines are skipped."""
    base = int(starts[0])
    seg = buf[base:int(ends[-1])]
    rel_starts, rel_ends = starts - base, ends - base
    full = rel_ends > rel_starts
    if not full.any():
        return np.empty((0, ncol - (demo_col is not None))), np.empty(0, np.int64), []
    commas = np.flatnonzero(seg == 0x2C)
    per_line = np.searchsorted(commas, rel_ends) - np.searchsorted(commas, rel_starts)
    if np.any(per_line[full] != ncol - 1) or np.any(per_line[~full]):
        return None
    rows = np.flatnonzero(full)
    row_starts, row_ends = rel_starts[rows], rel_ends[rows]
    fields = commas.reshape(len(rows), ncol - 1)
    odd = ~_NUMERIC_BYTES[seg]  # bytes a number cannot hold
    ids: list[tuple[int, str]] = [(0, "1")]
    if demo_col is not None:
        id_start = row_starts if demo_col == 0 else fields[:, demo_col - 1] + 1
        id_end = row_ends if demo_col == ncol - 1 else fields[:, demo_col]
        width = id_end - id_start
        if width.min() < 1 or width.max() > _MAX_FAST_ID:
            return None
        inside = np.arange(width.max()) < width[:, None]
        cells = np.where(inside, seg[np.minimum(id_start[:, None] + np.arange(width.max()),
                                                len(seg) - 1)], 0)
        if not np.all(_ID_BYTES[cells] | ~inside):
            return None
        if np.count_nonzero(odd) != np.count_nonzero(~_NUMERIC_BYTES[cells] & inside):
            return None  # an odd byte outside the demo ids
        change = np.flatnonzero((width[1:] != width[:-1]) | np.any(cells[1:] != cells[:-1],
                                                                    axis=1)) + 1
        firsts = np.concatenate([[0], change])
        ids = [(int(i), cells[i, :width[i]].tobytes().decode("ascii")) for i in firsts]
    elif odd.any():
        return None
    usecols = [c for c in range(ncol) if c != demo_col]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            parsed = np.loadtxt(io.BytesIO(seg.tobytes()), delimiter=",", comments=None,
                                usecols=usecols, ndmin=2, dtype=float, encoding="ascii")
    except ValueError:
        return None
    if parsed.shape != (len(rows), len(usecols)) or not np.all(np.isfinite(parsed)):
        return None
    return parsed, rows, ids


def _slow_block(data: bytes, offset: int, starts: np.ndarray, ends: np.ndarray,
                first_line: int, header: list[str], path: str) -> _Block:
    """Lines read one by one with :func:`_parse_row` (it raises at the first defect)."""
    demo_col = header.index(DEMO) if DEMO in header else None
    rows: list[list[float]] = []
    numbers: list[int] = []
    ids: list[tuple[int, str]] = []
    for k, (a, b) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        line = data[offset + a:offset + b].decode("utf-8")
        if line.strip() == "":
            continue
        row, demo_id = _parse_row(line, first_line + k, header, demo_col, path)
        if not ids or ids[-1][1] != demo_id:
            ids.append((len(rows), demo_id))
        rows.append(row)
        numbers.append(k)
    width = len(header) - (demo_col is not None)
    return np.array(rows, dtype=float).reshape(-1, width), np.array(numbers, np.int64), ids


def _parse_row(line: str, line_no: int, header: list[str], demo_col: int | None,
               path: str) -> tuple[list[float], str]:
    """One sample line: its numbers (all columns but 'demo') and its demo id ("1" without
    a 'demo' column).  A number must match :data:`DECIMAL` once stripped of white space and
    double quotes, and be finite."""
    cells = line.split(",")
    if len(cells) != len(header):
        raise DsmpError(
            f"line {line_no}: {len(cells)} fields, the header has {len(header)}; give one value "
            "per column, with '.' as the decimal point", path
        )
    row: list[float] = []
    demo_id = "1"
    for c, cell in enumerate(cells):
        cell = cell.strip().strip('"')
        if c == demo_col:
            if cell == "":
                raise DsmpError(f"line {line_no}, column 'demo': empty demonstration id", path)
            demo_id = cell
            continue
        if cell == "":
            raise DsmpError(f"line {line_no}, column '{header[c]}': empty cell; fill it or "
                            "remove the sample", path)
        if DECIMAL.fullmatch(cell) is None:
            if _NON_FINITE.fullmatch(cell):
                raise DsmpError(f"line {line_no}, column '{header[c]}': {cell} is not a finite "
                                "number; remove or fill the sample", path)
            shown = cell if len(cell) <= 20 else cell[:20] + "..."
            raise DsmpError(
                f"line {line_no}, column '{header[c]}': {shown!r} is not a number; give a "
                "decimal number such as 0.25", path
            )
        v = float(cell)
        if not math.isfinite(v):
            raise DsmpError(
                f"line {line_no}, column '{header[c]}': {cell} is not a finite number; "
                "remove or fill the sample",
                path,
            )
        row.append(v)
    return row, demo_id


UNIT_TOLERANCE = 0.1  # |norm - 1| of a quaternion or an axis in a CSV; within it, normalised


def _unit_quaternions(q: Array | None, line_numbers: np.ndarray, label: str, path: str) -> Array:
    assert q is not None
    return _unit_rows(q, line_numbers, path,
                      zero=f"zero-norm quaternion ({label}); a rotation needs a unit quaternion",
                      far=(f"quaternion ({label}) has norm {{norm}}, expected 1; check the "
                           "column order (scalar first: qw,qx,qy,qz)"))


def _unit_rows(rows: Array, line_numbers: np.ndarray, path: str, zero: str, far: str) -> Array:
    """``rows`` (quaternions or rotation axes) normalised, each within :data:`UNIT_TOLERANCE`
    of norm 1; the first row that is not is refused, naming its line: ``zero`` for a zero
    norm, ``far`` (with ``{norm}``) otherwise."""
    with np.errstate(over="ignore"):  # a huge cell gives an infinite norm, refused below
        norms = np.linalg.norm(rows, axis=1)
    bad = np.flatnonzero((norms < 1e-9) | ~(np.abs(norms - 1.0) <= UNIT_TOLERANCE))
    if bad.size:
        i = bad[0]
        message = zero if norms[i] < 1e-9 else far.format(norm=f"{norms[i]:.3g}")
        raise DsmpError(f"line {line_numbers[i]}: {message}", path)
    return rows / norms[:, None]
