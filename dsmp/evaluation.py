"""Metrics of recorded rollouts (``dsmp evaluate ROLLOUT.h5...``; schema
``schemas/metrics.schema.json``).

Numerics (:func:`rollout_metrics`, :func:`aggregate` and the small helpers they use) are pure
functions of the arrays and attributes :func:`dsmp.formats.rollout.read_rollout` returns;
file handling is in :func:`evaluate_rollouts` only.  Units are SI (m, s, rad) except where a
key says otherwise (``_deg``, ``_us``).

Definitions (``e_p(t) = |rel_position(t)|`` is the position error, the end effector's
distance from the target in m; ``e_r(t) = |rel_rotvec(t)|`` the orientation error, the angle of
the relative rotation in rad; a rollout recorded with ``position_only`` ignores ``e_r``
everywhere below):

* **within tolerance** at a sample: ``e_p <= pos_tol`` and ``e_r <= ori_tol``.  **success**:
  within tolerance at the last sample.
* **time to converge** (``converge_time_s``, on the rollout's clock): the first sample time
  ``t_k >= T_end`` (``T_end`` the end of the last event, 0 without events) such that every
  sample from ``k`` to the end is within tolerance; ``None`` if the last sample is not.
* **jumps**: instantaneous events teleport the state at the step they are applied at
  (``push`` and ``joint_push`` move the end effector, ``target_shift`` moves the target).
  The finite-difference interval that ends at such a step is not motion of the controller and
  is left out of every difference below (world jumps for ``ee_position``; world and target
  jumps for ``rel_position``).
* **path length**: ``sum_k |p_{k+1} - p_k|`` of ``ee_position`` (world) over the kept
  intervals; **speed** ``|p_{k+1} - p_k| / (t_{k+1} - t_k)``: its maximum and mean over the
  kept intervals.
* **smoothness**: the mean squared jerk ``(1/K) sum_k |j_k|^2`` in m^2/s^6, with
  ``j_k = (p_{k+3} - 3 p_{k+2} + 3 p_{k+1} - p_k) / dt^3`` the third forward difference on
  the uniform time grid (``dt`` the median sample period), over the ``K`` stencils that span
  no jump.  Exact for a cubic: ``p = a t^3`` gives ``j = 6 a``.
* **joint-limit margin** of a bounded joint: ``min_t min(theta - lower, upper - theta)`` (rad,
  or m for a prismatic joint; negative when the limit was crossed); the overall margins are
  the minimum over the bounded revolute joints (``min_margin_rad``) and, apart, over the
  prismatic ones (``min_margin_m``): a metre and a radian are not compared.  ``violations``
  is the sum of the per-step ``violations`` array (joints outside their limits, summed over
  steps).
* **time to recover** from an event: with ``t_end`` its end (``applied_at + duration`` for
  ``target_motion``, ``hold``, ``sensor_noise``; ``applied_at`` for the instantaneous ones)
  and the references ``e_p^ref = max(e_p(t_before), pos_tol)``, ``e_r^ref = max(e_r(t_before),
  ori_tol)`` where ``t_before`` is the last sample before ``applied_at``: ``t_k - t_end`` for
  the first sample ``t_k >= t_end`` with ``e_p <= e_p^ref`` and ``e_r <= e_r^ref``; ``None`` if
  no such sample (the rollout ended first).  An event applied at the first sample has no
  sample before it; its references are the tolerances (recovery = reaching the target).
* **QP**: ``failures`` = steps with ``qp_ok == 0`` (each of them sent the zero-velocity safe
  fallback); ``fallback_episodes`` = maximal runs of consecutive such steps; solve-time
  percentiles (linear interpolation, ``numpy.percentile``) in microseconds over the steps with
  ``qp_time > 0`` (``None`` when there are none, e.g. the ideal end effector).
* **against a dataset** (positions in the target frame, the DS state), the imitation
  measures a person reads: the rollout up to its arrival (``converge_time_s``; the whole
  rollout if it never converged: waiting at the target afterwards would dilute the mean) is
  compared with each demonstration by :func:`dsmp.metrics.imitation_distance` (both
  resampled by time at one period, the longer to 1000 points, then paired by DTW):
  ``path_distance_m``, the mean distance between paired points, and
  ``orientation_distance_deg``, the same pairs' mean rotation angle, for the nearest
  demonstration (smallest path distance, ``closest_demo``; every one in ``per_demo``);
  ``duration_ratio`` = ``converge_time_s`` / that demonstration's own time to converge to
  its last pose within the same tolerances (:func:`demo_arrival`; 1: on time).
  **Held out** (``--held-out DATASET.h5``, demonstrations kept out of the fit): the rollout
  against the held-out demonstration whose first position is nearest to the rollout's start,
  and that demonstration against its nearest training demonstration, the demo-to-demo floor
  (the smallest path distance and, separately, the smallest orientation distance over the
  training demonstrations): ``path_distance_ratio`` and ``orientation_distance_ratio``, the
  rollout's measure over the floor (1: as close as another demonstration is).
  **Rollout-side velocity RMSE and e_dot**: the LASA
  benchmark evaluates the model's field at the demonstrated states; a rollout file holds no
  model, so here the rollout's own velocity in the target frame,
  ``(x_{k+1} - x_k) / (t_{k+1} - t_k)`` at state ``x_k`` (kept intervals up to the arrival),
  is compared with the demonstrated velocity of the demonstration sample nearest to ``x_k``
  in position (over all demonstrations), by :func:`dsmp.metrics.velocity_rmse` and
  :func:`dsmp.metrics.direction_error`.  It measures how closely the closed loop moves like
  the demonstrations where it goes, perturbations included (a hold counts as a zero velocity).
  The **swept error area** (:func:`dsmp.metrics.swept_area`, m^2) between the path,
  subsampled to the demonstrations' sample period (every ``s``-th sample, ``s = round(median
  demo period / dt)``, the last kept), and the closest demonstration is given for planar
  tasks only: 2-D positions, or 3-D demonstrations whose z extent is zero (the rollout's z
  is then dropped); else ``None``.

Every float in a report is finite: NaN and infinities become ``None``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from dsmp.errors import DsmpError
from dsmp.jsontext import dumps, json_ready
from dsmp.metrics import (
    Imitation,
    direction_error,
    imitation_distance,
    swept_area,
    velocity_rmse,
)

if TYPE_CHECKING:  # pragma: no cover
    from dsmp.demonstrations import Demonstration
    from dsmp.formats.dataset import Dataset
    from dsmp.sim.kinematics import ArmKinematics

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SCALAR_METRICS",
    "aggregate",
    "evaluate_rollouts",
    "event_size",
    "fallback_episodes",
    "format_csv",
    "format_json",
    "format_table",
    "joint_limit_margins",
    "mean_squared_jerk",
    "path_length",
    "qp_time_percentiles",
    "recovery_time",
    "rollout_metrics",
    "time_to_converge",
]

FORMAT = "dsmp-metrics"
FORMAT_VERSION = 2  # 2: imitation measures in the unit they read in (the DTW sums went)
DEFAULT_POSITION_TOLERANCE = 2e-3  # m, as the reproduction loop
DEFAULT_ORIENTATION_TOLERANCE = math.radians(1.0)  # rad
TIME_EPS = 1e-9  # s: sample times and event times are compared with this slack
PLANAR_EXTENT = 1e-9  # m: demonstrations with a z extent up to this are planar

INSTANT_EVENTS = ("push", "joint_push", "target_shift")
WORLD_JUMPS = ("push", "joint_push")  # events that move the end effector in the world
RELATIVE_JUMPS = ("push", "joint_push", "target_shift")  # ... or relative to the target
# events that constrain the motion without disturbing it (an obstacle stays to the end): no
# recovery time, not counted among the unrecovered
CONSTRAINTS = ("obstacle",)

# (column, path in a rollout entry, worst direction, unit): every numeric scalar of a rollout
# entry; drives aggregate() and format_csv().  "max": larger is worse (errors, times, counts,
# effort); "min": smaller is worse (margins).
SCALAR_METRICS: tuple[tuple[str, tuple[str, ...], str, str], ...] = (
    ("final_position_error_m", ("final_position_error_m",), "max", "m"),
    ("final_orientation_error_deg", ("final_orientation_error_deg",), "max", "deg"),
    ("converge_time_s", ("converge_time_s",), "max", "s"),
    ("duration_s", ("duration_s",), "max", "s"),
    ("worst_recovery_time_s", ("worst_recovery_time_s",), "max", "s"),
    ("unrecovered_events", ("unrecovered_events",), "max", "count"),
    ("motion.path_length_m", ("motion", "path_length_m"), "max", "m"),
    ("motion.peak_speed_m_s", ("motion", "peak_speed_m_s"), "max", "m/s"),
    ("motion.mean_speed_m_s", ("motion", "mean_speed_m_s"), "max", "m/s"),
    ("motion.mean_squared_jerk_m2_s6", ("motion", "mean_squared_jerk_m2_s6"), "max",
     "m^2/s^6"),
    ("joint_limits.min_margin_rad", ("joint_limits", "min_margin_rad"), "min", "rad"),
    ("joint_limits.min_margin_m", ("joint_limits", "min_margin_m"), "min", "m"),
    ("joint_limits.violations", ("joint_limits", "violations"), "max", "count"),
    ("qp.failures", ("qp", "failures"), "max", "count"),
    ("qp.fallback_episodes", ("qp", "fallback_episodes"), "max", "count"),
    ("qp.time_us.p50", ("qp", "time_us", "p50"), "max", "us"),
    ("qp.time_us.p90", ("qp", "time_us", "p90"), "max", "us"),
    ("qp.time_us.p99", ("qp", "time_us", "p99"), "max", "us"),
    ("qp.time_us.max", ("qp", "time_us", "max"), "max", "us"),
    ("dataset.path_distance_m", ("dataset", "path_distance_m"), "max", "m"),
    ("dataset.orientation_distance_deg", ("dataset", "orientation_distance_deg"), "max", "deg"),
    ("dataset.duration_ratio", ("dataset", "duration_ratio"), "max", "1"),
    ("dataset.velocity_rmse_m_s", ("dataset", "velocity_rmse_m_s"), "max", "m/s"),
    ("dataset.direction_error", ("dataset", "direction_error"), "max", "1"),
    ("dataset.swept_area_m2", ("dataset", "swept_area_m2"), "max", "m^2"),
    ("held_out.path_distance_ratio", ("dataset", "held_out", "path_distance_ratio"), "max", "1"),
    ("held_out.orientation_distance_ratio",
     ("dataset", "held_out", "orientation_distance_ratio"), "max", "1"),
)


# ---------------------------------------------------------------------------------------------
# Small numerics
# ---------------------------------------------------------------------------------------------

def _finite(x: Any) -> float | None:
    """``float(x)``, or ``None`` if it is None, NaN or infinite."""
    if x is None:
        return None
    value = float(x)
    return value if math.isfinite(value) else None


def _sample_index(time: np.ndarray, t: float) -> int:
    """Index of the first sample with ``time >= t`` (up to :data:`TIME_EPS`); ``len(time)``
    if none."""
    return int(np.searchsorted(time, t - TIME_EPS, side="left"))


def path_length(points: ArrayLike, keep: ArrayLike | None = None) -> float:
    """``sum_k |p_{k+1} - p_k|`` over the intervals ``k`` with ``keep[k]`` (all by default)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return 0.0
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if keep is not None:
        steps = steps[np.asarray(keep, dtype=bool)]
    return float(steps.sum())


def mean_squared_jerk(points: ArrayLike, dt: float, keep: ArrayLike | None = None
                      ) -> float | None:
    """``(1/K) sum_k |j_k|^2`` with ``j_k = (p_{k+3} - 3 p_{k+2} + 3 p_{k+1} - p_k) / dt^3``.

    ``keep`` (length ``N - 1``) marks the usable intervals; a stencil ``k`` needs intervals
    ``k, k+1, k+2``.  Units: (length/s^3)^2.  ``None`` with fewer than 4 samples or no usable
    stencil.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p[:, None]
    if len(p) < 4:
        return None
    jerk = (p[3:] - 3.0 * p[2:-1] + 3.0 * p[1:-2] - p[:-3]) / dt ** 3
    ok = np.ones(len(jerk), dtype=bool)
    if keep is not None:
        k = np.asarray(keep, dtype=bool)
        ok = k[:-2] & k[1:-1] & k[2:]
    if not ok.any():
        return None
    return float(np.mean(np.einsum("ij,ij->i", jerk[ok], jerk[ok])))


def _within(e_p: np.ndarray, e_r: np.ndarray | None, pos_tol: float,
            ori_tol: float) -> np.ndarray:
    ok = e_p <= pos_tol
    if e_r is not None:
        ok &= e_r <= ori_tol
    return ok


def time_to_converge(time: ArrayLike, e_p: ArrayLike, e_r: ArrayLike | None, pos_tol: float,
                     ori_tol: float, after: float = 0.0) -> float | None:
    """First sample time ``t_k >= after`` from which ``e_p <= pos_tol`` and ``e_r <= ori_tol``
    hold at every later sample; ``None`` if the last sample is outside.  ``e_r=None``: the
    orientation is ignored."""
    t = np.asarray(time, dtype=float)
    ok = _within(np.asarray(e_p, float), None if e_r is None else np.asarray(e_r, float),
                 pos_tol, ori_tol)
    bad = np.flatnonzero(~ok)
    k = max(_sample_index(t, after), int(bad[-1]) + 1 if len(bad) else 0)
    return float(t[k]) if k < len(t) else None


def recovery_time(time: ArrayLike, e_p: ArrayLike, e_r: ArrayLike | None, applied_at: float,
                  end: float, pos_tol: float, ori_tol: float) -> dict[str, Any]:
    """Time to recover from one event (module docstring): ``t_k - end`` for the first sample
    ``t_k >= end`` with ``e_p <= max(e_p(t_before), pos_tol)`` and ``e_r <= max(e_r(t_before),
    ori_tol)``, ``t_before`` the last sample before ``applied_at`` (the tolerances alone if
    there is none).

    Returns ``{"recovery_time_s", "recovered_at_s", "reference_position_error_m",
    "reference_orientation_error_rad", "peak_position_error_m", "peak_orientation_error_rad"}``,
    the peaks over the samples from ``applied_at`` until recovery (or the end); ``None`` where
    undefined.  ``e_r=None``: the orientation is ignored.
    """
    t = np.asarray(time, dtype=float)
    ep = np.asarray(e_p, dtype=float)
    er = None if e_r is None else np.asarray(e_r, dtype=float)
    if len(t) == 0:
        raise ValueError("no samples")
    applied = _sample_index(t, applied_at)
    ref_p, ref_r = pos_tol, ori_tol
    if applied > 0:
        ref_p = max(float(ep[applied - 1]), pos_tol)
        if er is not None:
            ref_r = max(float(er[applied - 1]), ori_tol)
    start = _sample_index(t, end)
    hit = None
    if start < len(t):
        ok = _within(ep[start:], None if er is None else er[start:], ref_p, ref_r)
        idx = np.flatnonzero(ok)
        if len(idx):
            hit = start + int(idx[0])
    first = min(applied, len(t) - 1)
    span = slice(first, max(hit if hit is not None else len(t) - 1, first) + 1)
    return {
        "recovery_time_s": None if hit is None else max(0.0, float(t[hit]) - end),
        "recovered_at_s": None if hit is None else float(t[hit]),
        "reference_position_error_m": ref_p,
        "reference_orientation_error_rad": None if er is None else ref_r,
        "peak_position_error_m": float(np.max(ep[span])),
        "peak_orientation_error_rad": None if er is None else float(np.max(er[span])),
    }


def joint_limit_margins(theta: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                        bounded: ArrayLike) -> tuple[np.ndarray, float | None]:
    """Per joint ``min_t min(theta_i(t) - lower_i, upper_i - theta_i(t))`` (NaN where
    unbounded) and the minimum over bounded joints (``None`` if there are none).

    ``theta``: (T, n) joint positions; ``lower``, ``upper``, ``bounded``: (n,).
    """
    th = np.asarray(theta, dtype=float)
    if th.ndim == 1:
        th = th[:, None]
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    b = np.asarray(bounded, dtype=bool)
    margins = np.full(th.shape[1], np.nan)
    if b.any() and len(th):
        margins[b] = np.min(np.minimum(th[:, b] - lo[b], hi[b] - th[:, b]), axis=0)
    overall = float(np.min(margins[b])) if b.any() and len(th) else None
    return margins, overall


def fallback_episodes(qp_ok: ArrayLike) -> int:
    """Number of maximal runs of consecutive steps with ``qp_ok == 0``."""
    failed = np.asarray(qp_ok).astype(int) == 0
    if not failed.any():
        return 0
    return int(failed[0]) + int(np.sum(failed[1:] & ~failed[:-1]))


def qp_time_percentiles(qp_time: ArrayLike) -> dict[str, float | None]:
    """``p50, p90, p99, max`` of the solve times (s) of the steps with ``qp_time > 0``, in
    microseconds (``numpy.percentile``, linear interpolation); all ``None`` if no step was
    timed."""
    times = np.asarray(qp_time, dtype=float)
    times = times[np.isfinite(times) & (times > 0)]
    keys = (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("max", 100.0))
    if len(times) == 0:
        return {k: None for k, _ in keys}
    return {k: float(np.percentile(times, q)) * 1e6 for k, q in keys}


def _norm(value: Any) -> float:
    return float(np.linalg.norm(np.asarray(value if value is not None else 0.0, dtype=float)))


def event_size(event: dict[str, Any]) -> dict[str, float]:
    """Size of the disturbance of one applied event (its own fields, SI units, angles in deg).

    push, target_shift: ``displacement_m = |displacement|``, ``rotation_deg = |rotation|``
    (a push given as an impulse adds ``impulse_Ns``, ``angular_impulse_Nms``, the norms);
    joint_push: ``delta_rad = |delta|`` (``delta_m`` for a prismatic joint); target_motion:
    ``speed_m_s = |velocity|``, ``distance_m = |velocity| duration``,
    ``angular_speed_deg_s = |angular_velocity|``, ``rotation_deg = |angular_velocity| duration``;
    hold: ``duration_s``; sensor_noise: ``position_std_m``, ``angle_std_deg``.  Unknown: ``{}``.
    """
    kind = event.get("type")
    duration = float(event.get("duration", 0.0) or 0.0)
    if kind in ("push", "target_shift"):
        size = {"displacement_m": _norm(event.get("displacement")),
                "rotation_deg": math.degrees(_norm(event.get("rotation")))}
        if "impulse_Ns" in event or "angular_impulse_Nms" in event:  # an impulse push
            size["impulse_Ns"] = _norm(event.get("impulse_Ns"))
            size["angular_impulse_Nms"] = _norm(event.get("angular_impulse_Nms"))
        if "realised_displacement" in event:  # what the arm made of it (a stop may cut it)
            size["realised_displacement_m"] = _norm(event.get("realised_displacement"))
            size["realised_rotation_deg"] = math.degrees(_norm(event.get("realised_rotation")))
        return size
    if kind == "joint_push":  # in its joint's unit (recorded since this release; rad before)
        unit = "m" if event.get("unit") == "m" else "rad"
        return {f"delta_{unit}": abs(float(event.get("delta", 0.0)))}
    if kind == "target_motion":
        speed = _norm(event.get("velocity"))
        turn = _norm(event.get("angular_velocity"))
        return {"speed_m_s": speed, "distance_m": speed * duration,
                "angular_speed_deg_s": math.degrees(turn),
                "rotation_deg": math.degrees(turn * duration)}
    if kind == "hold":
        return {"duration_s": duration}
    if kind == "sensor_noise":
        return {"position_std_m": float(event.get("position_std", 0.0)),
                "angle_std_deg": math.degrees(float(event.get("angle_std", 0.0)))}
    return {}


def _event_end(event: dict[str, Any], spans: dict[tuple[float, str], float] | None = None
               ) -> float:
    """When an event ends: an instantaneous one where it was applied, unless the simulated
    arm took time to make it (``spans``: a MuJoCo push carried out over ``duration_s``, an
    impulse over ``pulse_s``, by ``(applied_at, type)``); an interval event after its
    duration."""
    applied = float(event.get("applied_at", event.get("time", 0.0)))
    if event.get("type") in INSTANT_EVENTS:
        return applied + (spans or {}).get((applied, str(event.get("type"))), 0.0)
    return applied + float(event.get("duration", 0.0) or 0.0)


def _realised_spans(attrs: dict[str, Any]) -> dict[tuple[float, str], float]:
    """How long the simulated arm took to make each push (``simulator_settings``'s
    ``perturbations``, as the MuJoCo loop records them): ``{(applied_at, type): s}``."""
    settings = attrs.get("simulator_settings")
    spans: dict[tuple[float, str], float] = {}
    if not isinstance(settings, dict):
        return spans
    for record in settings.get("perturbations") or []:
        if not isinstance(record, dict):
            continue
        span = record.get("duration_s", record.get("pulse_s"))
        applied = record.get("applied_at")
        if (isinstance(span, int | float) and math.isfinite(span) and span > 0
                and isinstance(applied, int | float) and math.isfinite(applied)):
            spans[(float(applied), str(record.get("type", "")))] = float(span)
    return spans


def _jump_mask(time: np.ndarray, events: Sequence[dict[str, Any]],
               kinds: tuple[str, ...]) -> np.ndarray:
    """``keep`` over the ``T - 1`` intervals: False for an interval ending at a step where an
    instantaneous event of ``kinds`` was applied."""
    keep = np.ones(max(len(time) - 1, 0), dtype=bool)
    for e in events:
        if e.get("type") in kinds:
            j = _sample_index(time, float(e.get("applied_at", e.get("time", 0.0))))
            if 0 < j < len(time):
                keep[j - 1] = False
    return keep


# ---------------------------------------------------------------------------------------------
# One rollout
# ---------------------------------------------------------------------------------------------

def _motion(time: np.ndarray, position: np.ndarray, keep: np.ndarray) -> dict[str, Any]:
    dt = float(np.median(np.diff(time))) if len(time) > 1 else None
    out: dict[str, Any] = {"path_length_m": path_length(position, keep), "peak_speed_m_s": None,
                           "mean_speed_m_s": None, "mean_squared_jerk_m2_s6": None}
    if len(time) < 2:
        return out
    speed = np.linalg.norm(np.diff(position, axis=0), axis=1) / np.diff(time)
    if keep.any():
        out["peak_speed_m_s"] = float(np.max(speed[keep]))
        out["mean_speed_m_s"] = float(np.mean(speed[keep]))
    if dt is not None and dt > 0:
        out["mean_squared_jerk_m2_s6"] = mean_squared_jerk(position, dt, keep)
    return out


def _joint_block(arrays: dict[str, np.ndarray], joints: ArmKinematics | None,
                 note: str | None) -> dict[str, Any]:
    """Joint-limit margins, each joint in its own unit: revolute joints in rad
    (``min_margin_rad``), prismatic ones in m (``min_margin_m``), never mixed in one minimum."""
    out: dict[str, Any] = {"available": False, "note": note, "min_margin_rad": None,
                           "min_margin_joint": None, "min_margin_m": None,
                           "min_margin_m_joint": None, "joints": [],
                           "violations": int(np.sum(arrays["violations"]))}
    if joints is None:
        if out["note"] is None:
            out["note"] = "no joint model given; joint-limit margins skipped"
        return out
    q = np.asarray(arrays["q"], dtype=float)
    theta = np.array([joints.theta(row) for row in q]).reshape(len(q), joints.nv)
    space = joints.joints
    margins, _ = joint_limit_margins(theta, space.lower, space.upper, space.bounded)
    units = list(getattr(joints, "units", None) or ["rad"] * joints.nv)
    names = [f"v{i}" for i in range(joints.nv)]
    for j, name in enumerate(joints.joint_names):
        i = joints.joint_velocity_index(j)
        if 0 <= i < joints.nv:
            names[i] = name
    out["available"] = True
    out["joints"] = [{"index": i, "name": names[i], "unit": units[i],
                      "lower": float(space.lower[i]), "upper": float(space.upper[i]),
                      "min_margin": float(margins[i])}
                     for i in range(joints.nv) if space.bounded[i]]
    for unit, value_key, joint_key in (("rad", "min_margin_rad", "min_margin_joint"),
                                       ("m", "min_margin_m", "min_margin_m_joint")):
        of_unit = [i for i in range(joints.nv) if space.bounded[i] and units[i] == unit]
        if of_unit:
            k = min(of_unit, key=lambda i: (float(margins[i]), i))
            out[value_key], out[joint_key] = float(margins[k]), names[k]
    if not out["joints"] and out["note"] is None:
        out["note"] = "the robot has no bounded joints"
    return out


def _qp_block(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    qp_ok = np.asarray(arrays["qp_ok"])
    qp_time = np.asarray(arrays["qp_time"], dtype=float)
    return {"failures": int(np.sum(qp_ok.astype(int) == 0)),
            "fallback_episodes": fallback_episodes(qp_ok),
            "timed_steps": int(np.sum(np.isfinite(qp_time) & (qp_time > 0))),
            "time_us": qp_time_percentiles(qp_time)}


def _compare_with(time: np.ndarray, rel: np.ndarray, quat: np.ndarray | None,
                  demo: Demonstration) -> Imitation:
    """:func:`dsmp.metrics.imitation_distance` of the rollout part ``(time, rel, quat)`` and
    one demonstration (orientation when both have it)."""
    q_demo = demo.quaternion if quat is not None else None
    return imitation_distance(time, rel, demo.t, demo.position,
                              quat if q_demo is not None else None, q_demo)


def demo_arrival(demo: Demonstration, pos_tol: float, ori_tol: float,
                 orientation: bool = True) -> float:
    """The demonstration's own time to converge: :func:`time_to_converge` of its distance to
    its last position and (with ``orientation``) its angle to its last orientation, within
    the rollout's tolerances, from its first sample; so a still tail kept by the trim does
    not count (its whole duration if it moves to the end)."""
    t = np.asarray(demo.t, dtype=float)
    if len(t) < 2:
        return 0.0
    e_p = np.linalg.norm(demo.position - demo.position[-1], axis=1)
    e_r = None
    if orientation and demo.quaternion is not None:
        dots = np.clip(np.abs(demo.quaternion @ demo.quaternion[-1]), 0.0, 1.0)
        e_r = 2.0 * np.arccos(dots)
    arrived = time_to_converge(t, e_p, e_r, pos_tol, ori_tol)
    return float((t[-1] if arrived is None else arrived) - t[0])


def _duration_ratio(arrival: float | None, demo: Demonstration, tolerances: tuple[float, float],
                    orientation: bool) -> float | None:
    """``arrival`` over the demonstration's own arrival (:func:`demo_arrival`)."""
    demo_time = demo_arrival(demo, *tolerances, orientation=orientation)
    return None if arrival is None or demo_time <= 0 else arrival / demo_time


FLOOR_RESOLUTION = {"m": 1e-9, "rad": 1e-6}  # a floor below this: the demo is a training one


def _ratio(value: float | None, floor: float | None, unit: str) -> float | None:
    """``value / floor``; ``None`` when either is missing or the floor is below resolution (a
    held-out demonstration that is also a training one has no floor to speak of)."""
    if value is None or floor is None or floor <= FLOOR_RESOLUTION[unit]:
        return None
    return value / floor


FloorCache = dict[tuple[str, bool], tuple[float, float | None]]


def _held_out_block(start: np.ndarray, time: np.ndarray, rel: np.ndarray,
                    quat: np.ndarray | None, arrival: float | None, held_out: Dataset,
                    training: list[Demonstration], floors: FloorCache,
                    tolerances: tuple[float, float]) -> dict[str, Any]:
    """The rollout against the held-out demonstration that starts nearest to it, and that
    demonstration against its nearest training demonstration (the floor; computed once per
    held-out demonstration into ``floors``, shared by the rollouts of one report)."""
    where = held_out.path or None
    tests = [d for d in held_out.demos if d.position is not None and len(d.position)]
    if not tests:
        raise DsmpError("the held-out dataset holds no demonstrated positions", where)
    if held_out.position_dim != rel.shape[1]:
        raise DsmpError(f"the held-out dataset holds {held_out.position_dim}-D positions but "
                        f"the rollouts' are {rel.shape[1]}-D; give held-out demonstrations of "
                        "the same task", where)
    test = tests[int(np.argmin([np.linalg.norm(d.position[0] - start) for d in tests]))]
    own = _compare_with(time, rel, quat, test)
    key = (test.name, quat is not None)
    if key not in floors:
        q_test = test.quaternion if quat is not None else None
        pairs = [imitation_distance(test.t, test.position, d.t, d.position, q_test,
                                    d.quaternion if q_test is not None else None)
                 for d in training]
        angles = [f.orientation_distance for f in pairs if f.orientation_distance is not None]
        floors[key] = (min(f.path_distance for f in pairs), min(angles) if angles else None)
    floor_p, floor_r = floors[key]
    own_r = own.orientation_distance
    return {
        "demo": test.name,
        "demo_source": f"{test.source}#{test.source_demo_id}",
        "start_gap_m": float(np.linalg.norm(test.position[0] - start)),
        "path_distance_m": own.path_distance,
        "orientation_distance_deg": _deg(own_r),
        "duration_ratio": _duration_ratio(arrival, test, tolerances, quat is not None),
        "floor_path_distance_m": floor_p,
        "floor_orientation_distance_deg": _deg(floor_r),
        "path_distance_ratio": _ratio(own.path_distance, floor_p, "m"),
        "orientation_distance_ratio": _ratio(own_r, floor_r, "rad"),
    }


def _dataset_block(time: np.ndarray, rel: np.ndarray, rel_rotvec: np.ndarray | None,
                   keep: np.ndarray, arrival: float | None, dataset: Dataset,
                   tolerances: tuple[float, float], held_out: Dataset | None = None,
                   floors: FloorCache | None = None) -> dict[str, Any]:
    from scipy.spatial import cKDTree

    from dsmp.rotations import rotvec_to_quat

    dim = rel.shape[1]
    where = dataset.path or None
    if dataset.position_dim != dim:
        what = ("has no positions (orientation only)" if dataset.position_dim == 0
                else f"holds {dataset.position_dim}-D positions")
        raise DsmpError(f"the dataset {what} but the rollouts' positions (rel_position) are "
                        f"{dim}-D; give the dataset of the task the model was fitted on", where)
    demos = [d for d in dataset.demos if d.position is not None and len(d.position)]
    if not demos:
        raise DsmpError("the dataset holds no demonstrated positions to compare with", where)
    # the motion up to its arrival (the rest waits at the target and would dilute the mean)
    end = len(time) if arrival is None else int(np.searchsorted(time, arrival - TIME_EPS)) + 1
    end = max(2, min(end, len(time))) if len(time) > 1 else 1
    quat = None
    if rel_rotvec is not None and dataset.has_orientation:
        quat = rotvec_to_quat(rel_rotvec[:end])
    scores = [_compare_with(time[:end], rel[:end], quat, d) for d in demos]
    best = int(np.argmin([s.path_distance for s in scores]))
    nearest = scores[best]
    dt = float(np.median(np.diff(time))) if len(time) > 1 else 0.0
    periods = np.concatenate([np.diff(d.t) for d in demos if len(d.t) > 1] or [np.zeros(0)])
    stride = 1
    if dt > 0 and len(periods):
        stride = max(1, round(float(np.median(periods)) / dt))
    idx = np.arange(0, end, stride)
    if idx[-1] != end - 1:
        idx = np.append(idx, end - 1)
    path = rel[idx]  # up to the arrival
    out: dict[str, Any] = {
        "demos": len(demos), "stride": stride,
        "compared_until_s": float(time[end - 1]),
        "per_demo": [{"demo": d.name, "path_distance_m": sc.path_distance,
                      "orientation_distance_deg": _deg(sc.orientation_distance)}
                     for d, sc in zip(demos, scores, strict=True)],
        "closest_demo": demos[best].name,
        "path_distance_m": nearest.path_distance,
        "orientation_distance_deg": _deg(nearest.orientation_distance),
        "duration_ratio": _duration_ratio(arrival, demos[best], tolerances, quat is not None),
        "velocity_samples": 0, "velocity_rmse_m_s": None, "direction_error": None,
        "planar": False, "swept_area_m2": None, "held_out": None,
    }
    with_velocity = [d for d in demos if d.velocity is not None]
    keep = keep[:end - 1]  # the intervals up to the arrival, as the path distance
    if end > 1 and keep.any() and with_velocity:
        states = rel[:end - 1][keep]
        vel = (np.diff(rel[:end], axis=0) / np.diff(time[:end])[:, None])[keep]
        ref_x = np.concatenate([d.position for d in with_velocity])
        ref_v = np.concatenate([d.velocity for d in with_velocity])
        _, nearest_sample = cKDTree(ref_x).query(states)
        out["velocity_samples"] = len(states)
        out["velocity_rmse_m_s"] = velocity_rmse(vel, ref_v[nearest_sample])
        out["direction_error"] = direction_error(vel, ref_v[nearest_sample])
    planar = dim == 2 or (dim == 3 and all(float(np.ptp(d.position[:, 2])) <= PLANAR_EXTENT
                                           for d in demos))
    out["planar"] = bool(planar)
    if planar:
        out["swept_area_m2"] = swept_area(path[:, :2], demos[best].position[:, :2])
    if held_out is not None:
        out["held_out"] = _held_out_block(rel[0], time[:end], rel[:end], quat, arrival,
                                          held_out, demos, {} if floors is None else floors,
                                          tolerances)
    return out


def rollout_metrics(arrays: dict[str, np.ndarray], attrs: dict[str, Any],
                    dataset: Dataset | None = None, joints: ArmKinematics | None = None,
                    pos_tol: float = DEFAULT_POSITION_TOLERANCE,
                    ori_tol: float = DEFAULT_ORIENTATION_TOLERANCE,
                    joints_note: str | None = None,
                    held_out: Dataset | None = None,
                    floors: FloorCache | None = None) -> dict[str, Any]:
    """Metrics of one rollout (definitions in the module docstring), JSON-ready.

    ``arrays``, ``attrs``: as :func:`dsmp.formats.rollout.read_rollout` returns them (only
    ``time``, ``q``, ``ee_position``, ``rel_position``, ``rel_rotvec``, ``qp_ok``, ``qp_time``,
    ``violations`` and the ``events`` / ``position_only`` attributes are used).  ``dataset``:
    the task's demonstrations (adds the ``dataset`` block); ``held_out``: demonstrations kept
    out of the fit (adds ``dataset.held_out``, the ratios to the demo-to-demo floor; needs
    ``dataset``); ``joints``: the robot's kinematics for joint-limit margins (``None``:
    skipped, ``joints_note`` says why); ``floors``: a dict the held-out floors are kept in
    between calls with the same datasets (each is computed once).  Tolerances in m and rad.
    """
    time = np.asarray(arrays["time"], dtype=float)
    if len(time) == 0:
        raise ValueError("the rollout holds no samples")
    rel = np.asarray(arrays["rel_position"], dtype=float)
    if rel.ndim == 1:
        rel = rel[:, None]
    ee = np.asarray(arrays["ee_position"], dtype=float)
    position_only = bool(attrs.get("position_only", False))
    e_p = np.linalg.norm(rel, axis=1)
    e_r_all = np.linalg.norm(np.asarray(arrays["rel_rotvec"], dtype=float), axis=1)
    e_r = None if position_only else e_r_all
    events = list(attrs.get("events") or [])
    spans = _realised_spans(attrs)
    last_end = max((_event_end(e, spans) for e in events), default=0.0)

    entries = []
    for i, e in enumerate(events):
        applied = float(e.get("applied_at", e.get("time", 0.0)))
        end = _event_end(e, spans)
        if e.get("type") in CONSTRAINTS:  # not a disturbance: nothing to recover from
            rec = dict.fromkeys(("recovery_time_s", "recovered_at_s",
                                 "reference_position_error_m", "reference_orientation_error_rad",
                                 "peak_position_error_m", "peak_orientation_error_rad"))
        else:
            rec = recovery_time(time, e_p, e_r, applied, end, pos_tol, ori_tol)
        entry: dict[str, Any] = {
            "index": i, "type": str(e.get("type", "")), "time_s": float(e.get("time", applied)),
            "applied_at_s": applied, "end_s": end, "size": event_size(e),
            "recovery_time_s": rec["recovery_time_s"], "recovered_at_s": rec["recovered_at_s"],
            "reference_position_error_m": rec["reference_position_error_m"],
            "reference_orientation_error_deg": _deg(rec["reference_orientation_error_rad"]),
            "peak_position_error_m": rec["peak_position_error_m"],
            "peak_orientation_error_deg": _deg(rec["peak_orientation_error_rad"]),
        }
        if "joint" in e:
            entry["joint"] = e["joint"]
        entries.append(entry)
    recovered = [x["recovery_time_s"] for x in entries if x["recovery_time_s"] is not None]
    disturbances = sum(1 for x in entries if x["type"] not in CONSTRAINTS)

    final_p, final_r = float(e_p[-1]), float(e_r_all[-1])
    success = math.isfinite(final_p) and final_p <= pos_tol
    if not position_only:
        success = success and math.isfinite(final_r) and final_r <= ori_tol
    scenario = attrs.get("scenario")
    recorded = attrs.get("summary") if isinstance(attrs.get("summary"), dict) else {}
    outcome = rollout_outcome(bool(success), recorded.get("outcome"))
    out: dict[str, Any] = {
        "robot": str(attrs.get("robot", "")),
        "ik": attrs.get("ik"),
        "coupling": attrs.get("coupling"),
        "position_only": position_only,
        "scenario": scenario.get("name") if isinstance(scenario, dict) else None,
        "steps": len(time),
        "duration_s": float(time[-1]),
        "success": bool(success),
        "outcome": outcome,
        "outcome_detail": recorded.get("outcome_detail") if outcome != "converged" else None,
        "final_position_error_m": final_p,
        # a position-only rollout never controlled its orientation: no error to report
        "final_orientation_error_deg": None if position_only else math.degrees(final_r),
        "converge_time_s": time_to_converge(time, e_p, e_r, pos_tol, ori_tol, after=last_end),
        "motion": _motion(time, ee, _jump_mask(time, events, WORLD_JUMPS)),
        "joint_limits": _joint_block(arrays, joints, joints_note),
        "events": entries,
        "worst_recovery_time_s": max(recovered) if recovered else None,
        "unrecovered_events": disturbances - len(recovered),
        "qp": _qp_block(arrays),
        "dataset": None,
    }
    if held_out is not None and dataset is None:
        raise ValueError("held-out demonstrations are compared with a floor from the training "
                         "demonstrations: give the dataset too")
    if dataset is not None:
        rotvec = None if position_only else np.asarray(arrays["rel_rotvec"], dtype=float)
        # a planar task ran on the target frame's x-y plane: compared there
        planar = bool(attrs.get("planar", False)) and rel.shape[1] == 3
        out["dataset"] = _dataset_block(time, rel[:, :2] if planar else rel, rotvec,
                                        _jump_mask(time, events, RELATIVE_JUMPS),
                                        out["converge_time_s"], dataset, (pos_tol, ori_tol),
                                        held_out, floors)
    return json_ready(out)


OUTCOME_OUTSIDE_TOLERANCE = "outside_tolerance"


def rollout_outcome(success: bool, recorded: Any) -> str:
    """Why the rollout ended, at these tolerances: ``converged`` on success, else the cause
    the rollout recorded (:data:`dsmp.sim.recovery.OUTCOMES`), ``outside_tolerance`` when it
    stopped as converged at looser tolerances than these, ``timeout`` for a rollout written
    before causes were recorded."""
    if success:
        return "converged"
    if recorded == "converged":
        return OUTCOME_OUTSIDE_TOLERANCE
    return str(recorded) if isinstance(recorded, str) and recorded else "timeout"


def outcome_counts(metrics_list: Sequence[dict[str, Any]]) -> dict[str, int]:
    """How many rollouts ended with each outcome (most frequent first)."""
    counts: dict[str, int] = {}
    for m in metrics_list:
        key = str(m.get("outcome") or ("converged" if m.get("success") else "timeout"))
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _deg(rad: float | None) -> float | None:
    return None if rad is None else math.degrees(rad)


# ---------------------------------------------------------------------------------------------
# Several rollouts
# ---------------------------------------------------------------------------------------------

def _lookup(entry: dict[str, Any], path: tuple[str, ...]) -> Any:
    value: Any = entry
    for key in path:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


def aggregate(metrics_list: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Summary over rollouts: ``count``, ``successes``, ``success_rate`` and, for every metric of
    :data:`SCALAR_METRICS`, ``{n, missing, mean, std, worst, worst_is, worst_index, unit}``.

    ``None`` values are skipped (and counted in ``missing``); ``std`` is the population
    standard deviation (``ddof = 0``); ``worst`` is the maximum or the minimum as ``worst_is``
    says, ``worst_index`` the position of that rollout in ``metrics_list`` (the first one on a
    tie).  Statistics of a metric with no values are ``None``.
    """
    count = len(metrics_list)
    successes = sum(1 for m in metrics_list if m.get("success"))
    outcomes = outcome_counts(metrics_list)
    reachable = count - outcomes.get("unreachable", 0)
    stats: dict[str, Any] = {}
    for column, path, worst_is, unit in SCALAR_METRICS:
        values, where = [], []
        for i, m in enumerate(metrics_list):
            v = _lookup(m, path)
            if isinstance(v, bool) or v is None:
                continue
            v = _finite(v)
            if v is not None:
                values.append(v)
                where.append(i)
        entry: dict[str, Any] = {"n": len(values), "missing": count - len(values),
                                 "mean": None, "std": None, "worst": None,
                                 "worst_is": worst_is, "worst_index": None, "unit": unit}
        if values:
            arr = np.array(values)
            k = int(np.argmax(arr) if worst_is == "max" else np.argmin(arr))
            entry.update(mean=float(np.mean(arr)), std=float(np.std(arr)), worst=values[k],
                         worst_index=where[k])
        stats[column] = entry
    return json_ready({"count": count, "successes": successes,
                   "success_rate": successes / count if count else None,
                   "outcomes": outcomes, "reachable": reachable,
                   "reachable_success_rate": successes / reachable if reachable else None,
                   "metrics": stats})


def rollout_kinematics(robot: str, ee_frame: Any, nq: int,
                       cache: dict[tuple[str, str | None], Any], urdf: str | None = None
                       ) -> tuple[Any, str | None]:
    """The kinematics of a rollout's robot (for joint margins and plots), or ``(None, why
    not)``: the ideal end effector has no joints, a URDF may no longer load, ``nq`` must match.
    Only a robot the registry names is loaded from what the file says; a URDF path recorded in
    a rollout is never opened by itself (the file could name any path): ``urdf``, the user's
    own ``--robot-urdf``, is loaded instead."""
    from dsmp.robots import is_named_robot
    from dsmp.sim.reproduce import IDEAL_NAMES

    if robot in IDEAL_NAMES:
        return None, f"robot '{robot}' is the ideal end effector: it has no joints"
    if not is_named_robot(robot):
        if urdf is None:
            return None, (f"robot '{robot}' is not one dsmp names; a URDF path recorded in a "
                          "rollout is not opened (give --robot-urdf FILE); joint-limit "
                          "margins skipped")
        robot = urdf
    frame = ee_frame if isinstance(ee_frame, str) and ee_frame not in ("", "-") else None
    key = (robot, frame)
    if key not in cache:
        try:
            from dsmp.robots import load_robot
            from dsmp.sim.kinematics import ArmKinematics

            cache[key] = (ArmKinematics(load_robot(robot, frame)), None)
        except (DsmpError, ValueError, OSError, ImportError) as exc:
            reason = exc.message if isinstance(exc, DsmpError) else str(exc)
            cache[key] = (None, f"robot '{robot}' could not be loaded ({reason}); joint-limit "
                                "margins skipped")
    kin, note = cache[key]
    if kin is not None and kin.nq != nq:
        return None, (f"robot '{robot}' has nq = {kin.nq} but the rollout's q has {nq} "
                      "columns; joint-limit margins skipped")
    return kin, note


def _read(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """read_rollout with rollout-specific messages for files that are not rollouts."""
    from dsmp.formats.hdf5 import reader

    return reader(_read_checked)(path)


def _read_checked(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from dsmp.formats.hdf5 import open_hdf5
    from dsmp.formats.rollout import FORMAT as ROLLOUT
    from dsmp.formats.rollout import read_rollout

    with open_hdf5(path) as f:
        fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != ROLLOUT:
        what = (f"a {fmt} file" if isinstance(fmt, str) and fmt.startswith("dsmp-")
                else "an HDF5 file but not a dsmp file (no dsmp 'format' attribute)")
        raise DsmpError(f"is {what}, not a rollout; give a file written by dsmp reproduce", path)
    return read_rollout(path)


_JOINTS_CACHE: dict[tuple[str, str | None], Any] = {}  # per process, for sweeps


def _metrics_of_files(job: tuple[list[str], Any, float, float, str | None, Any]
                      ) -> list[dict[str, Any]]:
    """The metrics of a chunk of rollout files (one sweep job)."""
    paths, dataset, pos_tol, ori_tol, urdf, held_out = job
    floors: FloorCache = {}  # the held-out floors, once for the chunk's rollouts
    out = []
    for path in paths:  # a file, or (name, arrays, attrs) of a rollout in memory
        if isinstance(path, tuple):
            path, arrays, attrs = path
        else:
            arrays, attrs = _read(path)
        q = np.asarray(arrays["q"])
        kin, note = rollout_kinematics(str(attrs.get("robot", "")), attrs.get("ee_frame"),
                                       q.shape[1] if q.ndim == 2 else 0, _JOINTS_CACHE, urdf)
        metrics = rollout_metrics(arrays, attrs, dataset, kin, pos_tol, ori_tol, note,
                                  held_out, floors)
        out.append({"file": str(path), **metrics})
    return out


def evaluate_rollouts(paths: Sequence[str | Path | tuple[str, dict[str, Any], dict[str, Any]]],
                      dataset_path: Any = None,
                      pos_tol: float = DEFAULT_POSITION_TOLERANCE,
                      ori_tol: float = DEFAULT_ORIENTATION_TOLERANCE, n_jobs: int = 1,
                      dask_address: str | None = None, robot_urdf: str | None = None,
                      held_out_path: Any = None) -> dict[str, Any]:
    """Load rollout files (and optionally the task's dataset, and demonstrations held out of
    the fit) and build the metrics report.  A rollout may be given in memory as ``(name,
    arrays, attrs)``, a dataset as a :class:`~dsmp.formats.dataset.Dataset`.

    ``{"format": "dsmp-metrics", "format_version": 1, "tolerances": {...}, "dataset": file or
    None, "rollouts": [{"file": path as given, ...}], "aggregate": {...}}``, in the order the
    files are given.  Deterministic: the same files give the same report (no timestamps),
    whatever ``n_jobs`` or ``dask_address`` (the workers then read the files: they must see
    them at the same paths).  User mistakes raise :class:`DsmpError` naming the file.
    """
    if not paths:
        raise DsmpError("no rollout files given")
    if not (math.isfinite(pos_tol) and pos_tol > 0 and math.isfinite(ori_tol) and ori_tol > 0):
        raise DsmpError(f"the tolerances must be positive, got {pos_tol!r} m and "
                        f"{ori_tol!r} rad")
    if held_out_path is not None and dataset_path is None:
        raise DsmpError("held-out demonstrations are measured against the training ones (the "
                        "floor): give --dataset too", held_out_path)
    from dsmp.formats.dataset import Dataset, read_dataset

    def loaded(given: Any) -> Any:
        return given if given is None or isinstance(given, Dataset) else read_dataset(given)

    def shown(given: Any) -> str | None:
        return given.path or "<in memory>" if isinstance(given, Dataset) else (
            None if given is None else str(given))

    dataset = loaded(dataset_path)
    held_out = None if dataset is None else loaded(held_out_path)
    names = [p if isinstance(p, tuple) else str(p) for p in paths]
    if n_jobs == 1 and not dask_address:
        rollouts = _metrics_of_files((names, dataset, pos_tol, ori_tol, robot_urdf, held_out))
    else:
        from dsmp.sweep import run_jobs

        size = max(1, math.ceil(len(names) / (4 * max(n_jobs, 1))))  # a few chunks per worker
        chunks = [(names[i:i + size], dataset, pos_tol, ori_tol, robot_urdf, held_out)
                  for i in range(0, len(names), size)]
        rollouts = [m for chunk in run_jobs(_metrics_of_files, chunks, n_jobs, dask_address,
                                            label="rollout files") for m in chunk]
    return json_ready({
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "tolerances": {"position_m": pos_tol, "orientation_rad": ori_tol,
                       "orientation_deg": math.degrees(ori_tol)},
        "dataset": shown(dataset_path),
        "held_out": shown(held_out_path),
        "rollouts": rollouts,
        "aggregate": aggregate(rollouts),
    })


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------

def format_json(report: dict[str, Any]) -> str:
    """The report as byte-stable JSON: sorted keys, 2-space indent, no NaN, final newline."""
    return dumps(report) + "\n"


CSV_LEADING = ("file", "robot", "scenario", "success", "steps", "events")


def format_csv(report: dict[str, Any]) -> str:
    """One row per rollout: ``file, robot, scenario, success, steps, events`` then the
    :data:`SCALAR_METRICS` columns in that order; empty cells for ``None``; floats in full
    precision (``repr``); ``true``/``false`` for success."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([*CSV_LEADING, *(c for c, _, _, _ in SCALAR_METRICS)])
    for r in report.get("rollouts", []):
        row = [r.get("file", ""), r.get("robot", ""), r.get("scenario") or "",
               "true" if r.get("success") else "false", r.get("steps", ""),
               len(r.get("events", []))]
        for _, path, _, _ in SCALAR_METRICS:
            v = _lookup(r, path)
            row.append("" if v is None else repr(float(v)) if isinstance(v, float) else v)
        writer.writerow(row)
    return buffer.getvalue()


def _fmt(value: Any, scale: float = 1.0, digits: int = 2, none: str = "-") -> str:
    if value is None:
        return none
    return f"{float(value) * scale:.{digits}f}"


# (heading, column of SCALAR_METRICS, scale, digits) shown by format_table
_TABLE = (
    ("pos mm", "final_position_error_m", 1e3, 2),
    ("ori deg", "final_orientation_error_deg", 1.0, 2),
    ("conv s", "converge_time_s", 1.0, 2),
    ("length m", "motion.path_length_m", 1.0, 3),
    ("margin rad", "joint_limits.min_margin_rad", 1.0, 3),
    ("recov s", "worst_recovery_time_s", 1.0, 2),
    ("QP p99 us", "qp.time_us.p99", 1.0, 0),
)
# with --dataset: how far from the nearest demonstration; with --held-out: over the floor
_IMITATION_TABLE = (
    ("dist mm", "dataset.path_distance_m", 1e3, 2),
    ("dist deg", "dataset.orientation_distance_deg", 1.0, 2),
    ("T/T_demo", "dataset.duration_ratio", 1.0, 2),
)
_HELD_OUT_TABLE = (
    ("dist/floor", "held_out.path_distance_ratio", 1.0, 2),
    ("deg/floor", "held_out.orientation_distance_ratio", 1.0, 2),
)


def _table_columns(report: dict[str, Any]) -> tuple[tuple[str, str, float, int], ...]:
    """The table's columns: the imitation ones when the report compares with demonstrations."""
    rollouts = report.get("rollouts", [])
    columns = _TABLE
    if any((r.get("joint_limits") or {}).get("min_margin_m") is not None for r in rollouts):
        columns += (("margin mm", "joint_limits.min_margin_m", 1e3, 1),)  # prismatic joints
    if any(r.get("dataset") for r in rollouts):
        columns += _IMITATION_TABLE
    if any((r.get("dataset") or {}).get("held_out") for r in rollouts):
        columns += _HELD_OUT_TABLE
    return columns


def describe_outcome(metrics: dict[str, Any]) -> str:
    """``joint_stop (joint2 lower, joint5 upper)``, ``unreachable (misses by 12.3 mm)``, ..."""
    outcome = str(metrics.get("outcome") or "timeout")
    detail = metrics.get("outcome_detail") or {}
    if outcome == "joint_stop" and detail.get("joints_at_stop"):
        stops = ", ".join(f"{j.get('joint')} {j.get('side')}" for j in detail["joints_at_stop"])
        return f"{outcome} ({stops})"
    if outcome == "unreachable" and "reach_miss_m" in detail:
        return (f"{outcome} (misses by {_fmt(detail['reach_miss_m'], 1e3)} mm, "
                f"{_fmt(math.degrees(float(detail.get('reach_miss_rad', 0.0))))} deg)")
    if outcome == "singular" and "singular_value_ratio" in detail:
        return f"{outcome} (sigma ratio {_fmt(detail['singular_value_ratio'], 1.0, 4)})"
    return outcome


def format_table(report: dict[str, Any]) -> str:
    """A plain-text table, one row per rollout (success, final errors in mm and deg, time to
    converge, path length, smallest joint-limit margin, worst recovery time, QP p99 solve
    time; against a dataset the mean distance in mm and deg from the nearest demonstration and
    the time over its duration; with held-out demonstrations those distances over the
    demo-to-demo floor), then the aggregate: success rate and mean / std / worst of those
    columns.  ``-``: not applicable; ``never``: an event the rollout did not recover from /
    never converged."""
    rollouts = report.get("rollouts", [])
    paths = {c: p for c, p, _, _ in SCALAR_METRICS}
    columns = _table_columns(report)
    heads = ["file", "ok", *(h for h, _, _, _ in columns)]
    rows = []
    for r in rollouts:
        cells = [str(r.get("file", "")), "yes" if r.get("success") else "NO"]
        for _, column, scale, digits in columns:
            value = _lookup(r, paths[column])
            if column == "converge_time_s" and value is None:
                cells.append("never")
            elif column == "worst_recovery_time_s" and r.get("unrecovered_events"):
                cells.append("never")
            else:
                cells.append(_fmt(value, scale, digits))
        rows.append(cells)
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h)
              for i, h in enumerate(heads)]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True)]
        return "  ".join([first, *rest]).rstrip()

    tol = report.get("tolerances", {})
    out = []
    if tol:
        out.append(f"tolerances: {_fmt(tol.get('position_m'), 1e3)} mm, "
                   f"{_fmt(tol.get('orientation_deg'))} deg")
    out += [line(heads), line(["-" * w for w in widths]), *(line(row) for row in rows)]
    agg = report.get("aggregate") or aggregate(rollouts)
    count = agg.get("count", 0)
    rate = agg.get("success_rate")
    out.append("")
    share = f" ({_fmt(rate, 100.0, 1)} %)" if rate is not None else ""
    out.append(f"{count} rollout{'s' if count != 1 else ''}: {agg.get('successes', 0)} "
               f"succeeded{share}")
    outcomes = agg.get("outcomes") or outcome_counts(rollouts)
    if outcomes:
        out.append("  outcomes   " + ", ".join(f"{k} {v}" for k, v in outcomes.items()))
    if outcomes.get("unreachable"):
        out.append(f"  of the {agg.get('reachable')} with a reachable target: "
                   f"{_fmt(agg.get('reachable_success_rate'), 100.0, 1)} % succeeded")
    for i, r in enumerate(rollouts):
        if not r.get("success"):
            out.append(f"  why {r.get('file', i)}: {describe_outcome(r)}")
    stats = agg.get("metrics", {})
    for head, column, scale, digits in columns:
        s = stats.get(column)
        if not s or s.get("n", 0) == 0:
            out.append(f"  {head:<10} n/a")
            continue
        worst_at = s.get("worst_index")
        where = (f" ({rollouts[worst_at].get('file', worst_at)})"
                 if worst_at is not None and worst_at < len(rollouts) else "")
        missing = f", n/a in {s['missing']}" if s.get("missing") else ""
        out.append(f"  {head:<10} mean {_fmt(s['mean'], scale, digits)}, std "
                   f"{_fmt(s['std'], scale, digits)}, worst ({s['worst_is']}) "
                   f"{_fmt(s['worst'], scale, digits)}{where}{missing}")
    out += _skipped_joint_notes(rollouts)
    return "\n".join(out) + "\n"


def _skipped_joint_notes(rollouts: list[dict[str, Any]]) -> list[str]:
    """Why the joint-limit margins are missing (``-`` in the table), once per reason: a URDF
    path not opened, a robot that did not load (the ideal end effector has no joints: no
    note)."""
    notes: dict[str, int] = {}
    for r in rollouts:
        block = r.get("joint_limits") if isinstance(r.get("joint_limits"), dict) else {}
        note = block.get("note")
        if not block.get("available") and note and str(r.get("robot")) != "none":
            notes[str(note)] = notes.get(str(note), 0) + 1
    return [f"note: {n} rollout{'s' * (n != 1)}: {note}" for note, n in notes.items()]
