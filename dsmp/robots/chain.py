"""Forward kinematics, end-effector Jacobian and configuration integration of a dsmp arm,
compiled with numba: the control loop's robot model without Pinocchio.

The same math as :func:`dsmp.robots.registry.ee_pose_and_jacobian`,
:func:`dsmp.robots.registry.integrate` and :meth:`dsmp.sim.kinematics.ArmKinematics.theta`
(Pinocchio stays the definition); ``tests/test_chain.py`` checks they agree to 1e-10.

A dsmp arm's joints have one velocity coordinate each (``registry._build_from_urdf``):
revolute or prismatic along a unit axis ``a`` of the joint frame (one ``q`` entry, the angle
or the travel), or continuous (``q = (cos theta, sin theta)``).  With Pinocchio's
composition, joint ``i`` with parent ``p(i)`` and placement ``pMi`` is placed at

    oMi = oMp(i) * pMi * M_i(q_i),   M_i = (Rodrigues(a, theta), 0)  or  (I, a d),

and the end-effector frame at ``oMf = oMj * jMf`` (``j`` its parent joint, ``jMf`` the frame's
placement: fixed joints and locked joints are already merged into it).  Only ``j`` and its
ancestors move the frame, so the kernels walk that path alone, root to tip.

Packed layout (:func:`pack_chain`): ``ints`` is a header (:data:`_N_HEAD` entries: number of
joints, nq, nv, the frame's parent joint, length of the path), then per joint ``1..n``
:data:`_J_INTS` entries (parent, kind, idx_q, idx_v), then the path's joint numbers.
``floats`` holds per joint :data:`_J_FLOATS` numbers (placement rotation row-major, placement
translation, axis), then the frame placement (rotation row-major, translation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from dsmp.robots.registry import PRISMATIC_JOINTS, Robot, _pinocchio

Array = np.ndarray

# int header of a packed chain
_NJ, _NQ, _NV, _EE_JOINT, _NPATH = range(5)
_N_HEAD = 5
_J_INTS = 4  # parent, kind, idx_q, idx_v
_J_FLOATS = 15  # placement R (9, row-major), placement t (3), axis (3)
_F_FLOATS = 12  # end-effector frame placement: R (9, row-major), t (3)

# joint kinds
REVOLUTE, PRISMATIC, CONTINUOUS = 0, 1, 2

_KINDS = {
    "JointModelRX": REVOLUTE, "JointModelRY": REVOLUTE, "JointModelRZ": REVOLUTE,
    "JointModelRevoluteUnaligned": REVOLUTE,
    **dict.fromkeys(PRISMATIC_JOINTS, PRISMATIC),
    "JointModelRUBX": CONTINUOUS, "JointModelRUBY": CONTINUOUS, "JointModelRUBZ": CONTINUOUS,
    "JointModelRevoluteUnboundedUnaligned": CONTINUOUS,
}


@dataclass(frozen=True)
class Chain:
    """A dsmp arm packed for the compiled kernels."""

    floats: np.ndarray  # float64, 1-D
    ints: np.ndarray  # int64, 1-D
    nq: int
    nv: int


def pack_chain(robot: Robot) -> Chain:
    """Pack ``robot.model``'s joints (parent, placement, kind, axis, idx_q, idx_v) and the
    end-effector frame ``robot.ee_frame_id`` (parent joint and placement).

    The axis is the joint's motion subspace ``S`` (angular part for revolute and continuous
    joints, linear part for prismatic ones).  Raises ``ValueError`` for a joint of another
    type (dsmp refuses them when it loads a URDF).
    """
    model = robot.model
    n = int(model.njoints) - 1
    q0 = np.asarray(_pinocchio().neutral(model), dtype=float)  # S is constant for these
    ints = np.zeros(_N_HEAD + _J_INTS * n, dtype=np.int64)
    floats = np.zeros(_J_FLOATS * n + _F_FLOATS)
    for j in range(1, n + 1):
        joint = model.joints[j]
        kind = _KINDS.get(joint.shortname())
        if kind is None or joint.nv != 1 or joint.nq != (2 if kind == CONTINUOUS else 1):
            raise ValueError(f"joint {model.names[j]!r} is a {joint.shortname()} joint; the "
                             "compiled chain handles revolute, prismatic and continuous "
                             "joints only")
        jdata = joint.createData()
        joint.calc(jdata, q0)
        s = np.asarray(jdata.S, dtype=float).ravel()  # [linear; angular]
        axis, other = (s[:3], s[3:]) if kind == PRISMATIC else (s[3:], s[:3])
        if np.any(other != 0.0) or not abs(float(np.linalg.norm(axis)) - 1.0) < 1e-9:
            raise ValueError(f"joint {model.names[j]!r}: motion subspace {s.tolist()} is not "
                             "a unit axis")
        k = _N_HEAD + _J_INTS * (j - 1)
        ints[k:k + _J_INTS] = (int(model.parents[j]), kind, int(model.idx_qs[j]),
                               int(model.idx_vs[j]))
        placement = model.jointPlacements[j]
        o = _J_FLOATS * (j - 1)
        floats[o:o + 9] = np.asarray(placement.rotation, dtype=float).ravel()
        floats[o + 9:o + 12] = np.asarray(placement.translation, dtype=float)
        floats[o + 12:o + 15] = axis
    frame = model.frames[robot.ee_frame_id]
    ee_joint = int(frame.parentJoint)
    floats[_J_FLOATS * n:_J_FLOATS * n + 9] = np.asarray(frame.placement.rotation,
                                                         dtype=float).ravel()
    floats[_J_FLOATS * n + 9:] = np.asarray(frame.placement.translation, dtype=float)
    path = []
    j = ee_joint
    while j > 0:
        path.append(j)
        j = int(model.parents[j])
    path.reverse()
    ints[:_N_HEAD] = (n, int(model.nq), int(model.nv), ee_joint, len(path))
    ints = np.concatenate([ints, np.array(path, dtype=np.int64)])
    return Chain(floats=floats, ints=ints, nq=int(model.nq), nv=int(model.nv))


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _compose(r: Array, t: Array, fl: Array, o: int) -> None:
    """``(r, t) <- (r, t) * (R, p)`` in place, ``R = fl[o:o+9]`` row-major, ``p = fl[o+9:o+12]``:
    ``t += r p``, ``r = r R``."""
    for i in range(3):
        t[i] += r[i, 0] * fl[o + 9] + r[i, 1] * fl[o + 10] + r[i, 2] * fl[o + 11]
    for i in range(3):
        a0, a1, a2 = r[i, 0], r[i, 1], r[i, 2]
        for k in range(3):
            r[i, k] = a0 * fl[o + k] + a1 * fl[o + 3 + k] + a2 * fl[o + 6 + k]


@njit(cache=True, inline="always")
def _rotate(r: Array, x: float, y: float, z: float, c: float, s: float) -> None:
    """``r <- r Rot(a, theta)`` in place, ``a = (x, y, z)`` unit, ``c, s = cos, sin theta``
    (Rodrigues: ``Rot = c I + s [a]_x + (1 - c) a a^T``)."""
    v = 1.0 - c
    m00, m01, m02 = c + v * x * x, v * x * y - s * z, v * x * z + s * y
    m10, m11, m12 = v * x * y + s * z, c + v * y * y, v * y * z - s * x
    m20, m21, m22 = v * x * z - s * y, v * y * z + s * x, c + v * z * z
    for i in range(3):
        a0, a1, a2 = r[i, 0], r[i, 1], r[i, 2]
        r[i, 0] = a0 * m00 + a1 * m10 + a2 * m20
        r[i, 1] = a0 * m01 + a1 * m11 + a2 * m21
        r[i, 2] = a0 * m02 + a1 * m12 + a2 * m22


@njit(cache=True, inline="always")
def _quat_wxyz(r: Array, out: Array) -> None:
    """Unit quaternion ``[w, x, y, z]`` of the rotation ``r``, ``w >= 0``: Eigen's (so
    Pinocchio's) branch on the trace, else on the largest diagonal entry (Shepperd)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        t = math.sqrt(trace + 1.0)
        out[0] = 0.5 * t
        t = 0.5 / t
        out[1] = (r[2, 1] - r[1, 2]) * t
        out[2] = (r[0, 2] - r[2, 0]) * t
        out[3] = (r[1, 0] - r[0, 1]) * t
    else:
        i = 0
        if r[1, 1] > r[0, 0]:
            i = 1
        if r[2, 2] > r[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = math.sqrt(r[i, i] - r[j, j] - r[k, k] + 1.0)
        out[1 + i] = 0.5 * t
        t = 0.5 / t
        out[0] = (r[k, j] - r[j, k]) * t
        out[1 + j] = (r[j, i] + r[i, j]) * t
        out[1 + k] = (r[k, i] + r[i, k]) * t
    norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    scale = (1.0 if out[0] >= 0.0 else -1.0) / norm
    for a in range(4):
        out[a] *= scale


@njit(cache=True)
def chain_pose_jacobian(q: Array, floats: Array, ints: Array) -> tuple[Array, Array, Array]:
    """End-effector ``(position (3,), quaternion [w, x, y, z] with w >= 0 (4,), J (6, nv))``
    at ``q``, ``J`` in LOCAL_WORLD_ALIGNED: ``[p_dot; omega] = J v``.

    Along the path ``oM <- oM * pMi * M_i(q_i)``; joint ``i`` with world axis ``w = R_i a`` and
    origin ``o_i`` gives the column ``[w x (p - o_i); w]`` (revolute, continuous) or
    ``[w; 0]`` (prismatic), ``p`` the frame origin; joints off the path give zero columns.
    """
    n, nv, npath = ints[_NJ], ints[_NV], ints[_NPATH]
    r = np.eye(3)
    pos = np.zeros(3)
    jac = np.zeros((6, nv))
    for m in range(npath):
        j = ints[_N_HEAD + _J_INTS * n + m]
        h = _N_HEAD + _J_INTS * (j - 1)
        kind, iq, iv = ints[h + 1], ints[h + 2], ints[h + 3]
        o = _J_FLOATS * (j - 1)
        _compose(r, pos, floats, o)
        x, y, z = floats[o + 12], floats[o + 13], floats[o + 14]
        wx = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z
        wy = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z
        wz = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z
        if kind == PRISMATIC:
            d = q[iq]
            pos[0] += wx * d
            pos[1] += wy * d
            pos[2] += wz * d
            jac[0, iv], jac[1, iv], jac[2, iv] = wx, wy, wz
        else:
            if kind == CONTINUOUS:
                c, s = q[iq], q[iq + 1]
            else:
                c, s = math.cos(q[iq]), math.sin(q[iq])
            _rotate(r, x, y, z, c, s)
            jac[0, iv], jac[1, iv], jac[2, iv] = pos[0], pos[1], pos[2]  # o_i for now
            jac[3, iv], jac[4, iv], jac[5, iv] = wx, wy, wz
    _compose(r, pos, floats, _J_FLOATS * n)
    for m in range(npath):
        j = ints[_N_HEAD + _J_INTS * n + m]
        h = _N_HEAD + _J_INTS * (j - 1)
        if ints[h + 1] != PRISMATIC:
            iv = ints[h + 3]
            dx, dy, dz = pos[0] - jac[0, iv], pos[1] - jac[1, iv], pos[2] - jac[2, iv]
            wx, wy, wz = jac[3, iv], jac[4, iv], jac[5, iv]
            jac[0, iv] = wy * dz - wz * dy
            jac[1, iv] = wz * dx - wx * dz
            jac[2, iv] = wx * dy - wy * dx
    quat = np.empty(4)
    _quat_wxyz(r, quat)
    return pos, quat, jac


@njit(cache=True)
def chain_integrate(q: Array, v: Array, dt: float, floats: Array, ints: Array) -> Array:
    """``pinocchio.integrate(model, q, v dt)``: ``q[iq] += v[iv] dt`` for revolute and
    prismatic joints; a continuous joint's ``(c, s)`` rotated by ``phi = v[iv] dt``,
    ``(c cos phi - s sin phi, s cos phi + c sin phi)``, then renormalised to first order
    (times ``(3 - |.|^2) / 2``, as Pinocchio does)."""
    n = ints[_NJ]
    out = q.copy()
    for j in range(1, n + 1):
        h = _N_HEAD + _J_INTS * (j - 1)
        kind, iq, iv = ints[h + 1], ints[h + 2], ints[h + 3]
        step = v[iv] * dt
        if kind == CONTINUOUS:
            c, s = q[iq], q[iq + 1]
            cp, sp = math.cos(step), math.sin(step)
            a = cp * c - sp * s
            b = sp * c + cp * s
            scale = 0.5 * (3.0 - (a * a + b * b))
            out[iq] = a * scale
            out[iq + 1] = b * scale
        else:
            out[iq] = q[iq] + step
    return out


@njit(cache=True)
def chain_theta(q: Array, ints: Array) -> Array:
    """Joint position per velocity coordinate (``ArmKinematics.theta``): ``q[iq]`` for
    revolute and prismatic joints, 0 for continuous ones (no limits)."""
    n = ints[_NJ]
    out = np.zeros(ints[_NV])
    for j in range(1, n + 1):
        h = _N_HEAD + _J_INTS * (j - 1)
        if ints[h + 1] != CONTINUOUS:
            out[ints[h + 3]] = q[ints[h + 2]]
    return out
