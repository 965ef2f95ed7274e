"""The one exception type for a user's mistake (bad input file, bad option).

The CLI prints it as a single ``error:`` line and exits non-zero; anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class DsmpError(Exception):
    """A problem with the user's input, reported as one line naming the file and the fix."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.path = None if path is None else str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)



class DsmpWarning(UserWarning):
    """Something a user should know about a result that is still written (the CLI prints it
    as one ``warning:`` line)."""
