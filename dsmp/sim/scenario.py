"""Perturbation scenarios for ``dsmp reproduce``: the TOML format, its data model and checks.

A scenario is a list of events applied at given times of a closed-loop rollout (SI units: m,
rad, s; vectors in the world frame, rotations as rotation vectors ``r = phi s``, see
:mod:`dsmp.rotations`)::

    name = "push and shift"            # optional (default: the file's stem)
    description = "what it is for"     # optional

    [[event]]
    type = "push"                      # displace the end effector (through the joints)
    time = 0.8                         # s, >= 0
    displacement = [0.03, 0.0, -0.02]  # m
    rotation = [0.0, 0.0, 0.3]         # rad

The event types and their fields (``time`` is required everywhere, ``duration`` wherever it
is listed; of a pair joined by "and/or" at least one must be given, the other defaults to 0):

=================  =====================================================================
``push``           ``displacement`` (m) and/or ``rotation`` (rad) of the end effector; the
                   arm is released at rest (behind a motor lag, its velocity is zero).  Or,
                   instead, ``impulse_Ns`` (N s) and/or ``angular_impulse_Nms`` (N m s):
                   a physical impulse on the hand (world axes, at the end-effector point),
                   for the simulated arm only (the kinematic loop refuses it)
``joint_push``     ``joint`` (index from 0, or the joint's name), ``delta`` (rad, or m);
                   released at rest likewise
``target_shift``   the target jumps: ``displacement`` (m) and/or ``rotation`` (rad)
``target_motion``  ``duration`` (s); the target moves at ``velocity`` (m/s) and/or
                   ``angular_velocity`` (rad/s)
``hold``           ``duration`` (s); the joints are frozen (the temporal perturbation)
``sensor_noise``   ``duration`` (s); Gaussian noise of ``position_std`` (m) and/or
                   ``angle_std`` (rad) on the end-effector pose fed to the DS
``obstacle``       a box appears and stays: ``position`` (m, its centre) and ``size`` (m,
                   its full edge lengths along x, y, z, each > 0; a table is a wide, thin
                   box); the simulated arm (``--simulator mujoco``) collides with it, the
                   kinematic loop, which has nothing to collide, records it only
=================  =====================================================================

Conventions:

* **Time** is the rollout's clock, starting at 0 (the initial state).
  :meth:`Scenario.events_at` returns the events whose ``time`` is in the half-open window
  ``(t_prev, t_now]``; the rollout's first window is ``(None, 0]`` (``t_prev`` None or any
  negative number), taken at the initial state.  So a simulator that asks for
  ``(t_{k-1}, t_k]`` at every step ``t_k = k dt``, with ``t_{-1} = None``, applies every event
  exactly once, at the first step at or after its time: an event at time 0 at the first step
  (``t = 0``), before the first command.  (A window that starts at 0, ``(0, dt]``, does not
  contain 0: a loop whose first call is ``events_at(0, dt)`` misses time-0 events.)
  Interval events (``target_motion``, ``hold``, ``sensor_noise``) are active on
  ``[time, time + duration)`` (:meth:`Scenario.active`); their start also appears in
  :meth:`Scenario.events_at`.  Overlapping interval events are all active (the intended
  meaning: target velocities add, noise variances add, any hold freezes the arm).
* An **empty scenario** (no ``[[event]]``) is valid and means no perturbation.
* Events are **sorted by time**, stably (equal times keep their order in the file).  Error
  messages number events from 1 in file order, ``event 3 (push) at line 14``.
* A **joint** is a 0-based index or a joint name (as listed by ``dsmp robots``); the range
  and the names are checked against a robot by :meth:`Scenario.check_joints`.
* Values that are certainly a unit mistake are refused (limits below: a 30 m push was meant
  in millimetres, a 17 rad rotation in degrees), as are times and durations beyond
  :data:`MAX_TIME`.
* The document is bounded: at most :data:`MAX_SCENARIO_BYTES` bytes, :data:`MAX_EVENTS`
  events, a name of :data:`MAX_NAME_LENGTH` and a description of
  :data:`MAX_DESCRIPTION_LENGTH` characters; TOML nested deeper than Python's stack allows is
  refused (a scenario nests nothing beyond its ``[[event]]`` tables and 3-vectors).

Everything here is plain data and parsing; the simulator applies the events.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.files import read_input_bytes, regular_input
from dsmp.validation import arg

Vector3 = tuple[float, float, float]
ZERO3: Vector3 = (0.0, 0.0, 0.0)

# Limits beyond which a value is certainly a unit mistake (checked on the norm of a vector).
MAX_DISPLACEMENT = 2.0  # m: four times a table-top arm's reach
MAX_ROTATION = 2.0 * math.pi  # rad: a full turn
MAX_JOINT_DELTA = 2.0 * math.pi  # rad (or m for a prismatic joint)
MAX_SPEED = 2.0  # m/s
MAX_ANGULAR_SPEED = 2.0 * math.pi  # rad/s
MAX_POSITION_STD = 0.1  # m: 10 cm of tracker noise
MAX_ANGLE_STD = 0.5  # rad: about 29 degrees of tracker noise
MAX_IMPULSE = 1000.0  # N s: 1 kN for a second (a 3 cm push of a UR5's hand: ~50 N s)
MAX_ANGULAR_IMPULSE = 100.0  # N m s
MAX_OBSTACLE_POSITION = 10.0  # m: an obstacle's centre from the origin
MAX_OBSTACLE_SIZE = 10.0  # m: the norm of its edge lengths (a 4 m x 4 m table is 5.7 m)
MAX_TIME = 1e6  # s: 'time' and 'duration' (11.6 days; no rollout dsmp records is longer)

# Limits on the document itself: a scenario is a short list of events, and its name,
# description and events are copied into every rollout it perturbs.
MAX_SCENARIO_BYTES = 8_000_000  # the file (100,000 compact events fit in 5 MB)
MAX_EVENTS = 100_000
MAX_NAME_LENGTH = 200  # characters
MAX_DESCRIPTION_LENGTH = 10_000  # characters


# ---------------------------------------------------------------------------------------------
# The events
# ---------------------------------------------------------------------------------------------

class _EventMixin:
    """What every event has: a ``type`` name, ``time`` and a JSON-able ``to_dict``."""

    type: ClassVar[str]
    is_interval: ClassVar[bool] = False
    time: float

    def to_dict(self) -> dict[str, Any]:
        """``{"type": ..., "time": ..., [duration], other fields}``: vectors as lists."""
        out: dict[str, Any] = {"type": self.type}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


class _IntervalMixin(_EventMixin):
    is_interval: ClassVar[bool] = True
    duration: float

    @property
    def end(self) -> float:
        """``time + duration``: the event is active on ``[time, end)``."""
        return self.time + self.duration

    def contains(self, t: float) -> bool:
        """Whether ``t`` is in ``[time, time + duration)``."""
        return self.time <= t < self.time + self.duration


@dataclass(frozen=True)
class Push(_EventMixin):
    """Displace and/or rotate the end effector (world frame); applied to the joints.  Or, with
    ``impulse_Ns`` / ``angular_impulse_Nms`` (world axes, at the end-effector point), a
    physical impulse on the hand, which only a simulated arm can take (:attr:`is_impulse`)."""

    type: ClassVar[str] = "push"
    time: float
    displacement: Vector3 = ZERO3  # m
    rotation: Vector3 = ZERO3  # rad, rotation vector
    impulse_Ns: Vector3 | None = None  # N s; None: a displacement push
    angular_impulse_Nms: Vector3 | None = None  # N m s

    @property
    def is_impulse(self) -> bool:
        """Whether the push is given as an impulse (the displacement fields are then zero)."""
        return self.impulse_Ns is not None or self.angular_impulse_Nms is not None

    def impulse(self) -> tuple[Vector3, Vector3]:
        """``(linear N s, angular N m s)``, zeros for a field not given."""
        return (self.impulse_Ns or ZERO3, self.angular_impulse_Nms or ZERO3)

    def to_dict(self) -> dict[str, Any]:
        """As every event's, the impulse fields only when given (a displacement push's record
        is what it always was) and the displacement fields only when no impulse is."""
        out = super().to_dict()
        drop = ("displacement", "rotation") if self.is_impulse else ()
        drop += tuple(k for k in ("impulse_Ns", "angular_impulse_Nms") if out[k] is None)
        return {k: v for k, v in out.items() if k not in drop}


@dataclass(frozen=True)
class JointPush(_EventMixin):
    """Add ``delta`` to one joint's coordinate (rad for a revolute joint, m for a prismatic)."""

    type: ClassVar[str] = "joint_push"
    time: float
    joint: int | str  # 0-based index or joint name
    delta: float

    def joint_index(self, joint_names: Sequence[str] | None = None) -> int:
        """The joint's index: itself if an index, else its position in ``joint_names``."""
        if isinstance(self.joint, int):
            return self.joint
        if joint_names is None or self.joint not in joint_names:
            raise KeyError(self.joint)
        return list(joint_names).index(self.joint)


@dataclass(frozen=True)
class TargetShift(_EventMixin):
    """The target (object) jumps to a new pose: moved and/or rotated in the world frame."""

    type: ClassVar[str] = "target_shift"
    time: float
    displacement: Vector3 = ZERO3  # m
    rotation: Vector3 = ZERO3  # rad, rotation vector


@dataclass(frozen=True)
class TargetMotion(_IntervalMixin):
    """The target moves with constant linear and/or angular velocity for ``duration``."""

    type: ClassVar[str] = "target_motion"
    time: float
    duration: float
    velocity: Vector3 = ZERO3  # m/s
    angular_velocity: Vector3 = ZERO3  # rad/s


@dataclass(frozen=True)
class Hold(_IntervalMixin):
    """The arm is blocked: joints frozen for ``duration`` (the temporal perturbation)."""

    type: ClassVar[str] = "hold"
    time: float
    duration: float


@dataclass(frozen=True)
class SensorNoise(_IntervalMixin):
    """Gaussian noise on the measured end-effector pose fed to the DS, for ``duration``."""

    type: ClassVar[str] = "sensor_noise"
    time: float
    duration: float
    position_std: float = 0.0  # m, per axis
    angle_std: float = 0.0  # rad, per axis of the rotation vector


@dataclass(frozen=True)
class Obstacle(_EventMixin):
    """A box appears at ``time`` and stays: centre ``position`` (m, world), edge lengths
    ``size`` (m, along the world axes).  Only a simulated arm can touch it."""

    type: ClassVar[str] = "obstacle"
    time: float
    position: Vector3 = ZERO3  # m
    size: Vector3 = ZERO3  # m, full edge lengths


Event = Push | JointPush | TargetShift | TargetMotion | Hold | SensorNoise | Obstacle
IntervalEvent = TargetMotion | Hold | SensorNoise
# what a rollout's record of an applied event holds beyond its scenario fields: the time it
# was applied (s), a joint push's unit (its joint's: rad, or m for a prismatic joint), and
# the push the hand underwent on the kinematic loop (m, rotation vector in rad, world)
APPLIED_KEYS = frozenset({"applied_at", "unit", "realised_displacement", "realised_rotation"})

EVENT_TYPES: dict[str, type[Event]] = {
    cls.type: cls for cls in (Push, JointPush, TargetShift, TargetMotion, Hold, SensorNoise,
                              Obstacle)
}


# ---------------------------------------------------------------------------------------------
# The scenario
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    """A named list of events, sorted by time (stable); ``source`` says where it came from."""

    name: str
    description: str = ""
    events: tuple[Event, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        for e in self.events:
            if not isinstance(e, tuple(EVENT_TYPES.values())):
                raise TypeError(f"not a scenario event: {e!r}")
        ordered = tuple(sorted(self.events, key=lambda e: e.time))  # sorted() is stable
        object.__setattr__(self, "events", ordered)

    @property
    def end_time(self) -> float:
        """When the last event starts or ends (0 for an empty scenario)."""
        return max((e.end if e.is_interval else e.time for e in self.events), default=0.0)

    def events_at(self, t_prev: float | None, t_now: float) -> tuple[Event, ...]:
        """Events with ``t_prev < time <= t_now``, in time order; ``t_prev=None`` means
        from the beginning (the first window, ``(None, 0]``, holds the events at time 0).
        Interval events appear at their start."""
        if t_prev is None:
            return tuple(e for e in self.events if e.time <= t_now)
        if t_now < t_prev:
            raise ValueError(f"window ({t_prev}, {t_now}] runs backwards")
        return tuple(e for e in self.events if t_prev < e.time <= t_now)

    def active(self, t: float) -> tuple[IntervalEvent, ...]:
        """The ``target_motion`` / ``hold`` / ``sensor_noise`` events with
        ``time <= t < time + duration``, in time order."""
        return tuple(e for e in self.events if e.is_interval and e.contains(t))  # type: ignore[union-attr]

    def check_joints(self, n_joints: int, joint_names: Sequence[str] | None = None) -> None:
        """Raise :class:`DsmpError` (naming ``source``) if a ``joint_push`` names a joint the
        robot does not have: an index outside ``0..n_joints-1`` or an unknown name."""
        names = list(joint_names) if joint_names is not None else None
        for e in self.events:
            if not isinstance(e, JointPush):
                continue
            label = f"joint_push at t = {e.time:g} s"
            if isinstance(e.joint, int):
                if not 0 <= e.joint < n_joints:
                    span = f"0..{n_joints - 1}" if n_joints > 0 else "none"
                    raise DsmpError(f"{label}: joint index {e.joint} is out of range for a "
                                    f"robot with {n_joints} joints (indices {span})",
                                    self.source or None)
            elif names is None or e.joint not in names:
                known = ", ".join(names) if names else "(the robot has no named joints)"
                hint = _did_you_mean(e.joint, names or [])
                raise DsmpError(f"{label}: unknown joint {e.joint!r}{hint}; the robot's joints "
                                f"are {known}", self.source or None)

    def late_events(self, duration: float) -> str | None:
        """A warning for the events starting after ``duration``, the rollout's end (they do
        not happen: a rollout cut short on purpose, or a time in the wrong unit), or None."""
        late = [e for e in self.events if e.time > duration]
        if not late:
            return None
        first = late[0]
        more = f" and {len(late) - 1} more event(s)" if len(late) > 1 else ""
        where = f"{self.source}: " if self.source else ""
        return (f"{where}{first.type} at t = {first.time:g} s{more} start(s) after the rollout "
                f"ends ({arg('duration')} {duration:g} s) and will not happen")

    def check_simulator(self, simulator: str) -> None:
        """Raise :class:`DsmpError` (naming ``source``) for a push given as an impulse on the
        kinematic simulator: a massless arm has no response to an impulse (no principled
        conversion to a displacement without the arm's inertia and servo)."""
        if simulator == "mujoco":
            return
        for e in self.events:
            if isinstance(e, Push) and e.is_impulse:
                raise DsmpError(f"push at t = {e.time:g} s is an impulse (impulse_Ns / "
                                "angular_impulse_Nms): only the simulated arm (--simulator "
                                "mujoco) has the mass to take one; run with --simulator mujoco, "
                                "or give the push as displacement / rotation", self.source or None)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able, stable key order: ``name, description, source, event`` (the TOML
        document's layout plus ``source``; :func:`scenario_from_dict` reads it back)."""
        return {"name": self.name, "description": self.description, "source": self.source,
                "event": [e.to_dict() for e in self.events]}

    def to_toml(self) -> str:
        """The scenario as a TOML document that :func:`load_scenario` reads back equal."""
        lines = []
        if self.source:
            lines.append(f"# source: {' '.join(self.source.splitlines())}")
        lines += [f"name = {_toml_string(self.name)}",
                  f"description = {_toml_string(self.description)}"]
        for e in self.events:
            lines += ["", "[[event]]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in e.to_dict().items()]
        return "\n".join(lines) + "\n"


class EventClock:
    """A scenario's events for a rollout whose clock only moves forwards.

    ``advance(t)`` at ``t_0 <= t_1 <= ...`` returns what ``events_at(t_prev, t)`` (with
    ``t_prev`` the previous call's ``t``, None at the first) and ``active(t)`` return, in the
    same order, in O(1) amortised time per call plus the active events themselves: the events
    are sorted by time, so one moving index finds those that start, and the started interval
    events are kept until they end (instead of scanning every event at every control step).
    """

    def __init__(self, scenario: Scenario) -> None:
        self._events = scenario.events  # sorted by time, stably
        self._next = 0  # events[:_next] have started
        self._running: tuple[IntervalEvent, ...] = ()  # started, not ended, in time order
        self._first_end = math.inf  # the earliest end among them
        self._t: float | None = None

    def advance(self, t: float) -> tuple[tuple[Event, ...], tuple[IntervalEvent, ...]]:
        """``(events starting in (t_prev, t], interval events active at t)``."""
        if self._t is not None and t < self._t:
            raise ValueError(f"time runs backwards: {t} after {self._t}")
        self._t = t
        first, events = self._next, self._events
        while self._next < len(events) and events[self._next].time <= t:
            self._next += 1
        started = events[first:self._next]
        new = tuple(e for e in started if isinstance(e, TargetMotion | Hold | SensorNoise))
        if new or t >= self._first_end:
            self._running = tuple(e for e in (*self._running, *new) if e.contains(t))
            self._first_end = min((e.end for e in self._running), default=math.inf)
        return started, self._running

    def next_change(self) -> float:
        """When the events next change after the last ``advance``: the next start or the
        earliest end of a running event (inf if none)."""
        upcoming = self._events[self._next].time if self._next < len(self._events) else math.inf
        return min(upcoming, self._first_end)


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):  # never produced; keep bools out of the int branch
        raise TypeError(v)
    return repr(v)  # int, or float: repr round-trips and is valid TOML for finite values


# ---------------------------------------------------------------------------------------------
# Parsing and validation
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Field:
    kind: str  # "time", "duration", "vector", "scalar", "std", "joint"
    unit: str
    required: bool = False
    limit: float | None = None  # unit-mistake limit on |value| (norm for vectors)
    hint: str = ""  # what to write instead when the limit is exceeded


_LENGTH = "give metres, not millimetres or centimetres"
_ANGLE = "give radians, not degrees"
_SPEED = "give m/s, not mm/s or cm/s"
_ANGULAR_SPEED = "give rad/s, not degrees per second"

_IMPULSE = "give N s, force times duration (100 N for 0.1 s is 10 N s)"
_ANGULAR_IMPULSE = "give N m s, torque times duration (10 N m for 0.1 s is 1 N m s)"

_TIME = _Field("time", "s", required=True)
_DURATION = _Field("duration", "s", required=True)
_DISPLACEMENT = _Field("vector", "m", limit=MAX_DISPLACEMENT, hint=_LENGTH)
_ROTATION = _Field("vector", "rad", limit=MAX_ROTATION, hint=_ANGLE)

# type -> (field -> spec, fields of which at least one must be given)
_SPECS: dict[str, tuple[dict[str, _Field], tuple[str, ...]]] = {
    "push": ({"time": _TIME, "displacement": _DISPLACEMENT, "rotation": _ROTATION,
              "impulse_Ns": _Field("vector", "N s", limit=MAX_IMPULSE, hint=_IMPULSE),
              "angular_impulse_Nms": _Field("vector", "N m s", limit=MAX_ANGULAR_IMPULSE,
                                            hint=_ANGULAR_IMPULSE)},
             ("displacement", "rotation", "impulse_Ns", "angular_impulse_Nms")),
    "joint_push": ({"time": _TIME, "joint": _Field("joint", "", required=True),
                    "delta": _Field("scalar", "rad", required=True, limit=MAX_JOINT_DELTA,
                                    hint="give radians (metres for a prismatic joint), "
                                         "not degrees")}, ()),
    "target_shift": ({"time": _TIME, "displacement": _DISPLACEMENT, "rotation": _ROTATION},
                     ("displacement", "rotation")),
    "target_motion": ({"time": _TIME, "duration": _DURATION,
                       "velocity": _Field("vector", "m/s", limit=MAX_SPEED, hint=_SPEED),
                       "angular_velocity": _Field("vector", "rad/s", limit=MAX_ANGULAR_SPEED,
                                                  hint=_ANGULAR_SPEED)},
                      ("velocity", "angular_velocity")),
    "hold": ({"time": _TIME, "duration": _DURATION}, ()),
    "sensor_noise": ({"time": _TIME, "duration": _DURATION,
                      "position_std": _Field("std", "m", limit=MAX_POSITION_STD, hint=_LENGTH),
                      "angle_std": _Field("std", "rad", limit=MAX_ANGLE_STD, hint=_ANGLE)},
                     ("position_std", "angle_std")),
    "obstacle": ({"time": _TIME,
                  "position": _Field("vector", "m", required=True,
                                     limit=MAX_OBSTACLE_POSITION, hint=_LENGTH),
                  "size": _Field("extent", "m", required=True, limit=MAX_OBSTACLE_SIZE,
                                 hint=_LENGTH)}, ()),
}

TOP_LEVEL_KEYS = ("name", "description", "event")
_EVENT_HEADER = re.compile(r"""^\s*\[\[\s*(?:event|"event"|'event')\s*\]\]\s*(?:#.*)?$""")


def allowed_fields(event_type: str) -> tuple[str, ...]:
    """The fields an event of this type may have, ``type`` first."""
    return ("type", *_SPECS[event_type][0])


def required_fields(event_type: str) -> tuple[str, ...]:
    """The fields an event of this type must have, ``type`` first."""
    return ("type", *(k for k, f in _SPECS[event_type][0].items() if f.required))


def load_scenario(path: str | Path) -> Scenario:
    """Read and strictly validate a scenario TOML file; every mistake is one
    :class:`DsmpError` naming the file (and the event, with its line) and the fix."""
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise DsmpError("no such file; give the path of a scenario TOML file (examples in "
                        "sample_data/scenarios/)", path)
    regular_input(p, "a scenario TOML file")  # a FIFO or a device would block or never end
    size = p.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise DsmpError(f"is {size / 1e6:.1f} MB, more than {MAX_SCENARIO_BYTES / 1e6:g} MB: "
                        "not a scenario (a scenario is a list of at most "
                        f"{MAX_EVENTS:,} events)", path)
    raw = read_input_bytes(p, "a scenario TOML file", MAX_SCENARIO_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DsmpError(f"not UTF-8 text (byte {exc.start}, line {line}): save the scenario "
                        "as UTF-8", path) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DsmpError(f"not valid TOML: {exc}", path) from None
    except RecursionError:
        raise DsmpError("nests arrays or tables too deeply to read; a scenario holds "
                        "[[event]] tables of numbers and 3-vectors only", path) from None
    except ValueError as exc:  # an integer of more than 4300 digits, say
        reason = str(exc).split(":", 1)[0]
        raise DsmpError(f"not valid TOML: {reason}; give numbers of at most 17 digits",
                        path) from None
    lines = [i + 1 for i, ln in enumerate(text.splitlines()) if _EVENT_HEADER.match(ln)]
    return _parse(doc, str(path), p.stem, lines)


def scenario_from_dict(doc: Mapping[str, Any], source: str | None = None) -> Scenario:
    """Validate a parsed document (as from ``tomllib`` or :meth:`Scenario.to_dict`, whose
    ``source`` key is taken as the source unless ``source`` is given)."""
    doc = dict(doc)
    recorded = doc.pop("source", None)
    src = source if source is not None else recorded if isinstance(recorded, str) else ""
    return _parse(doc, src, "scenario", [])


def _parse(doc: Mapping[str, Any], source: str, default_name: str,
           header_lines: list[int]) -> Scenario:
    where = source or None

    def fail(message: str) -> DsmpError:
        return DsmpError(message, where)

    for key in doc:
        if key not in TOP_LEVEL_KEYS:
            if key.lower() in ("events", "event", "perturbation", "perturbations"):
                raise fail(f"unknown top-level key {key!r}: write each event under its own "
                           "[[event]] header")
            raise fail(f"unknown top-level key {key!r}{_did_you_mean(key, TOP_LEVEL_KEYS)}; "
                       f"allowed: {', '.join(TOP_LEVEL_KEYS)}")
    name = doc.get("name", default_name)
    if not isinstance(name, str):
        raise fail(f"'name' must be a string, got {_describe(name)}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise fail(f"'description' must be a string, got {_describe(description)}")
    for key, text, limit in (("name", name, MAX_NAME_LENGTH),
                             ("description", description, MAX_DESCRIPTION_LENGTH)):
        if len(text) > limit:
            raise fail(f"'{key}' is {len(text):,} characters long, more than {limit:,}; "
                       "shorten it (it is copied into every rollout)")
    items = doc.get("event", [])
    if not isinstance(items, list):
        raise fail(f"'event' must be an array of tables, got {_describe(items)}: write each "
                   "event under its own [[event]] header")
    if len(items) > MAX_EVENTS:
        raise fail(f"has {len(items):,} events, more than {MAX_EVENTS:,}; split it into "
                   "several scenarios")
    lines = header_lines if len(header_lines) == len(items) else []
    events = []
    for i, item in enumerate(items):
        at = f" at line {lines[i]}" if lines else ""
        if not isinstance(item, dict):
            raise fail(f"event {i + 1}{at} must be a table of fields, got {_describe(item)}: "
                       "write it under an [[event]] header")
        events.append(_parse_event(item, i + 1, at, fail))
    return Scenario(name=name, description=description, events=tuple(events), source=source)


def _parse_event(item: dict[str, Any], number: int, at: str, fail: Any) -> Event:
    known = ", ".join(EVENT_TYPES)
    kind = item.get("type")
    if kind is None:
        raise fail(f"event {number}{at} has no 'type'; give one of {known}")
    if not isinstance(kind, str):
        raise fail(f"event {number}{at}: 'type' must be a string, got {_describe(kind)}; give "
                   f"one of {known}")
    if kind not in _SPECS:
        raise fail(f"event {number}{at}: unknown event type {kind!r}"
                   f"{_did_you_mean(kind, list(EVENT_TYPES))}; the known types are {known}")
    label = f"event {number} ({kind}){at}"
    specs, one_of = _SPECS[kind]
    allowed = allowed_fields(kind)
    for key in item:
        if key not in allowed:
            raise fail(f"{label}: unknown field {key!r}{_did_you_mean(key, allowed)}; a "
                       f"{kind} event allows {', '.join(allowed)}")
    for key, spec in specs.items():
        if spec.required and key not in item:
            unit = f" ({spec.unit})" if spec.unit else " (index from 0, or name)"
            raise fail(f"{label}: missing required field '{key}'{unit}")
    if one_of and not any(k in item for k in one_of):
        need = " and/or ".join(f"'{k}' ({specs[k].unit})" for k in one_of)
        raise fail(f"{label}: give {need}; as written the event does nothing")
    if kind == "push":
        given = [k for k in ("displacement", "rotation") if k in item]
        impulse = [k for k in ("impulse_Ns", "angular_impulse_Nms") if k in item]
        if given and impulse:
            raise fail(f"{label}: gives both '{given[0]}' and '{impulse[0]}'; a push is either "
                       "a displacement (displacement / rotation, m and rad) or an impulse "
                       "(impulse_Ns / angular_impulse_Nms): split it into two push events")
    values = {key: _value(item[key], key, spec, label, fail)
              for key, spec in specs.items() if key in item}
    return EVENT_TYPES[kind](**values)


def _value(value: Any, key: str, spec: _Field, label: str, fail: Any) -> Any:
    if spec.kind == "joint":
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise fail(f"{label}: 'joint' must be an integer index (from 0) or a joint name, "
                       f"got {_describe(value)}")
        if isinstance(value, int) and value < 0:
            raise fail(f"{label}: joint index {value} is negative; joints are numbered from 0 "
                       "(or give the joint's name)")
        if isinstance(value, str) and not value.strip():
            raise fail(f"{label}: 'joint' is an empty name; give an index (from 0) or a name")
        return value
    if spec.kind in ("vector", "extent"):
        if not isinstance(value, list):
            raise fail(f"{label}: '{key}' must be a list of 3 numbers [x, y, z] in "
                       f"{spec.unit}, got {_describe(value)}")
        if len(value) != 3:
            raise fail(f"{label}: '{key}' has {len(value)} numbers; give 3, [x, y, z] in "
                       f"{spec.unit}")
        vec = tuple(_number(v, f"{key}[{j}]", spec.unit, label, fail)
                    for j, v in enumerate(value))
        if spec.kind == "extent" and not all(v > 0 for v in vec):
            raise fail(f"{label}: '{key}' must be 3 edge lengths > 0 in {spec.unit}, got "
                       f"{list(vec)}")
        magnitude = math.hypot(*vec)
    else:
        vec = None
        magnitude = abs(_number(value, key, spec.unit, label, fail))
    number = float(value) if vec is None else None
    if spec.kind == "time" and number is not None and number < 0.0:
        raise fail(f"{label}: 'time' is {number:g} s; it must be >= 0 (0 is the start of the "
                   "reproduction)")
    if spec.kind == "duration" and number is not None and number <= 0.0:
        raise fail(f"{label}: 'duration' is {number:g} s; it must be > 0")
    if spec.kind in ("time", "duration") and number is not None and number > MAX_TIME:
        raise fail(f"{label}: '{key}' is {number:g} s, more than {MAX_TIME:g} s (11.6 days): "
                   "longer than any rollout; give seconds")
    if spec.kind == "std" and number is not None and number < 0.0:
        raise fail(f"{label}: '{key}' is {number:g} {spec.unit}; a standard deviation must "
                   "be >= 0")
    if spec.limit is not None and magnitude > spec.limit:
        what = "has a norm of" if vec is not None else "is"
        limit = "2 pi" if math.isclose(spec.limit, 2 * math.pi) else f"{spec.limit:g}"
        raise fail(f"{label}: '{key}' {what} {magnitude:g} {spec.unit}, more than "
                   f"{limit} {spec.unit}: certainly a unit mistake; {spec.hint}")
    return vec if vec is not None else number


def _number(value: Any, key: str, unit: str, label: str, fail: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        extra = "; remove the quotes" if isinstance(value, str) and _is_number(value) else ""
        raise fail(f"{label}: '{key}' must be a number ({unit}), got {_describe(value)}{extra}")
    try:
        x = float(value)
    except OverflowError:  # an integer beyond 1e308
        raise fail(f"{label}: '{key}' is an integer of {len(str(value))} digits; give a "
                   f"finite number ({unit})") from None
    if not math.isfinite(x):
        raise fail(f"{label}: '{key}' is {x}; give a finite number ({unit})")
    return x


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    return f"a {type(value).__name__}"


def _did_you_mean(word: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ---------------------------------------------------------------------------------------------
# Random scenarios (--perturb random --seed S)
# ---------------------------------------------------------------------------------------------

RANDOM_KINDS: tuple[str, ...] = ("push", "target_shift", "target_motion", "hold", "sensor_noise")
"""The default kinds of :func:`random_scenario`: ``joint_push`` is left out because a joint
index means nothing without a robot (and the ideal end effector has none); ask for it with
``kinds`` (it then pushes one of joints 0-2); ``obstacle`` too (asked for, it is a 5-15 cm
box on the floor 1.5-2 m from the origin: where nothing it would block can be drawn)."""

RANDOM_WINDOW = 0.6  # events start within the first 60 % of the rollout


def random_scenario(seed: int, duration: float, n_events: int | None = None,
                    kinds: tuple[str, ...] | None = None) -> Scenario:
    """A seeded random scenario for a rollout of ``duration`` seconds.

    Deterministic given the arguments (``numpy.random.default_rng(seed)``).  ``n_events``
    (default: 2-5, drawn) events of the ``kinds`` (default :data:`RANDOM_KINDS`), one per
    equal slice of the first 60 % of the rollout, with table-top magnitudes: pushes 1-5 cm in
    a random direction, half of them with a 0.05-0.3 rad rotation; target shifts 2-5 cm on the
    table (horizontal), half with a 0.05-0.2 rad turn about the vertical; target motion at
    0.5-3 cm/s horizontally for 0.5-1.5 s, half with up to 0.1 rad/s about the vertical; holds
    of 0.2-0.6 s; sensor noise of 0.5-1.5 mm and 0.005-0.015 rad for 0.5-1.5 s; joint pushes
    of 0.05-0.2 rad on joint 0, 1 or 2.  Durations are cut at the end of the rollout.  Values
    are rounded (times to 1 ms, vectors to 0.1 mm / 1e-4 rad) so the record reads well.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise DsmpError(f"--seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if isinstance(duration, bool) or not isinstance(duration, int | float) \
            or not math.isfinite(duration) or duration <= 0:
        raise DsmpError(f"the rollout duration must be a positive number of seconds, got "
                        f"{duration!r}")
    duration = float(duration)
    chosen = RANDOM_KINDS if kinds is None else tuple(kinds)
    if not chosen:
        raise DsmpError(f"no event kinds to draw from; give some of {', '.join(EVENT_TYPES)}")
    for k in chosen:
        if k not in EVENT_TYPES:
            raise DsmpError(f"unknown event type {k!r}{_did_you_mean(k, list(EVENT_TYPES))}; "
                            f"the known types are {', '.join(EVENT_TYPES)}")
    if n_events is not None and (isinstance(n_events, bool) or not isinstance(n_events, int)
                                 or n_events < 0):
        raise DsmpError(f"the number of events must be an integer >= 0, got {n_events!r}")
    if n_events is not None and n_events > MAX_EVENTS:
        raise DsmpError(f"the number of events must be at most {MAX_EVENTS:,}, got {n_events}")

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6)) if n_events is None else n_events
    window = RANDOM_WINDOW * duration
    events: list[Event] = []
    for i in range(n):
        kind = chosen[int(rng.integers(len(chosen)))]
        t = min(round((i + rng.uniform()) * window / n, 3), window)
        remaining = duration - t
        events.append(_random_event(kind, t, remaining, rng))
    options = f"seed={seed},duration={duration:g}"
    if n_events is not None:
        options += f",n_events={n_events}"
    if kinds is not None:
        options += f",kinds={'+'.join(chosen)}"
    return Scenario(name=f"random seed {seed}",
                    description=f"{n} seeded random perturbations over the first 60 % of a "
                                f"{duration:g} s rollout",
                    events=tuple(events), source=f"random:{options}")


def _random_event(kind: str, t: float, remaining: float, rng: np.random.Generator) -> Event:
    def direction() -> np.ndarray:
        v = rng.normal(size=3)
        return v / np.linalg.norm(v)

    def horizontal() -> np.ndarray:
        a = rng.uniform(0.0, 2.0 * math.pi)
        return np.array([math.cos(a), math.sin(a), 0.0])

    def vec(v: np.ndarray) -> Vector3:
        return tuple(round(float(x), 4) + 0.0 for x in v)  # type: ignore[return-value]

    def span(lo: float, hi: float) -> float:
        return max(round(min(float(rng.uniform(lo, hi)), remaining), 3), 0.001)

    if kind == "push":
        d = direction() * rng.uniform(0.01, 0.05)
        r = direction() * rng.uniform(0.05, 0.3) if rng.uniform() < 0.5 else np.zeros(3)
        return Push(t, vec(d), vec(r))
    if kind == "joint_push":
        joint = int(rng.integers(3))
        delta = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.2))
        return JointPush(t, joint, round(delta, 4))
    if kind == "target_shift":
        d = horizontal() * rng.uniform(0.02, 0.05)
        r = np.array([0.0, 0.0, rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.2)]) \
            if rng.uniform() < 0.5 else np.zeros(3)
        return TargetShift(t, vec(d), vec(r))
    if kind == "target_motion":
        dur = span(0.5, 1.5)
        v = horizontal() * rng.uniform(0.005, 0.03)
        w = np.array([0.0, 0.0, rng.uniform(-0.1, 0.1)]) if rng.uniform() < 0.5 \
            else np.zeros(3)
        return TargetMotion(t, dur, vec(v), vec(w))
    if kind == "hold":
        return Hold(t, span(0.2, 0.6))
    if kind == "obstacle":
        edge = float(rng.uniform(0.05, 0.15))
        centre = horizontal() * rng.uniform(1.5, 2.0) + np.array([0.0, 0.0, 0.5 * edge])
        return Obstacle(t, vec(centre), vec(np.full(3, edge)))
    dur = span(0.5, 1.5)
    return SensorNoise(t, dur, round(float(rng.uniform(0.0005, 0.0015)), 5),
                       round(float(rng.uniform(0.005, 0.015)), 4))
