"""Quaternions, scalar-last q = [q1 q2 q3 q4] = [e sin(a/2), cos(a/2)] as in the thesis (eq. 2.5-2.8).

Every function broadcasts over leading axes (q shape (..., 4)). The product is Hamilton's product written
scalar-last, q o p = W(p) q (eq. 2.7). Conversions to MAVLink's scalar-first [w x y z] happen only at the
boundary (`from_mavlink` / `to_mavlink`), never inside the model.

Attitude quaternions rotate body vectors into the reference frame (as MAVLink ATTITUDE_QUATERNION and
ArduPilot do), so the body-rate kinematics are q_b' = 1/2 q_b o [w, 0].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

IDENTITY: Array = np.array([0.0, 0.0, 0.0, 1.0])


def _arr(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=float)


def quat_mul(q: ArrayLike, p: ArrayLike) -> Array:
    """Hamilton product q o p, scalar-last; equals W(p) @ q with W from eq. (2.7)."""
    q = _arr(q)
    p = _arr(p)
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    p1, p2, p3, p4 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    return np.stack(
        (
            q4 * p1 + q1 * p4 + q2 * p3 - q3 * p2,
            q4 * p2 + q2 * p4 + q3 * p1 - q1 * p3,
            q4 * p3 + q3 * p4 + q1 * p2 - q2 * p1,
            q4 * p4 - q1 * p1 - q2 * p2 - q3 * p3,
        ),
        axis=-1,
    )


def W_matrix(p: ArrayLike) -> Array:
    """W(p) of eq. (2.7): W(p) @ q = q o p. Shape (..., 4, 4)."""
    p = _arr(p)
    p1, p2, p3, p4 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    rows = (
        (p4, p3, -p2, p1),
        (-p3, p4, p1, p2),
        (p2, -p1, p4, p3),
        (-p1, -p2, -p3, p4),
    )
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate [-q1 -q2 -q3 q4] (the inverse rotation of a unit quaternion)."""
    q = _arr(q)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_norm(q: ArrayLike) -> Array:
    return np.sqrt(np.sum(_arr(q) ** 2, axis=-1))


def quat_normalize(q: ArrayLike) -> Array:
    """q / ||q||; raises ValueError for a zero quaternion."""
    q = _arr(q)
    n = quat_norm(q)
    if np.any(n == 0.0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n[..., None]


def sign_fix(q: ArrayLike) -> Array:
    """Multiply by sgn(q4) (sgn(0) = +1) so that q4 >= 0 (same rotation, shortest way round)."""
    q = _arr(q)
    s = np.where(q[..., 3] < 0.0, -1.0, 1.0)
    return q * s[..., None]


def error_quaternion(q_body: ArrayLike, q_desired: ArrayLike) -> Array:
    """Attitude error q = conj(q_b) o q_d (eq. 2.13), sign fixed so that q4 >= 0."""
    return sign_fix(quat_mul(quat_conj(q_body), q_desired))


def from_mavlink(wxyz: ArrayLike) -> Array:
    """MAVLink's scalar-first [w x y z] -> scalar-last [x y z w]."""
    wxyz = _arr(wxyz)
    return np.concatenate((wxyz[..., 1:4], wxyz[..., 0:1]), axis=-1)


def to_mavlink(q: ArrayLike) -> Array:
    """Scalar-last [x y z w] -> MAVLink's scalar-first [w x y z]."""
    q = _arr(q)
    return np.concatenate((q[..., 3:4], q[..., 0:3]), axis=-1)


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Rotation by `angle` (rad) about the unit vector `axis`."""
    axis = _arr(axis)
    half = 0.5 * _arr(angle)
    return np.concatenate((axis * np.sin(half)[..., None], np.cos(half)[..., None]), axis=-1)


def from_euler(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> Array:
    """ZYX (yaw, then pitch, then roll) aerospace Euler angles -> q, as MAVLink ATTITUDE / ArduPilot."""
    cr, sr = np.cos(0.5 * _arr(roll)), np.sin(0.5 * _arr(roll))
    cp, sp = np.cos(0.5 * _arr(pitch)), np.sin(0.5 * _arr(pitch))
    cy, sy = np.cos(0.5 * _arr(yaw)), np.sin(0.5 * _arr(yaw))
    return np.stack(
        (
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ),
        axis=-1,
    )


def to_euler(q: ArrayLike) -> tuple[Array, Array, Array]:
    """q -> (roll, pitch, yaw) in rad, ZYX convention (pitch clipped to [-pi/2, pi/2] at gimbal lock)."""
    q = _arr(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vector v (..., 3) by q: q o [v, 0] o conj(q)."""
    v = _arr(v)
    vq = np.concatenate((v, np.zeros(v.shape[:-1] + (1,))), axis=-1)
    return quat_mul(quat_mul(q, vq), quat_conj(q))[..., :3]


def body_rate_derivative(q_body: ArrayLike, w: ArrayLike) -> Array:
    """q_b' = 1/2 q_b o [w, 0] for body rates w (rad/s)."""
    w = _arr(w)
    wq = np.concatenate((w, np.zeros(w.shape[:-1] + (1,))), axis=-1)
    return 0.5 * quat_mul(q_body, wq)


def error_derivative(q: ArrayLike, w: ArrayLike) -> Array:
    """Error-quaternion kinematics q' = -1/2 W_R(q) w = -1/2 [w, 0] o q (eq. 2.9, q_d constant)."""
    w = _arr(w)
    wq = np.concatenate((w, np.zeros(w.shape[:-1] + (1,))), axis=-1)
    return -0.5 * quat_mul(wq, q)


def integrate_body(q_body: ArrayLike, w: ArrayLike, dt: float) -> Array:
    """Exact integration of q_b' = 1/2 q_b o [w, 0] over dt for constant body rate w (normalised)."""
    w = _arr(w)
    angle = np.sqrt(np.sum(w * w, axis=-1)) * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle[..., None] > 0.0, w * dt / np.where(angle > 0, angle, 1.0)[..., None], 0.0)
    dq = from_axis_angle(axis, angle)
    return quat_normalize(quat_mul(q_body, dq))
