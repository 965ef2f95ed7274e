r"""Optimal-control inverse kinematics (paper Eq. 9-10) as a quadratic program.

For the joint velocity ``v`` over one control step ``dt``, minimise

.. math::

    (J_x v - \dot x)^T W_x (J_x v - \dot x) + (J_\omega v - \omega)^T W_\omega (J_\omega v - \omega)
    + (v - \gamma(\theta_0 - \theta))^T W_\theta (v - \gamma(\theta_0 - \theta))

subject to the joint limits over the step, ``theta_min <= theta + v dt <= theta_max``, and the
velocity limits ``|v| <= v_max``.  ``W_x`` and ``W_omega`` are the inverse GMR covariances of
the position and orientation DS (Eq. 9: the task is followed most tightly where the
demonstrations agree); ``W_theta = diag(w_i)`` is the joint-centering weight

.. math::  w_i = \lambda (\epsilon + \zeta_i^8),\qquad
           \zeta_i = \frac{\theta_i - \theta_{0,i}}{(\theta_{max,i} - \theta_{min,i}) / 2}

largest at the joint boundaries (``zeta = +-1``) and falling off quickly towards the middle of
the range ``theta_0`` (at half way it is ``2^-8`` of its boundary value).  ``lambda`` scales
it against the task terms (``centering_weight`` x the mean weight of the weaker task term).
Continuous joints have no boundary and no centering.

Solvers: ``QpIk`` with ``solver="active-set"`` (the default) solves the box-constrained QP
exactly with a compiled primal active-set method warm-started from the last step's solution
(:mod:`dsmp.control.box_qp`; the compiled loop calls the same function); ``"osqp"`` keeps one
``osqp.OSQP`` problem for a whole rollout (set up once with the
dense upper-triangular pattern of ``P`` and ``A = I``, then updated and warm-started every
step); ``solver=`` any other name (``daqp``, or ``qpsolvers:osqp`` for OSQP rebuilt every
call) solves each step with ``qpsolvers.solve_qp``.  Baselines the
paper argues against: ``ClipIk`` (the unconstrained weighted least squares of Eq. 10, then the
joints clipped at their limits) and ``PinvIk`` (a damped pseudo-inverse without variance
weighting, clipped likewise).  A failed or infeasible QP returns ``ok = False`` and the caller
falls back to a safe command; no solver ever hands back NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from dsmp.control.box_qp import default_max_iter, solve_box_qp
from dsmp.control.qp_kernel import qp_data
from dsmp.rotations import Array

OSQP_INFINITY = 1e30
ACTIVE_SET = "active-set"  # the compiled exact solver (dsmp.control.box_qp), the default
CENTERING_POWER = 8
CENTERING_FLOOR = 1e-3


@dataclass
class IkTask:
    """One step's inputs: Jacobian rows, desired velocities and their weights."""

    jacobian: Array  # (6, nv): [linear; angular], world axes
    linear_velocity: Array  # (3,) desired end-effector velocity (world)
    angular_velocity: Array  # (3,) desired angular velocity (world)
    linear_weight: Array  # (3, 3) W_x (zeros to ignore)
    angular_weight: Array  # (3, 3) W_omega
    # where the joint limits are checked (``theta + v dt`` within them): None for theta itself;
    # behind a motor lag, the position the joints would drift to (:func:`lagged_limit_theta`)
    limit_theta: Array | None = None

    def limits_at(self, theta: Array) -> Array:
        """The position the step's joint limits are checked from."""
        return theta if self.limit_theta is None else self.limit_theta


@dataclass
class IkResult:
    velocity: Array  # (nv,)
    ok: bool
    status: str
    solve_time: float  # s


@dataclass
class JointSpace:
    """Limits of the velocity coordinates (continuous joints: infinite, no centering)."""

    lower: Array  # (nv,) joint position limits per velocity coordinate (inf if continuous)
    upper: Array
    velocity_limit: Array  # (nv,)
    middle: Array  # (nv,) theta_0
    bounded: Array  # (nv,) bool

    def violations(self, theta: Array, tol: float = 1e-9) -> int:
        """Bounded joints outside ``[lower - tol, upper + tol]``."""
        b = self.bounded
        return int(np.sum((theta[b] < self.lower[b] - tol) | (theta[b] > self.upper[b] + tol)))


def centering_weights(theta: Array, joints: JointSpace, scale: float) -> Array:
    """``w_i = scale (eps + zeta_i^8)`` (zero for continuous joints)."""
    half = np.where(joints.bounded, 0.5 * (joints.upper - joints.lower), 1.0)
    zeta = np.where(joints.bounded, (theta - joints.middle) / half, 0.0)
    return np.where(joints.bounded, scale * (CENTERING_FLOOR + zeta**CENTERING_POWER), 0.0)


def lagged_limit_theta(theta: Array, applied: Array, lag: float, dt: float) -> Array:
    r"""The position at which a command's joint limits are checked behind a motor lag.

    The joints follow the command ``c`` with a first-order lag ``tau``:
    ``v' = v + a (c - v)``, ``a = dt / tau``, ``theta' = theta + v' dt``.  If every later
    command were zero the joint would come to rest at ``theta' + (tau - dt) v'``
    ``= theta + (tau - dt) v + c dt``.  Keeping that point within the limits (one step's box
    around ``theta~ = theta + (tau - dt) v``) keeps every lagged position within them, for
    ever: a zero command is always admissible and ``theta'`` lies between ``theta`` and the
    rest point.  Without lag (``tau <= dt``) ``theta~ = theta``.
    """
    if lag <= dt:
        return theta
    return theta + (lag - dt) * applied


def step_bounds(theta: Array, joints: JointSpace, dt: float) -> tuple[Array, Array]:
    """Box on ``v``: velocity limits and the joint limits reached within one step from
    ``theta`` (or from :func:`lagged_limit_theta` behind a motor lag)."""
    lower = -joints.velocity_limit.copy()
    upper = joints.velocity_limit.copy()
    b = joints.bounded
    lower[b] = np.maximum(lower[b], (joints.lower[b] - theta[b]) / dt)
    upper[b] = np.minimum(upper[b], (joints.upper[b] - theta[b]) / dt)
    # a joint already past a limit (numerical drift) must be allowed back, never pushed further
    lower = np.minimum(lower, np.maximum(upper, 0.0))
    upper = np.maximum(upper, np.minimum(lower, 0.0))
    return lower, upper


CENTERING_MODES = ("nullspace", "paper")
NULLSPACE_DAMPING = 1e-3  # damping of the pseudo-inverse in the null-space projector
TASK_DAMPING = 1e-3  # Levenberg damping of the task term, relative to its mean diagonal
DAMPING_SPREAD = 10.0  # ... which counts for at most this multiple of the weaker task's


class _Objective:
    """Assemble ``1/2 v^T P v + q^T v`` of Eq. 9 (P, q with a factor 2 absorbed)."""

    def __init__(self, joints: JointSpace, centering_weight: float, centering_gain: float,
                 centering: str = "nullspace"):
        if centering not in CENTERING_MODES:
            raise ValueError(f"unknown centering {centering!r}")
        self.joints = joints
        self.centering_weight = centering_weight
        self.centering_gain = centering_gain
        self.centering = centering
        self._bounded = joints.bounded.astype(float)

    def build(self, task: IkTask, theta: Array) -> tuple[Array, Array]:
        jl, ja = task.jacobian[:3], task.jacobian[3:]
        p_lin = jl.T @ task.linear_weight @ jl
        p_ang = ja.T @ task.angular_weight @ ja
        p = p_lin + p_ang
        q = -(jl.T @ task.linear_weight @ task.linear_velocity
              + ja.T @ task.angular_weight @ task.angular_velocity)
        # centering is scaled against the weaker of the two task terms, so it never outweighs
        # either: the task is followed, the posture is chosen among the ways to follow it
        traces = [float(np.trace(w)) / 3.0 for w in (task.linear_weight, task.angular_weight)
                  if np.any(w)]
        task_scale = min(traces) if traces else 1.0
        w = centering_weights(theta, self.joints, self.centering_weight * max(task_scale, 1e-12))
        away = self.centering_gain * (self.joints.middle - theta) * self._bounded
        centre = away
        if self.centering == "nullspace":
            centre = self._null_space_part(task, away)
        # damped least squares: bounded joint speeds through singularities; scaled like the
        # task term, but at most DAMPING_SPREAD x the weaker task's (a far more confident task
        # would otherwise damp the other one away)
        parts = [float(np.mean(np.diag(part))) for part, weight in
                 ((p_lin, task.linear_weight), (p_ang, task.angular_weight)) if np.any(weight)]
        scale = min(float(np.mean(np.diag(p))), DAMPING_SPREAD * min(parts)) if parts else 0.0
        damping = TASK_DAMPING * scale + 1e-9 * max(task_scale, 1.0)
        p = p + np.diag(w + damping)
        q = q - w * centre
        return 0.5 * (p + p.T), q

    @staticmethod
    def _null_space_part(task: IkTask, velocity: Array) -> Array:
        """``(I - J^+ J) velocity`` for the task rows in use (damped pseudo-inverse)."""
        rows = [r for r, w in ((task.jacobian[:3], task.linear_weight),
                               (task.jacobian[3:], task.angular_weight)) if np.any(w)]
        if not rows:
            return velocity
        jac = rows[0] if len(rows) == 1 else task.jacobian
        gram = jac @ jac.T
        gram[np.diag_indices_from(gram)] += NULLSPACE_DAMPING**2
        return velocity - jac.T @ np.linalg.solve(gram, jac @ velocity)


class QpIk:
    """Eq. 9-10 with hard limits, one persistent warm-started OSQP problem (or qpsolvers)."""

    def __init__(self, joints: JointSpace, dt: float, solver: str = ACTIVE_SET,
                 centering_weight: float = 1e-2, centering_gain: float = 1.0,
                 centering: str = "nullspace", compiled: bool = True) -> None:
        # finite velocity bounds, so every step's box is finite for the solvers
        joints = replace(joints, velocity_limit=np.minimum(joints.velocity_limit, OSQP_INFINITY))
        self.joints, self.dt, self.solver = joints, dt, solver
        self.objective = _Objective(joints, centering_weight, centering_gain, centering)
        n = len(joints.lower)
        self.n = n
        self.compiled = compiled
        self._bounded = joints.bounded.astype(np.bool_)
        self._osqp = None
        self._rows = self._cols = np.zeros(0, dtype=np.int64)
        self.warm = np.zeros(n)  # the last solution: the active-set solver's warm start
        if solver == "osqp":
            import osqp

            pattern = sp.csc_matrix(np.triu(np.ones((n, n))))
            # P's values are handed over in CSC order of its upper triangle
            self._rows = pattern.indices.astype(np.int64)
            self._cols = np.repeat(np.arange(n), np.diff(pattern.indptr)).astype(np.int64)
            self._osqp = osqp.OSQP()
            self._osqp.setup(P=pattern, q=np.zeros(n), A=sp.identity(n, format="csc"),
                             l=-np.ones(n), u=np.ones(n), verbose=False, warm_starting=True,
                             polishing=False, eps_abs=1e-7, eps_rel=1e-7, max_iter=4000)
            self._ext = self._osqp._solver  # the extension object (osqp >= 1.0)

    def data(self, task: IkTask, theta: Array) -> tuple[Array, Array, Array, Array, Array]:
        """``P``, its upper triangle in OSQP's order, ``q`` and the step's bounds."""
        limit_theta = task.limits_at(theta)
        if self.compiled:
            o, j = self.objective, self.joints
            return qp_data(task.jacobian, task.linear_velocity, task.angular_velocity,
                           task.linear_weight, task.angular_weight, theta, limit_theta,
                           j.lower, j.upper,
                           j.velocity_limit, j.middle, self._bounded, self.dt,
                           o.centering_weight, o.centering_gain, o.centering == "nullspace",
                           CENTERING_POWER, CENTERING_FLOOR, TASK_DAMPING, DAMPING_SPREAD,
                           NULLSPACE_DAMPING,
                           self._rows, self._cols)
        p, q = self.objective.build(task, theta)
        lower, upper = step_bounds(limit_theta, self.joints, self.dt)
        return p, p[self._rows, self._cols], q, lower, upper

    def solve(self, task: IkTask, theta: Array) -> IkResult:
        try:
            p, px, q, lower, upper = self.data(task, theta)
        except np.linalg.LinAlgError:  # NaN or singular task data: the safe command
            return IkResult(np.zeros(self.n), False, "invalid data", 0.0)
        if not math.isfinite(float(px.sum() + q.sum())):
            return IkResult(np.zeros(self.n), False, "invalid data", 0.0)
        start = time.perf_counter()
        if self.solver == ACTIVE_SET:
            x, code, _ = solve_box_qp(p, q, lower, upper, self.warm, default_max_iter(self.n))
            elapsed = time.perf_counter() - start
            ok = code <= 1  # solved, or the iteration cap's best feasible point
            status = "solved" if code == 0 else ("iteration cap" if code == 1 else
                                                  "invalid data")
        elif self._osqp is not None:
            solver = self._ext  # the extension object: no per-call Python wrapping
            solver.update_data_vec(q=q, l=lower, u=upper)  # finite: velocity limits bound both
            solver.update_data_mat(P_x=px, P_i=None, A_x=None, A_i=None)
            solver.solve()
            elapsed = time.perf_counter() - start
            code = int(solver.info.status_val)
            status = "solved" if code == 1 else ("solved inaccurate" if code == 2 else
                                                  f"osqp status {code}")
            x = solver.solution.x
            ok = code in (1, 2) and x is not None
        else:
            from qpsolvers import solve_qp

            name = self.solver.removeprefix("qpsolvers:")
            x = solve_qp(p, q, lb=np.maximum(lower, -OSQP_INFINITY),
                         ub=np.minimum(upper, OSQP_INFINITY), solver=name)
            elapsed = time.perf_counter() - start
            ok = x is not None
            status = "solved" if ok else "failed"
        if ok:
            x = np.asarray(x, float)
            ok = bool(np.all(np.isfinite(x)))
            if ok:  # the solver's tolerance must not cross a limit
                x = np.clip(x, lower, upper)
                if self.solver == ACTIVE_SET:
                    self.warm = x
        if not ok:
            return IkResult(np.zeros(self.n), False, status, elapsed)
        return IkResult(x, True, status, elapsed)


class ClipIk:
    """Baseline of the paper's §V-A: the variance-weighted least squares of Eq. 10 without the
    joint-centering term and without constraints, then each joint that would leave its range
    set to the boundary ("merely assigns a joint's value to the boundary value")."""

    def __init__(self, joints: JointSpace, dt: float) -> None:
        self.joints, self.dt = joints, dt
        self.objective = _Objective(joints, 0.0, 0.0, "paper")

    def solve(self, task: IkTask, theta: Array) -> IkResult:
        start = time.perf_counter()
        p, q = self.objective.build(task, theta)
        try:
            v = np.linalg.solve(p, -q)
        except np.linalg.LinAlgError:
            return IkResult(np.zeros(len(q)), False, "singular", time.perf_counter() - start)
        v = np.clip(v, -self.joints.velocity_limit, self.joints.velocity_limit)
        v = clip_to_limits(v, task.limits_at(theta), self.joints, self.dt)
        return IkResult(v, bool(np.all(np.isfinite(v))), "solved", time.perf_counter() - start)


class PinvIk:
    """Baseline: damped pseudo-inverse ``v = J^T (J J^T + mu^2 I)^{-1} [x_dot; omega]``."""

    def __init__(self, joints: JointSpace, dt: float, damping: float = 1e-2) -> None:
        self.joints, self.dt, self.damping = joints, dt, damping

    def solve(self, task: IkTask, theta: Array) -> IkResult:
        start = time.perf_counter()
        jac = task.jacobian
        want = np.concatenate([task.linear_velocity, task.angular_velocity])
        if not np.any(task.angular_weight):
            jac, want = jac[:3], want[:3]
        gram = jac @ jac.T + self.damping**2 * np.eye(len(jac))
        v = jac.T @ np.linalg.solve(gram, want)
        v = np.clip(v, -self.joints.velocity_limit, self.joints.velocity_limit)
        v = clip_to_limits(v, task.limits_at(theta), self.joints, self.dt)
        return IkResult(v, bool(np.all(np.isfinite(v))), "solved", time.perf_counter() - start)


def clip_to_limits(v: Array, theta: Array, joints: JointSpace, dt: float) -> Array:
    """The velocity that puts each bounded joint exactly at its limit if it would cross it."""
    b = joints.bounded
    nxt = theta + v * dt
    out = v.copy()
    out[b] = (np.clip(nxt[b], joints.lower[b], joints.upper[b]) - theta[b]) / dt
    return out


def check_qp_solver(solver: Any) -> str:
    """A QP solver dsmp has: ``active-set``, ``osqp`` or one of qpsolvers' (``daqp``...)."""
    from dsmp.validation import InvalidArgument, arg

    if solver in (ACTIVE_SET, "osqp"):
        return str(solver)
    import qpsolvers

    if not (isinstance(solver, str)
            and solver.removeprefix("qpsolvers:") in qpsolvers.available_solvers):
        shown = f"'{solver}'" if isinstance(solver, str) else repr(solver)
        raise InvalidArgument(
            f"{arg('qp_solver')}: unknown solver {shown}; give active-set, osqp or one of "
            f"qpsolvers': {', '.join(qpsolvers.available_solvers)}")
    return solver


def make_ik(kind: str, joints: JointSpace, dt: float, solver: str = ACTIVE_SET,
            centering_weight: float = 1e-2, centering: str = "nullspace",
            compiled: bool = True) -> QpIk | ClipIk | PinvIk:
    """``kind``: ``qp`` (Eq. 9-10 with hard limits), ``clip`` or ``pinv`` (baselines)."""
    if kind == "qp":
        return QpIk(joints, dt, solver=solver, centering_weight=centering_weight,
                    centering=centering, compiled=compiled)
    if kind == "clip":
        return ClipIk(joints, dt)
    if kind == "pinv":
        return PinvIk(joints, dt)
    raise ValueError(f"unknown IK {kind!r}")
