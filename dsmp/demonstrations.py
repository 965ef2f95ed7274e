"""From recorded poses to the DS training data (ingest's numerics, no file handling).

For each demonstration: express the end-effector pose in the target's frame (attractor at
the origin), keep quaternion signs continuous, form the rotation vector and the paper's
axis-angle pair, differentiate with smoothed finite differences, and trim the motionless head
and tail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dsmp.derivatives import local_polynomial_derivative, window_samples
from dsmp.errors import DsmpError
from dsmp.formats.demo_csv import RawDemonstration
from dsmp.frames import orientation_in_target_frame, position_in_target_frame
from dsmp.rotations import (
    Array,
    angular_velocity,
    full_turn_continuous,
    make_continuous,
    mean_quaternion,
    quat_to_rotvec,
    rotvec_to_axis_angle,
)

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
FALLBACK_AXIS = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class IngestOptions:
    """How ingest derives velocities and trims; all recorded in the dataset file."""

    window: float = 0.15  # s, derivative window
    order: int = 2  # polynomial degree of the local fit
    trim: str = "head"  # none | head | tail | both
    still_speed: float = 0.01  # m/s
    still_angular_speed: float = 0.2  # rad/s
    trim_window: float = 0.3  # s, smoothing window of the speeds used for trimming
    axis_hold_angle: float = math.radians(5.0)  # rad, below it the axis-angle axis is held
    # position frame when the target is each demo's final pose (no target columns):
    # "mean" (one frame for all demos, the mean final orientation) or "demo" (its own)
    position_frame: str = "mean"


POSITION_FRAMES = ("mean", "demo")


@dataclass
class Demonstration:
    """One demonstration in the target frame, SI units, ready for fitting."""

    name: str
    source: str
    source_demo_id: str
    t: Array  # (N,), starts at 0
    position: Array | None = None  # (N, d) target frame
    velocity: Array | None = None
    quaternion: Array | None = None  # (N, 4) relative orientation, continuous, ends near +1
    rotvec: Array | None = None  # (N, 3)
    rotvec_velocity: Array | None = None
    axis_angle: Array | None = None  # (N, 4) [s; phi]
    axis_angle_velocity: Array | None = None
    angular_velocity: Array | None = None  # (N, 3) target frame
    world_position: Array | None = None
    world_quaternion: Array | None = None
    target_position: Array | None = None
    target_quaternion: Array | None = None
    window_samples: int = 0
    trimmed: tuple[int, int] = (0, 0)  # samples removed at head and tail
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return len(self.t)


TARGET_SPREAD_WARNING = (0.01, math.radians(5.0))  # m, rad: ingest warns beyond either


def target_offsets(demos: list[Demonstration]) -> tuple[Array, Array]:
    """Each demonstration's final target pose against the mean of them: the distance (m) and
    the angle (rad).  Zeros where a demonstration has no position or orientation."""
    dist, angle = np.zeros(len(demos)), np.zeros(len(demos))
    positions = [d.target_position[-1] for d in demos if d.target_position is not None]
    if positions and len(positions) == len(demos):
        dist = np.linalg.norm(np.stack(positions) - np.mean(positions, axis=0), axis=1)
    quats = [d.target_quaternion[-1] for d in demos if d.target_quaternion is not None]
    if quats and len(quats) == len(demos):
        mean = mean_quaternion(np.stack(quats))
        dots = np.clip(np.abs(np.stack(quats) @ mean), 0.0, 1.0)
        angle = 2.0 * np.arccos(dots)
    return dist, angle


def process_demonstrations(raws: list[RawDemonstration], options: IngestOptions,
                           names: list[str] | None = None) -> list[Demonstration]:
    """:func:`process_demonstration` for every demonstration of a dataset.

    Where a demonstration has no target columns its final pose is the target.  The final
    orientations of a person's demonstrations scatter (several degrees, up to ~25 on real
    recordings) although the task's target is one: with ``position_frame = "mean"`` their
    positions are then expressed in one frame, rotated by the mean final orientation
    ``q_m``, ``x = R(q_m)^T (p - p*)``, instead of each in its own final orientation's frame
    (which would rotate the paths apart about the target by that scatter).  The orientation
    stays relative to each demonstration's own final orientation, so every demonstration
    ends at the identity (a re-alignment of its orientations to the common target).
    """
    if options.position_frame not in POSITION_FRAMES:
        raise DsmpError(f"unknown position frame '{options.position_frame}'; use one of "
                        f"{', '.join(POSITION_FRAMES)}")
    frame = None
    finals = [r.quaternion[-1] for r in raws
              if r.quaternion is not None and r.target_quaternion is None]
    if options.position_frame == "mean" and finals:
        frame = mean_quaternion(np.stack(finals))
    names = names or [f"demo_{i + 1:03d}" for i in range(len(raws))]
    return [process_demonstration(raw, name, options, frame)
            for raw, name in zip(raws, names, strict=True)]


def process_demonstration(
    raw: RawDemonstration, name: str, options: IngestOptions,
    frame_quaternion: Array | None = None,
) -> Demonstration:
    """Target frame, continuity, derivatives and trimming for one recorded demonstration.

    ``frame_quaternion``: the orientation of the position frame where the target is the final
    pose (see :func:`process_demonstrations`); None: the target's own orientation.
    Overflow is not warned about but checked: a non-finite result is a :class:`DsmpError`.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _process(raw, name, options, frame_quaternion)


def _process(raw: RawDemonstration, name: str, options: IngestOptions,
             frame_quaternion: Array | None) -> Demonstration:
    t = raw.t - raw.t[0]
    if not np.all(np.diff(t) > 0):  # increasing as read, equal once shifted: too large
        raise DsmpError(f"demo '{raw.demo_id}': times too large to tell apart once shifted to "
                        "start at 0 (rounding); give times in seconds from the start",
                        raw.source)
    dt = float(np.median(np.diff(t)))
    win = window_samples(options.window, dt, options.order)
    demo = Demonstration(
        name=name, source=raw.source, source_demo_id=raw.demo_id, t=t, window_samples=win
    )

    # the target: columns if given, else the final sample (DESIGN: attractor = final pose)
    tq = raw.target_quaternion
    if raw.quaternion is not None:
        world_q = make_continuous(raw.quaternion)
        if tq is None:
            tq = np.repeat(world_q[-1:], len(t), axis=0)
        demo.world_quaternion = world_q
        demo.target_quaternion = tq
    elif tq is not None:
        demo.target_quaternion = tq
    if raw.position is not None:
        tp = raw.target_position
        if tp is None:
            tp = np.repeat(raw.position[-1:], len(t), axis=0)
        demo.world_position = raw.position
        demo.target_position = tp
        frame = tq
        if frame_quaternion is not None and raw.target_quaternion is None:
            frame = np.repeat(np.asarray(frame_quaternion, float)[None], len(t), axis=0)
        demo.position = position_in_target_frame(raw.position, tp, frame)
        demo.velocity = local_polynomial_derivative(t, demo.position, win, options.order)

    if raw.quaternion is not None:
        q_rel = make_continuous(orientation_in_target_frame(demo.world_quaternion, tq), IDENTITY)
        demo.quaternion = q_rel
        demo.rotvec = full_turn_continuous(quat_to_rotvec(q_rel))
        demo.rotvec_velocity = local_polynomial_derivative(t, demo.rotvec, win, options.order)
        q_dot = local_polynomial_derivative(t, q_rel, win, options.order)
        demo.angular_velocity = angular_velocity(q_rel, q_dot)
        demo.axis_angle, demo.axis_angle_velocity = _axis_angle(
            t, demo.rotvec, demo.rotvec_velocity, win, options
        )

    for key, value in vars(demo).items():
        if isinstance(value, np.ndarray) and not np.all(np.isfinite(value)):
            raise DsmpError(f"demo '{raw.demo_id}': the {key.replace('_', ' ')} overflows (values "
                            "too large); check the numbers and the unit options", raw.source)
    if options.trim != "none":
        _trim(demo, options, dt, raw)
    return demo


def _axis_angle(
    t: Array, rotvec: Array, rotvec_velocity: Array, win: int, options: IngestOptions
) -> tuple[Array, Array]:
    """The paper's ``[s; phi]`` and its derivative, from the locally smoothed rotation vector.

    The axis of a small noisy rotation is mostly noise, so ``s`` comes from the smoothed
    ``r`` and is held where ``phi < axis_hold_angle``.  With ``r = phi s``:
    ``phi_dot = s . r_dot`` and ``s_dot = (I - s s^T) r_dot / phi`` (zero where held).
    """
    smooth = local_polynomial_derivative(t, rotvec, win, options.order, deriv=0)
    axis_angle = rotvec_to_axis_angle(smooth, options.axis_hold_angle, FALLBACK_AXIS)
    s, phi = axis_angle[:, :3], axis_angle[:, 3]
    phi_dot = np.einsum("ij,ij->i", s, rotvec_velocity)
    held = phi < max(options.axis_hold_angle, 1e-9)
    tangential = rotvec_velocity - phi_dot[:, None] * s
    s_dot = np.where(held[:, None], 0.0, tangential / np.where(held, 1.0, phi)[:, None])
    return axis_angle, np.hstack([s_dot, phi_dot[:, None]])


def _trim(demo: Demonstration, options: IngestOptions, dt: float, raw: RawDemonstration) -> None:
    """Cut the motionless head and/or tail (speeds below both thresholds)."""
    # linear local fits over a wide window: robust to tracker noise, also at the ends
    win = window_samples(options.trim_window, dt, 1)
    moving = np.zeros(demo.n_samples, dtype=bool)
    if demo.position is not None:
        v = local_polynomial_derivative(demo.t, demo.position, win, 1)
        moving |= np.linalg.norm(v, axis=1) > options.still_speed
    if demo.rotvec is not None:
        w = local_polynomial_derivative(demo.t, demo.rotvec, win, 1)
        moving |= np.linalg.norm(w, axis=1) > options.still_angular_speed
    if not moving.any():
        raise DsmpError(
            f"demo '{raw.demo_id}' never moves faster than the still thresholds "
            f"({options.still_speed:g} m/s, {options.still_angular_speed:g} rad/s); "
            "lower --still-speed/--still-angular-speed or use --trim none",
            raw.source,
        )
    n = demo.n_samples
    first = int(np.argmax(moving))
    last = n - 1 - int(np.argmax(moving[::-1]))
    start = max(first - 1, 0) if options.trim in ("head", "both") else 0
    stop = min(last + 2, n) if options.trim in ("tail", "both") else n
    if stop - start < 5:
        raise DsmpError(
            f"demo '{raw.demo_id}' keeps only {stop - start} samples after trimming; "
            "use --trim none or lower the still thresholds",
            raw.source,
        )
    for name in (
        "position", "velocity", "quaternion", "rotvec", "rotvec_velocity", "axis_angle",
        "axis_angle_velocity", "angular_velocity", "world_position", "world_quaternion",
        "target_position", "target_quaternion",
    ):
        value = getattr(demo, name)
        if value is not None:
            setattr(demo, name, value[start:stop])
    demo.t = demo.t[start:stop] - demo.t[start]
    demo.trimmed = (start, n - stop)


def check_consistent(raws: list[RawDemonstration]) -> None:
    """All demonstrations of one data set must share the same columns."""
    first = raws[0]
    for raw in raws[1:]:
        if set(raw.columns) - {"demo"} != set(first.columns) - {"demo"}:
            a = ",".join(c for c in first.columns if c != "demo")
            b = ",".join(c for c in raw.columns if c != "demo")
            raise DsmpError(
                f"columns differ from {first.source} ({b} vs {a}); one data set needs one "
                "column layout: ingest them separately",
                raw.source,
            )
