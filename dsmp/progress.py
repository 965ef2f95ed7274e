"""Progress of a command's long steps, on a terminal only (stderr; nothing in a pipe or a log).

A command opens an :func:`activity` (a tqdm bar); the numerics it calls report finished units
with :func:`tick` without knowing whether anyone watches.  ``DSMP_PROGRESS=1`` shows the bars
when stderr is not a terminal, ``DSMP_PROGRESS=0`` hides them on one.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

_bars: list[Any] = []


def enabled() -> bool:
    """Whether bars are shown: on a terminal, unless ``DSMP_PROGRESS`` says otherwise."""
    forced = os.environ.get("DSMP_PROGRESS")
    return forced == "1" if forced in ("0", "1") else sys.stderr.isatty()


@contextlib.contextmanager
def activity(label: str, total: int | None = None, unit: str = "it") -> Iterator[None]:
    """A bar for one long step (``total`` units, or a counter when unknown)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=label, unit=unit, disable=not enabled(), file=sys.stderr,
               leave=False, dynamic_ncols=True)
    _bars.append(bar)
    try:
        yield
    finally:
        _bars.remove(bar)
        bar.close()


def tick(n: int = 1) -> None:
    """``n`` more units of the innermost activity done (nothing when none is open)."""
    if _bars:
        _bars[-1].update(n)
