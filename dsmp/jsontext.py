"""The one place dsmp writes JSON text (files and stdout): always valid JSON.

NaN and infinities (not JSON) become ``null``; numpy scalars and arrays become numbers and
lists; ``allow_nan=False`` makes any value that slipped through a bug, not invalid output.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def json_ready(value: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, tuples to lists, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_ready(v) for v in value.tolist()]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def dumps(value: Any, indent: int | None = 2) -> str:
    """``value`` as JSON text: sorted keys, no NaN (see :func:`json_ready`)."""
    return json.dumps(json_ready(value), indent=indent, sort_keys=True, allow_nan=False)
