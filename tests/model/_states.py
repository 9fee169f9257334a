"""Helpers to build error quaternions and body rates with given angles and rates (for the property tests)."""

import numpy as np

from benchtool.model.quaternion import quat_mul


def q_from_angles(phi, psi, theta, sz=1.0):
    """q = q_xy o q_z with thrust-direction error phi about axis angle psi and yaw error theta (sign sz)."""
    phi, psi, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (phi, psi, theta)))
    A = np.sin(phi / 2)
    qxy = np.stack((A * np.cos(psi), A * np.sin(psi), np.zeros_like(A), np.cos(phi / 2)), axis=-1)
    qz = np.stack((np.zeros_like(A), np.zeros_like(A), sz * np.sin(theta / 2), np.cos(theta / 2)), axis=-1)
    return quat_mul(qxy, qz)


def w_from_rates(phi, psi, theta, phi_dot, b_perp, wz, sz=1.0):
    """w with phi_dot = -e_phi'w, e_perp'w = b_perp, w_z = wz (e_phi = [cos psi, sin psi, 0])."""
    ex, ey = np.cos(psi), np.sin(psi)
    return np.stack(
        (-phi_dot * ex + b_perp * ey, -phi_dot * ey - b_perp * ex, np.broadcast_to(wz, np.shape(ex))), -1
    )


def random_states(rng, n, wmax=4.0):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, 3:] < 0, -1, 1)
    w = rng.uniform(-wmax, wmax, size=(n, 3))
    return q, w
