r"""The control loop compiled end to end: one call per control step, or one per stretch of steps.

:func:`control_step` goes from the joint configuration to the joint command in one compiled
call (Table I steps 2-5): the arm's kinematics (:mod:`dsmp.robots.chain`), both DS with their
covariances and the world-frame twist (:func:`dsmp.sim.kernel.task`), the QP data of Eq. 9-10
(:func:`dsmp.control.qp_kernel.qp_data`), the exact active-set solve
(:func:`dsmp.control.box_qp.solve_box_qp`, warm-started from the last solution) and the
safe-command check.  :func:`run_steps` runs consecutive steps of :func:`dsmp.sim.loop.run`
the same way, with the motor lag, the joint integration, the recording and the stall monitor
inside, and hands back to Python where Python is needed: an event starts or ends, sensor
noise, a stall (its cause and the homing), the end of the run.

It is the same math as the step-by-step loop, call for call (the same compiled functions in
the same order), so a rollout is the same whichever path ran it; ``tests/test_fast_loop.py``
checks they agree.

Everything a controller keeps fixed is packed once into one float and one int array
(:func:`pack_controller`); the state that changes is one float array (:data:`STATE` layout),
so a step from Python is one call with four arguments (numba's dispatch cost grows with
their number).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from numba import njit

from dsmp.control.box_qp import solve_box_qp
from dsmp.control.qp_kernel import qp_data
from dsmp.robots.chain import chain_integrate, chain_pose_jacobian, chain_theta
from dsmp.rotations import Array
from dsmp.sim import kernel

# float blocks of a packed controller (offsets stored in ints[:_NF + 1])
(_F_CHAIN, _F_POS, _F_ORI, _F_COUP, _F_COUPP, _F_AXIS, _F_LOWER, _F_UPPER, _F_VLIM, _F_MIDDLE,
 _F_BOUNDED, _F_SCALARS) = range(12)
_NF = 12
# int blocks (offsets stored in ints[_NF + 1: _NF + 1 + _NI + 1])
_I_CHAIN, _I_POS, _I_ORI, _I_COUP, _I_FLAGS = range(5)
_NI = 5
_HEADER = _NF + 1 + _NI + 1
# scalars
(_S_DT, _S_SWITCH, _S_HYSTERESIS, _S_COV_FLOOR, _S_CENTERING_WEIGHT, _S_CENTERING_GAIN,
 _S_CENTERING_FLOOR, _S_DAMPING, _S_SPREAD, _S_NS_DAMPING, _S_LAG, _S_POS_TOL, _S_ORI_TOL,
 _S_SETTLE, _S_LAST_EVENT_END) = range(15)
# flags
(_G_USE_ORI, _G_COUPLED, _G_SEQUENTIAL, _G_NULLSPACE, _G_NQ, _G_NV, _G_POWER, _G_MONITOR,
 _G_IDEAL) = range(9)

# reasons run_steps hands back
RAN_ALL, FINISHED, STALLED = 0, 1, 2
# the longest stretch of one call: its recording is allocated up front, so a long --duration
# costs memory only as far as the rollout gets (4096 steps: 8 s at 2 ms, ~1.5 MB)
STRETCH_STEPS = 4096


# The state array of a rollout: q (nq), the applied joint velocity (nv), the QP's warm start
# (nv), then these fields, offsets from ``nq + 2 nv`` (flags as floats; converged time -1 if
# none).  One definition for the kernels and StateLayout.
_TP, _TQ, _PREV_REL_Q, _TARGET_V, _TARGET_W, _NOISE_P, _NOISE_R = 0, 3, 7, 11, 14, 17, 20
_ORIENTATION_ON, _HOLDING, _SKIP_QP, _CONVERGED_TIME, _STATE_TAIL = 23, 24, 25, 26, 27
# The result of a step: the command (nv), then these fields, offsets from nv; theta (nv) at
# _THETA, then ok and the QP's iterations after it.
_POSITION, _QUATERNION, _COMMAND, _THETA = 0, 3, 7, 13


@dataclass(frozen=True)
class StateLayout:
    """Slices of the mutable state array of one rollout (or one controller)."""

    nq: int
    nv: int

    @property
    def q(self) -> slice:
        return slice(0, self.nq)

    @property
    def applied(self) -> slice:  # the joints' velocity (behind a motor lag)
        return slice(self.nq, self.nq + self.nv)

    @property
    def warm(self) -> slice:  # the last QP solution
        return slice(self.nq + self.nv, self.nq + 2 * self.nv)

    def _at(self, k: int, n: int = 1) -> slice | int:
        base = self.nq + 2 * self.nv
        return base + k if n == 1 else slice(base + k, base + k + n)

    tp = property(lambda self: self._at(_TP, 3))
    tq = property(lambda self: self._at(_TQ, 4))
    prev_rel_q = property(lambda self: self._at(_PREV_REL_Q, 4))
    target_v = property(lambda self: self._at(_TARGET_V, 3))
    target_w = property(lambda self: self._at(_TARGET_W, 3))
    noise_p = property(lambda self: self._at(_NOISE_P, 3))  # sensor noise of this step (added)
    noise_r = property(lambda self: self._at(_NOISE_R, 3))  # rotation vector (on the left)
    orientation_on = property(lambda self: self._at(_ORIENTATION_ON))
    holding = property(lambda self: self._at(_HOLDING))
    skip_qp = property(lambda self: self._at(_SKIP_QP))  # homing: no QP
    converged_time = property(lambda self: self._at(_CONVERGED_TIME))

    @property
    def size(self) -> int:
        return self.nq + 2 * self.nv + _STATE_TAIL


def result_layout(nv: int) -> dict[str, slice]:
    """Slices of :func:`control_step`'s result array."""
    theta = nv + _THETA
    return {"velocity": slice(0, nv), "position": slice(nv + _POSITION, nv + _POSITION + 3),
            "quaternion": slice(nv + _QUATERNION, nv + _QUATERNION + 4),
            "command": slice(nv + _COMMAND, nv + _COMMAND + 6),
            "theta": slice(theta, theta + nv), "ok": slice(theta + nv, theta + nv + 1),
            "iterations": slice(theta + nv + 1, theta + nv + 2)}


def _result_size(nv: int) -> int:
    return 2 * nv + _THETA + 2


def _is_ideal(kin) -> bool:
    """The ideal end effector (``q = [p; quat]``, ``v`` the twist) has no compiled chain."""
    return not hasattr(kin, "chain")


def pack_controller(kin, policy_task, joints, dt: float,
                    objective, sequential_switch: float, hysteresis: float,
                    covariance_floor: float, motor_lag: float, position_tolerance: float,
                    orientation_tolerance: float, settle: float, last_event_end: float,
                    monitor: bool) -> tuple[Array, Array]:
    """``(floats, ints)``: the arm's chain (``kin``, an :class:`~dsmp.sim.kinematics.
    ArmKinematics`), the packed DS (``policy_task``, a :class:`~dsmp.sim.loop.CompiledTask`),
    the joint space and the QP's constants (``joints``, ``objective`` of a
    :class:`~dsmp.control.ik.QpIk`), the loop's tolerances."""
    from dsmp.control.ik import (
        CENTERING_FLOOR,
        CENTERING_POWER,
        DAMPING_SPREAD,
        NULLSPACE_DAMPING,
        TASK_DAMPING,
    )

    ideal = _is_ideal(kin)
    chain_floats = np.zeros(0) if ideal else kin.chain.floats
    chain_ints = np.zeros(0, dtype=np.int64) if ideal else kin.chain.ints
    t = policy_task
    scalars = np.zeros(15)
    scalars[[_S_DT, _S_SWITCH, _S_HYSTERESIS, _S_COV_FLOOR, _S_CENTERING_WEIGHT,
             _S_CENTERING_GAIN, _S_CENTERING_FLOOR, _S_DAMPING, _S_SPREAD, _S_NS_DAMPING,
             _S_LAG, _S_POS_TOL, _S_ORI_TOL, _S_SETTLE, _S_LAST_EVENT_END]] = (
        dt, sequential_switch, hysteresis, covariance_floor, objective.centering_weight,
        objective.centering_gain, CENTERING_FLOOR, TASK_DAMPING, DAMPING_SPREAD,
        NULLSPACE_DAMPING, motor_lag, position_tolerance, orientation_tolerance, settle,
        last_event_end)
    float_blocks = [chain_floats, t.pos[0], t.ori[0], t.coup[0], t.coup[2], t.axis,
                    joints.lower, joints.upper, joints.velocity_limit, joints.middle,
                    joints.bounded.astype(float), scalars]
    flags = np.array([t.use_orientation, t.coupled, 0, objective.centering == "nullspace",
                      kin.nq, kin.nv, CENTERING_POWER, monitor, ideal], dtype=np.int64)
    int_blocks = [chain_ints, t.pos[1], t.ori[1], t.coup[1], flags]
    f_off = np.cumsum([0] + [len(b) for b in float_blocks])
    i_off = _HEADER + np.cumsum([0] + [len(b) for b in int_blocks])
    header = np.concatenate([f_off, i_off]).astype(np.int64)
    floats = np.concatenate(float_blocks).astype(float)
    ints = np.concatenate([header, *[np.asarray(b, np.int64) for b in int_blocks]])
    return floats, ints


def with_sequential(ints: Array, sequential: bool) -> Array:
    """``ints`` with the sequential-coupling flag set (the two-stage baseline)."""
    out = ints.copy()
    out[out[_NF + 1 + _I_FLAGS] + _G_SEQUENTIAL] = int(sequential)
    return out


@njit(cache=True)
def _fblock(fl: Array, it: Array, k: int) -> Array:
    return fl[it[k]:it[k + 1]]


@njit(cache=True)
def _iblock(it: Array, k: int) -> Array:
    return it[it[_NF + 1 + k]:it[_NF + 1 + k + 1]]


@njit(cache=True)
def _rotvec_to_quat(r: Array) -> Array:
    """``[cos(|r|/2), sin(|r|/2) r / |r|]`` (:func:`dsmp.rotations.rotvec_to_quat`)."""
    angle = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    k = 0.5 - angle**2 / 48.0 if angle < 1e-8 else math.sin(angle / 2.0) / angle
    out = np.empty(4)
    out[0] = math.cos(angle / 2.0)
    out[1], out[2], out[3] = r[0] * k, r[1] * k, r[2] * k
    return out


@njit(cache=True)
def _normalised(q: Array) -> Array:
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit(cache=True)
def control_step(fl: Array, it: Array, st: Array, res: Array, nq: int, nv: int) -> bool:
    """Pose read to joint command, one compiled call: one control step of an arm with ``nq``
    coordinates and ``nv`` joints from the state ``st`` (see :class:`StateLayout`). Writes
    the command, the pose, the twist, theta, ok and the QP's iterations into ``res``; updates
    the relative quaternion, the orientation switch and the QP's warm start in ``st``.
    Returns whether the step is ok (a finite command from a solved QP)."""
    sc = _fblock(fl, it, _F_SCALARS)
    fg = _iblock(it, _I_FLAGS)
    base = nq + 2 * nv
    q = st[:nq]
    applied = st[nq:nq + nv]
    tp = st[base + _TP:base + _TP + 3]
    tq = st[base + _TQ:base + _TQ + 4]
    ideal = fg[_G_IDEAL] != 0
    if ideal:  # the ideal end effector: q = [p; quat], J = I
        p, quat, jac = q[:3].copy(), q[3:7].copy(), np.eye(6)
    else:
        p, quat, jac = chain_pose_jacobian(q, _fblock(fl, it, _F_CHAIN),
                                           _iblock(it, _I_CHAIN))
    meas_p, meas_q = p, quat
    noise_p = st[base + _NOISE_P:base + _NOISE_P + 3]
    noise_r = st[base + _NOISE_R:base + _NOISE_R + 3]
    if noise_p[0] != 0.0 or noise_p[1] != 0.0 or noise_p[2] != 0.0 or noise_r[0] != 0.0 \
            or noise_r[1] != 0.0 or noise_r[2] != 0.0:
        meas_p = p + noise_p
        meas_q = _normalised(kernel._qmul(_rotvec_to_quat(noise_r), quat))
    coup_params = _fblock(fl, it, _F_COUPP)
    p_dot, omega, w_x, w_w, rel_q, orientation_on = kernel.task(
        p, meas_p, meas_q, tp, tq, st[base + _TARGET_V:base + _TARGET_V + 3],
        st[base + _TARGET_W:base + _TARGET_W + 3], st[base + _PREV_REL_Q:base + _PREV_REL_Q + 4],
        _fblock(fl, it, _F_POS), _iblock(it, _I_POS),
        _fblock(fl, it, _F_ORI), _iblock(it, _I_ORI), fg[_G_USE_ORI] != 0,
        st[base + _ORIENTATION_ON] != 0.0, fg[_G_SEQUENTIAL] != 0, sc[_S_SWITCH], sc[_S_HYSTERESIS],
        sc[_S_COV_FLOOR], _fblock(fl, it, _F_AXIS), _fblock(fl, it, _F_COUP),
        _iblock(it, _I_COUP), coup_params, fg[_G_COUPLED] != 0)
    st[base + _PREV_REL_Q:base + _PREV_REL_Q + 4] = rel_q
    st[base + _ORIENTATION_ON] = 1.0 if orientation_on else 0.0
    theta = np.zeros(nv) if ideal else chain_theta(q, _iblock(it, _I_CHAIN))
    command = np.empty(6)
    command[:3] = p_dot
    command[3:] = omega
    total = 0.0
    for i in range(6):
        total += command[i]
    ds_failed = not math.isfinite(total)
    if ds_failed:  # a diverged DS: record zeros, not inf, and stop the arm
        command[:] = 0.0
        p_dot = command[:3].copy()
        omega = command[3:].copy()
    dt, lag = sc[_S_DT], sc[_S_LAG]
    limit_theta = theta + (lag - dt) * applied if lag > dt else theta
    ok = True
    iterations = 0
    velocity = np.zeros(nv)
    if ideal:  # it follows the twist exactly
        ok = not ds_failed
        if ok:
            velocity[:] = command
    elif st[base + _SKIP_QP] == 0.0:  # the DS is in charge (not homing): the QP of Eq. 9-10
        empty = np.zeros(0, dtype=np.int64)
        lower = _fblock(fl, it, _F_LOWER)
        upper = _fblock(fl, it, _F_UPPER)
        bounded = _fblock(fl, it, _F_BOUNDED) != 0.0
        p_mat, _, q_vec, lb, ub = qp_data(
            jac, p_dot, omega, w_x, w_w, theta, limit_theta, lower, upper,
            _fblock(fl, it, _F_VLIM), _fblock(fl, it, _F_MIDDLE), bounded, dt,
            sc[_S_CENTERING_WEIGHT], sc[_S_CENTERING_GAIN], fg[_G_NULLSPACE] != 0,
            fg[_G_POWER], sc[_S_CENTERING_FLOOR], sc[_S_DAMPING], sc[_S_SPREAD],
            sc[_S_NS_DAMPING], empty, empty)
        finite = True
        for i in range(nv):
            if not math.isfinite(q_vec[i]):
                finite = False
        if finite:
            warm = st[nq + nv:nq + 2 * nv]
            # the default cap, an int64 (a literal 0 would compile a second QP: not the IK's)
            x, status, iterations = solve_box_qp(p_mat, q_vec, lb, ub, warm, np.int64(0))
            ok = status <= 1
            if ok:
                for i in range(nv):
                    if not math.isfinite(x[i]):
                        ok = False
            if ok:
                for i in range(nv):
                    velocity[i] = min(max(x[i], lb[i]), ub[i])
                warm[:] = velocity
        else:
            ok = False
        if ds_failed or not ok:
            velocity[:] = 0.0
            ok = False
    elif ds_failed:
        ok = False
    res[:nv] = velocity
    res[nv + _POSITION:nv + _POSITION + 3] = p
    res[nv + _QUATERNION:nv + _QUATERNION + 4] = quat
    res[nv + _COMMAND:nv + _COMMAND + 6] = command
    res[nv + _THETA:2 * nv + _THETA] = theta
    res[2 * nv + _THETA] = 1.0 if ok else 0.0
    res[2 * nv + _THETA + 1] = iterations
    return ok


# --- the stall monitor's window, shared by Python (dsmp.sim.recovery) and run_steps ----------
# mst: [head, count, asked_sum, recorded]; poses (capacity, 6) rows [x; r]; asked (capacity,)

@njit(cache=True)
def monitor_reset(mst: Array) -> None:
    """Forget the window."""
    mst[0] = 0.0
    mst[1] = 0.0
    mst[2] = 0.0


@njit(cache=True)
def monitor_observe(poses: Array, asked: Array, mst: Array, x: Array, r: Array,
                    command: Array, turns: bool, dt: float, length_scale: float) -> None:
    """Append the pose in the target frame and the commanded path ``|u|_L dt``; beyond
    ``capacity`` entries the oldest drops out."""
    turn = 0.0
    if turns:
        turn = command[3] * command[3] + command[4] * command[4] + command[5] * command[5]
    a = math.sqrt(command[0] * command[0] + command[1] * command[1] + command[2] * command[2]
                  + length_scale * length_scale * turn) * dt
    cap = poses.shape[0]
    head, count = int(mst[0]), int(mst[1])
    mst[2] += a
    if count < cap:
        slot = (head + count) % cap
        mst[1] = count + 1
    else:
        slot = head
        mst[2] -= asked[head]
        mst[0] = (head + 1) % cap
    poses[slot, :3] = x
    poses[slot, 3:] = r
    asked[slot] = a


@njit(cache=True)
def monitor_stalled(poses: Array, asked: Array, mst: Array, position_tolerance: float,
                    orientation_tolerance: float, turns: bool, progress: float, still: float,
                    length_scale: float) -> bool:
    """A full window, away from the target, with no progress of either error outside its
    tolerance and a net motion below ``still`` of the commanded path
    (:class:`dsmp.sim.recovery.StallMonitor`)."""
    cap = poses.shape[0]
    if int(mst[1]) < cap:
        return False
    first = int(mst[0])
    last = (first + cap - 1) % cap
    x0, r0 = poses[first, :3], poses[first, 3:]
    x1, r1 = poses[last, :3], poses[last, 3:]
    p0 = math.sqrt(x0[0] ** 2 + x0[1] ** 2 + x0[2] ** 2)
    p1 = math.sqrt(x1[0] ** 2 + x1[1] ** 2 + x1[2] ** 2)
    a0 = math.sqrt(r0[0] ** 2 + r0[1] ** 2 + r0[2] ** 2)
    a1 = math.sqrt(r1[0] ** 2 + r1[1] ** 2 + r1[2] ** 2)
    if p1 <= position_tolerance and (not turns or a1 <= orientation_tolerance):
        return False  # at the target: resting there is no stall (e.g. under --settle)
    if (p1 > position_tolerance and p1 < (1 - progress) * p0) or (
            a1 > orientation_tolerance and a1 < (1 - progress) * a0):
        return False
    moved2 = 0.0
    for i in range(3):
        moved2 += (x1[i] - x0[i]) ** 2
        if turns:
            moved2 += length_scale * length_scale * (r1[i] - r0[i]) ** 2
    return math.sqrt(moved2) < still * (mst[2] - asked[first])


@njit(cache=True)
def run_steps(fl: Array, it: Array, st: Array, step0: int, n: int, last_step: int,
              poses: Array, asked: Array, mst: Array, monitor_constants: Array,
              rec: tuple) -> tuple[int, int]:
    """Steps ``step0 .. step0 + n - 1`` of :func:`dsmp.sim.loop.run` with the events fixed
    (the target's velocity and the hold flag in ``st``; no sensor noise, no homing): the
    command, the motor lag, the hold, the recording into ``rec``, convergence, the stall
    monitor, the integration of the joints and of a moving target.  Returns
    ``(steps done, reason)``: :data:`RAN_ALL`; :data:`FINISHED` (converged and settled: the
    run ends); :data:`STALLED` (a new stall seen at the last step done: its joints and target
    are not yet integrated)."""
    (r_time, r_q, r_v, r_p, r_quat, r_tp, r_tq, r_x, r_r, r_cmd, r_ok, r_viol) = rec
    fg = _iblock(it, _I_FLAGS)
    nq, nv = fg[_G_NQ], fg[_G_NV]
    sc = _fblock(fl, it, _F_SCALARS)
    dt, lag = sc[_S_DT], sc[_S_LAG]
    pos_tol, ori_tol = sc[_S_POS_TOL], sc[_S_ORI_TOL]
    turning = fg[_G_USE_ORI] != 0 or fg[_G_COUPLED] != 0  # the orientation is controlled
    monitor = fg[_G_MONITOR] != 0
    ideal = fg[_G_IDEAL] != 0
    progress, still, length_scale = monitor_constants[0], monitor_constants[1], \
        monitor_constants[2]
    turns = math.isfinite(monitor_constants[3])
    lower = _fblock(fl, it, _F_LOWER)
    upper = _fblock(fl, it, _F_UPPER)
    bounded = _fblock(fl, it, _F_BOUNDED)
    chain_f, chain_i = _fblock(fl, it, _F_CHAIN), _iblock(it, _I_CHAIN)
    base = nq + 2 * nv
    res = np.empty(2 * nv + _THETA + 2)
    holding = st[base + _HOLDING] != 0.0
    tv = st[base + _TARGET_V:base + _TARGET_V + 3].copy()
    tw = st[base + _TARGET_W:base + _TARGET_W + 3].copy()
    moving = tv[0] != 0.0 or tv[1] != 0.0 or tv[2] != 0.0 or tw[0] != 0.0 or tw[1] != 0.0 \
        or tw[2] != 0.0
    for k in range(n):
        step = step0 + k
        t = step * dt
        ok = control_step(fl, it, st, res, nq, nv)
        applied = st[nq:nq + nv]
        if lag > 0:
            a = min(1.0, dt / lag)
            for i in range(nv):
                applied[i] = applied[i] + a * (res[i] - applied[i])
        else:
            applied[:] = res[:nv]
        if holding:
            applied[:] = 0.0
        q = st[:nq]
        tp = st[base + _TP:base + _TP + 3]
        tq = st[base + _TQ:base + _TQ + 4]
        p = res[nv + _POSITION:nv + _POSITION + 3]
        quat = res[nv + _QUATERNION:nv + _QUATERNION + 4]
        command = res[nv + _COMMAND:nv + _COMMAND + 6]
        x, r = kernel.relative_pose(p, quat, tp, tq)
        r_time[k] = t
        r_q[k] = q
        r_v[k] = applied
        r_p[k] = p
        r_quat[k] = quat
        r_tp[k] = tp
        r_tq[k] = tq
        r_x[k] = x
        r_r[k] = r
        r_cmd[k] = command
        r_ok[k] = ok
        theta = res[nv + _THETA:2 * nv + _THETA]
        bad = 0
        for i in range(nv):
            if bounded[i] != 0.0 and (theta[i] < lower[i] - 1e-9 or theta[i] > upper[i] + 1e-9):
                bad += 1
        r_viol[k] = bad
        reached = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2) <= pos_tol and (
            not turning or math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) <= ori_tol)
        conv = base + _CONVERGED_TIME
        if reached and t >= sc[_S_LAST_EVENT_END] and st[conv] < 0.0:
            st[conv] = t
        if st[conv] >= 0.0 and t >= st[conv] + sc[_S_SETTLE] - 1e-12:
            return k + 1, FINISHED
        if monitor:
            if holding:
                monitor_reset(mst)
            else:
                monitor_observe(poses, asked, mst, x, r, command, turns, dt,
                                length_scale)
                if not monitor_stalled(poses, asked, mst, pos_tol, monitor_constants[3],
                                       turns, progress, still, length_scale):
                    mst[3] = 0.0
                elif mst[3] == 0.0:  # a new stall: Python finds its cause and homes
                    return k + 1, STALLED
        if step < last_step:
            if ideal:
                q[:3], q[3:7] = move_target(q[:3], q[3:7], applied[:3], applied[3:], dt)
            else:
                q[:] = chain_integrate(q, applied, dt, chain_f, chain_i)
            if moving:
                tp += tv * dt
                tq[:] = _normalised(kernel._qmul(_rotvec_to_quat(tw * dt), tq))
    return n, RAN_ALL


def recording(n: int, nq: int, nv: int) -> tuple:
    """Empty arrays for :func:`run_steps` to record ``n`` steps into."""
    return (np.empty(n), np.empty((n, nq)), np.empty((n, nv)), np.empty((n, 3)),
            np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)),
            np.empty((n, 3)), np.empty((n, 6)), np.empty(n, dtype=np.bool_),
            np.empty(n, dtype=np.int64))


@njit(cache=True)
def move_target(tp: Array, tq: Array, v: Array, w: Array, dt: float) -> tuple[Array, Array]:
    """A moving target one period on: ``p + v dt``, ``exp(w dt) q`` (normalised)."""
    return tp + v * dt, _normalised(kernel._qmul(_rotvec_to_quat(w * dt), tq))


class FastLoop:
    """The compiled steps of one rollout of :func:`dsmp.sim.loop.run` on an arm: the packed
    controller, the state array it shares with Python between stretches, the recording.
    ``monitor`` (the rollout's :class:`~dsmp.sim.recovery.StallMonitor`) None: single steps
    only (:class:`dsmp.Controller`)."""

    def __init__(self, kin, task, ik, options, hysteresis: float, covariance_floor: float,
                 last_event_end: float, monitor, sequential: bool) -> None:
        self.nq, self.nv = kin.nq, kin.nv
        self.dt = options.dt
        orientation_tolerance = (options.orientation_tolerance
                                 if task.use_orientation or task.coupled else math.inf)
        # ik None: the ideal end effector (no QP: its constants are unused)
        objective = ik.objective if ik is not None else SimpleNamespace(
            centering_weight=0.0, centering_gain=0.0, centering="paper")
        self.floats, self.ints = pack_controller(
            kin, task, kin.joints, options.dt, objective, options.sequential_switch,
            hysteresis, covariance_floor, options.motor_lag, options.position_tolerance,
            orientation_tolerance, options.settle, last_event_end, monitor is not None)
        if sequential:
            self.ints = with_sequential(self.ints, True)
        self.layout = StateLayout(self.nq, self.nv)
        self.state = np.zeros(self.layout.size)
        lay = self.layout  # the slices load() writes, computed once (it runs every step)
        self._load_slices = (lay.q, lay.applied, lay.tp, lay.tq, lay.prev_rel_q, lay.target_v,
                             lay.target_w, lay.noise_p, lay.noise_r, lay.holding,
                             lay.orientation_on, lay.skip_qp, lay.converged_time)
        self.result = np.zeros(_result_size(self.nv))
        self.monitor = monitor
        self._res = result_layout(self.nv)
        # load the compiled kernels now (from numba's cache, or compile): not in the first step
        scratch = self.state.copy()
        scratch[self.layout.tq] = scratch[self.layout.prev_rel_q] = (1.0, 0.0, 0.0, 0.0)
        if _is_ideal(kin):  # the ideal end effector's q = [p; quat]: a unit quaternion
            scratch[3] = 1.0
        control_step(self.floats, self.ints, scratch, self.result.copy(), self.nq, self.nv)
        poses, asked, mst, constants = self._monitor_arrays()
        run_steps(self.floats, self.ints, scratch, 0, 0, 0, poses.copy(), asked.copy(),
                  mst.copy(), constants, recording(0, self.nq, self.nv))

    def _monitor_arrays(self) -> tuple[Array, Array, Array, Array]:
        """The stall monitor's window for run_steps (stand-ins without a monitor)."""
        m = self.monitor
        if m is None:
            return np.zeros((1, 6)), np.zeros(1), np.zeros(4), np.array([0.0, 0.0, 0.0,
                                                                          math.inf])
        return m.poses, m.asked, m.state, m.constants

    def stretch(self, step: int, steps: int, change: float) -> int:
        """How many steps from ``step`` (at most to ``steps``, at most :data:`STRETCH_STEPS`)
        start before ``change`` (s), when the events next start or end."""
        last = steps
        if math.isfinite(change):
            last = min(steps, int(change / self.dt) + 1)
            while last >= step and last * self.dt >= change:
                last -= 1
        return min(STRETCH_STEPS, max(0, last - step + 1))

    def load(self, q: Array, applied: Array, tp: Array, tq: Array, prev_rel_q: Array,
             target_v: Array, target_w: Array, holding: bool, orientation_on: bool,
             converged_time: float | None, noise_p: Array | None = None,
             noise_r: Array | None = None, skip_qp: bool = False) -> None:
        """Python's state of the loop into the state array (the QP's warm start stays)."""
        s = self.state
        (i_q, i_applied, i_tp, i_tq, i_prev, i_tv, i_tw, i_np, i_nr, i_hold, i_on, i_skip,
         i_conv) = self._load_slices
        s[i_q], s[i_applied], s[i_tp], s[i_tq] = q, applied, tp, tq
        s[i_prev], s[i_tv], s[i_tw] = prev_rel_q, target_v, target_w
        s[i_np] = 0.0 if noise_p is None else noise_p
        s[i_nr] = 0.0 if noise_r is None else noise_r
        s[i_hold], s[i_on], s[i_skip] = float(holding), float(orientation_on), float(skip_qp)
        s[i_conv] = -1.0 if converged_time is None else converged_time

    def unload(self) -> tuple[Array, Array, Array, Array, Array, bool, float | None]:
        """``(q, applied, tp, tq, prev_rel_q, orientation_on, converged_time)``."""
        s, lay = self.state, self.layout
        conv = float(s[lay.converged_time])
        return (s[lay.q].copy(), s[lay.applied].copy(), s[lay.tp].copy(), s[lay.tq].copy(),
                s[lay.prev_rel_q].copy(), bool(s[lay.orientation_on]),
                None if conv < 0.0 else conv)

    def step(self) -> tuple[Array, bool, Array, Array, Array, Array]:
        """One compiled control step from the loaded state: ``(command, ok, position,
        quaternion, twist, theta)``."""
        ok = control_step(self.floats, self.ints, self.state, self.result, self.nq, self.nv)
        r, lay = self.result, self._res
        return (r[lay["velocity"]].copy(), bool(ok), r[lay["position"]].copy(),
                r[lay["quaternion"]].copy(), r[lay["command"]].copy(), r[lay["theta"]].copy())

    def command(self) -> tuple[Array, bool]:
        """Only the joint command of one compiled step: ``(velocity, ok)``."""
        ok = control_step(self.floats, self.ints, self.state, self.result, self.nq, self.nv)
        return self.result[:self.nv].copy(), bool(ok)

    def relative_quaternion(self) -> Array:
        return self.state[self.layout.prev_rel_q].copy()

    def orientation_on(self) -> bool:
        return bool(self.state[self.layout.orientation_on])

    def moved_target(self, tp: Array, tq: Array, v: Array, w: Array) -> tuple[Array, Array]:
        return move_target(tp, tq, np.asarray(v, float), np.asarray(w, float), self.dt)

    def run(self, step: int, n: int, steps: int, out) -> tuple[int, str, dict]:
        """``n`` steps from ``step`` in one call, recorded into ``out`` (a Rollout):
        ``(steps done, "ran" | "finished" | "stalled", the last step's t, x and r)``."""
        rec = recording(n, self.nq, self.nv)
        poses, asked, mst, constants = self._monitor_arrays()
        done, reason = run_steps(self.floats, self.ints, self.state, step, n, steps, poses,
                                 asked, mst, constants, rec)
        r_time, r_q, r_v, r_p, r_quat, r_tp, r_tq, r_x, r_r, r_cmd, r_ok, r_viol = rec
        out.time.extend(r_time[:done].tolist())
        for name, arr in (("q", r_q), ("v", r_v), ("ee_position", r_p),
                          ("ee_quaternion", r_quat), ("target_position", r_tp),
                          ("target_quaternion", r_tq), ("rel_position", r_x),
                          ("rel_rotvec", r_r), ("command", r_cmd)):
            getattr(out, name).extend(arr[:done])
        out.qp_ok.extend(r_ok[:done].tolist())
        out.qp_time.extend([0.0] * done)
        out.violations.extend(r_viol[:done].tolist())
        last = {"t": float(r_time[done - 1]), "x": r_x[done - 1].copy(),
                "r": r_r[done - 1].copy()}
        return done, ("ran", "finished", "stalled")[reason], last
