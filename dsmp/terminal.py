"""What the command line does at the terminal's edge: the signals that stop it (each cleanly,
in one line) and standard output that cannot take what is written."""

from __future__ import annotations

import contextlib
import errno
import io
import os
import signal
import sys
from typing import Any

from dsmp.validation import printable, shortened

# what writing to standard output raises when it cannot take the output
STDOUT_ERRORS = (errno.EPIPE, errno.ENOSPC, errno.EBADF, errno.EIO, errno.EDQUOT)
# Ctrl-C, kill's default and a closed terminal: each stops dsmp cleanly
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_STOPPED = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)",
            signal.SIGHUP: "hung up (SIGHUP)"}


class ClosedStdout(io.TextIOBase):
    """Standard output when the caller closed it: writing raises ``EBADF``."""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "it is closed")


def os_error_line(exc: OSError) -> str | None:
    """The ``error:`` line of an ``OSError`` that is the user's to fix (a path too long for
    the file system; standard output that cannot take the output, after which nothing more
    goes there), or None (a bug: raised as it is)."""
    if exc.errno == errno.ENAMETOOLONG:  # Path.exists() and the like raise it
        name = printable(shortened(os.fsdecode(exc.filename or "a path")))
        return f"error: {name}: a path longer than the file system allows; give a shorter path"
    if exc.filename is not None or exc.errno not in STDOUT_ERRORS:
        return None
    with contextlib.suppress(OSError):  # nothing more goes there (nor at exit)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    return (f"error: cannot write to standard output ({exc.strerror}); give a place that "
            "takes it (or -o FILE)")


def stop(signum: int, _frame: Any) -> None:
    """Ctrl-C (or SIGTERM, SIGHUP): stop a sweep's workers, remove the temporaries of the
    outputs being written, one line, exit 128 + the signal's number (130 for Ctrl-C) — at
    once and whatever runs (an exception raised here could land where Python ignores
    exceptions, such as a weakref callback, and be lost)."""
    sweep = sys.modules.get("dsmp.sweep")
    if sweep is not None:
        sweep.stop_workers()
    from dsmp.formats.files import remove_temporaries

    remove_temporaries()
    with contextlib.suppress(Exception):
        sys.stderr.write(f"error: {_STOPPED.get(signum, 'stopped')}; no output is left "
                         "half-written (each is written whole or not at all)\n")
        sys.stderr.flush()
    os._exit(128 + signum)
