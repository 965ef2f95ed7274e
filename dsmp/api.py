r"""The Python API for one's own control loop: a learned policy read out as a world-frame
twist, and the Eq. 9-10 step as joint velocities.

.. code-block:: python

    import dsmp

    policy = dsmp.load_policy("model.h5")        # target: the demonstrations' mean target
    twist = policy.twist(position, quaternion)   # world frame: linear (m/s), angular (rad/s)
    controller = dsmp.Controller(policy, robot="ur5")
    q_dot = controller.step(q)                   # the QP of Eq. 9-10, within the joint limits

Conventions as everywhere in dsmp: metres, radians, seconds; quaternions scalar first
``[w, x, y, z]``; poses in the robot's base (world) frame.  :meth:`Policy.twist` is steps 2-4
of the paper's Table I (the same compiled code as ``dsmp reproduce``): the end effector in
the target's frame, both DS (the orientation coupled to the position when the model has the
coupling), mapped back to the world,

.. math::  v = \dot p^* + \omega^* \times (p - p^*) + R^* \dot x, \qquad
           \omega = \omega^* + R^* J_l(r) \dot r,

with the conditional covariances mapped the same way; the IK weights are their inverses.
A policy keeps the sign of the relative quaternion continuous between calls (as the loop
does), so call it once per control step, in order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.rotations import Array
from dsmp.validation import (
    IK_KINDS,
    MAX_POSITION,
    MAX_SPEED,
    MAX_STATE,
    Interval,
    InvalidArgument,
    check_choice,
    check_number,
    check_quaternion,
    check_text,
    check_vector,
    in_api_words,
    python_words,
)

_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Twist:
    """The velocity command at one pose, world frame.  The covariances are the weights'
    inverses, computed when read (a control loop that only uses the weights pays nothing)."""

    linear: Array  # (3,) m/s
    angular: Array  # (3,) rad/s
    linear_weight: Array  # (3, 3) W_x of Eq. 9: the inverse of linear_covariance
    angular_weight: Array  # (3, 3) W_omega (zeros without an orientation DS)

    @property
    def linear_covariance(self) -> Array:
        """(3, 3) the GMR's conditional covariance, world frame, floored: ``W_x^-1``."""
        return np.linalg.inv(self.linear_weight)

    @property
    def angular_covariance(self) -> Array:
        """(3, 3) ``W_omega^-1`` (inf on the diagonal without an orientation DS)."""
        if not self.angular_weight.any():
            return np.diag([np.inf] * 3)
        return np.linalg.inv(self.angular_weight)


class Policy:
    """A fitted model with its target: the learned DS as a world-frame twist."""

    @python_words
    def __init__(self, model: Any, target_position: Array | None = None,
                 target_quaternion: Array | None = None, use_orientation: bool = True) -> None:
        from dsmp.policy import Policy as Learned
        from dsmp.sim.loop import CompiledTask
        from dsmp.sim.reproduce import default_target

        if isinstance(model, str | Path):
            from dsmp.formats.model import read_model

            model = read_model(model)
        model = getattr(model, "policy", model)  # a dsmp.Model (dsmp.fit, dsmp.load)
        if not isinstance(model, Learned):
            raise InvalidArgument(f"model: {type(model).__name__}; give a fitted model "
                                  "(dsmp.fit, dsmp.load) or the path of a model file")
        if not isinstance(use_orientation, bool | np.bool_):
            raise InvalidArgument(f"use_orientation: {use_orientation!r}; give True or False")
        self.model = model
        if model.position is None or model.position.dim not in (2, 3):
            raise InvalidArgument("model: the model has no position DS")
        if target_position is None:  # the model's own target (checked by its reader)
            target_position, default_q = default_target(model, "the model")
            self.target_position = np.asarray(target_position, float)
            self.target_quaternion = default_q
            if target_quaternion is not None:
                self.target_quaternion = check_quaternion(target_quaternion,
                                                          "target_quaternion")
        else:
            self._target(target_position,
                         _IDENTITY if target_quaternion is None else target_quaternion,
                         "target_position", "target_quaternion")
        ori = model.orientation if use_orientation else None
        self._task = CompiledTask(model.position, ori,
                                  model.coupling if ori is not None else None)
        self._prev = _IDENTITY.copy()

    def set_target(self, position: Array, quaternion: Array) -> None:
        """Move the target (the DS is time-invariant: the motion adapts at once); within
        100 m of the origin, as ``--target-pose``."""
        self._target(position, quaternion, "position", "quaternion")

    def _target(self, position: Array, quaternion: Array, position_name: str,
                quaternion_name: str) -> None:
        # both checked before either is set: a refused target leaves the old one
        checked_position = check_vector(position, position_name, 3, MAX_POSITION)
        self.target_quaternion = check_quaternion(quaternion, quaternion_name)
        self.target_position = checked_position

    def twist(self, position: Array, quaternion: Array, target_velocity: Array | None = None,
              target_angular_velocity: Array | None = None) -> Twist:
        """The world-frame command at the end-effector pose ``(position, quaternion)``; a
        moving target's own velocity is added (``target_velocity``, m/s, and
        ``target_angular_velocity``, rad/s)."""
        p = check_vector(position, "position", 3, MAX_STATE)
        quat = check_quaternion(quaternion, "quaternion")
        tv, tw = _target_velocities(target_velocity, target_angular_velocity)
        linear, angular, w_x, w_w, rel_q, _ = self._task(
            p, p, quat, self.target_position, self.target_quaternion, tv, tw, self._prev,
            True, False, 0.0)
        self._prev = rel_q
        if not all(map(math.isfinite, linear.tolist() + angular.tolist())):  # 6 floats
            raise FloatingPointError("the DS gave a non-finite velocity (a damaged model?)")
        return Twist(linear, angular, w_x, w_w)

    def reset(self) -> None:
        """Forget the quaternion-sign history (before a new, unrelated motion)."""
        self._prev = _IDENTITY.copy()


def load_policy(path: str | Path, target_position: Array | None = None,
                target_quaternion: Array | None = None, use_orientation: bool = True
                ) -> Policy:
    """A model file (``dsmp fit``'s output) as a :class:`Policy`; the target defaults to the
    demonstrations' mean target the model records."""
    from dsmp.formats.model import read_model

    return Policy(read_model(path), target_position, target_quaternion, use_orientation)


class Controller:
    """The Eq. 9-10 step on an arm: ``step(q) -> q_dot`` (``nv``), within the joint limits over
    the control period ``dt`` and the velocity limits.  ``robot`` (required: no arm is
    assumed): a name of ``dsmp robots`` or a URDF path (with ``ee_frame``).  ``motor_lag``:
    the joints' first-order lag (s), so the command keeps the lagged joints within their
    limits; pass the measured joint velocity to :meth:`step` then.  A failed QP gives zero
    velocity (``last_ok`` is False)."""

    @python_words
    def __init__(self, policy: Policy | str | Path, robot: str,
                 ee_frame: str | None = None, dt: float = 0.002, ik: str = "qp",
                 qp_solver: str = "active-set", motor_lag: float = 0.0) -> None:
        from dsmp.control.ik import ACTIVE_SET, check_qp_solver, make_ik
        from dsmp.sim.kinematics import ArmKinematics
        from dsmp.sim.reproduce import check_control_period, continuous_pairs, load_kinematics

        if not isinstance(policy, Policy | str | Path):
            raise InvalidArgument(f"policy: {type(policy).__name__}; give a dsmp.Policy "
                                  "(dsmp.load_policy) or the path of a model file")
        self.policy = policy if isinstance(policy, Policy) else Policy(policy)
        dt = check_number(dt, "dt", _PERIOD)
        motor_lag = check_number(motor_lag, "motor_lag", Interval(0.0, 10.0, unit="s"))
        check_choice(ik, "ik", IK_KINDS)
        if ik == "qp":
            check_qp_solver(qp_solver)
        if not isinstance(robot, str | Path):
            raise InvalidArgument(f"robot: {type(robot).__name__}; give a name of "
                                  "dsmp.robots.list_robots() or the path of a URDF file")
        if ee_frame is not None:
            check_text(ee_frame, "ee_frame")
        try:
            check_control_period(self.policy.model, dt, None)
        except DsmpError as exc:  # worded with --dt: say it of the argument
            raise InvalidArgument(f"dt: {exc.message.removeprefix('--dt ')}") from None
        try:
            kin, _ = load_kinematics(str(robot), ee_frame)
        except DsmpError as exc:  # the loader words its fixes as the CLI's flags
            argument = "ee_frame" if "frame" in exc.message.split(";")[0] else "robot"
            where = f"{exc.path}: " if exc.path else ""
            raise InvalidArgument(f"{argument}: {where}{in_api_words(exc.message)}") from None
        if not isinstance(kin, ArmKinematics):
            raise InvalidArgument(f"robot: {robot!r} is the ideal end effector; the Controller "
                                  "drives an arm (for the end effector alone use Policy.twist)")
        self.kinematics, self.dt, self.motor_lag = kin, dt, motor_lag
        self._pairs = continuous_pairs(kin)  # checked in every call: found once
        self._bands = _plausible_bands(kin)
        self._ik = make_ik(ik, kin.joints, dt, qp_solver)
        self.last_ok = True
        self._fast = None
        if ik == "qp" and qp_solver == ACTIVE_SET:  # the whole step in one compiled call
            from dsmp.sim.fast_loop import FastLoop
            from dsmp.sim.loop import _BRANCH_HYSTERESIS, COVARIANCE_FLOOR, LoopOptions

            self._fast = FastLoop(kin, self.policy._task, self._ik,
                                  LoopOptions(dt=dt, motor_lag=motor_lag), _BRANCH_HYSTERESIS,
                                  COVARIANCE_FLOOR, 0.0, None, False)

    @property
    def nq(self) -> int:
        return self.kinematics.nq

    @property
    def nv(self) -> int:
        return self.kinematics.nv

    def pose(self, q: Array) -> tuple[Array, Array]:
        """The end-effector position and quaternion at ``q``."""
        p, quat, _ = self.kinematics.pose_and_jacobian(self._configuration(q))
        return p, quat

    def _configuration(self, q: Array, name: str = "q") -> Array:
        """``q``: ``nq`` finite values within :data:`MAX_STATE`, each continuous joint's
        ``(cos, sin)`` of unit norm (normalised within 1 %)."""
        q = check_vector(q, name, self.nq)
        values = q.tolist()  # a few floats: Python's math
        largest = max(map(abs, values), default=0.0)
        if largest > MAX_STATE:
            raise InvalidArgument(f"{name}: holds {largest:g}, beyond +-{MAX_STATE:g} "
                                  "(not a joint configuration)")
        for i, low, high, joint, unit in self._bands:
            if not low <= values[i] <= high:
                raise InvalidArgument(
                    f"{name}: joint {joint!r} at {values[i]:.4g} {unit} is more than its whole "
                    f"range outside its limits (not this arm's configuration, or in degrees?)")
        if not self._pairs:
            return q
        from dsmp.sim.reproduce import unit_pairs

        return unit_pairs(self.kinematics, q.copy(), name, self._pairs)

    def step(self, q: Array, joint_velocity: Array | None = None,
             target_velocity: Array | None = None,
             target_angular_velocity: Array | None = None) -> Array:
        """The joint velocity command at configuration ``q`` (``nq``; continuous joints as
        (cos, sin)).  ``joint_velocity``: the joints' present velocity (``nv``), used with a
        motor lag."""
        q = self._configuration(q)
        applied = (np.zeros(self.nv) if joint_velocity is None
                   else check_vector(joint_velocity, "joint_velocity", self.nv, MAX_SPEED))
        tv, tw = _target_velocities(target_velocity, target_angular_velocity)
        if self._fast is not None:
            policy = self.policy
            self._fast.load(q, applied, policy.target_position, policy.target_quaternion,
                            policy._prev, tv, tw, False, True, None)
            velocity, self.last_ok = self._fast.command()
            policy._prev = self._fast.relative_quaternion()
            return velocity
        from dsmp.control.ik import IkTask, lagged_limit_theta

        p, quat, jac = self.kinematics.pose_and_jacobian(q)
        twist = self.policy.twist(p, quat, tv, tw)
        theta = self.kinematics.theta(q)
        limit = lagged_limit_theta(theta, applied, self.motor_lag, self.dt)
        result = self._ik.solve(IkTask(jac, twist.linear, twist.angular, twist.linear_weight,
                                       twist.angular_weight, limit), theta)
        self.last_ok = result.ok
        return result.velocity

    def integrate(self, q: Array, v: Array, dt: float | None = None) -> Array:
        """``q`` moved by ``v`` for ``dt`` (default the control period): Pinocchio's integrate,
        so continuous joints stay on their circle."""
        return self.kinematics.integrate(
            self._configuration(q), check_vector(v, "v", self.nv, MAX_SPEED),
            self.dt if dt is None else check_number(dt, "dt", Interval(-1e5, 1e5, unit="s")))


_PERIOD = Interval(1e-5, 1.0, unit="s")  # the control period, as reproduce's --dt


def _plausible_bands(kin: Any) -> list[tuple[int, float, float, str, str]]:
    """Per bounded joint ``(q index, lower - span, upper + span, name, unit)`` with ``span =
    upper - lower``: a measured configuration may stray past a limit, not by a whole range."""
    names = {kin.joint_velocity_index(j): n for j, n in enumerate(kin.joint_names)}
    bands = []
    for v in range(kin.nv):
        iq = kin.position_index(v)
        if kin.joints.bounded[v] and iq >= 0:
            low, high = float(kin.joints.lower[v]), float(kin.joints.upper[v])
            span = high - low
            bands.append((iq, low - span, high + span, names.get(v, f"v{v}"), kin.units[v]))
    return bands


def _target_velocities(linear: Array | None, angular: Array | None) -> tuple[Array, Array]:
    """A moving target's velocities (zero when not given), checked."""
    return (np.zeros(3) if linear is None
            else check_vector(linear, "target_velocity", 3, MAX_SPEED),
            np.zeros(3) if angular is None
            else check_vector(angular, "target_angular_velocity", 3, MAX_SPEED))
