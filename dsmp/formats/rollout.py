"""``rollout.h5``: one closed-loop reproduction (schema: ``schemas/rollout.schema.json``).

Layout::

    /            attrs: format="dsmp-rollout", format_version, dsmp_version, created,
                        provenance (JSON: model file and SHA-256, its own provenance, options),
                        robot, ee_frame, dt, ik, coupling, qp_solver, motor_lag,
                        scenario (JSON), events (JSON: the events as applied, with times),
                        summary (JSON: convergence, final errors, QP and limit statistics)
    time               (T,)      s
    q                  (T, nq)   joint configuration (Pinocchio order; [p; quat] for none)
    v                  (T, nv)   joint velocity applied over the next step
    ee_position        (T, 3)    end effector, world frame
    ee_quaternion      (T, 4)    [w, x, y, z], world frame
    target_position    (T, 3)    world frame
    target_quaternion  (T, 4)
    rel_position       (T, 3)    end effector in the target frame (the position DS state)
    rel_rotvec         (T, 3)    orientation relative to the target, rotation vector
    command            (T, 6)    desired [p_dot; omega] from the DS, world frame
    qp_ok              (T,)      1 if the IK solved, 0 if the safe fallback was sent
    qp_time            (T,)      s, solver time of the step
    violations         (T,)      joints outside their limits at the step
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.hdf5 import (
    atomic_output,
    open_dsmp,
    provenance_of,
    read_array,
    stamp_root,
    write_array,
)

FORMAT = "dsmp-rollout"
FORMAT_VERSION = 1
INT_ARRAYS = ("qp_ok", "violations")


def write_rollout(path: str | Path, arrays: dict[str, np.ndarray], attrs: dict[str, Any],
                  provenance: dict[str, Any]) -> None:
    """Write one rollout atomically."""
    with atomic_output(path) as tmp, h5py.File(tmp, "w") as f:
        stamp_root(f, FORMAT, FORMAT_VERSION, provenance)
        for key, value in attrs.items():
            if isinstance(value, (dict, list)) or value is None:
                f.attrs[key] = json.dumps(value, sort_keys=True)
            else:
                f.attrs[key] = value
        for name, value in arrays.items():
            if name in INT_ARRAYS:
                f.create_dataset(name, data=np.asarray(value))
            else:
                write_array(f, name, value)


# Arrays every rollout holds: name -> width of each row (None: a vector; 0: any width).
COLUMNS: dict[str, int | None] = {
    "time": None, "q": 0, "v": 0, "ee_position": 3, "ee_quaternion": 4, "target_position": 3,
    "target_quaternion": 4, "rel_position": 3, "rel_rotvec": 3, "command": 6, "qp_ok": None,
    "qp_time": None, "violations": None,
}
JSON_ATTRS = ("scenario", "events", "summary")


def read_rollout(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and attributes (JSON ones decoded) of a rollout file, checked.

    Every array of :data:`COLUMNS` must be there, finite, with one row per step of ``time``
    (strictly increasing, at least one step); a damaged file raises :class:`DsmpError`.
    """
    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        arrays = {name: read_array(f, name, path) for name in COLUMNS}
        arrays.update({name: np.asarray(f[name][()]) for name in f
                       if name not in COLUMNS and isinstance(f[name], h5py.Dataset)})
        for name in INT_ARRAYS:
            arrays[name] = arrays[name].astype(np.int64)
        attrs: dict[str, Any] = {}
        for key, value in f.attrs.items():
            if isinstance(value, bytes):
                value = value.decode(errors="replace")
            if key in JSON_ATTRS and isinstance(value, str):
                try:
                    value = json.loads(value)
                except ValueError:
                    raise DsmpError(f"attribute '{key}' is not valid JSON; the file is damaged",
                                    path) from None
            attrs[key] = value.item() if isinstance(value, np.generic) else value
        attrs["provenance"] = provenance_of(f)
    _check_shapes(arrays, path)
    return arrays, attrs


def _check_shapes(arrays: dict[str, np.ndarray], path: str | Path) -> None:
    t = arrays["time"]
    if t.ndim != 1 or len(t) == 0:
        raise DsmpError("the rollout holds no steps ('/time' is empty); the file is damaged",
                        path)
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise DsmpError("'/time' does not increase; the file is damaged", path)
    for name, width in COLUMNS.items():
        shape = arrays[name].shape
        ok = (shape == (len(t),) if width is None
              else len(shape) == 2 and shape[0] == len(t) and (width == 0 or shape[1] == width))
        if not ok:
            want = f"({len(t)},)" if width is None else f"({len(t)}, {width or 'n'})"
            raise DsmpError(f"'/{name}' has shape {shape}, expected {want} like '/time'; "
                            "the file is damaged", path)
