"""``dsmp reproduce``'s library side: resolve the robot, target and start, then run the loop."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.policy import Policy, lift_planar
from dsmp.rotations import (
    Array,
    axis_angle_to_quat,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    rotvec_to_quat,
)
from dsmp.sim.kinematics import ArmKinematics, IdealEndEffector
from dsmp.sim.postures import UNREACHABLE_ANGLE, UNREACHABLE_POSITION, centred_solution
from dsmp.validation import (
    AUTO,
    MAX_POSITION,
    UNIT_TOLERANCE,
    InvalidArgument,
    decimal,
    unit_norm,
)

IDEAL_NAMES = ("none",)
# streams of the seeded searches: each candidate, draw and posture search has its own
# generator, keyed by (seed, search, index), so one search taking another branch (a
# restart more or less) cannot shift the random numbers of the others
TARGET_SEARCH, START_SEARCH, POSE_SEARCH = 0, 1, 2


def search_rng(seed: int, search: int, *index: int) -> np.random.Generator:
    """The generator of candidate ``index`` (one or more integers) of search ``search``."""
    return np.random.default_rng([seed, search, *index])



@dataclass
class Setup:
    kin: ArmKinematics | IdealEndEffector
    ee_frame: str
    target_position: Array
    target_quaternion: Array


def load_kinematics(robot: str, ee_frame: str | None) -> tuple[ArmKinematics | IdealEndEffector,
                                                               str]:
    if robot in IDEAL_NAMES:
        return IdealEndEffector(), "-"
    from dsmp.robots import load_robot

    arm = load_robot(robot, ee_frame)
    return ArmKinematics(arm), arm.ee_frame


def check_control_period(policy: Policy, dt: float, model_file: str | None) -> None:
    """Refuse a control period longer than the Euler step a DS's certificate covers."""
    for ds in policy.systems:
        tau = ds.field.step_margin
        certified = ds.field.lyapunov is not None or ds.field.lpv is not None
        if certified and tau > 0 and dt > tau * (1 + 1e-9):
            duration = float(ds.info.get("demo_duration", float("nan")))
            raise DsmpError(f"--dt {dt:g} s is longer than the step the {ds.name} DS is "
                            f"certified for ({tau:g} s; its demonstrations last {duration:g} s); "
                            f"give --dt {tau:g} or less", model_file)


AUTO_DURATION_FACTOR = 10.0  # --duration auto: this many times the demonstrations' duration
AUTO_DURATION_MIN = 10.0  # s


def demo_duration(policy: Policy) -> float:
    """The longest of the DS's (median) demonstration durations, 0 if none is recorded."""
    durations = [float(ds.info.get("demo_duration", 0.0)) for ds in policy.systems]
    return max((d for d in durations if math.isfinite(d) and d > 0), default=0.0)


def event_window(policy: Policy) -> float:
    """Span of ``--perturb random`` with ``--duration auto``: 2 x the demonstrations'
    duration (10 s if unknown)."""
    duration = demo_duration(policy)
    return 2.0 * duration if duration > 0 else AUTO_DURATION_MIN


AUTO_BOUND_FACTOR = 1.5  # --duration auto: at least this times the certified arrival bound


def parse_duration(text: str, policy: Policy | None) -> float:
    """``--duration``: seconds, or ``auto`` = the largest of 10 s, 10 x the demonstrations'
    duration and 1.5 x the DS's certified arrival-time bound from the 2x region
    (:meth:`dsmp.policy.DynamicalSystem.arrival_bound`, the region study's budget), room for
    the arm's stalls and homing; a rollout that converges stops sooner, so a long budget
    costs only the rollouts that fail."""
    if text == AUTO:
        assert policy is not None
        bounds = [ds.arrival_bound() for ds in policy.systems]
        bound = max((b for b in bounds if b is not None and math.isfinite(b)), default=0.0)
        return max(AUTO_DURATION_MIN, AUTO_DURATION_FACTOR * demo_duration(policy),
                   AUTO_BOUND_FACTOR * bound)
    try:
        return decimal(text)
    except ValueError:
        raise DsmpError(f"--duration takes seconds or 'auto', got '{text}'") from None


# What a pose or configuration given on the command line (or a model's reference target) may be.
# m: |reference target| a model may record: its arrays' bound (a dataset ingested with
# --allow-implausible may be km-scale, and its model must still reproduce)
MAX_MODEL_POSITION = 1e6


def _numbers(text: str, option: str, form: str) -> list[float]:
    """Comma-separated finite numbers of ``option``."""
    try:
        values = [decimal(v) for v in text.split(",")]
    except ValueError:
        raise DsmpError(f"{option} takes numbers {form}, got '{text}'") from None
    bad = [v for v in values if not math.isfinite(v)]
    if bad:
        raise DsmpError(f"{option}: {bad[0]} is not a finite number; give {form}")
    return values


def checked_position(position: Array, what: str, source: str | None = None,
                     fix: str = "certainly a unit mistake: give metres",
                     limit: float = MAX_POSITION) -> Array:
    """A position within ``limit`` (:data:`MAX_POSITION`) of the origin."""
    distance = math.hypot(*(float(v) for v in position))  # no overflow for 1e300
    if distance > limit:
        raise DsmpError(f"{what}: the position is {distance:g} m from the origin, more than "
                        f"{limit:g} m; {fix}", source)
    return np.asarray(position, float)


def unit_quaternion(quat: Array, what: str, source: str | None = None,
                    fix: str = "give a unit quaternion qw,qx,qy,qz, e.g. 1,0,0,0") -> Array:
    """``quat`` normalised if its norm is within :data:`UNIT_TOLERANCE` of 1, else refused."""
    values = [float(v) for v in quat]
    norm = unit_norm(values)
    if norm is None:
        shown = ",".join(f"{v:g}" for v in values)
        raise DsmpError(f"{what}: the quaternion {shown} has norm {math.hypot(*values):.4g}, "
                        f"not 1 (within {UNIT_TOLERANCE:g}); {fix}", source)
    return np.asarray(values) / norm


def parse_pose(text: str, option: str) -> tuple[Array, Array]:
    """``x,y,z[,qw,qx,qy,qz]`` (m, unit quaternion scalar first) from the command line:
    finite, within :data:`MAX_POSITION`, the quaternion unit within :data:`UNIT_TOLERANCE`
    (then normalised)."""
    form = "x,y,z[,qw,qx,qy,qz]"
    values = _numbers(text, option, form)
    if len(values) not in (3, 7):
        raise DsmpError(f"{option} takes 3 or 7 numbers {form}, got {len(values)}")
    position = checked_position(np.array(values[:3]), option)
    if len(values) == 3:
        return position, np.array([1.0, 0.0, 0.0, 0.0])
    return position, unit_quaternion(np.array(values[3:]), option)


def default_target(policy: Policy, model_file: str) -> tuple[Array, Array]:
    """The reference target the model records (its demonstrations' mean target), checked:
    ``{"position": [x, y, z], "quaternion": [qw, qx, qy, qz]}``, finite, unit quaternion."""
    ref = policy.provenance.get("reference_target")
    if not ref:
        raise DsmpError("records no target pose (its dataset had no 3-D target); give "
                        "--target-pose x,y,z,qw,qx,qy,qz", model_file)
    fix = ("the file is damaged or was altered: write it again with dsmp fit, or give "
           "--target-pose x,y,z,qw,qx,qy,qz")
    what = "provenance 'reference_target'"
    if not isinstance(ref, dict):
        raise DsmpError(f"{what} is not a table of 'position' and 'quaternion'; {fix}",
                        model_file)
    arrays = []
    for key, n in (("position", 3), ("quaternion", 4)):
        value = ref.get(key)
        if not (isinstance(value, list) and len(value) == n and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value)):
            raise DsmpError(f"{what}: '{key}' is not a list of {n} finite numbers; {fix}",
                            model_file)
        arrays.append(np.array(value, float))
    return (checked_position(arrays[0], what, model_file, fix, MAX_MODEL_POSITION),
            unit_quaternion(arrays[1], what, model_file, fix))


def parse_start_q(text: str, kin: ArmKinematics | IdealEndEffector) -> Array:
    """``--start-q``: ``nq`` finite numbers, checked by :func:`check_start_q`."""
    return check_start_q(kin, np.array(_numbers(text, "--start-q", "q1,q2,...")))


def relative_start(policy: Policy) -> tuple[Array, Array]:
    """The demonstrations' mean start, in the target frame (position, quaternion)."""
    def start_of(ds: Any) -> Array:
        value = ds.info.get("demo_start")  # the model reader decodes it from JSON
        return np.asarray(value if value is not None else ds.bounding_box.mean(axis=0), float)

    position = (lift_planar(start_of(policy.position)) if policy.position is not None
                else np.zeros(3))
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    if policy.orientation is not None:
        quat = _state_to_quat(policy, start_of(policy.orientation))
    return position, quat


def to_world(target_p: Array, target_q: Array, rel_p: Array, rel_q: Array) -> tuple[Array, Array]:
    """Pose in the world from a pose in the target frame."""
    return (target_p + quat_to_matrix(target_q) @ rel_p,
            quat_normalize(quat_multiply(target_q, rel_q)))


def target_for_start(start_p: Array, start_q: Array, rel_p: Array,
                     rel_q: Array) -> tuple[Array, Array]:
    """The target pose that puts a world pose at ``(rel_p, rel_q)`` in the target's frame
    (the inverse of :func:`to_world`)."""
    target_q = quat_normalize(quat_multiply(start_q, quat_conjugate(rel_q)))
    return start_p - quat_to_matrix(target_q) @ rel_p, target_q


FULL_POSE_DOF = 6  # joints an arm needs to reach every orientation at a position


def check_reachable(kin: ArmKinematics | IdealEndEffector, position: Array, quat: Array | None,
                    what: str, rng: np.random.Generator, q0: Array | None = None,
                    source: str | None = None, full_pose: bool | None = None,
                    fix: str = "move the target (--target-pose, or 'auto'), the start, or use "
                               "another robot") -> Array:
    """A configuration reaching the pose, or a DsmpError saying by how much it is missed
    (naming ``source``, the model file, when the pose comes from its demonstrations, and
    ``fix``).  ``full_pose``: the orientation must be reached too (within 2 degrees);
    default: when the arm has 6 or more joints moving the end effector, else (a 5-DOF arm)
    the position within 2 mm and the orientation as closely as the arm allows, the rule of
    the region's starts (:func:`region_start_configurations`)."""
    if isinstance(kin, IdealEndEffector):
        return np.concatenate([position, quat if quat is not None else [1.0, 0, 0, 0]])
    start = kin.robot.q_middle if q0 is None else q0
    if full_pose is None:
        full_pose = kin.task_dof >= FULL_POSE_DOF
    closest = not full_pose and quat is not None
    centred = centred_solution(kin, position, quat, start, rng, attempts=12,
                                angle_tolerance=None if closest else UNREACHABLE_ANGLE)
    if centred is not None:
        return centred
    q, err_p, err_r = kin.solve_pose(position, None if closest else quat, start, rng)
    if err_p > UNREACHABLE_POSITION or err_r > UNREACHABLE_ANGLE:
        missed = (f"{err_p * 1000:.1f} mm (the position; a {kin.task_dof}-joint arm matches "
                  "the orientation as closely as it can)" if closest else
                  f"{err_p * 1000:.1f} mm and {math.degrees(err_r):.1f} degrees")
        raise DsmpError(f"{what} is out of reach of {kin.name}: the closest configuration "
                        f"misses it by {missed}; {fix}", source)
    return q


def start_solution(kin: ArmKinematics, position: Array, quat: Array | None, q_seed: Array,
                   rng: np.random.Generator, attempts: int = 2) -> Array | None:
    """The demonstrations' start as :func:`check_reachable` judges it, in ``attempts``
    (``--target-pose auto`` places the target by it, so the start it promises is reached):
    the full pose on an arm of 6 or more joints, else the position and the closest
    orientation."""
    full = quat is not None and kin.task_dof >= FULL_POSE_DOF
    return centred_solution(kin, position, quat, q_seed, rng, attempts=attempts,
                             angle_tolerance=UNREACHABLE_ANGLE if full else None)


def continuous_pairs(kin: ArmKinematics) -> tuple[tuple[int, str], ...]:
    """``(index in q, joint name)`` of every continuous joint's ``(cos, sin)`` pair."""
    model = kin.robot.model
    return tuple((int(model.idx_qs[j]), str(model.names[j])) for j in range(1, model.njoints)
                 if model.nqs[j] == 2)


def unit_pairs(kin: ArmKinematics, q: Array, name: str,
               pairs: tuple[tuple[int, str], ...] | None = None) -> Array:
    """``q`` with every continuous joint's ``(cos, sin)`` pair normalised; a pair farther than
    :data:`UNIT_TOLERANCE` from unit norm is refused, naming ``name`` (the argument).
    ``pairs``: :func:`continuous_pairs` of ``kin``, computed once by a caller in a loop."""
    for iq, joint in continuous_pairs(kin) if pairs is None else pairs:
        c, s = float(q[iq]), float(q[iq + 1])
        norm = unit_norm([c, s])
        if norm is None:
            raise InvalidArgument(
                f"{name}: joint {joint!r} is continuous, its values {iq + 1} "
                f"and {iq + 2} are (cos, sin) of its angle; ({c:g}, {s:g}) has norm "
                f"{math.hypot(c, s):.4g}, not 1 (within {UNIT_TOLERANCE:g}): give cos a, "
                "sin a, e.g. 1,0")
        q[iq], q[iq + 1] = c / norm, s / norm
    return q


def check_start_q(kin: ArmKinematics | IdealEndEffector, q: Array) -> Array:
    """A start configuration: ``nq`` finite values; for the ideal end effector ``[p; quat]``
    (position within :data:`MAX_POSITION`, unit quaternion); for an arm every continuous
    joint's ``(cos, sin)`` pair of unit norm and every bounded joint within its limits.
    Quaternions and pairs within :data:`UNIT_TOLERANCE` of unit norm come back normalised."""
    q = np.array(q, float)
    if len(q) != kin.nq:
        raise DsmpError(f"--start-q has {len(q)} values; {kin.name} has nq = {kin.nq}")
    if not np.all(np.isfinite(q)):
        raise DsmpError(f"--start-q: {q[~np.isfinite(q)][0]} is not a finite number")
    if isinstance(kin, IdealEndEffector):
        checked_position(q[:3], "--start-q (x,y,z of the ideal end effector)")
        q[3:] = unit_quaternion(q[3:], "--start-q (qw,qx,qy,qz of the ideal end effector)")
        return q
    q = unit_pairs(kin, q, "--start-q")
    if kin.violations(q, tol=0.0):
        th = kin.theta(q)
        j = kin.joints
        bad = [i for i in range(kin.nv) if j.bounded[i] and not j.lower[i] <= th[i] <= j.upper[i]]
        i = bad[0]
        raise DsmpError(
            f"--start-q is outside the joint limits: joint {i} ({kin.joint_names[i]}) = "
            f"{th[i]:.4g}, limits [{j.lower[i]:.4g}, {j.upper[i]:.4g}]"
        )
    return q


def region_start_configurations(
    kin: ArmKinematics | IdealEndEffector, policy: Policy, target_p: Array, target_q: Array,
    n: int, factor: float, seed: int, use_orientation: bool, max_draws: int = 50,
    q_seed: Array | None = None,
) -> list[Array]:
    """``n`` seeded starts filling the demonstrations' box scaled by ``factor``.

    Positions (and orientations) are drawn in the target frame from the DS bounding boxes
    (:func:`dsmp.region.region_starts`); each is solved by IK from ``q_seed`` (the
    configuration reaching the target: starts stay on the arm's IK branch of the task, default
    the middle of the ranges).  A drawn position the robot cannot reach within 2 mm is replaced
    by the next draw of the same seeded stream; the orientation is matched as closely as the
    arm allows (an under-actuated arm reaches only a subset: its position is then solved
    alone, from the closest full-pose solution), and the rollout records the start it really
    had.
    """
    from dsmp.region import region_starts

    count = n * max_draws
    positions = lift_planar(region_starts(policy.position, factor, count, seed))
    orientations = (region_starts(policy.orientation, factor, count, seed + 1)
                    if use_orientation and policy.orientation is not None else None)
    starts: list[Array] = []
    for i in range(count):
        if len(starts) == n:
            break
        rel_q = None if orientations is None else _state_to_quat(policy, orientations[i])
        q = _start_configuration(kin, target_p, target_q, positions[i], rel_q, q_seed,
                                 search_rng(seed, START_SEARCH, i))
        if q is not None:
            starts.append(q)
    if len(starts) < n:
        raise DsmpError(
            f"only {len(starts)} of {count} drawn starts in the {factor:g}x region are within "
            f"reach of {kin.name}; lower --region or --starts, or move the target"
        )
    return starts


def _start_configuration(kin: ArmKinematics | IdealEndEffector, target_p: Array,
                         target_q: Array, rel_p: Array, rel_q: Array | None,
                         q_seed: Array | None, rng: np.random.Generator) -> Array | None:
    """The configuration of a start given relative to the target (``rel_q`` None: the
    orientation is free, the target's used): the pose itself on the ideal end effector, else
    :func:`centred_solution` from ``q_seed`` (default the middle of the ranges), or None out
    of reach."""
    position, quat = to_world(target_p, target_q, rel_p,
                              np.array([1.0, 0.0, 0.0, 0.0]) if rel_q is None else rel_q)
    if isinstance(kin, IdealEndEffector):
        return np.concatenate([position, quat])
    return centred_solution(kin, position, None if rel_q is None else quat,
                             kin.robot.q_middle if q_seed is None else q_seed, rng)


def demonstration_start_configurations(
    kin: ArmKinematics | IdealEndEffector, dataset: Any, target_p: Array, target_q: Array,
    seed: int, use_orientation: bool, q_seed: Array | None = None,
) -> list[Array]:
    """One start per demonstration of ``dataset``: its first pose (position, and orientation
    when the dataset and the run have one), taken relative to the target as recorded and
    placed at ``(target_p, target_q)``, solved by IK as the region starts are (from
    ``q_seed``, on the task's IK branch).  A start out of the arm's reach is a
    :class:`DsmpError` naming the demonstration."""
    starts: list[Array] = []
    where = getattr(dataset, "path", None) or None
    for i, demo in enumerate(dataset.demos):
        if demo.position is None or not len(demo.position):
            raise DsmpError(f"demonstration '{demo.name}' has no positions to start from", where)
        rel_p = lift_planar(np.asarray(demo.position[:1], float))[0]
        rel_q = (np.asarray(demo.quaternion[0], float)
                 if use_orientation and demo.quaternion is not None else None)
        q = _start_configuration(kin, target_p, target_q, rel_p, rel_q, q_seed,
                                 search_rng(seed, START_SEARCH, i))
        if q is None:
            raise DsmpError(f"the start of demonstration '{demo.name}' is out of reach of "
                            f"{kin.name} at this target; move the target (--target-pose)",
                            where)
        starts.append(q)
    return starts


def place_target(kin: ArmKinematics | IdealEndEffector, policy: Policy, seed: int,
                 factor: float = 2.0, candidates: int = 60, probes: int = 8,
                 use_orientation: bool = True) -> tuple[Array, Array, Array]:
    """A target pose for a robot the task was not recorded on (``--target-pose auto``).

    Candidates are the end-effector poses of seeded random configurations 25 % inside the joint
    ranges (so the target itself is reachable, in a posture natural for the arm); the first
    one from which the demonstrations' mean start (the full pose, or on an arm of fewer
    than 6 joints the position and the closest orientation, as :func:`check_reachable`
    judges it) and the positions of ``probes`` seeded poses of the ``factor`` region
    (:func:`region_start_configurations`' draws) are all within reach wins, else the one
    reaching the mean start and the most probes.  Returns the target
    position, quaternion and the configuration reaching it.  Deterministic given ``seed``:
    each candidate draws from its own stream (:func:`search_rng`), and candidates rank by
    the integer count, the earliest on a tie.
    """
    if isinstance(kin, IdealEndEffector):
        return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0, 0, 0, 1.0, 0, 0, 0])
    from dsmp.region import region_starts
    from dsmp.robots import random_configuration

    rel = [relative_start(policy)]
    positions = lift_planar(region_starts(policy.position, factor, probes, seed))
    rotations = (region_starts(policy.orientation, factor, probes, seed + 1)
                 if use_orientation and policy.orientation is not None else None)
    for i in range(probes):
        rel_q = np.array([1.0, 0.0, 0.0, 0.0])
        if rotations is not None:
            rel_q = _state_to_quat(policy, rotations[i])
        rel.append((positions[i], rel_q))
    best: tuple[int, Array, Array, Array] | None = None
    for c in range(candidates):
        q_target = random_configuration(kin.robot, search_rng(seed, TARGET_SEARCH, c, 0), 0.25)
        tp, tq, _ = kin.pose_and_jacobian(q_target)
        if policy.position is not None and policy.position.dim == 2:
            tq = np.array([1.0, 0.0, 0.0, 0.0])  # a planar task: the horizontal plane
        reached = 0
        for j, (rel_p, rel_q) in enumerate(rel):
            p, quat = to_world(tp, tq, rel_p, rel_q)
            rng = search_rng(seed, TARGET_SEARCH, c, j + 1)
            quat = quat if use_orientation else None
            if j == 0 and quat is not None and kin.task_dof < FULL_POSE_DOF:
                ok = start_solution(kin, p, quat, q_target, rng) is not None
            else:  # the full pose from the target's posture (and one restart)
                _, err_p, err_r = kin.solve_pose(p, quat, q_target, rng, restarts=1,
                                                 iterations=150)
                ok = err_p <= UNREACHABLE_POSITION and (j > 0 or err_r <= UNREACHABLE_ANGLE)
            if not ok:
                if j == 0:  # the mean start is the first probe: skip this candidate
                    break
                continue
            reached += 1
        if reached and (best is None or reached > best[0]):
            best = (reached, tp, tq, q_target)
        if reached == len(rel):
            break
    if best is None:
        raise DsmpError(
            f"--target-pose auto: none of {candidates} targets in the workspace of {kin.name} "
            "puts the demonstrations' mean start within its reach (is the task larger than "
            "the arm?); give --target-pose and --start-q, or use another robot")
    return best[1], best[2], best[3]


def _state_to_quat(policy: Policy, state: Array) -> Array:
    """The relative orientation of an orientation-DS state."""
    if policy.orientation is not None and policy.orientation.representation == "axis-angle":
        return axis_angle_to_quat(state[:3], state[3])
    return rotvec_to_quat(state)


@dataclass(frozen=True)
class RolloutJob:
    """One reproduction of a sweep: everything a worker needs, nothing it must read."""

    policy: Policy
    robot: str  # registry name, 'none', or a URDF path the worker can read
    ee_frame: str | None
    q_start: Array
    target: tuple[Array, Array]
    options: Any  # dsmp.sim.loop.LoopOptions
    scenario: Any  # dsmp.sim.scenario.Scenario | None


_KINEMATICS: dict[tuple[str, str | None], ArmKinematics | IdealEndEffector] = {}


def run_rollout_job(job: RolloutJob) -> tuple[dict[str, Array], list[dict[str, Any]],
                                              dict[str, Any]]:
    """``(arrays, events, summary)`` of one rollout; the robot is loaded once per process."""
    from dsmp.sim.simulators import run, summary

    key = (job.robot, job.ee_frame)
    if key not in _KINEMATICS:
        _KINEMATICS[key] = load_kinematics(job.robot, job.ee_frame)[0]
    rollout = run(job.policy, _KINEMATICS[key], job.q_start, *job.target, job.options,
                  job.scenario)
    return rollout.arrays(), rollout.events, summary(rollout, job.options)


def random_perturbation_rollout(job: tuple[Policy, str, int, float]) -> dict[str, Any]:
    """One soak rollout: ``(policy, robot, seed, duration)`` -> what must never go wrong.

    The start is drawn anywhere in the joint ranges (5 % from the stops), the target placed so
    the start is at the demonstrations' mean start relative to it, and a random scenario
    (:func:`dsmp.sim.scenario.random_scenario`) perturbs the run; odd seeds put the joints
    behind a seeded motor lag of 10-300 ms.  Returns the counts of
    joint-limit violations and QP failures and whether every joint and task command was finite.
    """
    from dsmp.robots import random_configuration
    from dsmp.sim.loop import LoopOptions
    from dsmp.sim.scenario import random_scenario

    policy, robot, seed, duration = job
    key = (robot, None)
    if key not in _KINEMATICS:
        _KINEMATICS[key] = load_kinematics(robot, None)[0]
    kin = _KINEMATICS[key]
    assert isinstance(kin, ArmKinematics)
    rng = np.random.default_rng(seed)
    q0 = random_configuration(kin.robot, rng, 0.05)
    p, quat, _ = kin.pose_and_jacobian(q0)
    target = target_for_start(p, quat, *relative_start(policy))
    lag = float(rng.uniform(0.01, 0.3)) if seed % 2 else 0.0  # odd seeds: lagged joints
    options = LoopOptions(duration=duration, seed=seed, motor_lag=lag)
    arrays, _, result = run_rollout_job(RolloutJob(policy, robot, None, q0, target, options,
                                                   random_scenario(seed, duration)))
    return {"robot": robot, "seed": seed, "motor_lag": lag,
            "joint_limit_violations": int(result["joint_limit_violations"]),
            "qp_failures": int(result["qp_failures"]),
            "finite": bool(all(np.all(np.isfinite(arrays[k])) for k in ("q", "v", "command")))}
