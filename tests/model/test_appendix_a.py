"""Appendix A's printed partials of T, transcribed term by term, against finite differences and jacobian_T.

The transcription keeps the thesis's letters: A = sqrt(1 - qp^2), B = sqrt(1 - qw^2),
C = c_theta ILambda(theta), D = c_phi / A, E = c_theta / B, F = acos(qw), G = acos(qp), all at q_k.
Appendix A differentiates (3.10), the printed T (factor 1 in T_tp), so it is compared in the thesis variant.
If the appendix had a printed slip (as (2.23) and the d_zdec branch do), one of the columns below would
disagree with the finite differences of (3.10).
"""

import math

import numpy as np
import pytest

from benchtool.model import controller as C
from benchtool.model.params import TABLE_3_1

from ._states import q_from_angles

P = TABLE_3_1.replace(variant="thesis")
PI = math.pi


def appendix_a(c):
    """The columns dT/dqx, dT/dqy, dT/dqz, dT/dqp, dT/dqw as printed, at c = (qx, qy, qz, qp, qw)."""
    qx, qy, qz, qp, qw = (float(v) for v in c)
    p = P
    A = math.sqrt(1 - qp**2)
    B = math.sqrt(1 - qw**2)
    phi = 2 * math.acos(qp)
    th = 2 * math.acos(qw)
    C_ = p.c_th * float(C.ilam(th, p.th_l, p.th_u))
    D = p.c_phi / A
    E = p.c_th / B
    F = math.acos(qw)
    G = math.acos(qp)
    Lp = float(C.lam(phi, p.phi_l, p.phi_u))
    Lt = float(C.lam(th, p.th_l, p.th_u))
    pl, pu, tl, tu = p.phi_l, p.phi_u, p.th_l, p.th_u
    dqx = [D * Lp - qp**3 * C_, -qz * qp**3 * E * Lt, 0.0]
    dqy = [qz * qp**3 * E * Lt, D * Lp - qp**3 * C_, 0.0]
    dqz = [qy * qp**3 * E * Lt, -qx * qp**3 * E * Lt, qp**4 * E * Lt]
    if phi <= pl:
        K = -2 * D / A + 2 * qp * D * G / A**2 - 3 * qp**2 * C_
    elif phi <= pu:
        K = pl * D * qp / A**2 - 3 * qp**2 * C_
    else:
        K = -2 * D * pl / (A * (pu - PI)) + D * pl * qp * (2 * G - PI) / (A**2 * (pu - PI)) - 3 * qp**2 * C_
    tang = 3 * qz * qp**2 * E * Lt
    dqp = [K * qx + tang * qy, K * qy - tang * qx, 4 * qz * qp**3 * E * Lt]
    if th <= tl:
        dqw = [
            4 * qp**3 * qx * E * F + 2 * qw * qz * qp**3 * qy * E * F / B**2 - 2 * qz * qp**3 * qy * E / B,
            4 * qp**3 * qy * E * F - 2 * qw * qz * qp**3 * qx * E * F / B**2 + 2 * qz * qp**3 * qx * E / B,
            2 * qz * qp**4 * qw * E * F / B**2 - 2 * qz * qp**4 * E / B,
        ]
    elif th <= tu:
        dqw = [
            2 * tl * qp**3 * qx * E + tl * qw * qz * qp**3 * qy * E / B**2,
            2 * tl * qp**3 * qy * E - tl * qw * qz * qp**3 * qx * E / B**2,
            tl * qz * qp**4 * qw * E / B**2,
        ]
    else:
        dqw = [
            -2 * qp**3 * qx * tl * E * ((PI - 2 * F) / (tu - PI))
            - 2 * qz * qp**3 * qy * tl * E / (B * (tu - PI))
            + qz * qp**3 * qw * qy * tl * (2 * F - PI) * E / (B**2 * (tu - PI)),
            -2 * qp**3 * qy * tl * E * ((PI - 2 * F) / (tu - PI))
            + 2 * qz * qp**3 * qx * tl * E / (B * (tu - PI))
            - qz * qp**3 * qw * qx * tl * (2 * F - PI) * E / (B**2 * (tu - PI)),
            -2 * qz * qp**4 * E * tl / (B * (tu - PI))
            - qz * qp**4 * qw * E * tl * (PI - 2 * F) / (B**2 * (tu - PI)),
        ]
    return np.array([dqx, dqy, dqz, dqp, dqw]).T  # (3, 5)


# one state in each of the nine (phi branch, theta branch) cells, axis and yaw sign varied, away from kinks
PHIS = (math.radians(6.0), math.radians(90.0), math.radians(178.0))
THETAS = (math.radians(8.0), math.radians(60.0), math.radians(177.0))
CASES = [
    (phi, th, psi, sz)
    for i, phi in enumerate(PHIS)
    for j, th in enumerate(THETAS)
    for psi, sz in ((0.3 + i + 2 * j, 1.0), (2.1 - i + j, -1.0))
]


@pytest.mark.parametrize("phi,theta,psi,sz", CASES)
def test_printed_partials_equal_finite_differences_of_3_10(phi, theta, psi, sz):
    q = q_from_angles(phi, psi, theta, sz)
    c = C.decomposition_coords(q)
    printed = appendix_a(c)
    h = 1e-7
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        fd = (C.torque_from_coords(c + e, P) - C.torque_from_coords(c - e, P)) / (2 * h)
        np.testing.assert_allclose(printed[:, j], fd, rtol=1e-6, atol=1e-8, err_msg=f"column {j}")


@pytest.mark.parametrize("phi,theta,psi,sz", CASES)
def test_printed_partials_equal_the_model_jacobian(phi, theta, psi, sz):
    q = q_from_angles(phi, psi, theta, sz)
    np.testing.assert_allclose(
        appendix_a(C.decomposition_coords(q)), C.jacobian_T(q, P), rtol=1e-9, atol=1e-12
    )
