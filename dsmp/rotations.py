"""Unit quaternions (scalar first, ``[w, x, y, z]``), rotation vectors and axis-angle pairs.

All functions are vectorised over leading axes.  Conventions:

* ``q = [cos(phi/2), sin(phi/2) s]`` rotates by ``phi`` about the unit axis ``s``;
* ``q_a ⊗ q_b`` composes: first ``q_b`` then ``q_a`` when acting on vectors;
* the rotation vector is ``r = phi s`` (``log`` of the rotation), axis-angle is ``[s; phi]``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_SMALL_ANGLE = 1e-8


def quat_normalize(q: Array) -> Array:
    """Return ``q / |q|`` along the last axis."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:  # fast path for one quaternion (the control loop)
        return q / math.sqrt(float(q @ q))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_conjugate(q: Array) -> Array:
    """Inverse of a unit quaternion: ``[w, -v]``."""
    q = np.asarray(q, dtype=float)
    out = q.copy()
    out[..., 1:] *= -1.0
    return out


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product ``a ⊗ b``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:
        aw, ax, ay, az = a.tolist()
        bw, bx, by, bz = b.tolist()
        return np.array([
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ])
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def mean_quaternion(quats: Array) -> Array:
    """Normalised mean of unit quaternions (rows), signs aligned with the first: the chordal
    L2 mean, close to the geodesic mean for rotations a few tens of degrees apart."""
    quats = np.atleast_2d(np.asarray(quats, float))
    aligned = np.where((quats @ quats[0])[:, None] >= 0, quats, -quats)
    mean = aligned.mean(axis=0)
    norm = float(np.linalg.norm(mean))
    return mean / norm if norm > 1e-12 else quats[0] / np.linalg.norm(quats[0])


def quat_to_matrix(q: Array) -> Array:
    """Rotation matrix ``R(q)`` with ``R v = q ⊗ [0, v] ⊗ q*``."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        w, x, y, z = quat_normalize(q).tolist()
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vectors ``v`` by quaternions ``q``: ``R(q) v``."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), np.asarray(v, dtype=float))


def make_continuous(q: Array, reference: Array | None = None) -> Array:
    """Flip signs along axis 0 so that consecutive quaternions have a positive dot product.

    ``q`` and ``-q`` are the same rotation; a sign jump would look like a full turn to a
    finite difference.  If ``reference`` is given, the sequence is anchored so that its last
    element has a non-negative dot product with it.
    """
    q = np.array(q, dtype=float, copy=True)
    if len(q) == 0:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))])
    q *= flips[:, None]
    if reference is not None and float(np.dot(q[-1], reference)) < 0.0:
        q *= -1.0
    return q


def quat_to_rotvec(q: Array) -> Array:
    """Rotation vector ``r = 2 atan2(|v|, w) v/|v|`` of ``q = [w, v]``.

    No sign canonicalisation is done: for a sign-continuous sequence ending near ``+1`` the
    result is continuous, with angles up to ``2 pi`` when the path goes past a half turn.  At
    ``q = -1`` exactly (a full turn) the axis is undefined and the result is 0; a sequence
    through it is mended by :func:`full_turn_continuous`.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        w = float(q[0])
        v = q[1:]
        n = math.sqrt(float(v @ v))
        if n < _SMALL_ANGLE and w > 0:
            return v * (2.0 / w)
        return v * (2.0 * math.atan2(n, w) / n) if n > 0 else np.zeros(3)
    w = q[..., 0]
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(n, w)
    # angle / n -> 2 / w as n -> 0 near w = +1; near w = -1 angle -> 2 pi (long way round)
    small = (n < _SMALL_ANGLE) & (w > 0)
    safe_n = np.where(n > 0, n, 1.0)
    scale = np.where(small, 2.0 / np.where(small, w, 1.0),
                     np.where(n > 0, angle / safe_n, 0.0))
    return v * scale[..., None]


def full_turn_continuous(r: Array) -> Array:
    """Mend the samples of a rotation-vector sequence ``(N, 3)`` that sit exactly on a full
    turn (``|r| = 2 pi`` maps to ``q = -1``, whose axis is undefined, so
    :func:`quat_to_rotvec` gives 0 there): they take ``2 pi`` times the nearest sample's axis.
    """
    r = np.array(r, dtype=float)
    angle = np.linalg.norm(r, axis=1)
    defined = angle > 0
    for i in np.flatnonzero(~defined):
        neighbours = np.flatnonzero(defined)
        if neighbours.size == 0:
            break
        j = neighbours[np.argmin(np.abs(neighbours - i))]
        if angle[j] > math.pi:  # the neighbour is on the long branch: so is this sample
            r[i] = r[j] * (2.0 * math.pi / angle[j])
    return r


def rotvec_to_quat(r: Array) -> Array:
    """Unit quaternion ``[cos(|r|/2), sin(|r|/2) r/|r|]`` of a rotation vector."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1)
    small = angle < _SMALL_ANGLE
    # sin(a/2)/a -> 1/2 - a^2/48
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(angle / 2.0) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(angle / 2.0)[..., None], r * k[..., None]], axis=-1)


def axis_angle_to_quat(s: Array, phi: Array) -> Array:
    """Quaternion of a rotation by ``phi`` about unit axis ``s`` (``s`` normalised here)."""
    s = np.asarray(s, dtype=float)
    phi = np.asarray(phi, dtype=float)
    s = s / np.abs(s).max(axis=-1, keepdims=True)  # first to order 1: no overflow in the norm
    s = s / np.linalg.norm(s, axis=-1, keepdims=True)
    return np.concatenate([np.cos(phi / 2.0)[..., None], np.sin(phi / 2.0)[..., None] * s], -1)


def rotvec_to_axis_angle(r: Array, hold_below: float, fallback_axis: Array) -> Array:
    """Axis-angle ``[s; phi]`` (shape ``(N, 4)``) of a sequence of rotation vectors.

    The axis of a rotation by a tiny angle is undefined (pure noise for tracked data), so
    wherever ``phi < hold_below`` the axis is held at the nearest earlier well-defined axis
    (or the nearest later one at the start of the sequence, or ``fallback_axis`` when no
    sample is well defined).
    """
    r = np.asarray(r, dtype=float)
    phi = np.linalg.norm(r, axis=-1)
    defined = phi >= max(hold_below, _SMALL_ANGLE)
    axes = np.empty_like(r)
    axes[defined] = r[defined] / phi[defined, None]
    if not defined.any():
        axes[:] = np.asarray(fallback_axis, dtype=float)
    else:
        idx = np.where(defined, np.arange(len(r)), -1)
        idx = np.maximum.accumulate(idx)
        first = int(np.argmax(defined))
        idx[idx < 0] = first
        axes = axes[idx]
    return np.concatenate([axes, phi[:, None]], axis=-1)


def angular_velocity(q: Array, q_dot: Array) -> Array:
    """Angular velocity in the fixed frame, ``omega = 2 vec(q_dot ⊗ q*)``."""
    return 2.0 * quat_multiply(q_dot, quat_conjugate(q))[..., 1:]


def rotation_angle(q: Array) -> Array:
    """Angle in ``[0, pi]`` of the rotation ``q`` (sign-invariant)."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def skew(v: Array) -> Array:
    """``[v]x`` with ``[v]x w = v x w``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_left_jacobian(r: Array) -> Array:
    """``J_l(r)`` with ``omega = J_l(r) r_dot`` for ``R = exp([r]x)`` (fixed-frame omega).

    ``J_l = I + (1 - cos t)/t^2 [r]x + (t - sin t)/t^3 [r]x^2``, ``t = |r|``.
    """
    r = np.asarray(r, float)
    t = float(np.linalg.norm(r))
    k = skew(r)
    if t < 1e-6:
        return np.eye(3) + 0.5 * k + (1.0 / 6.0) * (k @ k)
    return np.eye(3) + (1 - np.cos(t)) / t**2 * k + (t - np.sin(t)) / t**3 * (k @ k)
