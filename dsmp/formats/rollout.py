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

A rollout of a simulated arm (``dsmp reproduce --simulator mujoco``, :mod:`dsmp.sim.mujoco_sim`)
has ``q`` and ``v`` measured on the simulated arm, and besides::

    /            attrs: simulator ("mujoco"; absent: the kinematic loop), simulator_settings
                        (JSON: version, physics step, servo gains, the defaults the URDF
                        lacked, the pushes as impulses)
    q_command          (T, nq)   the joint reference: the integrated Eq. 9-10 command
    v_command          (T, nv)   the Eq. 9-10 joint velocity of the step
    torque             (T, nv)   N m (N): the joint servo's torque over the step
    contact_force      (T,)      N: the sum of the contacts' normal forces
    external_force     (T, 6)    the perturbation's wrench on the end effector [F (N); M (N m)]
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.files import atomic_output
from dsmp.formats.hdf5 import (
    Damaged,
    create_hdf5,
    finite_number,
    open_dsmp,
    provenance_of,
    read_array,
    reader,
    stamp_root,
    typed_value,
    write_array,
)
from dsmp.validation import IK_KINDS, UNIT_TOLERANCE

FORMAT = "dsmp-rollout"
FORMAT_VERSION = 1
INT_ARRAYS = ("qp_ok", "violations")
SIMULATORS = ("kinematic", "mujoco")
# a simulated arm's arrays: name -> width (None: a vector; 0: nq or nv)
PHYSICS_COLUMNS: dict[str, int | None] = {"q_command": 0, "v_command": 0, "torque": 0,
                                          "contact_force": None, "external_force": 6}


def write_rollout(path: str | Path, arrays: dict[str, np.ndarray], attrs: dict[str, Any],
                  provenance: dict[str, Any], replace: bool = True) -> None:
    """Write one rollout atomically (over an existing file only if ``replace``).

    A rollout is never written with a NaN or an infinity in it (dsmp's guarantee of no silent
    NaN): a simulation that produced one is an error naming the array and the time.
    """
    times = np.asarray(arrays.get("time", []), dtype=float)
    for name, value in arrays.items():
        a = np.asarray(value)
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            row = int(np.argwhere(~np.isfinite(a.reshape(len(a), -1)))[0][0]) if a.ndim else 0
            when = f" from t = {times[row]:.3f} s" if row < len(times) and \
                np.isfinite(times[row]) else ""
            raise DsmpError(f"the simulation produced non-finite values in '{name}'{when} (a "
                            "damaged model, URDF or start); nothing was written", path)
    attrs = _simulator_attrs(attrs)
    with atomic_output(path, replace) as tmp, create_hdf5(tmp) as f:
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


def _simulator_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """A simulated arm's description moved from the summary (where the loop reports it) to
    the root: ``simulator`` (its name) and ``simulator_settings``; the summary keeps the
    name.  A kinematic rollout's attributes come back unchanged."""
    summary = attrs.get("summary")
    if not (isinstance(summary, dict) and isinstance(summary.get("simulator"), dict)):
        return attrs
    described = summary["simulator"]
    return {**attrs, "simulator": described["name"], "simulator_settings": described,
            "summary": {**summary, "simulator": described["name"]}}


# Arrays every rollout holds: name -> width of each row (None: a vector; 0: any width).
COLUMNS: dict[str, int | None] = {
    "time": None, "q": 0, "v": 0, "ee_position": 3, "ee_quaternion": 4, "target_position": 3,
    "target_quaternion": 4, "rel_position": 3, "rel_rotvec": 3, "command": 6, "qp_ok": None,
    "qp_time": None, "violations": None,
}
JSON_ATTRS = ("scenario", "events", "summary", "simulator_settings")


@reader
def read_rollout(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and attributes (JSON ones decoded) of a rollout file, checked.

    Every array of :data:`COLUMNS` must be there, finite, with one row per step of ``time``
    (strictly increasing, at least one step); a damaged file raises :class:`DsmpError`.
    """
    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        arrays = {name: read_array(f, name, path) for name in COLUMNS}
        arrays.update({name: read_array(f, name, path) for name in PHYSICS_COLUMNS
                       if name in f})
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
        attrs["provenance"] = provenance_of(f, _damaged(path))
    _check_shapes(arrays, path)
    _check_attrs(attrs, path)
    return arrays, attrs


SUMMARY_NUMBERS = ("duration_s", "final_position_error_m", "final_orientation_error_deg")
SUMMARY_COUNTS = ("steps", "qp_failures", "joint_limit_violations")


def _damaged(path: str | Path) -> Damaged:
    return lambda what: DsmpError(f"attribute {what}; the file is damaged", path)


def _check_attrs(attrs: dict[str, Any], path: str | Path) -> None:
    """The attributes later steps compute with: types, ranges, and the events and scenario
    parsed again by the scenario format's own checks."""
    from dsmp.sim.scenario import APPLIED_KEYS, scenario_from_dict

    damaged = _damaged(path)
    for key in ("robot", "ee_frame", "qp_solver"):
        if key in attrs:
            typed_value(attrs[key], key, "string", damaged)
    if attrs.get("simulator", "kinematic") not in SIMULATORS:
        raise damaged(f"'simulator' is {attrs.get('simulator')!r}, not one of "
                      f"{', '.join(SIMULATORS)}")
    if "simulator_settings" in attrs and not isinstance(attrs["simulator_settings"], dict):
        raise damaged("'simulator_settings' is not a table")
    if not finite_number(attrs.get("dt"), 0.0) or attrs["dt"] <= 0:
        raise damaged("'dt' is not a positive number")
    if not finite_number(attrs.get("motor_lag", 0.0), 0.0):
        raise damaged("'motor_lag' is not a number >= 0")
    for key, allowed in (("ik", IK_KINDS), ("coupling", ("coupled", "sequential"))):
        if attrs.get(key) not in allowed:
            raise damaged(f"'{key}' is {attrs.get(key)!r}, not one of {', '.join(allowed)}")
    for key in ("position_only", "planar"):
        if key in attrs:
            typed_value(attrs[key], key, "boolean", damaged)
    for key in ("position_tolerance", "orientation_tolerance"):
        if key in attrs and not (finite_number(attrs[key]) and attrs[key] > 0):
            raise damaged(f"'{key}' is not a positive number")
    summary = attrs.get("summary")
    if not (isinstance(summary, dict)
            and all(finite_number(summary.get(k), 0.0) for k in SUMMARY_NUMBERS)
            and all(isinstance(summary.get(k), int) and summary[k] >= 0 for k in SUMMARY_COUNTS)
            and isinstance(summary.get("converged"), bool)
            and (summary.get("converged_time_s") is None
                 or finite_number(summary["converged_time_s"], 0.0))):
        raise damaged("'summary' is not a rollout summary")
    scenario, events = attrs.get("scenario"), attrs.get("events")
    if not (isinstance(events, list) and all(isinstance(e, dict) and finite_number(
            e.get("applied_at"), 0.0) for e in events)):
        raise damaged("'events' is not a list of applied events")
    try:
        if scenario is not None:
            if not isinstance(scenario, dict):
                raise damaged("'scenario' is not a scenario")
            scenario_from_dict(scenario)
        scenario_from_dict({"event": [{k: v for k, v in e.items() if k not in APPLIED_KEYS}
                                      for e in events]})
    except DsmpError as exc:
        raise damaged(f"'scenario' or 'events' does not parse ({exc.message})") from None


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
    for name in ("ee_quaternion", "target_quaternion"):  # dsmp writes unit quaternions
        norms = np.linalg.norm(arrays[name], axis=1)
        if len(norms) and not np.all(np.abs(norms - 1.0) <= UNIT_TOLERANCE):
            row = int(np.argmax(np.abs(norms - 1.0)))
            raise DsmpError(f"'/{name}' row {row} has norm {norms[row]:.4g}, not a unit "
                            "quaternion; the file is damaged", path)
    flags = arrays["qp_ok"]
    if not np.all((flags == 0) | (flags == 1)):
        raise DsmpError("'/qp_ok' holds values other than 0 and 1 (one flag per step); the file "
                        "is damaged", path)
    for name, width in PHYSICS_COLUMNS.items():  # a simulated arm's, when present
        if name not in arrays:
            continue
        a = arrays[name]
        ok = (a.shape == (len(t),) if width is None else
              a.ndim == 2 and a.shape[0] == len(t) and (width == 0 or a.shape[1] == width))
        if not ok:
            raise DsmpError(f"'/{name}' has shape {a.shape}; expected one row per step like "
                            "'/time'; the file is damaged", path)
