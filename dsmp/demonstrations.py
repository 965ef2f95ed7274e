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

from dsmp.derivatives import local_polynomial_fit, window_samples
from dsmp.errors import DsmpError
from dsmp.formats.demo_csv import ARRAYS, LENGTH_UNITS, RawDemonstration
from dsmp.formats.hdf5 import MAX_ARRAY_MAGNITUDE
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

    if raw.quaternion is not None:
        q_rel = make_continuous(orientation_in_target_frame(demo.world_quaternion, tq), IDENTITY)
        demo.quaternion = q_rel
        rotvec = quat_to_rotvec(q_rel)
        angle = np.linalg.norm(rotvec, axis=1)
        # (a no-op unless some sample is past half a turn: then mend the full-turn samples)
        demo.rotvec = full_turn_continuous(rotvec) if np.any(angle > math.pi) else rotvec
    # one local fit per sample for every signal: position, rotation vector, quaternion
    signals = [a for a in (demo.position, demo.rotvec, demo.quaternion) if a is not None]
    smooth, rate = local_polynomial_fit(t, np.hstack(signals), win, options.order, (0, 1))
    dp = 0 if demo.position is None else demo.position.shape[1]
    if demo.position is not None:
        demo.velocity = rate[:, :dp].copy()  # copies: the rest of ``rate`` is not kept
    if demo.rotvec is not None and demo.quaternion is not None:
        demo.rotvec_velocity = rate[:, dp:dp + 3].copy()
        demo.angular_velocity = angular_velocity(demo.quaternion, rate[:, dp + 3:dp + 7])
        demo.axis_angle, demo.axis_angle_velocity = _axis_angle(
            smooth[:, dp:dp + 3], demo.rotvec_velocity, options
        )

    for key, value in vars(demo).items():
        if not isinstance(value, np.ndarray):
            continue
        if not np.all(np.isfinite(value)):
            raise DsmpError(f"demo '{raw.demo_id}': the {key.replace('_', ' ')} overflows (values "
                            "too large); check the numbers and the unit options", raw.source)
        largest = float(np.max(np.abs(value), initial=0.0))
        if largest > MAX_ARRAY_MAGNITUDE:  # a dataset holding it would be refused when read
            raise DsmpError(f"demo '{raw.demo_id}': the {key.replace('_', ' ')} reaches "
                            f"{largest:.3g}, more than a dataset holds ({MAX_ARRAY_MAGNITUDE:g}); "
                            "check the numbers and the unit options", raw.source)
    if options.trim != "none":
        _trim(demo, options, dt, raw)
    return demo


def _axis_angle(
    smooth: Array, rotvec_velocity: Array, options: IngestOptions
) -> tuple[Array, Array]:
    """The paper's ``[s; phi]`` and its derivative, from the locally smoothed rotation vector.

    The axis of a small noisy rotation is mostly noise, so ``s`` comes from the smoothed
    ``r`` and is held where ``phi < axis_hold_angle``.  With ``r = phi s``:
    ``phi_dot = s . r_dot`` and ``s_dot = (I - s s^T) r_dot / phi`` (zero where held).
    """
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
    signals = [a for a in (demo.position, demo.rotvec) if a is not None]
    (rate,) = local_polynomial_fit(demo.t, np.hstack(signals), win, 1, (1,))
    dp = 0 if demo.position is None else demo.position.shape[1]
    if demo.position is not None:
        moving |= np.linalg.norm(rate[:, :dp], axis=1) > options.still_speed
    if demo.rotvec is not None:
        moving |= np.linalg.norm(rate[:, dp:], axis=1) > options.still_angular_speed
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
            setattr(demo, name, value[start:stop].copy() if stop - start < n else value)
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


def check_window(raws: list[RawDemonstration], options: IngestOptions) -> None:
    """A derivative window asked for must fit in every demonstration: neither longer than it
    nor covering more samples than it has (at its median time step).  The error names the
    first demonstration that is too short and a window that fits all of them."""
    least = window_samples(0.0, 1.0, options.order)  # the order's smallest window
    for raw in raws:
        n, duration = len(raw.t), float(raw.t[-1] - raw.t[0])
        dt = float(np.median(np.diff(raw.t)))
        win = window_samples(options.window, dt, options.order)
        if win <= n and options.window <= duration:
            continue
        where = (f"demo '{raw.demo_id}': --window {options.window:g} s covers {win} samples "
                 f"(median step {dt:.3g} s) but the demo has {n} ({duration:.3g} s)")
        if least > n:
            raise DsmpError(f"{where}; --order {options.order} needs {least} samples: use "
                            "--order 3 or less", raw.source)
        raise DsmpError(f"{where}; use --window {_fitting_window(raws, options.order):g} or "
                        "less", raw.source)


def _fitting_window(raws: list[RawDemonstration], order: int) -> float:
    """A round window (two significant digits) that fits every demonstration: at most half
    the shortest one."""
    best = math.inf
    for raw in raws:
        if len(raw.t) < window_samples(0.0, 1.0, order):
            continue  # too short for the order at any window
        dt = float(np.median(np.diff(raw.t)))
        value = _round_down(float(raw.t[-1] - raw.t[0]) / 2.0)
        while value > 0 and window_samples(value, dt, order) > len(raw.t):
            value = _round_down(value * 0.9)
        best = min(best, value)
    return best


def _round_down(value: float) -> float:
    """``value`` rounded down to two significant digits."""
    if value <= 0:
        return 0.0
    unit = 10.0 ** (math.floor(math.log10(value)) - 1)
    return math.floor(value / unit * (1 + 1e-12)) * unit


# ---- plausibility: what a robot arm's end effector can do -------------------------------------
@dataclass(frozen=True)
class Plausibility:
    """Limits no real arm demonstration reaches; beyond them the data are in another unit
    than the options say (or wrong).  ``dsmp ingest`` refuses such data, naming the fix,
    unless ``--allow-implausible`` (the library and its Python API do not check).

    * ``max_distance = 10 m``: every position (and target) within 10 m of the world origin.
      The largest industrial arms reach ~4 m; 10 m leaves room for a world frame away from the
      base.  Millimetres read as metres exceed it from 1 cm, centimetres from 10 cm.
    * ``max_speed = 10 m/s``: linear speed, measured over ``speed_interval`` (so a one-sample
      tracking glitch does not count).  Fast industrial arms move their tool at 2-7 m/s,
      kinesthetic demonstrations below 2 m/s; mm read as m multiply speeds by 1000.  The
      target's speed too (an object held or carried moves no faster than the end effector;
      a jump of the tracked target exceeds it), and ``max_angular_speed`` its turning.
    * ``max_angular_speed = 50 rad/s``: the fastest wrist joints turn at ~20 rad/s (people's
      wrists similar); times 1000 too short (``--time-unit ms`` on seconds) exceed it.
    * ``max_sample_interval = 0.5 s``: the median step of 't'; recordings sample at 10 Hz or
      faster, so a 0.5 s step is a time column in ms read as s (1 kHz and slower).
    * ``max_phi = 2 pi``: the ``phi`` column in rad; degrees read as radians exceed it.
    * ``max_size_ratio = 50``: the demonstrations of one data set reach into one workspace,
      so their farthest distances from the origin differ by far less; a mix of cm and m
      differs by ~100x, of mm and m by ~1000x.
    """

    max_distance: float = 10.0  # m
    max_speed: float = 10.0  # m/s
    max_angular_speed: float = 50.0  # rad/s
    max_sample_interval: float = 0.5  # s
    max_phi: float = 2.0 * math.pi  # rad
    max_size_ratio: float = 50.0
    speed_interval: float = 0.05  # s


PLAUSIBLE = Plausibility()
_OVERRIDE = "or pass --allow-implausible"
MIN_REACH = 0.01  # m: a demonstration's farthest position is at least this far from the origin
_UNIT_PAIRS = {1: "mm and cm", 2: "cm and m", 3: "mm and m"}


def check_plausible(raws: list[RawDemonstration], length_unit: str = "m",
                    angle_unit: str = "rad", time_unit: str = "s",
                    limits: Plausibility = PLAUSIBLE) -> None:
    """Refuse data an arm's end effector cannot have produced (see :class:`Plausibility`):
    the demonstrations' sizes against each other first (a unit mix), then each demonstration
    in turn: its time step, distances, phi, speeds and angular speeds.  The units are the
    options the data were read with (to name the right fix).  Overflow is not warned about:
    an infinite speed is refused like a large one."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        _check_size_mix(raws, limits)
        for raw in raws:
            _check_one(raw, length_unit, angle_unit, time_unit, limits)


def _distances(p: Array) -> Array:
    """Row norms of ``p`` without overflow (scaled by each row's largest entry)."""
    top = np.max(np.abs(p), axis=1)
    safe = np.where(top > 0, top, 1.0)
    return top * np.sqrt(np.sum((p / safe[:, None]) ** 2, axis=1))


def _line_of(raw: RawDemonstration, i: int) -> str:
    """Where sample ``i`` of ``raw`` is: its CSV line, or its row of an array (from 0)."""
    if raw.source == ARRAYS:
        return f"sample {raw.rows[0] + i}"
    return f"line {int(raw.line_numbers[i]) if raw.line_numbers is not None else raw.rows[0] + i}"


def _check_size_mix(raws: list[RawDemonstration], limits: Plausibility) -> None:
    placed = [r for r in raws if r.position is not None]
    if len(placed) < 2:
        return
    sizes = np.array([max(float(np.max(_distances(r.position))), 1e-12) for r in placed])
    if not np.all(np.isfinite(sizes)):
        return  # beyond any unit: the distance check words it
    ref = int(np.argsort(sizes)[(len(sizes) - 1) // 2])  # the (lower) median demonstration
    orders = np.log10(sizes) - math.log10(sizes[ref])  # orders of magnitude apart
    odd = int(np.argmax(np.abs(orders)))
    apart = abs(float(orders[odd]))
    if apart < math.log10(limits.max_size_ratio):
        return
    a, b = placed[odd], placed[ref]
    other = f"demo '{b.demo_id}'" + ("" if b.source == a.source else f" of {b.source}")
    pair = _UNIT_PAIRS.get(round(apart), "different units")
    ratio = f"{10 ** apart:.0f}" if apart < 6 else f"{10 ** min(apart, 300.0):.0e}"
    raise DsmpError(
        f"demo '{a.demo_id}' reaches {sizes[odd]:.3g} m from the origin, {other} "
        f"{sizes[ref]:.3g} m: {ratio}x apart, like a mix of {pair}; convert "
        f"one of them, so that all are in one unit (every demonstration is read in the one "
        f"--length-unit), {_OVERRIDE}", a.source)


def _check_one(raw: RawDemonstration, length_unit: str, angle_unit: str, time_unit: str,
               limits: Plausibility) -> None:
    demo = f"demo '{raw.demo_id}'"
    steps = np.diff(raw.t)
    dt = float(np.median(steps))
    if dt > limits.max_sample_interval:
        fix = ("check the 't' column" if time_unit == "ms"
               else "if 't' is in milliseconds, use --time-unit ms")
        raise DsmpError(f"{demo}: samples {dt:.3g} s apart (median); an arm's recording samples "
                        f"at least every {limits.max_sample_interval:g} s: {fix}; {_OVERRIDE}",
                        raw.source)
    reach = 0.0
    for label, p in (("position", raw.position), ("target position", raw.target_position)):
        if p is None:
            continue
        distance = _distances(p)
        i = int(np.argmax(distance))
        if distance[i] > limits.max_distance:
            fix = (f"the positions are within {reach:.3g} m: give the target columns in their "
                   "unit" if label == "target position" and raw.position is not None
                   else _length_fix(distance[i], length_unit, typical=0.5))
            raise DsmpError(f"{demo}, {_line_of(raw, i)}: the {label} is {distance[i]:.3g} m "
                            f"from the origin; an arm's end effector stays within "
                            f"{limits.max_distance:g} m: {fix}; {_OVERRIDE}", raw.source)
        if label == "position":
            reach = float(distance[i])
    if raw.phi is not None:
        i = int(np.argmax(np.abs(raw.phi)))
        if abs(raw.phi[i]) > limits.max_phi * (1 + 1e-9):
            fix = ("check the 'phi' column" if angle_unit == "deg"
                   else "if phi is in degrees, use --angle-unit deg")
            raise DsmpError(f"{demo}, {_line_of(raw, i)}: phi = {raw.phi[i]:.4g} rad, "
                            f"outside [-2pi, 2pi]: {fix}; {_OVERRIDE}", raw.source)
    n = len(raw.t)
    per_interval = limits.speed_interval / dt  # samples (inf for steps below 1e-308 s)
    k = int(np.clip(round(per_interval) if per_interval < n else n, 1, max(1, (n - 1) // 10)))
    span = raw.t[k:] - raw.t[:-k]
    time_fix = "if 't' is in seconds, use --time-unit s" if time_unit == "ms" else None
    if raw.position is not None:
        speed = _speeds(raw.position, k, span)
        i = int(np.argmax(speed))
        if speed[i] > limits.max_speed:
            fix = time_fix or _length_fix(speed[i], length_unit, typical=0.5, reach=reach,
                                          otherwise="check that 't' is in seconds")
            raise DsmpError(f"{demo}, {_line_of(raw, i + k)}: speed {speed[i]:.3g} m/s; an "
                            f"arm's end effector moves slower than {limits.max_speed:g} m/s: "
                            f"{fix}; {_OVERRIDE}", raw.source)
    if raw.quaternion is not None:
        rate = _angular_rates(raw.quaternion, k, span)
        i = int(np.argmax(rate))
        if rate[i] > limits.max_angular_speed:
            fix = time_fix or ("if phi is in degrees, use --angle-unit deg"
                               if raw.phi is not None and angle_unit == "rad"
                               else "check the 't' and orientation columns")
            raise DsmpError(f"{demo}, {_line_of(raw, i + k)}: angular speed {rate[i]:.3g} "
                            f"rad/s; an arm's end effector turns slower than "
                            f"{limits.max_angular_speed:g} rad/s: {fix}; {_OVERRIDE}",
                            raw.source)
    # the target (the object) is held or carried: it moves no faster than the end effector
    target_fix = time_fix or "check the target columns there (a jump in the tracking?)"
    if raw.target_position is not None:
        speed = _speeds(raw.target_position, k, span)
        i = int(np.argmax(speed))
        if speed[i] > limits.max_speed:
            raise DsmpError(f"{demo}, {_line_of(raw, i + k)}: target speed {speed[i]:.3g} "
                            f"m/s; a task's target moves slower than an arm's end effector "
                            f"({limits.max_speed:g} m/s): {target_fix}; {_OVERRIDE}",
                            raw.source)
    if raw.target_quaternion is not None:
        rate = _angular_rates(raw.target_quaternion, k, span)
        i = int(np.argmax(rate))
        if rate[i] > limits.max_angular_speed:
            raise DsmpError(f"{demo}, {_line_of(raw, i + k)}: target angular speed "
                            f"{rate[i]:.3g} rad/s; a task's target turns slower than an arm's "
                            f"end effector ({limits.max_angular_speed:g} rad/s): {target_fix}; "
                            f"{_OVERRIDE}", raw.source)


def _speeds(p: Array, k: int, span: Array) -> Array:
    """Speeds over ``k`` samples (``span`` seconds each) of the positions ``p``."""
    return np.linalg.norm(p[k:] - p[:-k], axis=1) / span


def _angular_rates(q: Array, k: int, span: Array) -> Array:
    """Angular speeds over ``k`` samples of the unit quaternions ``q`` (either sign)."""
    dots = np.abs(np.einsum("ij,ij->i", q[k:], q[:-k]))
    return 2.0 * np.arccos(np.clip(dots, 0.0, 1.0)) / span


def _length_fix(value: float, length_unit: str, typical: float, reach: float | None = None,
                otherwise: str = "check the position columns") -> str:
    """The --length-unit that makes ``value`` (a distance or speed in SI units, read in
    ``length_unit``) an arm's: the smaller units, the one bringing it closest to ``typical``
    first.  With ``reach`` (the farthest position, m) only units that keep it at least
    :data:`MIN_REACH` from the origin; ``otherwise`` when no unit is left."""
    number = value / LENGTH_UNITS[length_unit]
    smaller = [u for u, f in LENGTH_UNITS.items() if f < LENGTH_UNITS[length_unit]
               and (reach is None or reach / LENGTH_UNITS[length_unit] * f >= MIN_REACH)]
    if not smaller:
        return otherwise
    smaller.sort(key=lambda u: abs(math.log10(max(number * LENGTH_UNITS[u], 1e-300) / typical)))
    fix = f"if the positions are in {smaller[0]}, use --length-unit {smaller[0]}"
    return fix + "".join(f" (in {u}: --length-unit {u})" for u in smaller[1:])
