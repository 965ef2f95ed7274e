"""Quaternion, rotation-vector and axis-angle conversions; frames; derivatives."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from dsmp import rotations as rot
from dsmp.derivatives import local_polynomial_derivative, window_samples
from dsmp.frames import orientation_in_target_frame, position_in_target_frame

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)


def scipy_quat(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q, -1, axis=-1))  # scipy is scalar last


@given(quats, quats)
@settings(max_examples=200, deadline=None)
def test_multiply_and_matrix_match_scipy(a: np.ndarray, b: np.ndarray) -> None:
    a, b = rot.quat_normalize(a), rot.quat_normalize(b)
    got = rot.quat_to_matrix(rot.quat_multiply(a, b))
    want = (scipy_quat(a) * scipy_quat(b)).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-12)


@given(quats)
@settings(max_examples=200, deadline=None)
def test_rotvec_round_trip(q: np.ndarray) -> None:
    q = rot.quat_normalize(q)
    q = q if q[0] >= 0 else -q
    r = rot.quat_to_rotvec(q)
    if np.linalg.norm(r) < np.pi - 1e-6:  # at a half turn r and -r are the same rotation
        np.testing.assert_allclose(r, scipy_quat(q).as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(Rotation.from_rotvec(r).as_matrix(), scipy_quat(q).as_matrix(),
                               atol=1e-9)
    np.testing.assert_allclose(rot.rotvec_to_quat(r), q, atol=1e-12)


def test_small_angles_are_exact() -> None:
    r = np.array([[1e-12, 0, 0], [0, 0, 0], [3e-9, -2e-9, 1e-9]])
    np.testing.assert_allclose(rot.quat_to_rotvec(rot.rotvec_to_quat(r)), r, atol=1e-20)


def test_rotvec_is_continuous_past_a_half_turn() -> None:
    """A sign-continuous path through 180 degrees gives angles up to 2 pi, no jump."""
    angles = np.linspace(0.1, 1.8 * np.pi, 200)
    q = rot.rotvec_to_quat(angles[:, None] * np.array([0.0, 0.0, 1.0]))
    q = rot.make_continuous(q)
    r = rot.quat_to_rotvec(q)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), angles, atol=1e-9)


def test_make_continuous_removes_sign_flips_and_anchors() -> None:
    q = rot.rotvec_to_quat(np.linspace(0, 1, 30)[:, None] * np.array([0.3, -0.2, 0.9]))
    flipped = q.copy()
    flipped[10:17] *= -1
    flipped[25] *= -1
    fixed = rot.make_continuous(flipped, reference=np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(fixed, q, atol=1e-15)
    assert rot.make_continuous(-q, reference=np.array([1.0, 0, 0, 0]))[-1, 0] > 0


def test_axis_angle_holds_the_axis_near_zero() -> None:
    axis = np.array([0.0, 0.6, 0.8])
    phis = np.concatenate([np.linspace(0.5, 0.0, 20), [0.0, 0.0]])
    r = phis[:, None] * axis
    r[-3:] += 1e-5 * np.array([1.0, -1.0, 0.5])  # noise where the axis is undefined
    aa = rot.rotvec_to_axis_angle(r, hold_below=0.01, fallback_axis=np.array([0.0, 0, 1]))
    np.testing.assert_allclose(aa[:, :3], np.broadcast_to(axis, (22, 3)), atol=1e-12)
    np.testing.assert_allclose(aa[:, 3], np.linalg.norm(r, axis=1))
    q = rot.axis_angle_to_quat(aa[:, :3], aa[:, 3])
    np.testing.assert_allclose(rot.quat_to_rotvec(q)[:-3], r[:-3], atol=1e-12)


def test_angular_velocity_of_constant_rotation_rate() -> None:
    w = np.array([0.2, -0.5, 0.3])
    t = np.linspace(0, 2, 201)
    q = rot.rotvec_to_quat(t[:, None] * w)
    q_dot = local_polynomial_derivative(t, q, 9, 3)
    np.testing.assert_allclose(rot.angular_velocity(q, q_dot)[5:-5], np.tile(w, (191, 1)),
                               atol=1e-6)


def test_target_frame_puts_the_target_at_the_origin() -> None:
    rng = np.random.default_rng(0)
    target_q = rot.quat_normalize(rng.normal(size=4))
    target_p = rng.normal(size=3)
    p = target_p + rot.quat_rotate(target_q, np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(position_in_target_frame(p, target_p, target_q), [0.1, 0.2, 0.3],
                               atol=1e-12)
    rel = orientation_in_target_frame(target_q, target_q)
    np.testing.assert_allclose(np.abs(rel), [1, 0, 0, 0], atol=1e-12)


def test_derivative_is_exact_on_polynomials_uniform_and_not() -> None:
    rng = np.random.default_rng(1)
    for t in (np.linspace(0, 1, 60), np.sort(rng.uniform(0, 1, 60))):
        y = np.stack([1 + 2 * t - 3 * t**2, t**2], axis=1)
        dy = np.stack([2 - 6 * t, 2 * t], axis=1)
        np.testing.assert_allclose(local_polynomial_derivative(t, y, 7, 2), dy, atol=1e-8)
        np.testing.assert_allclose(local_polynomial_derivative(t, y, 7, 2, deriv=0), y,
                                   atol=1e-10)


def test_derivative_smooths_noise() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(0, 3, 0.01)
    y = np.sin(t)[:, None] + rng.normal(0, 1e-3, (len(t), 1))
    naive = np.gradient(y[:, 0], t)
    smooth = local_polynomial_derivative(t, y, window_samples(0.15, 0.01, 2), 2)[:, 0]
    err_naive = np.sqrt(np.mean((naive - np.cos(t)) ** 2))
    err_smooth = np.sqrt(np.mean((smooth - np.cos(t)) ** 2))
    assert err_smooth < err_naive / 3, (err_smooth, err_naive)


def test_window_samples_is_odd_and_large_enough() -> None:
    assert window_samples(0.15, 0.01, 2) == 15
    assert window_samples(0.001, 0.01, 3) == 5
    assert window_samples(0.2, 0.01, 2) % 2 == 1
