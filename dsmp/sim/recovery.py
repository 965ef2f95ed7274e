r"""Stalls of the arm, the way out of them, and why a rollout ended.

The DS converges from every start; the arm following it through Eq. 9-10 need not: with a
joint on its stop or the arm stretched into a singularity, the QP's best joint velocity can
be zero while the task is still far.  Such a fixed point is a **stall**: at the end of the
last ``window`` seconds (with no event and no hold in them) the hand is not within both
tolerances (resting at the target is no stall), and

* neither error that is still outside its tolerance (position ``|x|``, orientation ``|r|``)
  fell by ``progress`` of itself, and
* the arm hardly moved, net, although told to: its pose in the target frame moved by less
  than ``STILL`` of the path the commanded twists ``u`` asked for,
  ``|x(t) - x(t - w), r(t) - r(t - w)|_L < STILL * integral |u|_L dt``, with
  ``|(v, w)|_L = sqrt(|v|^2 + (L |w|)^2)`` (``L = LENGTH_SCALE``).  A slow phase in which the
  arm moves, even badly, is not a stall; an arm chattering on the spot is.

**Cause** of a stall: ``joint_stop`` when a bounded joint is within ``STOP_FRACTION`` of its
range from a limit (the joints are named), else ``singular`` when the task Jacobian's
smallest singular value is below ``SINGULAR_RATIO`` of its largest (angular rows scaled by
``LENGTH_SCALE``), else ``stalled``.

**Recovery** (``home``): a straight line in joint space, inside the joint box so inside the
limits, towards a configuration that reaches the current target with the joints as far from
their stops as the IK finds (:func:`dsmp.sim.postures.centred_solution`), at most
``HOMING_SPEED`` of each joint's velocity limit.  The first homing of a rollout hands back to
the DS half way there (the rest of the motion is the learned one, from a posture on the
target's IK branch); a later one goes all the way.  Recovery is for the arm only; the ideal
end effector never stalls.

**Outcome** of a rollout: ``converged``; ``unreachable`` when the final target is out of the
arm's reach (IK misses it by more than the tolerances; not a failure of the controller);
``joint_stop`` / ``singular`` / ``stalled`` when it ended stalled; ``timeout`` when time ran
out while it was still approaching.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmp.rotations import Array
from dsmp.sim import fast_loop
from dsmp.sim.kinematics import ArmKinematics
from dsmp.sim.postures import UNREACHABLE_POSITION, centred_solution

OUTCOMES = ("converged", "timeout", "joint_stop", "singular", "stalled", "unreachable")
RECOVERY_MODES = ("home", "none")
STALL_WINDOW = 1.0  # s without progress
STALL_PROGRESS = 0.02  # relative decrease of an error that counts as progress over the window
STILL = 0.2  # net motion / commanded path below which the arm stands still against the command
STOP_FRACTION = 0.01  # of the joint range: a joint this close to a limit is on its stop
SINGULAR_RATIO = 1e-2  # sigma_min / sigma_max of [J_p; L J_w]
LENGTH_SCALE = 0.3  # m per rad: angular rows of the Jacobian against linear ones
HOMING_SPEED = 0.5  # fraction of each joint's velocity limit
HOMING_RATE = 2.0  # 1/s: the homing velocity is at most this times the remaining distance
HOMING_MAX_SPEED = 1.0  # rad/s (or m/s) cap for joints with no (or a huge) velocity limit
HOMED = 1e-3  # rad: joint-space distance at which a full homing is done


class StallMonitor:
    """Windowed progress of the two errors and the net motion against the command (see
    module doc).  The window is a ring of ``steps + 1`` entries in arrays that the compiled
    loop (:func:`dsmp.sim.fast_loop.run_steps`) updates in place, with the same functions."""

    def __init__(self, steps: int, dt: float, position_tolerance: float,
                 orientation_tolerance: float) -> None:
        self.steps, self.dt = steps, dt
        self.position_tolerance = position_tolerance
        self.orientation_tolerance = orientation_tolerance
        self.poses = np.zeros((steps + 1, 6))  # rows [x; r], oldest at state[0]
        self.asked = np.zeros(steps + 1)  # the commanded path of each step
        self.state = np.zeros(4)  # head, count, sum of asked, the stall is recorded
        # what run_steps needs besides: progress, still, length scale, orientation tolerance
        self.constants = np.array([STALL_PROGRESS, STILL, LENGTH_SCALE, orientation_tolerance])

    @classmethod
    def for_period(cls, dt: float, position_tolerance: float, orientation_tolerance: float,
                   window: float = STALL_WINDOW) -> StallMonitor:
        return cls(max(2, round(window / dt)), dt, position_tolerance, orientation_tolerance)

    @property
    def _turns(self) -> bool:
        """Whether the orientation counts (it has a finite tolerance)."""
        return math.isfinite(self.orientation_tolerance)

    @property
    def recorded(self) -> bool:
        """Whether the current stall is recorded already."""
        return bool(self.state[3])

    @recorded.setter
    def recorded(self, value: bool) -> None:
        self.state[3] = float(value)

    def reset(self) -> None:
        """Forget the window (after an event, during a hold or a homing)."""
        fast_loop.monitor_reset(self.state)

    def observe(self, x: Array, r: Array, command: Array) -> None:
        """The pose in the target frame (position, rotation vector) and the commanded twist."""
        fast_loop.monitor_observe(self.poses, self.asked, self.state, np.asarray(x, float),
                                  np.asarray(r, float), np.asarray(command, float),
                                  self._turns, self.dt, LENGTH_SCALE)

    def stalled(self) -> bool:
        """A full window with no progress and (net) no motion although motion was commanded."""
        return bool(fast_loop.monitor_stalled(self.poses, self.asked, self.state,
                                              self.position_tolerance,
                                              self.orientation_tolerance, self._turns,
                                              STALL_PROGRESS, STILL, LENGTH_SCALE))


def stall_cause(kin: ArmKinematics, q: Array, use_orientation: bool) -> tuple[str, dict[str, Any]]:
    """``(cause, detail)`` of a stall at ``q``: ``joint_stop`` (which joints, which side),
    ``singular`` (the singular-value ratio) or ``stalled``."""
    j = kin.joints
    theta = kin.theta(q)
    stops = []
    for i in np.flatnonzero(j.bounded):
        margin = STOP_FRACTION * (j.upper[i] - j.lower[i])
        side = ("lower" if theta[i] <= j.lower[i] + margin else
                "upper" if theta[i] >= j.upper[i] - margin else None)
        if side is not None:
            stops.append({"joint": kin.joint_names[i], "index": int(i), "side": side,
                          "value": float(theta[i])})
    ratio = jacobian_ratio(kin, q, use_orientation)
    detail: dict[str, Any] = {"joints_at_stop": stops, "singular_value_ratio": ratio}
    if stops:
        return "joint_stop", detail
    if ratio < SINGULAR_RATIO:
        return "singular", detail
    return "stalled", detail


def jacobian_ratio(kin: ArmKinematics, q: Array, use_orientation: bool) -> float:
    """``sigma_k / sigma_1`` of the task Jacobian ``[J_p; L J_w]`` (or ``J_p``), ``k`` the
    rank the arm could have (rows or joints, the fewer)."""
    _, _, jac = kin.pose_and_jacobian(q)
    task = np.vstack([jac[:3], LENGTH_SCALE * jac[3:]]) if use_orientation else jac[:3]
    s = np.linalg.svd(task, compute_uv=False)
    k = min(task.shape) - 1
    return float(s[k] / s[0]) if s[0] > 0 else 0.0


def goal_configuration(kin: ArmKinematics, tp: Array, tq: Array | None, q_seed: Array,
                       rng: np.random.Generator, position_tolerance: float,
                       orientation_tolerance: float, centred: bool = True
                       ) -> tuple[Array, bool, float, float]:
    """A configuration reaching the target (``centred``: with the joints as far from their
    stops as 8 IK attempts find; else the first that reaches it), and whether the target is
    reachable: ``(q, reachable, position miss m, angle miss rad)``.  Unreachable: the closest
    configuration the IK finds."""
    pos_tol = max(position_tolerance, UNREACHABLE_POSITION)
    quat = tq if math.isfinite(orientation_tolerance) else None
    angle_tol = max(orientation_tolerance, math.radians(1.0)) if quat is not None else None
    if not centred:  # a reachability check: from where the arm is, first
        q, err_p, err_r = kin.solve_pose(tp, quat, q_seed, rng, restarts=0, iterations=150)
        if err_p <= pos_tol and (angle_tol is None or err_r <= angle_tol):
            return q, True, err_p, err_r
    q = centred_solution(kin, tp, quat, q_seed, rng, attempts=8, angle_tolerance=angle_tol)
    if q is not None:
        return q, True, 0.0, 0.0
    q, err_p, err_r = kin.solve_pose(tp, quat, q_seed, rng, restarts=8, iterations=200)
    reachable = err_p <= pos_tol and (angle_tol is None or err_r <= angle_tol)
    return q, reachable, err_p, err_r


@dataclass
class Homing:
    """A straight joint-space move from ``start`` to ``goal`` (see module doc)."""

    kin: ArmKinematics
    start: Array
    goal: Array
    full: bool  # all the way (True) or hand back half way

    def __post_init__(self) -> None:
        self.distance0 = float(np.linalg.norm(self.kin.difference(self.start, self.goal)))
        limit = self.kin.joints.velocity_limit
        self.speed = np.minimum(HOMING_SPEED * limit, HOMING_MAX_SPEED)

    def velocity(self, q: Array) -> Array | None:
        """The joint velocity along the line (``delta`` scaled so no joint exceeds its speed),
        or None once done (all the way, or half way)."""
        delta = self.kin.difference(q, self.goal)
        left = float(np.linalg.norm(delta))
        if left <= (HOMED if self.full else max(HOMED, 0.5 * self.distance0)):
            return None
        with np.errstate(divide="ignore"):
            per_joint = np.where(np.abs(delta) > 0, self.speed / np.abs(delta), np.inf)
        return delta * min(HOMING_RATE, float(np.min(per_joint)))


class Recovery:
    """The stall monitor, the homing it starts and the outcome of one rollout on an arm."""

    def __init__(self, kin: ArmKinematics, dt: float, position_tolerance: float,
                 orientation_tolerance: float, use_orientation: bool, mode: str,
                 seed: int) -> None:
        if mode not in RECOVERY_MODES:
            raise ValueError(f"unknown recovery {mode!r}")
        self.kin, self.mode, self.use_orientation = kin, mode, use_orientation
        self.position_tolerance = position_tolerance
        self.orientation_tolerance = orientation_tolerance if use_orientation else math.inf
        self.monitor = StallMonitor.for_period(dt, position_tolerance,
                                               self.orientation_tolerance)
        self.rng = np.random.default_rng([seed, 13])  # IK restarts: apart from sensor noise
        self.homing: Homing | None = None
        self.events: list[dict[str, Any]] = []

    def command(self, q: Array) -> Array | None:
        """The homing joint velocity, or None when the DS is in charge."""
        if self.homing is None:
            return None
        velocity = self.homing.velocity(q)
        if velocity is None:  # done: the DS again, with a fresh window
            self.homing = None
            self.monitor.reset()
        return velocity

    def observe(self, t: float, q: Array, target: tuple[Array, Array], x: Array, r: Array,
                command: Array, quiet: bool) -> None:
        """One step's pose in the target frame and command; at a stall, record it and start
        homing."""
        if quiet or self.homing is not None:
            self.monitor.reset()
            return
        self.monitor.observe(x, r, command)
        if not self.monitor.stalled():
            self.monitor.recorded = False
            return
        if self.monitor.recorded:  # the same stall, still going on
            return
        self.stall_found(t, q, target, x, r)

    def stall_found(self, t: float, q: Array, target: tuple[Array, Array], x: Array,
                    r: Array) -> None:
        """A new stall at ``t``: record its cause; with ``home``, start homing."""
        self.monitor.recorded = True
        cause, detail = stall_cause(self.kin, q, self.use_orientation)
        event: dict[str, Any] = {"time": t, "cause": cause, **detail,
                                 "position_error_m": float(np.linalg.norm(x)),
                                 "orientation_error_rad": float(np.linalg.norm(r))}
        if self.mode == "home":
            goal, reachable, _, _ = goal_configuration(
                self.kin, *target, q, self.rng, self.position_tolerance,
                self.orientation_tolerance)
            homing = Homing(self.kin, q, goal, full=any(e.get("homing") for e in self.events))
            if homing.distance0 > HOMED:
                self.homing = homing
                event.update(homing="full" if homing.full else "half",
                             joint_distance=homing.distance0, target_reachable=reachable)
                self.monitor.reset()
                self.monitor.recorded = False
        self.events.append(event)

    def outcome(self, converged: bool, q: Array, target: tuple[Array, Array]
                ) -> tuple[str, dict[str, Any]]:
        """``(outcome, detail)`` at the end of the rollout (see module doc)."""
        if converged:
            return "converged", {}
        _, reachable, miss_p, miss_r = goal_configuration(
            self.kin, *target, q, self.rng, self.position_tolerance, self.orientation_tolerance,
            centred=False)
        if not reachable:
            return "unreachable", {"reach_miss_m": miss_p, "reach_miss_rad": miss_r}
        if self.homing is None and self.monitor.stalled():
            return stall_cause(self.kin, q, self.use_orientation)
        return "timeout", {}
