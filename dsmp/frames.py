"""Express end-effector poses in the target's frame (paper Fig. 1, Table I step 3).

With the target at position ``p*`` and orientation ``q*`` in the world frame, an end-effector
pose ``(p, q)`` becomes ``x = R(q*)^T (p - p*)`` and ``q_rel = q*^{-1} ⊗ q``, so the attractor
is the origin with the identity orientation.
"""

from __future__ import annotations

import numpy as np

from dsmp.rotations import Array, quat_conjugate, quat_multiply, quat_to_matrix


def position_in_target_frame(
    position: Array, target_position: Array, target_quat: Array | None
) -> Array:
    """``R(q*)^T (p - p*)``; a planar task or a target without orientation only translates."""
    delta = np.asarray(position, float) - np.asarray(target_position, float)
    if target_quat is None or delta.shape[-1] != 3:
        return delta
    rot = quat_to_matrix(target_quat)
    return np.einsum("...ji,...j->...i", rot, delta)


def orientation_in_target_frame(quat: Array, target_quat: Array | None) -> Array:
    """``q*^{-1} ⊗ q`` (the identity target when ``target_quat`` is None)."""
    if target_quat is None:
        return np.asarray(quat, float).copy()
    return quat_multiply(quat_conjugate(target_quat), quat)

