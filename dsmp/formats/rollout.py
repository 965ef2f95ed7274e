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

from dsmp.formats.hdf5 import atomic_output, open_dsmp, provenance_of, stamp_root, write_array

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


def read_rollout(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and attributes (JSON ones decoded) of a rollout file."""
    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        arrays = {name: np.asarray(f[name][()]) for name in f}
        attrs: dict[str, Any] = {}
        for key, value in f.attrs.items():
            if isinstance(value, bytes):
                value = value.decode()
            if key in ("scenario", "events", "summary") and isinstance(value, str):
                value = json.loads(value)
            attrs[key] = value.item() if isinstance(value, np.generic) else value
        attrs["provenance"] = provenance_of(f)
        return arrays, attrs
