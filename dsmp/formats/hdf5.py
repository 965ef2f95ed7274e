"""Shared HDF5 plumbing: in-memory writing, format checks, declared sizes, and a structural
description (atomic, exclusive outputs are :mod:`dsmp.formats.files`).

Every dsmp HDF5 file carries root attributes ``format`` (``dsmp-dataset``, ``dsmp-model``),
``format_version``, ``dsmp_version`` and ``created``.  :func:`describe` turns a file's tree
(attributes, groups, dataset shapes and dtypes) into plain JSON, which ``schemas/*.schema.json``
validate.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

import h5py
import numpy as np

from dsmp import __version__
from dsmp.errors import DsmpError
from dsmp.formats.files import regular_input, write_bytes

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


# The HDF5 1.8 file format: superblock v2 and object headers v2 carry checksums of their
# metadata, and text attributes are stored as fixed-length strings inside those headers (a
# variable-length string lives in the unchecksummed global heap, where a few damaged bytes
# send libhdf5 into an endless loop).  So a damaged file fails with an error, not a hang;
# HDF5 >= 1.8 (2008) reads it.
LIBVER = ("v108", "v108")


@contextlib.contextmanager
def create_hdf5(path: str | Path) -> Iterator[h5py.File]:
    """A new HDF5 file for writing (:data:`LIBVER`); text attributes become fixed-length
    UTF-8 strings when it is complete.

    The file is built in memory and written to ``path`` in one piece at the end, so the HDF5
    library never writes to disk itself: a full disk or a failing device is one OS error
    (then one line, see :func:`dsmp.formats.files.atomic_output`), not a library crash.
    """
    f = h5py.File(f"memory-{os.getpid()}-{id(path)}.h5", "w", libver=LIBVER, driver="core",
                  backing_store=False)
    try:
        yield f
        _fixed_length_text(f)
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    write_bytes(Path(path), image)


def _fixed_length_text(f: h5py.File) -> None:
    objects: list[h5py.HLObject] = [f]
    f.visititems(lambda _name, obj: objects.append(obj))
    for obj in objects:
        for key in list(obj.attrs):
            value = obj.attrs[key]
            if isinstance(value, str):
                raw = value.encode("utf-8")
                del obj.attrs[key]
                obj.attrs.create(key, np.array(raw, dtype=h5py.string_dtype("utf-8",
                                                                           max(1, len(raw)))))


# What a damaged or hand-altered file raises from inside h5py (which reads metadata lazily) or
# from converting its values: turned into one "damaged" line by :func:`reader`.
READ_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, AttributeError,
               OverflowError, UnicodeDecodeError, IndexError)

_F = TypeVar("_F", bound=Callable[..., Any])


def reader(function: _F) -> _F:
    """Decorate a reader whose first argument is the file's path: any low-level error while
    it reads becomes a :class:`DsmpError` naming the file."""

    @functools.wraps(function)
    def guarded(path: str | Path, *args: Any, **kwargs: Any) -> Any:
        if not isinstance(path, str | os.PathLike):
            from dsmp.validation import InvalidArgument

            raise InvalidArgument(f"path: {type(path).__name__}; give the path of a file")
        try:
            return function(path, *args, **kwargs)
        except DsmpError:
            raise
        except READ_ERRORS as exc:
            reason = " ".join(str(exc).split())[:120] or type(exc).__name__
            raise DsmpError(f"the file is damaged or was altered ({reason}); write it again "
                            "with dsmp", path) from None

    return guarded  # type: ignore[return-value]


def stamp_root(f: h5py.File, fmt: str, version: int, provenance: dict[str, Any]) -> None:
    """Write the root attributes every dsmp file carries."""
    f.attrs["format"] = fmt
    f.attrs["format_version"] = np.int64(version)
    f.attrs["dsmp_version"] = __version__
    f.attrs["created"] = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    f.attrs["provenance"] = json.dumps(provenance, sort_keys=True)


@reader
def file_format(path: str | Path) -> str:
    """The ``format`` attribute of a dsmp HDF5 file, with clear errors otherwise."""
    with open_hdf5(path) as f:
        return _format_of(f, path)


def _format_of(f: h5py.File, path: str | Path) -> str:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode(errors="replace")
    if not isinstance(fmt, str) or not fmt.startswith("dsmp-"):
        raise DsmpError(
            "an HDF5 file but not a dsmp file (no dsmp 'format' attribute); "
            "give a file written by dsmp ingest, fit or reproduce",
            path,
        )
    return fmt


def open_hdf5(path: str | Path) -> h5py.File:
    """Open an HDF5 file read-only, turning OS and format errors into one clear line."""
    p = regular_input(path, "an HDF5 file")  # a FIFO or a device would block or never end
    try:
        opened = h5py.File(p, "r")
    except OSError:
        opened = None
    if opened is not None:
        try:
            refuse_external(opened, path)
        except BaseException:
            opened.close()
            raise
        return opened
    try:
        with open(p, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise DsmpError(f"cannot read ({exc.strerror})", path) from None
    if not head:
        raise DsmpError("empty file (0 bytes); give a file written by dsmp", path)
    if head == HDF5_SIGNATURE:
        raise DsmpError("an HDF5 file that is truncated or damaged; write it again with dsmp",
                        path)
    raise DsmpError("not an HDF5 file; give a file written by dsmp", path)


MAX_OBJECTS = 100_000  # groups and datasets; a dsmp file holds a few hundred


# a compressed chunk can hold at most about 1032 times its stored size (deflate's limit)
MAX_COMPRESSION = 1100


def _check_declared_size(ds: h5py.Dataset, where: str, file_size: int,
                         path: str | Path) -> None:
    """A dataset's declared bytes (shape x item size) must be stored in the file: at most
    the file's size, or :data:`MAX_COMPRESSION` times its stored bytes when it is filtered.
    Otherwise reading it would allocate memory the file never held (a 30 KB file declaring
    10^10 elements)."""
    declared = int(np.prod(ds.shape, dtype=np.float64)) * ds.dtype.itemsize if ds.shape else 0
    if declared <= 4096:
        return
    stored = ds.id.get_storage_size()
    filtered = ds.id.get_create_plist().get_nfilters() > 0
    limit = MAX_COMPRESSION * stored if filtered else min(file_size, stored)
    if declared > limit:
        raise DsmpError(f"'{where}' declares {declared:,} bytes ({ds.shape}) but the file "
                        f"stores {stored:,} for it; the file is damaged or was altered: write "
                        "it again with dsmp", path)


def refuse_external(f: h5py.File, path: str | Path) -> None:
    """Refuse HDF5 external links, external raw storage and virtual datasets anywhere in the
    file: reading them would open files the user never named (dsmp files hold all their
    data).  Links are inspected without being followed."""
    stack: list[h5py.Group] = [f]
    count = 0
    file_size = os.stat(path).st_size
    try:
        while stack:
            group = stack.pop()
            for name in group:
                where = f"{group.name.rstrip('/')}/{name}"
                link = group.get(name, getlink=True)
                if isinstance(link, h5py.ExternalLink):
                    raise DsmpError(f"'{where}' is an external link to another file "
                                    f"({link.filename!r}); dsmp does not follow it: give a file "
                                    "written by dsmp", path)
                if isinstance(link, h5py.SoftLink):
                    continue  # inside this file; its target is visited where it lives
                obj = group[name]
                count += 1
                if count > MAX_OBJECTS:
                    raise DsmpError(f"holds more than {MAX_OBJECTS:,} groups and datasets; not "
                                    "a file dsmp wrote", path)
                if isinstance(obj, h5py.Group):
                    stack.append(obj)
                elif isinstance(obj, h5py.Dataset):
                    _check_declared_size(obj, where, file_size, path)
                    if obj.external:
                        raise DsmpError(f"'{where}' keeps its data in external files; dsmp "
                                        "does not read them: give a file written by dsmp", path)
                    if obj.is_virtual:
                        raise DsmpError(f"'{where}' is a virtual dataset mapping other files; "
                                        "dsmp does not read it: give a file written by dsmp",
                                        path)
    except DsmpError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise DsmpError(f"an HDF5 file that is damaged ({exc}); write it again with dsmp",
                        path) from None


def open_dsmp(path: str | Path, fmt: str, supported_version: int) -> h5py.File:
    """Open a dsmp file of format ``fmt``, checking format and version."""
    f = open_hdf5(path)
    try:
        actual = _format_of(f, path)
        if actual != fmt:
            made_by = {"dsmp-dataset": "dsmp ingest", "dsmp-model": "dsmp fit",
                       "dsmp-rollout": "dsmp reproduce"}
            raise DsmpError(
                f"is a {actual} file, expected {fmt} (written by {made_by.get(fmt, 'dsmp')})",
                path,
            )
        version = f.attrs.get("format_version")
        if version is None:
            raise DsmpError("no 'format_version' attribute; the file is damaged", path)
        if isinstance(version, bool | np.bool_) or not isinstance(version, int | np.integer):
            raise DsmpError(f"format_version {_attr_value(version)!r} is not a whole number; "
                            "the file is damaged or was altered: write it again with dsmp", path)
        if int(version) > supported_version:
            raise DsmpError(
                f"format_version {int(version)} is newer than this dsmp {__version__} reads "
                f"({supported_version}); upgrade dsmp",
                path,
            )
        if int(version) < 1:
            raise DsmpError(f"invalid format_version {int(version)}", path)
    except BaseException:
        f.close()
        raise
    return f


def finite_number(value: Any, minimum: float | None = None) -> bool:
    """Whether an attribute's value is a finite int or float (not a bool), ``>= minimum``."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and (minimum is None or value >= minimum))


def text_attr(obj: h5py.HLObject, name: str, default: str = "") -> str:
    """A text attribute, whether stored as a fixed- or variable-length string (any other
    value shown as text: for display; readers check with :func:`typed_attr`)."""
    value = obj.attrs.get(name, default)
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return str(value)


# The JSON-schema types of attributes (schemas/*.schema.json), as the readers check them.
ATTRIBUTE_TYPES = {"boolean": "true or false", "integer": "a whole number",
                   "number": "a finite number", "string": "text"}
_ABSENT = object()
Damaged = Callable[[str], DsmpError]  # words a reader's error line from what is wrong


def plain_value(value: Any) -> Any:
    """An attribute's value as Python: numpy scalars as numbers or bools, bytes as text."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value


def typed_value(value: Any, name: str, kind: str, damaged: Damaged) -> Any:
    """``value`` (of attribute ``name``, :func:`plain_value`) if it has the schema type
    ``kind`` of :data:`ATTRIBUTE_TYPES`; else ``damaged("NAME (VALUE) is not ...")``.  A bool
    is no number, and the text 'False' is no bool."""
    ok = {"boolean": isinstance(value, bool),
          "integer": isinstance(value, int) and not isinstance(value, bool),
          "number": finite_number(value),
          "string": isinstance(value, str)}[kind]
    if not ok:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."
        raise damaged(f"{name} ({shown}) is not {ATTRIBUTE_TYPES[kind]}")
    return value


def typed_attr(obj: h5py.HLObject, name: str, kind: str, damaged: Damaged,
               default: Any = _ABSENT) -> Any:
    """Attribute ``name`` of ``obj`` checked by :func:`typed_value`; ``default`` when absent
    (without one, absence is ``damaged("NAME is missing")``)."""
    if name not in obj.attrs:
        if default is _ABSENT:
            raise damaged(f"{name} is missing")
        return default
    return typed_value(plain_value(obj.attrs[name]), name, kind, damaged)


def provenance_of(f: h5py.File, damaged: Damaged) -> dict[str, Any]:
    """The root ``provenance`` JSON attribute as a dict (empty if absent); one that is not
    text holding a JSON object is ``damaged(...)``."""
    if "provenance" not in f.attrs:
        return {}
    raw = typed_attr(f, "provenance", "string", damaged)
    try:
        value = json.loads(raw)
    except (ValueError, RecursionError):
        value = None
    if not isinstance(value, dict):
        raise damaged("provenance is not a JSON object (what dsmp writes: the inputs, "
                      "options and seed)")
    return value


def _attr_value(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


@reader
def describe(path: str | Path) -> dict[str, Any]:
    """JSON-able tree of the file: ``{"attrs": ..., "groups": ..., "datasets": ...}``."""

    def walk(group: h5py.Group) -> dict[str, Any]:
        node: dict[str, Any] = {
            "attrs": {k: _attr_value(v) for k, v in group.attrs.items()},
            "groups": {},
            "datasets": {},
        }
        for name, item in group.items():
            if isinstance(item, h5py.Group):
                node["groups"][name] = walk(item)
            else:
                node["datasets"][name] = {
                    "shape": list(item.shape),
                    "dtype": str(item.dtype),
                    "attrs": {k: _attr_value(v) for k, v in item.attrs.items()},
                }
        return node

    with open_hdf5(path) as f:
        return walk(f)


# No array dsmp writes holds an entry this large (metres, seconds, radians, their squares in
# covariances); past it, arithmetic on the values can overflow to inf.
MAX_ARRAY_MAGNITUDE = 1e9


def read_array(group: h5py.Group, name: str, path: str | Path) -> np.ndarray:
    """Read dataset ``name`` as float64, with a clear error if it is missing, non-finite or
    larger in magnitude than :data:`MAX_ARRAY_MAGNITUDE`."""
    where = f"{group.name.rstrip('/')}/{name}"
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise DsmpError(f"missing dataset '{where}'; the file is damaged", path)
    try:
        raw = np.asarray(group[name][()])
        if raw.dtype.kind not in "fiub":  # text, complex, compound: not what dsmp wrote
            raise TypeError(raw.dtype)
        value = raw.astype(float)
    except (TypeError, ValueError, OSError):
        raise DsmpError(f"dataset '{where}' is not numeric; the file is damaged", path) from None
    if not np.all(np.isfinite(value)):
        raise DsmpError(f"dataset '{where}' holds NaN or infinite values; the file is damaged",
                        path)
    largest = float(np.max(np.abs(value), initial=0.0))
    if largest > MAX_ARRAY_MAGNITUDE:
        raise DsmpError(f"dataset '{where}' holds a value of magnitude {largest:.3g}, more than "
                        f"any dsmp file holds ({MAX_ARRAY_MAGNITUDE:g}); the file is damaged or "
                        "was altered: write it again with dsmp", path)
    return value


def write_array(group: h5py.Group, name: str, value: np.ndarray, compress: bool = True) -> None:
    """Write a float64 array, compressed when large and ``compress`` (deterministic: no
    timestamps in chunks)."""
    value = np.asarray(value, dtype=np.float64)
    if compress and value.size >= 1024:
        group.create_dataset(name, data=value, compression="gzip", compression_opts=4,
                             shuffle=True)
    else:
        group.create_dataset(name, data=value)
