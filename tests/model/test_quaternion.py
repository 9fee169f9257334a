"""Quaternion conventions: product = W(p) q (eq. 2.7), MAVLink order, Euler angles against pymavlink."""

import numpy as np
import pytest
from pymavlink import quaternion

from benchtool.model import quaternion as Q
from benchtool.protocols.attitude import euler_to_quat, quat_to_euler

RNG = np.random.default_rng(7)


def _rand_quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_product_equals_W_matrix():
    q, p = _rand_quats(50), _rand_quats(50)
    assert np.allclose(Q.quat_mul(q, p), np.einsum("nij,nj->ni", Q.W_matrix(p), q), rtol=0, atol=1e-15)
    # the printed matrix of (2.7), written out for one p
    p1, p2, p3, p4 = p[0]
    W = np.array([[p4, p3, -p2, p1], [-p3, p4, p1, p2], [p2, -p1, p4, p3], [-p1, -p2, -p3, p4]])
    assert np.allclose(W @ q[0], Q.quat_mul(q[0], p[0]), atol=1e-15)


def test_hamilton_units():
    i, j, k = np.eye(4)[0], np.eye(4)[1], np.eye(4)[2]
    assert np.allclose(Q.quat_mul(i, j), k)
    assert np.allclose(Q.quat_mul(j, i), -k)
    assert np.allclose(Q.quat_mul(i, i), [0, 0, 0, -1])


def test_conjugate_inverts():
    q = _rand_quats(20)
    assert np.allclose(Q.quat_mul(q, Q.quat_conj(q)), np.tile(Q.IDENTITY, (20, 1)), atol=1e-15)


def test_mavlink_round_trip():
    q = _rand_quats(10)
    wxyz = Q.to_mavlink(q)
    assert np.allclose(wxyz[:, 0], q[:, 3]) and np.allclose(wxyz[:, 1:], q[:, :3])
    assert np.array_equal(Q.from_mavlink(wxyz), q)


def test_euler_matches_pymavlink():
    for roll, pitch, yaw in RNG.uniform([-3, -1.4, -3], [3, 1.4, 3], size=(20, 3)):
        q = Q.from_euler(roll, pitch, yaw)
        ref = quaternion.Quaternion([roll, pitch, yaw])  # pymavlink takes euler, stores [w x y z]
        assert np.allclose(Q.to_mavlink(q), np.array(ref.q), atol=1e-12) or np.allclose(
            Q.to_mavlink(q), -np.array(ref.q), atol=1e-12
        )
        assert np.allclose(Q.to_euler(q), (roll, pitch, yaw), atol=1e-12)


def test_roll_is_rotation_about_x():
    q = Q.from_euler(np.pi / 2, 0.0, 0.0)
    assert np.allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert np.allclose(Q.rotate(q, [0, 1, 0]), [0, 0, 1], atol=1e-15)


def test_error_quaternion_sign_and_definition():
    qb, qd = _rand_quats(100), _rand_quats(100)
    e = Q.error_quaternion(qb, qd)
    assert np.all(e[:, 3] >= 0)
    raw = Q.quat_mul(Q.quat_conj(qb), qd)
    assert np.allclose(np.abs(np.sum(e * raw, axis=1)), 1.0)


def test_error_kinematics_follow_body_kinematics():
    """q = conj(q_b) o q_d with q_b' = 1/2 q_b o [w,0] gives q' = -1/2 W_R(q) w (eq. 2.9)."""
    qb, qd = _rand_quats(10), _rand_quats(10)
    w = RNG.normal(size=(10, 3))
    h = 1e-6
    plus = Q.quat_mul(Q.quat_conj(qb + h * Q.body_rate_derivative(qb, w)), qd)
    minus = Q.quat_mul(Q.quat_conj(qb - h * Q.body_rate_derivative(qb, w)), qd)
    q = Q.quat_mul(Q.quat_conj(qb), qd)
    WR = Q.W_matrix(q)[..., :3]
    assert np.allclose((plus - minus) / (2 * h), -0.5 * np.einsum("nij,nj->ni", WR, w), atol=1e-9)
    assert np.allclose(Q.error_derivative(q, w), -0.5 * np.einsum("nij,nj->ni", WR, w), atol=1e-15)


def test_integrate_body_exact_for_constant_rate():
    q = Q.integrate_body(Q.IDENTITY, [0.0, 0.0, 1.0], 0.5)
    assert np.allclose(Q.to_euler(q), (0.0, 0.0, 0.5), atol=1e-15)


def test_normalize_rejects_zero():
    with pytest.raises(ValueError):
        Q.quat_normalize([0.0, 0.0, 0.0, 0.0])


def test_scalar_mavlink_conversions_match_pymavlink_and_the_model():
    for roll, pitch, yaw in RNG.uniform([-3, -1.4, -3], [3, 1.4, 3], size=(20, 3)):
        wxyz = np.array(euler_to_quat(roll, pitch, yaw))
        ref = np.array(quaternion.Quaternion([roll, pitch, yaw]).q)  # pymavlink: [w x y z]
        assert np.allclose(wxyz, ref, atol=1e-12) or np.allclose(wxyz, -ref, atol=1e-12)
        assert np.allclose(wxyz, Q.to_mavlink(Q.from_euler(roll, pitch, yaw)), atol=1e-12)
        assert np.allclose(quat_to_euler(*wxyz), (roll, pitch, yaw), atol=1e-12)
