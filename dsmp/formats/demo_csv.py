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

Lengths are converted to metres, angles to radians and times to seconds by the caller's units.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsmp.errors import DsmpError
from dsmp.rotations import Array, axis_angle_to_quat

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
    for line in _decode(Path(path).read_bytes(), path).splitlines():
        if line.strip():
            return header_columns(line)
    return []


def read_demo_csv(
    path: str | Path,
    length_unit: str = "m",
    angle_unit: str = "rad",
    time_unit: str = "s",
) -> CsvFile:
    """Parse and validate one demonstration CSV; raise :class:`DsmpError` on any defect."""
    path = str(path)
    for unit, table, option in (
        (length_unit, LENGTH_UNITS, "--length-unit"),
        (angle_unit, ANGLE_UNITS, "--angle-unit"),
        (time_unit, TIME_UNITS, "--time-unit"),
    ):
        if unit not in table:
            raise DsmpError(f"unknown unit '{unit}' for {option}; use one of {', '.join(table)}")
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise DsmpError("no such file", path) from None
    except IsADirectoryError:
        raise DsmpError("is a directory, not a CSV file", path) from None
    except OSError as exc:
        raise DsmpError(f"cannot read ({exc.strerror})", path) from None
    sha256 = hashlib.sha256(raw).hexdigest()
    text = _decode(raw, path)
    lines = text.splitlines()
    # skip fully blank lines but remember line numbers (1-based)
    numbered = [(i + 1, line) for i, line in enumerate(lines) if line.strip() != ""]
    if not numbered:
        raise DsmpError(f"empty file; expected a header row and samples; {SCHEMA_HINT}", path)
    header_line, header_text = numbered[0]
    _check_text_table(raw, header_text, path)
    header = header_columns(header_text)
    layout = _layout(header, path)
    body = numbered[1:]
    if not body:
        raise DsmpError("header only, no samples; add one row per sample below it", path)
    ncol = len(header)
    demo_col = header.index(DEMO) if DEMO in header else None
    values = np.empty((len(body), ncol), dtype=float)
    demo_ids: list[str] = []
    for r, (line_no, line) in enumerate(body):
        cells = line.split(",")
        if len(cells) != ncol:
            raise DsmpError(
                f"line {line_no}: {len(cells)} fields, the header has {ncol}; give one value "
                "per column, with '.' as the decimal point", path
            )
        for c, cell in enumerate(cells):
            cell = cell.strip().strip('"')
            if c == demo_col:
                if cell == "":
                    raise DsmpError(f"line {line_no}, column 'demo': empty demonstration id", path)
                demo_ids.append(cell)
                values[r, c] = 0.0
                continue
            if cell == "":
                raise DsmpError(f"line {line_no}, column '{header[c]}': empty cell; fill it or "
                                "remove the sample", path)
            try:
                v = float(cell)
            except ValueError:
                shown = cell if len(cell) <= 20 else cell[:20] + "..."
                raise DsmpError(
                    f"line {line_no}, column '{header[c]}': {shown!r} is not a number; give a "
                    "decimal number such as 0.25", path
                ) from None
            if not math.isfinite(v):
                raise DsmpError(
                    f"line {line_no}, column '{header[c]}': {cell} is not a finite number; "
                    "remove or fill the sample",
                    path,
                )
            values[r, c] = v
    line_numbers = np.array([n for n, _ in body])

    def cols(names: tuple[str, ...] | None) -> Array | None:
        if names is None:
            return None
        return values[:, [header.index(n) for n in names]].copy()

    t = values[:, header.index(TIME)] * TIME_UNITS[time_unit]
    position = cols(layout["position"])
    if position is not None:
        position *= LENGTH_UNITS[length_unit]
    target_position = cols(layout["target_position"])
    if target_position is not None:
        target_position *= LENGTH_UNITS[length_unit]
    orientation_kind = None
    quaternion = None
    if layout["orientation"] == QUATERNION:
        orientation_kind = "quaternion"
        quaternion = _unit_quaternions(cols(QUATERNION), line_numbers, "qw,qx,qy,qz", path)
    elif layout["orientation"] == AXIS_ANGLE:
        orientation_kind = "axis-angle"
        aa = cols(AXIS_ANGLE)
        assert aa is not None
        with np.errstate(over="ignore"):
            norms = np.linalg.norm(aa[:, :3], axis=1)
        bad = np.flatnonzero(norms < 1e-9)
        if bad.size:
            raise DsmpError(
                f"line {line_numbers[bad[0]]}: zero-norm rotation axis (sx,sy,sz); "
                "give any unit axis when phi = 0",
                path,
            )
        quaternion = axis_angle_to_quat(aa[:, :3], aa[:, 3] * ANGLE_UNITS[angle_unit])
    target_quaternion = None
    if layout["target_quaternion"] is not None:
        target_quaternion = _unit_quaternions(
            cols(TARGET_QUATERNION), line_numbers, "target_qw,...,target_qz", path
        )

    # split into demonstrations (contiguous runs of one id)
    if demo_col is None:
        groups = [("1", np.arange(len(body)))]
    else:
        groups = []
        order: list[str] = []
        for i, d in enumerate(demo_ids):
            if not order or order[-1] != d:
                if d in order:
                    raise DsmpError(
                        f"line {line_numbers[i]}: rows of demo '{d}' are not contiguous; "
                        "sort the file by demo",
                        path,
                    )
                order.append(d)
                groups.append((d, []))
            groups[-1][1].append(i)  # type: ignore[union-attr]
        groups = [(d, np.asarray(ix)) for d, ix in groups]

    demos = []
    for demo_id, ix in groups:
        tt = t[ix]
        steps = np.diff(tt)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            ln = line_numbers[ix[bad[0] + 1]]
            raise DsmpError(
                f"line {ln}, column 't': time {tt[bad[0] + 1]:g} does not increase "
                f"(previous {tt[bad[0]]:g}); times must be strictly increasing",
                path,
            )
        if len(ix) < MIN_SAMPLES:
            raise DsmpError(
                f"demo '{demo_id}' has {len(ix)} samples; at least {MIN_SAMPLES} are needed",
                path,
            )

        def take(a: Array | None, ix: np.ndarray = ix) -> Array | None:
            return None if a is None else a[ix]

        demos.append(
            RawDemonstration(
                source=path,
                demo_id=demo_id,
                rows=(int(line_numbers[ix[0]]), int(line_numbers[ix[-1]])),
                t=tt,
                position=take(position),
                quaternion=take(quaternion),
                target_position=take(target_position),
                target_quaternion=take(target_quaternion),
                orientation_columns=orientation_kind,
                columns=tuple(header),
            )
        )
    del header_line
    return CsvFile(path=path, sha256=sha256, columns=tuple(header), demonstrations=demos)


def _unit_quaternions(q: Array | None, line_numbers: np.ndarray, label: str, path: str) -> Array:
    assert q is not None
    with np.errstate(over="ignore"):  # a huge cell gives an infinite norm, refused below
        norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(norms < 1e-9)
    if bad.size:
        raise DsmpError(
            f"line {line_numbers[bad[0]]}: zero-norm quaternion ({label}); "
            "a rotation needs a unit quaternion",
            path,
        )
    far = np.flatnonzero(np.abs(norms - 1.0) > 0.1)
    if far.size:
        raise DsmpError(
            f"line {line_numbers[far[0]]}: quaternion ({label}) has norm {norms[far[0]]:.3g}, "
            "expected 1; check the column order (scalar first: qw,qx,qy,qz)",
            path,
        )
    return q / norms[:, None]
