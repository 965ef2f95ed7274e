"""The arguments of each pipeline step, declared once: name, default, rule and help.

The Python functions (:func:`dsmp.ingest`, :func:`dsmp.fit`, :func:`dsmp.reproduce`,
:func:`dsmp.evaluate`, ...) check their arguments with these rules (:func:`check`), and the
command line builds its options from the same declarations (the flag is the name with dashes,
``min_components`` -> ``--min-components``, unless stated), so a value one refuses the other
refuses too, with the same words (the argument's name as the caller spells it,
:func:`dsmp.validation.arg`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dsmp.formats.demo_csv import ANGLE_UNITS, LENGTH_UNITS, TIME_UNITS
from dsmp.learn.choices import (
    CLI_DEFAULTS,
    COUPLING_GAIN,
    LYAPUNOV_KINDS,
    ORIENTATIONS,
    REG_COVAR,
    SELECTIONS,
    WHICH,
)
from dsmp.validation import (
    COUPLINGS,
    IK_KINDS,
    MAX_COMPONENTS,
    MAX_SAMPLES_PER_DEMO,
    SEED_MAX,
    STABILITY_MODES,
    TRIMS,
    Interval,
    InvalidArgument,
    arg,
    check_auto,
    check_choice,
    check_ingest_setting,
    check_int,
    check_number,
    check_order,
    check_text,
    whole,
)

MAX_STARTS = 100_000  # rollouts of one sweep or region study
MAX_JOBS = 1024  # parallel processes
MAX_LYAPUNOV_TERMS = 32  # asymmetric terms of a wsaqf Lyapunov function


# --- rules: each checks a Python value (or the command line's text) and returns it converted


@dataclass(frozen=True)
class Real:
    """A finite number within ``interval``."""

    interval: Interval

    def check(self, value: Any, name: str) -> float:
        return check_number(value, name, self.interval)


@dataclass(frozen=True)
class Whole:
    """An integer in ``[low, high]``."""

    low: int
    high: int

    def check(self, value: Any, name: str) -> int:
        return check_int(value, name, self.low, self.high)


@dataclass(frozen=True)
class OneOf:
    """One of ``choices``."""

    choices: tuple[str, ...]

    def check(self, value: Any, name: str) -> str:
        return check_choice(value, name, self.choices)


@dataclass(frozen=True)
class Flag:
    """``True`` or ``False``."""

    def check(self, value: Any, name: str) -> bool:
        if not isinstance(value, bool):
            raise InvalidArgument(f"{name}: {value!r}; give True or False")
        return value


@dataclass(frozen=True)
class Name:
    """A non-empty string: a name, a path, or text the step parses (a pose, a duration)."""

    def check(self, value: Any, name: str) -> str:
        return check_text(os.fspath(value) if isinstance(value, os.PathLike) else value, name)


@dataclass(frozen=True)
class Setting:
    """One of ingest's numeric settings (:func:`dsmp.validation.check_ingest_setting`)."""

    key: str

    def check(self, value: Any, name: str) -> float:
        return check_ingest_setting(self.key, value, name)


@dataclass(frozen=True)
class Degree:
    """The local polynomial's degree, 1 to 5."""

    def check(self, value: Any, name: str) -> int:
        return check_order(value, name)


@dataclass(frozen=True)
class Components:
    """A number of Gaussians, or ``'auto'`` (chosen by the selection): ``None`` for auto.
    From Python at most :data:`MAX_COMPONENTS`; the command line leaves the bound to the
    data (an error naming how many the samples support)."""

    def check(self, value: Any, name: str) -> int | None:
        if value is None or check_auto(value, name, f"an integer from 1 to {MAX_COMPONENTS}"):
            return None
        if not name.startswith("--"):
            return check_int(value, name, 1, MAX_COMPONENTS)
        try:
            k = whole(str(value))
        except ValueError:
            raise InvalidArgument(f"{name} must be a positive integer or 'auto', got "
                                  f"'{value}'") from None
        if k < 1:
            raise InvalidArgument(f"{name} must be at least 1, got {k}")
        return k


Rule = Real | Whole | OneOf | Flag | Name | Setting | Degree | Components


@dataclass(frozen=True)
class Param:
    """One argument: its name in Python, default, rule and help (the CLI's too)."""

    name: str
    default: Any
    rule: Rule
    help: str
    flag: str = ""  # the command line's spelling when not --name-with-dashes
    metavar: str | None = None
    show_default: bool = True
    required: bool = False

    @property
    def option(self) -> str:
        return self.flag or "--" + self.name.replace("_", "-")


def positive(high: float, unit: str = "") -> Real:
    """A finite number in ``(0, high]``."""
    return Real(Interval(0.0, high, open_low=True, unit=unit))


def non_negative(high: float, unit: str = "") -> Real:
    """A finite number in ``[0, high]``."""
    return Real(Interval(0.0, high, unit=unit))


SEED = Whole(0, SEED_MAX)


class _Spelt(dict):  # type: ignore[type-arg]
    """Argument names as the caller spells them (:func:`dsmp.validation.arg`), for
    ``str.format_map``."""

    def __missing__(self, key: str) -> str:
        return arg(key)


@dataclass(frozen=True)
class Needs:
    """Argument ``name`` has an effect only when ``applies(values)`` holds (``values``: every
    argument, defaults included, and ``rollouts``: whether rollouts are given); given when
    it does not, it is refused with ``message`` (``{name}``: this argument, ``{other}``:
    another, as the caller spells them), which names the argument it depends on."""

    name: str
    applies: Callable[[Mapping[str, Any]], bool]
    message: str


@dataclass(frozen=True)
class Spec:
    """The arguments of one step, in the order the CLI lists them, and the ones that apply
    only with another (``needs``)."""

    params: tuple[Param, ...]
    needs: tuple[Needs, ...] = ()
    flags: Mapping[str, str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "flags", {p.name: p.option for p in self.params})

    def __getitem__(self, name: str) -> Param:
        return next(p for p in self.params if p.name == name)

    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params}

    def explicit(self, values: Mapping[str, Any]) -> set[str]:
        """The names of ``values`` a caller gave: not ``None`` and not the default (the
        command line knows better: it asks click which options were typed)."""
        defaults = self.defaults()
        return {k for k, v in values.items()
                if v is not None and (k not in defaults or not _same(v, defaults[k]))}

    def check_needs(self, values: Mapping[str, Any], given: Iterable[str]) -> None:
        """Refuse an argument of ``given`` that has no effect with the other ``values`` (one
        line naming both, before any work) instead of ignoring it silently."""
        given = set(given)
        every = {**self.defaults(), **values}
        for rule in self.needs:
            if rule.name in given and not rule.applies(every):
                raise InvalidArgument(rule.message.format_map(_Spelt(name=arg(rule.name))))

    def check(self, values: Mapping[str, Any], skip: Sequence[str] = ()) -> dict[str, Any]:
        """``values`` checked and converted by their rules (``None`` passes where the default
        is ``None``); an unknown name is a :class:`TypeError`, as Python's own."""
        known = {p.name: p for p in self.params}
        out: dict[str, Any] = {}
        for key, value in values.items():
            if key not in known:
                raise TypeError(f"unexpected argument {key!r}; the arguments: "
                                f"{', '.join(known)}")
            p = known[key]
            if key in skip or (value is None and p.default is None and not p.required):
                out[key] = value
            else:
                out[key] = p.rule.check(value, arg(key))
        return out


def _same(value: Any, default: Any) -> bool:
    try:
        return bool(value == default)
    except (TypeError, ValueError):  # an array
        return False


def _ideal(values: Mapping[str, Any]) -> bool:
    """``robot`` is the ideal end effector (no joints, no IK)."""
    from dsmp.sim.reproduce import IDEAL_NAMES

    return values["robot"] in IDEAL_NAMES


def _arm_qp(values: Mapping[str, Any]) -> bool:
    """An arm driven by the QP IK (its solver and its homing recovery apply)."""
    return not _ideal(values) and values["ik"] == "qp"


# the smallest tolerances: a nanometre, a micro-degree (below them a rollout only times
# out: 1e-320 is a mistake, not a demand)
TOLERANCE_FLOOR = {"m": 1e-9, "deg": 1e-6}


def _tol(unit: str, what: str, high: float, default: float, of: str) -> Param:
    return Param({"m": "pos_tol", "deg": "ori_tol"}[unit], default,
                 Real(Interval(TOLERANCE_FLOOR[unit], high, unit=unit)),
                 f"{what} tolerance of {of} ({'m' if unit == 'm' else 'degrees'}).")


SEED_HELP = "Random seed."
JOBS = Param("jobs", None, Whole(1, MAX_JOBS), "", show_default=False)
DASK = Param("dask", None, Name(), "", metavar="ADDRESS", show_default=False)
ROBOT_URDF = Param("robot_urdf", None, Name(), "The URDF of rollouts reproduced on a URDF path "
                   "(for joint margins and plots); a path recorded in a rollout file is never "
                   "opened by itself.", show_default=False)

INGEST = Spec((
    Param("length_unit", "m", OneOf(tuple(LENGTH_UNITS)), "Unit of the position columns."),
    Param("angle_unit", "rad", OneOf(tuple(ANGLE_UNITS)), "Unit of the 'phi' column."),
    Param("time_unit", "s", OneOf(tuple(TIME_UNITS)), "Unit of the 't' column."),
    Param("window", 0.15, Setting("window"),
          "Derivative window in seconds (local polynomial fit)."),
    Param("order", 2, Degree(), "Degree of the local polynomial."),
    Param("trim", "head", OneOf(TRIMS),
          "Cut the motionless head and/or tail of each demonstration (the still tail at the "
          "target teaches the DS that the velocity vanishes there)."),
    Param("still_speed", 0.01, Setting("still_speed"),
          "Below this speed (m/s) the end effector counts as still."),
    Param("still_angular_speed", 0.2, Setting("still_angular_speed"),
          "Below this angular speed (rad/s) the end effector counts as still."),
    Param("axis_hold_angle", 5.0, Setting("axis_hold_angle"),
          "Degrees below which the axis-angle axis is held (it is undefined at 0)."),
    Param("position_frame", "mean", OneOf(("mean", "demo")),
          "Without target columns (the final pose is the target): express positions in one "
          "frame, the demos' mean final orientation, or each in its own."),
    Param("allow_implausible", False, Flag(),
          "Skip the unit checks: ingest positions beyond 10 m from the origin, speeds (the "
          "target's too) beyond 10 m/s or 50 rad/s, a median sample step over 0.5 s, |phi| "
          "beyond 2 pi or demos whose sizes differ 50x (by default an error naming the unit "
          "option)."),
))

_FIT_DEFAULTS = {"reg_covar": REG_COVAR, "coupling_gain": COUPLING_GAIN, **CLI_DEFAULTS}
FIT = Spec((
    Param("components", "auto", Components(),
          "Number of Gaussians K, or 'auto' to choose it by --select."),
    Param("selection", _FIT_DEFAULTS["selection"], OneOf(SELECTIONS),
          "How 'auto' K (and --stability auto) are chosen: rollouts from left-out "
          "demonstrations' starts scored against them, or BIC (K only).", flag="--select"),
    Param("samples_per_demo", _FIT_DEFAULTS["samples_per_demo"],
          Whole(0, MAX_SAMPLES_PER_DEMO),
          "Fit on at most this many samples of each demonstration, evenly spaced (0: all)."),
    Param("min_components", 1, Whole(1, MAX_COMPONENTS),
          "Smallest K tried by --components auto."),
    Param("max_components", 10, Whole(1, MAX_COMPONENTS),
          "Largest K tried by --components auto."),
    Param("init", "mesh", OneOf(("mesh", "kmeans++")),
          "k-means seeding: uniform mesh over the phase (the paper) or k-means++."),
    Param("seed", 0, SEED, SEED_HELP),
    Param("reg_covar", _FIT_DEFAULTS["reg_covar"], positive(10.0),
          "Covariance regularisation, relative to each dimension's data variance."),
    Param("orientation", "rotvec", OneOf(ORIENTATIONS), "State of the orientation DS."),
    Param("only", "both", OneOf(WHICH), "Fit only one of the two DS."),
    Param("stability", _FIT_DEFAULTS["stability"], OneOf(STABILITY_MODES),
          "diffeo: the demonstrations' path straightened by a learned diffeomorphism, a "
          "straight approach pulled back (exact certificate), the GMR repaired against its "
          "V taking over where the map cannot straighten the path; global: GMR repaired to "
          "converge from everywhere (Lyapunov certificate); lpv: a mixture of stable linear "
          "systems (exact certificate); auto: the best of the three by --select rollout; "
          "local: f(0) = 0 and a Hurwitz Jacobian there; none: Eq. 7 alone."),
    Param("lyapunov", _FIT_DEFAULTS["lyapunov"], OneOf(tuple(LYAPUNOV_KINDS)),
          "Lyapunov candidate of --stability global."),
    Param("lyapunov_terms", 3, Whole(0, MAX_LYAPUNOV_TERMS),
          "Asymmetric terms of a wsaqf Lyapunov function."),
    Param("decay_rate", None, positive(1000.0, "1/s"),
          "Minimum decay rate alpha (1/s) near the attractor [default: 12 / median "
          "demonstration duration for global, 3 / duration for lpv].", show_default=False),
    Param("local_radius", 0.1, positive(100.0),
          "Radius of the local repair, in standard deviations of the states."),
    Param("orientation_coupling", _FIT_DEFAULTS["orientation_coupling"], OneOf(COUPLINGS),
          "progress: the desired orientation learned as a function of the position DS's "
          "progress (its Lyapunov value), tracked; hybrid: of position and progress; "
          "position: of position; none: the paper's independent orientation DS."),
    Param("coupling_gain", _FIT_DEFAULTS["coupling_gain"], positive(1000.0),
          "Tracking gain of the orientation coupling (progress, hybrid or position), in "
          "e-folds of the tracking error per demonstration duration."),
    Param("background", _FIT_DEFAULTS["background"],
          Real(Interval(0.0, 0.5, open_high=True)),
          "Weight of the broad mixture component that heads for the target where the "
          "demonstrations thin out (0: none)."),
), needs=(
    *(Needs(name, lambda v: v["components"] in ("auto", None),
            "{name} bounds the K that {components} auto tries; with {components} N it has no "
            "effect: leave it out (or give {components} auto)")
      for name in ("min_components", "max_components")),
    # the options of some constructions (dsmp.learn.fit); auto tries global among them
    Needs("decay_rate", lambda v: v["stability"] != "none",
          "{name} is the decay rate of a stable construction; with {stability} none (Eq. 7 "
          "alone) it has no effect: leave it out"),
    Needs("local_radius", lambda v: v["stability"] in ("local", "global", "auto"),
          "{name} sizes the local repair of {stability} local or global (auto tries global); "
          "with another it has no effect: leave it out"),
    Needs("lyapunov", lambda v: v["stability"] in ("global", "auto"),
          "{name} is the Lyapunov candidate of {stability} global (auto tries it); with "
          "another it has no effect: leave it out"),
    Needs("lyapunov_terms", lambda v: v["stability"] in ("global", "auto")
          and v["lyapunov"] == "wsaqf",
          "{name} counts the asymmetric terms of {lyapunov} wsaqf with {stability} global or "
          "auto; otherwise it has no effect: leave it out"),
    Needs("coupling_gain", lambda v: v["orientation_coupling"] != "none",
          "{name} is the tracking gain of an orientation coupling; with {orientation_coupling} "
          "none it has no effect: leave it out"),
))

REPRODUCE = Spec((
    Param("robot", None, Name(), "Robot name (see dsmp robots), 'none', or a URDF.",
          required=True, show_default=False),
    Param("ee_frame", None, Name(), "End-effector frame (required with a URDF).",
          show_default=False),
    Param("target_pose", None, Name(),
          "Target pose x,y,z,qw,qx,qy,qz in the world frame, or 'auto': placed in the robot's "
          "workspace so the --region box is within reach (for a robot the task was not "
          "recorded on) [default: the demonstrations' mean target].", show_default=False),
    Param("start_q", None, Name(), "Start configuration q1,q2,... (rad).", show_default=False),
    Param("start_pose", None, Name(),
          "Start pose x,y,z,qw,qx,qy,qz in the world frame, solved by IK [default: the "
          "demonstrations' mean start relative to the target].", show_default=False),
    Param("dt", 0.002, Real(Interval(1e-5, 1.0, unit="s")), "Control period (s)."),
    Param("duration", "auto", Name(),
          "Longest rollout (s), or auto: the largest of 10 s, 10 x the demonstrations' "
          "duration and 1.5 x the model's certified arrival bound; a rollout stops earlier "
          "once converged (see --settle)."),
    _tol("m", "Position", 10.0, 0.002, "convergence, as evaluate's"),
    _tol("deg", "Orientation", 180.0, 1.0, "convergence, as evaluate's"),
    Param("settle", 0.0, non_negative(1e5, "s"),
          "Seconds to run on after the first reach (to record the steady state)."),
    Param("scenario", None, Name(),
          "Perturbation scenario (TOML, schemas/scenario.schema.json).", show_default=False),
    Param("perturb", None, OneOf(("random",)),
          "Draw a random perturbation scenario (with --seed).", show_default=False),
    Param("seed", 0, SEED, "Seed of --perturb random and of sensor noise."),
    Param("ik", "qp", OneOf(IK_KINDS),
          "qp: Eq. 9-10 with hard limits; clip, pinv: baselines."),
    Param("coupling", "coupled", OneOf(("coupled", "sequential")),
          "coupled (the paper) or sequential (position first, then orientation)."),
    Param("qp_solver", "active-set", Name(),
          "active-set (exact, compiled with the whole loop), osqp (persistent, warm-started) "
          "or any solver qpsolvers offers."),
    Param("motor_lag", 0.0, non_negative(10.0, "s"),
          "First-order lag (s) of the joints behind the command."),
    Param("recovery", "home", OneOf(("home", "none")),
          "At a stall (a joint on its stop, a singularity): home: move in joint space towards "
          "an IK solution of the target, then the DS again; none: the plain Eq. 9-10 step "
          "throughout (the paper's comparisons)."),
    Param("position_only", False, Flag(), "Control the position only."),
    Param("simulator", "kinematic", OneOf(("kinematic", "mujoco")),
          "kinematic: the joints integrate the command; mujoco: a simulated arm (masses, "
          "gravity, torque limits) tracks it, pushes are forces on the hand "
          "(pip install 'dsmp[sim]')."),
    Param("starts", None, Whole(1, MAX_STARTS),
          "Reproduce from N seeded starts in the --region box; -o is then a directory.",
          show_default=False),
    Param("starts_from", None, Name(),
          "Reproduce from the first pose of each demonstration in this dataset (e.g. ones "
          "held out of the fit, for evaluate --held-out); -o is then a directory.",
          metavar="DATASET.h5", show_default=False),
    Param("region", 2.0, positive(1000.0),
          "With --starts: scale of the demonstrations' bounding box."),
    Param("jobs", None, JOBS.rule, "With --starts: parallel processes [default: all cores].",
          show_default=False),
    Param("dask", None, Name(), "With --starts: run the rollouts on this Dask scheduler "
          "(e.g. tcp://10.0.0.5:8786).", metavar="ADDRESS", show_default=False),
), needs=(
    Needs("start_pose", lambda v: v["start_q"] is None,
          "{start_pose} and {start_q} both set the start (a pose solved by IK, a "
          "configuration); give one of them"),
    Needs("ee_frame", lambda v: not _ideal(v),
          "{ee_frame} picks an arm's end-effector frame; {robot} none (the ideal end "
          "effector) has none: leave {ee_frame} out"),
    Needs("ik", lambda v: not _ideal(v),
          "{ik} picks an arm's IK; {robot} none (the ideal end effector) follows the DS "
          "without one: leave {ik} out"),
    Needs("qp_solver", _arm_qp,
          "{qp_solver} is the solver of {ik} qp on an arm (not of {robot} none, clip or "
          "pinv): leave {qp_solver} out"),
    Needs("recovery", _arm_qp,
          "{recovery} (homing at a stall) is {ik} qp's on an arm (not {robot} none's, clip's "
          "or pinv's): leave {recovery} out"),
    Needs("region", lambda v: v["starts"] is not None or v["target_pose"] == "auto",
          "{region} scales the box of {starts} N (or of {target_pose} auto); without "
          "either it has no effect: give one or leave {region} out"),
))

EVALUATE = Spec((
    Param("dataset", None, Name(),
          "Compare the rollouts with these demonstrations: mean distance (mm, deg) from the "
          "nearest, time over its duration, velocity RMSE, e_dot.", metavar="DATASET.h5",
          show_default=False),
    Param("held_out", None, Name(),
          "Demonstrations kept out of the fit (ingested alone): each rollout is also measured "
          "against the one starting nearest it, over the demo-to-demo floor.",
          metavar="DATASET.h5", show_default=False),
    Param("model", None, Name(), "Without rollouts: the model's region of applicability.",
          metavar="MODEL.h5", show_default=False),
    Param("region", 2.0, positive(1000.0),
          "With --model: scale of the demonstrations' bounding box the starts fill."),
    Param("starts", 200, Whole(1, MAX_STARTS), "With --model: number of starts."),
    Param("seed", 0, SEED, "With --model: seed of the starts."),
    Param("time_budget", None, positive(1e5, "s"),
          "With --model: seconds per rollout [default: 10 x median demonstration duration].",
          show_default=False),
    _tol("m", "Position", 10.0, 0.002, "a successful rollout"),
    _tol("deg", "Orientation", 180.0, 1.0, "a successful rollout"),
    ROBOT_URDF,
    Param("jobs", None, JOBS.rule,
          "Rollout files evaluated in parallel processes [default: all cores].",
          show_default=False),
    Param("dask", None, Name(),
          "Evaluate on this Dask scheduler (the workers must see the files).",
          metavar="ADDRESS", show_default=False),
), needs=(
    *(Needs(name, lambda v: v["model"] is not None,
            "{name} is the region study's ({model} MODEL.h5, no rollouts); measuring rollouts "
            "it has no effect: leave it out")
      for name in ("region", "starts", "seed", "time_budget")),
    *(Needs(name, lambda v: v["model"] is None,
            "{name} is the rollouts' tolerance; the region study of {model} has its own "
            "(1 mm, 1 deg): leave it out")
      for name in ("pos_tol", "ori_tol")),
))

PLOT = Spec((
    Param("dataset", None, Name(), "Demonstrations to draw (paths, phase plots).",
          metavar="DATASET.h5", show_default=False),
    Param("model", None, Name(), "Model to draw (phase plots with the GMM, streamlines).",
          metavar="MODEL.h5", show_default=False),
    Param("region", 2.0, positive(1000.0),
          "Region box drawn on the streamlines (x the demonstrations' extent)."),
    ROBOT_URDF,
), needs=(
    Needs("region", lambda v: v["model"] is not None,
          "{region} sizes the box drawn on the streamlines of {model}; without {model} it "
          "has no effect: give {model} MODEL.h5 or leave {region} out"),
    Needs("robot_urdf", lambda v: bool(v.get("rollouts")),
          "{robot_urdf} draws the joints of rollouts reproduced on that URDF; without "
          "rollout files it has no effect: give them (ROLLOUT.h5...) or leave it out"),
))

REPLAY = Spec((
    Param("dataset", None, Name(), "Draw the task's demonstrations (in the target frame).",
          metavar="DATASET.h5", show_default=False),
    Param("layout", "side", OneOf(("side", "overlay")),
          "Several rollouts side by side, or overlaid in one place."),
    Param("fps", 30.0, Real(Interval(1.0, 120.0, unit="frames/s")),
          "Frames per second the animation is decimated to."),
    Param("robot_urdf", None, Name(), "The URDF of rollouts reproduced on a URDF path (to draw "
          "the arm); a path recorded in a rollout file is never opened by itself.",
          show_default=False),
))
