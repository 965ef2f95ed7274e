"""What the control loop needs of a robot: pose, Jacobian, integration, limits.

``ArmKinematics`` wraps a Pinocchio arm from :mod:`dsmp.robots`; ``IdealEndEffector`` is the
``none`` robot, a free-flying end effector whose "joints" are its own linear and angular
velocity (``J = I``), so it follows the DS exactly.  Configurations of the ideal end effector
are ``[p; q]`` (position and scalar-first quaternion).
"""

from __future__ import annotations

import numpy as np

from dsmp.control.ik import JointSpace
from dsmp.robots import Robot, difference, random_configuration
from dsmp.robots.chain import _NPATH, chain_integrate, chain_pose_jacobian, pack_chain
from dsmp.robots.registry import is_prismatic
from dsmp.rotations import (
    Array,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    rotvec_to_quat,
)
from dsmp.sim.fast_loop import move_target

# IK searches rank their candidates by scores rounded to these steps, the first candidate
# winning a tie: errors below the solver's own accuracy (or a joint-range fraction below
# 1e-6) do not pick a branch, so a 1e-12 change of the kinematics or of a seed posture picks
# the same one (floating point differs between machines, compilers and library versions)
POSE_SCORE_STEP = 1e-6  # m (+ 0.1 m per rad)
FRACTION_SCORE_STEP = 1e-6
LM_DAMPING = 1e-4  # lambda of solve_pose's steps (m^2): its smallest value
LM_DAMPING_MAX = 1e6  # beyond it no step lowers the error: a local minimum


def rounded_score(value: float, step: float) -> float:
    """``value`` rounded to a multiple of ``step`` (inf stays inf): the rank of a candidate."""
    return value if not np.isfinite(value) else float(np.round(value / step))


class ArmKinematics:
    """A fixed-base arm: FK, the 6 x nv Jacobian and the integration of the joints by the
    compiled chain (:mod:`dsmp.robots.chain`, equal to Pinocchio's to 1e-15, and the code the
    compiled loop runs), joint limits."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.chain = pack_chain(robot)
        # joints moving the end effector: below 6 it reaches a position with a subset of the
        # orientations only (a 5-DOF arm), so a start's orientation is matched as closely
        # as it allows
        self.task_dof = int(self.chain.ints[_NPATH])
        self.name = robot.name
        self.nq, self.nv = robot.nq, robot.nv
        model = robot.model
        lower = np.full(self.nv, -np.inf)
        upper = np.full(self.nv, np.inf)
        middle = np.zeros(self.nv)
        self._q_index = np.full(self.nv, -1)
        for j in range(1, model.njoints):
            iq, iv, nq_j, nv_j = model.idx_qs[j], model.idx_vs[j], model.nqs[j], model.nvs[j]
            if nq_j == nv_j:
                for k in range(nv_j):
                    self._q_index[iv + k] = iq + k
                    lower[iv + k] = robot.lower[iq + k]
                    upper[iv + k] = robot.upper[iq + k]
                    middle[iv + k] = robot.q_middle[iq + k]
        bounded = np.isfinite(lower) & np.isfinite(upper)
        self.joints = JointSpace(lower=lower, upper=upper,
                                 velocity_limit=np.where(np.isfinite(robot.velocity_limit),
                                                         robot.velocity_limit, 1e3),
                                 middle=middle, bounded=bounded)
        self.joint_names = robot.joint_names
        self._joint_v = [int(model.idx_vs[j]) for j in range(1, model.njoints)]
        # the unit of each velocity coordinate's position: m for prismatic joints, else rad
        self.units = ["rad"] * self.nv
        for j in range(1, model.njoints):
            if is_prismatic(model.joints[j]):
                for k in range(model.nvs[j]):
                    self.units[model.idx_vs[j] + k] = "m"

    def position_index(self, v: int) -> int:
        """The entry of ``q`` holding velocity coordinate ``v``'s position (-1 for a
        continuous joint, whose position is a ``(cos, sin)`` pair)."""
        return int(self._q_index[v])

    def joint_velocity_index(self, joint: int) -> int:
        """The velocity coordinate of joint number ``joint`` (0-based, URDF order)."""
        return self._joint_v[joint]

    def theta(self, q: Array) -> Array:
        """Joint positions per velocity coordinate (0 for continuous joints: no limits)."""
        out = np.zeros(self.nv)
        has = self._q_index >= 0
        out[has] = q[self._q_index[has]]
        return out

    def pose_and_jacobian(self, q: Array) -> tuple[Array, Array, Array]:
        """End-effector position, quaternion ``[w, x, y, z]`` (``w >= 0``) and the 6 x nv
        Jacobian (LOCAL_WORLD_ALIGNED) at ``q``."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"{self.name}: q must have shape ({self.nq},), got {q.shape}")
        return chain_pose_jacobian(q, self.chain.floats, self.chain.ints)

    def integrate(self, q: Array, v: Array, dt: float) -> Array:
        """``pinocchio.integrate(q, v dt)``: continuous joints stay on their circle."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if q.shape != (self.nq,) or v.shape != (self.nv,):
            raise ValueError(f"{self.name}: q must have shape ({self.nq},) and v ({self.nv},)")
        return chain_integrate(q, v, float(dt), self.chain.floats, self.chain.ints)

    def difference(self, q0: Array, q1: Array) -> Array:
        """``v`` with ``integrate(q0, v, 1) = q1``."""
        return difference(self.robot, q0, q1)

    def joint_position_fraction(self, q: Array) -> Array:
        """``zeta = (theta - middle) / half range`` per bounded joint (-1, 1 at the limits)."""
        j = self.joints
        b = j.bounded
        return (self.theta(q)[b] - j.middle[b]) / (0.5 * (j.upper[b] - j.lower[b]))

    def violations(self, q: Array, tol: float = 1e-9) -> int:
        """Bounded joints outside their limits."""
        return self.joints.violations(self.theta(q), tol)

    def clip(self, q: Array) -> Array:
        """``q`` with every bounded joint clipped into its limits."""
        q = q.copy()
        has = (self._q_index >= 0) & self.joints.bounded
        idx = self._q_index[has]
        q[idx] = np.clip(q[idx], self.joints.lower[has], self.joints.upper[has])
        return q

    def _pose_residual(self, q: Array, position: Array,
                       quaternion: Array | None) -> tuple[Array, Array]:
        """The weighted pose error ``[p* - p; 0.3 log(q* q^-1)]`` (position alone without a
        quaternion) and its Jacobian rows."""
        p, quat, jac = self.pose_and_jacobian(q)
        err_p = position - p
        if quaternion is None:
            return err_p, jac[:3]
        dq = quat_multiply(quaternion, quat_conjugate(quat))
        err_r = quat_to_rotvec(dq if dq[0] >= 0 else -dq)
        return np.concatenate([err_p, 0.3 * err_r]), np.vstack([jac[:3], 0.3 * jac[3:]])

    def solve_pose(self, position: Array, quaternion: Array | None, q0: Array,
                   rng: np.random.Generator, restarts: int = 20,
                   iterations: int = 300) -> tuple[Array, float, float]:
        """Configuration reaching a pose: damped least squares within limits (Levenberg-
        Marquardt: a step ``J^T (J J^T + lambda I)^-1 e`` is taken only if it lowers ``|e|``,
        else ``lambda`` grows ten-fold), with restarts from seeded random postures.  The error
        falls monotonically, so a start converges to one local solution, the same one after a
        1e-12 change of the inputs (a plain unit step can wander chaotically far from any).

        Returns ``(q, position error m, angle error rad)`` of the best attempt: the smallest
        ``e_p + 0.1 e_r`` rounded to :data:`POSE_SCORE_STEP`, the earliest on a tie.
        """
        best = (q0, np.inf, np.inf)
        best_score = np.inf
        for attempt in range(restarts + 1):
            q = q0.copy() if attempt == 0 else random_configuration(self.robot, rng, 0.05)
            err, j = self._pose_residual(q, position, quaternion)
            norm = float(np.linalg.norm(err))
            damping = LM_DAMPING
            for _ in range(iterations):
                if norm < 1e-7 or damping > LM_DAMPING_MAX:
                    break
                step = j.T @ np.linalg.solve(j @ j.T + damping * np.eye(len(j)), err)
                trial = self.clip(self.integrate(q, step, 1.0))
                err_t, j_t = self._pose_residual(trial, position, quaternion)
                norm_t = float(np.linalg.norm(err_t))
                if norm_t < norm:
                    q, err, j, norm = trial, err_t, j_t, norm_t
                    damping = max(LM_DAMPING, 0.5 * damping)
                else:
                    damping *= 10.0
            p, quat, _ = self.pose_and_jacobian(q)
            e_p = float(np.linalg.norm(position - p))
            e_r = 0.0
            if quaternion is not None:
                e_r = float(2 * np.arccos(min(1.0, abs(float(np.dot(quat, quaternion))))))
            score = rounded_score(e_p + 0.1 * e_r, POSE_SCORE_STEP)
            if score < best_score:
                best, best_score = (q, e_p, e_r), score
            if e_p < 1e-5 and e_r < 1e-4:
                break
        return best


class IdealEndEffector:
    """The ``none`` robot: ``q = [p; quat]``, ``v = [p_dot; omega]`` (world), ``J = I``."""

    name = "none"
    nq, nv = 7, 6
    task_dof = 6

    def __init__(self) -> None:
        self.joints = JointSpace(lower=np.full(6, -np.inf), upper=np.full(6, np.inf),
                                 velocity_limit=np.full(6, 1e3), middle=np.zeros(6),
                                 bounded=np.zeros(6, dtype=bool))
        self.joint_names = ("x", "y", "z", "wx", "wy", "wz")
        self.units = ["m"] * 3 + ["rad"] * 3  # a "joint" push moves the hand or turns it

    def theta(self, q: Array) -> Array:
        return np.zeros(6)

    def joint_velocity_index(self, joint: int) -> int:
        return joint

    def pose_and_jacobian(self, q: Array) -> tuple[Array, Array, Array]:
        return q[:3].copy(), q[3:].copy(), np.eye(6)

    def integrate(self, q: Array, v: Array, dt: float) -> Array:
        """``[p + v dt; exp(omega dt) quat]`` (compiled: the code of the compiled loop)."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        p, quat = move_target(q[:3].copy(), q[3:].copy(), v[:3].copy(), v[3:].copy(), float(dt))
        return np.concatenate([p, quat])

    def clip(self, q: Array) -> Array:
        return q

    def solve_pose(self, position: Array, quaternion: Array | None, q0: Array,
                   rng: np.random.Generator, restarts: int = 0,
                   iterations: int = 0) -> tuple[Array, float, float]:
        quat = q0[3:] if quaternion is None else quaternion
        return np.concatenate([position, quat]), 0.0, 0.0


def displaced_pose(position: Array, quaternion: Array, displacement: Array,
                   rotation: Array) -> tuple[Array, Array]:
    """A pose moved by ``displacement`` and rotated by the rotation vector ``rotation`` (world)."""
    return (position + displacement,
            quat_normalize(quat_multiply(rotvec_to_quat(rotation), quaternion)))

