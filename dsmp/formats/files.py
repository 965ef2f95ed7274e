"""Files in and out: every input is a regular file of bounded size; every output is written
whole or not at all, exclusively, and never over a device, a special file or an input.

Rules (each failure is one :class:`~dsmp.errors.DsmpError` line):

* an input must exist and be a regular file (a symbolic link to one is fine); FIFOs, devices
  and sockets are refused before they are opened, so nothing can block or read without end;
* an output is built in a temporary file beside it and moved in only once complete
  (:func:`atomic_output`); without ``--force`` the move is exclusive (a hard link), so of two
  processes writing the same new file one succeeds and the other gets an error line;
* an existing output is replaced only with ``--force`` and only if it is a regular file;
  an output that is one of the command's inputs is refused with or without ``--force``;
* a full disk, a read-only file system or a missing permission while writing becomes one line,
  and the temporary is removed.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from dsmp.errors import DsmpError

REPLACE_HINT = "pass --force to replace it (the old one stays until the new one is complete)"

# errors of the place written to, not of dsmp: reported as one line naming the output
WRITE_ERRNOS = {errno.ENOSPC: "no space left on the device; free some space or write elsewhere",
                errno.EDQUOT: "the disk quota is exceeded; free some space or write elsewhere",
                errno.EFBIG: "the file is larger than this file system allows; write elsewhere",
                errno.EROFS: "the file system is read-only; write elsewhere",
                errno.EACCES: "permission denied; write where you may (or fix the folder's "
                              "permissions)",
                errno.EPERM: "operation not permitted; write elsewhere",
                errno.EIO: "input/output error on the device; check the disk and write "
                           "elsewhere"}


def special_kind(mode: int) -> str | None:
    """What a non-regular, non-directory file is (``None`` for a regular file or a folder)."""
    for test, name in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character "
                       "device"), (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) or stat.S_ISDIR(mode) else "not a regular file"


def regular_input(path: str | Path, what: str = "a file") -> Path:
    """``path`` as a :class:`Path` if it is a regular file (following links); else one line.

    ``what`` names the expected kind in the message, e.g. ``"a CSV file"``.
    """
    if not str(path).strip():
        raise DsmpError(f"an empty name is not {what}; give the path of one")
    if str(path) == "-":
        raise DsmpError(f"'-' (standard input) is read by dsmp ingest only; give the path of "
                        f"{what}")
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise DsmpError("no such file", path) from None
    except OSError as exc:
        raise DsmpError(f"cannot read ({exc.strerror or exc})", path) from None
    if stat.S_ISDIR(mode):
        raise DsmpError(f"is a directory, not {what}", path)
    kind = special_kind(mode)
    if kind is not None:
        raise DsmpError(f"is {kind}, not a regular file; dsmp reads {what} from disk: save "
                        "the data to a file and give its path", path)
    return p


def read_input_bytes(path: str | Path, what: str, max_bytes: int,
                     too_large: str | None = None) -> bytearray:
    """The bytes of a regular input file, read in :data:`STREAM_CHUNK` pieces; a file larger
    than ``max_bytes`` is refused by its size before anything is read (and one that grows
    while it is read, at the limit), with the line ``too_large``."""
    p = regular_input(path, what)
    message = too_large or (f"is larger than {size_text(max_bytes)}, more than {what} dsmp "
                            "reads holds; give the right file (or split it)")
    try:
        with open(p, "rb") as f:
            if os.fstat(f.fileno()).st_size > max_bytes:
                raise DsmpError(message, path)
            return read_stream(f, str(path), max_bytes, message)
    except OSError as exc:
        raise DsmpError(f"cannot read ({exc.strerror or exc})", path) from None
    except MemoryError:
        raise DsmpError("does not fit in the memory available; give a smaller file",
                        path) from None


STDIN_NAME = "<stdin>"  # how an input given as '-' is named in messages and provenance
STREAM_CHUNK = 1 << 20  # inputs are read in bounded chunks, never the whole limit at once


def read_stream(stream: BinaryIO, name: str, max_bytes: int, too_large: str) -> bytearray:
    """All of ``stream``, read in :data:`STREAM_CHUNK` pieces into one growing buffer (memory
    grows with what arrives, never with the limit, and is never twice the data); more than
    ``max_bytes`` is the line ``too_large``, and so is running out of memory on the way."""
    data = bytearray()
    try:
        while True:
            chunk = stream.read(min(STREAM_CHUNK, max_bytes + 1 - len(data)))
            if not chunk:
                return data
            if len(data) + len(chunk) > max_bytes:
                break
            data += chunk
    except MemoryError:
        size = len(data)
        del data
        raise DsmpError(f"does not fit in the memory available ({size_text(size)} read); "
                        "give smaller data", name) from None
    except OSError as exc:
        raise DsmpError(f"cannot read ({exc.strerror or exc})", name) from None
    del data
    raise DsmpError(too_large, name)


def read_stdin_bytes(what: str, max_bytes: int, too_large: str | None = None) -> bytearray:
    """All of standard input (an input given as ``-``), refused when it is a terminal (it
    would wait for typing) or larger than ``max_bytes`` (the line ``too_large``)."""
    import sys

    if sys.stdin is None or sys.stdin.isatty():
        raise DsmpError(f"'-' reads {what} from standard input, which is a terminal; pipe or "
                        "redirect one in (dsmp ingest - < demo.csv)", STDIN_NAME)
    return read_stream(sys.stdin.buffer, STDIN_NAME, max_bytes,
                       too_large or f"is larger than {size_text(max_bytes)}; give smaller data")


def size_text(n: int) -> str:
    """A byte count as people read it (``1 GiB``, ``8 MiB``)."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:g} {unit}"
    return f"{n} bytes"


def _same_file(a: str | Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        if os.path.samefile(a, b):
            return True
    return Path(os.path.abspath(a)) == Path(os.path.abspath(b))


def refuse_non_regular_output(out: Path) -> None:
    """An existing output that is a device, FIFO or socket is never replaced."""
    try:
        mode = os.lstat(out).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise DsmpError(f"cannot check the output ({exc.strerror or exc})", out) from None
    if stat.S_ISLNK(mode):
        with contextlib.suppress(OSError):
            mode = os.stat(out).st_mode
    kind = special_kind(mode)
    if kind is not None:
        raise DsmpError(f"is {kind}; dsmp writes only regular files and never replaces a "
                        "special file (not even with --force): give a file name", out)


def check_writable(folder: Path, out: Path) -> None:
    """Create and remove a probe file in ``folder``: a read-only file system or a missing
    permission is found before any work."""
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.probe.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise write_error(exc, out) from None


def write_error(exc: OSError, out: str | Path) -> DsmpError:
    """The one line for an OS error while writing ``out``."""
    reason = WRITE_ERRNOS.get(exc.errno or 0, f"{exc.strerror or exc}; write elsewhere")
    return DsmpError(f"cannot write: {reason}", out)


def check_output_path(path: str | Path, inputs: Iterable[str | Path] | None = None,
                      force: bool = False) -> Path:
    """Fail early (before any work) if ``path`` cannot be written or would be replaced.

    An existing output is replaced only with ``force`` (``--force``), only if it is a regular
    file, and then only once the new one is complete (:func:`atomic_output`).  An output that
    is one of ``inputs`` is refused even with ``force``.
    """
    out = Path(path)
    parent = out.parent if str(out.parent) != "" else Path(".")
    if not parent.exists():
        raise DsmpError(
            f"output directory '{parent}' does not exist; create it first (mkdir -p {parent})",
            out,
        )
    if not parent.is_dir():
        raise DsmpError(f"'{parent}' is not a directory", out)
    if out.is_dir():
        raise DsmpError("is a directory; give a file name for the output", out)
    refuse_non_regular_output(out)
    for name in inputs or []:
        if _same_file(name, out):
            raise DsmpError("the output would overwrite an input of this command; choose "
                            "another output name", out)
    if out.exists() and not force:
        raise DsmpError(f"exists; {REPLACE_HINT}", out)
    check_writable(parent, out)
    return out


def check_save_path(path: str | Path, force: bool = False) -> Path:
    """The checks of a ``save(path)`` from Python, as the command line's ``-o``: a name the
    file system can hold, not standard output, then :func:`check_output_path`."""
    from dsmp.validation import InvalidArgument, check_file_name

    if not isinstance(path, str | os.PathLike):
        raise InvalidArgument(f"path: {type(path).__name__}; give a file path")
    if os.fspath(path) == "-":
        raise InvalidArgument("path: '-' (standard output) is not a place for a file; give a "
                              "path")
    check_file_name(os.fspath(path), "path")
    if os.fspath(path).endswith(("/", os.sep)):
        raise InvalidArgument(f"path: '{os.fspath(path)}' ends with '/', so it names a folder; "
                              "give a file name")
    return check_output_path(path, [], force)


def check_output_dir(path: str | Path, inputs: Iterable[str | Path] = (),
                     names: Iterable[str] | None = None) -> Path:
    """The same checks for an output folder: its parent exists, it is a folder if it exists,
    it is writable, and no input is a file to be written, that is one of ``names`` in it, or
    (``names`` is ``None``: the folder is replaced whole) anything inside it."""
    out = Path(path)
    parent = out.parent if str(out.parent) != "" else Path(".")
    if not parent.is_dir():
        raise DsmpError(f"the parent folder '{parent}' does not exist; create it first "
                        f"(mkdir -p {parent})", out)
    if out.exists() and not out.is_dir():
        raise DsmpError("exists and is not a directory; give a folder for the output", out)
    targets = [out / n for n in names or ()]
    inside = os.path.realpath(out) + os.sep
    for name in inputs:
        within = names is None and os.path.realpath(name).startswith(inside)
        if within or _same_file(name, out) or any(_same_file(name, t) for t in targets):
            raise DsmpError("the output would overwrite an input of this command; choose "
                            "another output folder", out)
    for t in targets:
        refuse_non_regular_output(t)
    check_writable(out if out.is_dir() else parent, out)
    return out


def check_sweep_dir(path: str | Path, inputs: Iterable[str | Path], replace: bool) -> Path:
    """An output folder a sweep fills whole: its parent exists, it is a folder (or absent)
    and writable, no input is inside it, and it is empty unless ``replace``."""
    out = Path(path)
    if not out.parent.exists():
        raise DsmpError(f"output directory '{out.parent}' does not exist; create it first "
                        f"(mkdir -p {out.parent})", out)
    if out.exists() and not out.is_dir():
        raise DsmpError("exists and is not a directory; a sweep is written as a folder of "
                        "rollouts: give a folder name", out)
    check_output_dir(out, inputs)
    if out.is_dir() and any(out.iterdir()) and not replace:
        raise DsmpError(f"exists; {REPLACE_HINT}", out)
    return out


_temporaries: set[Path] = set()  # of the outputs being written now, for remove_temporaries


def remove_temporaries() -> None:
    """Delete the temporaries of every output being written (Ctrl-C: nothing half-written
    stays behind)."""
    for tmp in list(_temporaries):
        with contextlib.suppress(OSError):
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink()


def _temporary_prefix(out: Path) -> str:
    return f".{out.name}."


def remove_stale_temporaries(out: Path) -> None:
    """Delete temporaries of ``out`` left by a process that died (killed mid-write).

    A temporary is ``.NAME.PID.RANDOM.tmp`` beside ``NAME``; one whose PID no longer runs on
    this machine is stale.
    """
    parent = out.parent if str(out.parent) != "" else Path(".")
    for tmp in parent.glob(f"{_temporary_prefix(out)}*.tmp"):
        pid_text = tmp.name[len(_temporary_prefix(out)):].split(".", 1)[0]
        if not pid_text.isdigit() or _running(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            if tmp.is_dir():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists but is not ours
        return True
    return True


_UMASK = os.umask(0)
os.umask(_UMASK)


def _move_in(tmp: Path, out: Path, replace: bool) -> None:
    """Move the complete ``tmp`` to ``out``: exclusively (a hard link, so an ``out`` another
    process created meanwhile is an error) unless ``replace``."""
    if replace:
        refuse_non_regular_output(out)
        os.replace(tmp, out)
        return
    try:
        os.link(tmp, out)
    except FileExistsError:
        raise DsmpError("exists: another process wrote it while this one ran; "
                        f"{REPLACE_HINT}", out) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV,
                             errno.EMLINK):
            raise
        # a file system without hard links: claim the name exclusively, then rename over it
        try:
            os.close(os.open(out, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            raise DsmpError("exists: another process wrote it while this one ran; "
                            f"{REPLACE_HINT}", out) from None
        os.replace(tmp, out)
        return
    tmp.unlink()


@contextlib.contextmanager
def atomic_output(path: str | Path, replace: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it to ``path`` only on success.

    Readers see the old file or the complete new one, never a partial one, whatever kills the
    process.  With ``replace`` (the library's default) a regular file at ``path`` is
    replaced; without it (the CLI without ``--force``) an existing ``path`` is an error,
    checked at the move itself, so a concurrent writer is never silently overwritten.
    An OS error of the place written to becomes one :class:`DsmpError` line.
    """
    out = Path(path)
    remove_stale_temporaries(out)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{_temporary_prefix(out)}{os.getpid()}.",
                                   suffix=".tmp", dir=out.parent or ".")
    except OSError as exc:
        raise write_error(exc, out) from None
    os.close(fd)
    tmp_path = Path(tmp)
    _temporaries.add(tmp_path)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600: give the usual mode
        _move_in(tmp_path, out, replace)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            raise write_error(exc, out) from None
        raise
    finally:
        _temporaries.discard(tmp_path)


@contextlib.contextmanager
def atomic_directory(path: str | Path, replace: bool = True) -> Iterator[Path]:
    """Like :func:`atomic_output` for a folder of files: fill the yielded one, then it moves in.

    An existing folder at ``path`` (only if ``replace``) is moved aside and deleted only after
    the new one is in place (the two renames are each atomic; between them ``path`` is
    briefly absent).
    """
    out = Path(path)
    remove_stale_temporaries(out)
    try:
        tmp_path = Path(tempfile.mkdtemp(prefix=f"{_temporary_prefix(out)}{os.getpid()}.",
                                         suffix=".tmp", dir=out.parent or "."))
    except OSError as exc:
        raise write_error(exc, out) from None
    _temporaries.add(tmp_path)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o777 & ~_UMASK)
        old = None
        if out.exists() and not replace and (not out.is_dir() or any(out.iterdir())):
            raise DsmpError("exists: another process wrote it while this one ran; "
                            f"{REPLACE_HINT}", out)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f"{_temporary_prefix(out)}{os.getpid()}.",
                                        suffix=".tmp", dir=out.parent or "."))
            os.replace(out, old / out.name)
        os.replace(tmp_path, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException as exc:
        shutil.rmtree(tmp_path, ignore_errors=True)
        _raise_for_folder(exc, tmp_path, out)
        raise
    finally:
        _temporaries.discard(tmp_path)


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` (a temporary of :func:`atomic_output`) and flush it to disk,
    so a full disk is found here and not after the move."""
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


@contextlib.contextmanager
def staged_files(path: str | Path, replace: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside the output folder ``path``; on success its files move
    into ``path`` (which is created if absent), each with :func:`atomic_output`'s rule for
    existing files; on failure nothing of it remains, and ``path`` is as it was."""
    out = Path(path)
    remove_stale_temporaries(out)
    parent = out.parent if str(out.parent) != "" else Path(".")
    try:
        stage = Path(tempfile.mkdtemp(prefix=f"{_temporary_prefix(out)}{os.getpid()}.",
                                      suffix=".tmp", dir=parent))
    except OSError as exc:
        raise write_error(exc, out) from None
    _temporaries.add(stage)
    try:
        yield stage
        os.chmod(stage, 0o777 & ~_UMASK)
        if not out.exists():
            os.rename(stage, out)
            return
        for item in sorted(stage.iterdir()):
            _move_in(item, out / item.name, replace)
        stage.rmdir()
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        _raise_for_folder(exc, stage, out)
        raise
    finally:
        _temporaries.discard(stage)


def _raise_for_folder(exc: BaseException, tmp: Path, out: Path) -> None:
    """A write error inside the temporary folder ``tmp`` is reported for ``out``, the folder
    the user named."""
    if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
        raise write_error(exc, out) from None
    if isinstance(exc, DsmpError) and exc.path is not None and \
            os.path.realpath(exc.path).startswith(os.path.realpath(tmp) + os.sep):
        raise DsmpError(exc.message, out) from None
