"""The control law of `benchtool.model.controller` for one run, as numba-compiled scalar functions.

Used only by `benchtool.sim.fast` (the optional compiled engine, `pip install 'benchtool[fast]'`); this module
imports numba and is imported only when numba is installed. Nothing compiles at import: each function
compiles on its first call (and is cached on disk).

Every expression is the model's, in the model's order of operations (the same left-to-right products and
sums, pow() where the model writes ** 3 and ** 4), so each run computes what the numpy engine computes, to
the last bit except where numpy's own kernels round differently: np.einsum may use fused multiply-adds,
which depend on a run's position in the batch, and the compiled code never does (no fastmath, no FMA
contraction). tests/sim/test_fast.py checks that both engines give the same update counts and metrics.

The parameters travel as one float array P (see `param_vector`); the indices are module constants, which
numba folds into the code.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from benchtool.model.params import ControllerParams

#: compiled lazily, cached on disk; error_model="numpy": a division by zero gives inf/NaN as numpy does
#: (the model selects branches after computing them; here the unused branch is never computed anyway)
jit = numba.njit(cache=True, error_model="numpy", fastmath=False)

_SMALL = 1e-3  # controller._SMALL
PI = math.pi

(PHI_L, TH_L, PHI_U, TH_U, DPHI_W, DTH_W, C_PHI, C_TH, VPHIMAX2, VTHMAX2, DPHI, DZ, R_PHI, R_TH, V_PHI, V_TH,
 J1, J2, TXY, TZ, TXY2, TZ2, FACTOR, CORRECTED, PHI_L_P, PHI_U_M, TH_L_P, TH_U_M, TWO_TXY, TWO_TZ,
 N_PARAMS) = range(31)


def param_vector(p: ControllerParams) -> np.ndarray:
    """P for the compiled functions; the constant sub-expressions as the model's Python evaluates them."""
    v = np.empty(N_PARAMS)
    v[PHI_L], v[TH_L], v[PHI_U], v[TH_U] = p.phi_l, p.th_l, p.phi_u, p.th_u
    v[DPHI_W], v[DTH_W], v[C_PHI], v[C_TH] = p.Dphi, p.Dth, p.c_phi, p.c_th
    v[VPHIMAX2], v[VTHMAX2] = p.vphimax**2, p.vthmax**2
    v[DPHI], v[DZ], v[R_PHI], v[R_TH], v[V_PHI], v[V_TH] = p.dphi, p.dz, p.r_phi, p.r_th, p.v_phi, p.v_th
    v[J1], v[J2], v[TXY], v[TZ], v[TXY2], v[TZ2] = p.J1, p.J2, p.txy, p.tz, p.txy**2, p.tz**2
    v[FACTOR] = 2.0 if p.variant == "corrected" else 1.0
    v[CORRECTED] = 1.0 if p.variant == "corrected" else 0.0
    v[PHI_L_P], v[PHI_U_M] = p.phi_l + p.Dphi, p.phi_u - p.Dphi
    v[TH_L_P], v[TH_U_M] = p.th_l + p.Dth, p.th_u - p.Dth
    v[TWO_TXY], v[TWO_TZ] = 2.0 * p.txy, 2.0 * p.tz
    return v


# --- helpers (controller.lam, dlam, ilam, _chi, _chi2, _lam_over_sin, _dratio, _kappa) ---------------
@jit
def maximum(a: float, b: float) -> float:
    """np.maximum: NaN propagates."""
    return a if (a >= b or a != a) else b


@jit
def lam(z: float, zl: float, zu: float) -> float:
    if z <= zl:
        return z
    if z <= zu:
        return zl
    return zl * (z - PI) / (zu - PI)


@jit
def dlam(z: float, zl: float, zu: float) -> float:
    if z <= zl:
        return 1.0
    if z <= zu:
        return 0.0
    return zl / (zu - PI)


@jit
def ilam(z: float, zl: float, zu: float) -> float:
    if z <= zl:
        return 0.5 * z * z
    if z <= zu:
        return 0.5 * zl * zl + zl * (z - zl)
    return 0.5 * zl * zl + zl * (zu - zl) + zl * (0.5 * (z * z - zu * zu) - PI * (z - zu)) / (zu - PI)


@jit
def chi(z: float, z1: float, z2: float, f1: float, f2: float) -> float:
    if z <= z1:
        return f1
    if z <= z2:
        return ((z2 - z) * f1 + (z - z1) * f2) / (z2 - z1)
    return f2


@jit
def chi2(z: float, z1: float, z2: float, z3: float, z4: float, f1: float, f2: float) -> float:
    return chi(z, z1, z2, f1, chi(z, z3, z4, f2, f1))


@jit
def lam_over_sin(angle: float, s: float, zl: float, zu: float) -> float:
    if s < _SMALL:
        return 2.0 + s * s / 3.0
    return lam(angle, zl, zu) / s


@jit
def dratio(angle: float, s: float, c: float, zl: float, zu: float) -> float:
    if s < _SMALL:
        return -2.0 / 3.0 - 4.0 * s * s / 15.0
    return -2.0 * dlam(angle, zl, zu) / (s * s) + lam(angle, zl, zu) * c / (s * s * s)


@jit
def kappa(a: float, b: float, c: float) -> float:
    disc = maximum(b * b - 4.0 * a * c, 0.0)
    den = b + math.sqrt(disc)
    k = -2.0 * c / den if den > 0.0 else math.inf
    if not a > 0.0:
        k = 1.0
    if k != k:  # np.clip keeps NaN
        return k
    return min(max(k, 0.0), 1.0)


# --- decomposition (controller.normalize_error, _coords, decompose) ---------------------------------
@jit
def normalize_error(q1: float, q2: float, q3: float, q4: float) -> tuple[float, float, float, float]:
    n = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)
    f = (-1.0 if q4 < 0.0 else 1.0) / n
    return q1 * f, q2 * f, q3 * f, q4 * f


@jit
def coords(q1: float, q2: float, q3: float, q4: float) -> tuple[float, float, float, float, float]:
    """(qx, qy, qz, qp, qw) of q (normalised here, as controller._coords does)."""
    q1, q2, q3, q4 = normalize_error(q1, q2, q3, q4)
    n = math.sqrt(q3 * q3 + q4 * q4)
    if n < 1e-300:
        qz, qw = 0.0, 1.0
    else:
        qz, qw = q3 / n, q4 / n
    return qw * q1 - qz * q2, qz * q1 + qw * q2, qz, n, qw


@jit
def decompose(q1: float, q2: float, q3: float, q4: float) -> tuple[float, ...]:
    """(qx, qy, qz, qp, qw, A, B, phi, theta)."""
    qx, qy, qz, qp, qw = coords(q1, q2, q3, q4)
    A = math.sqrt(qx * qx + qy * qy)
    B = abs(qz)
    return qx, qy, qz, qp, qw, A, B, 2.0 * math.atan2(A, qp), 2.0 * math.atan2(B, qw)


# --- artificial torque, control law, Jacobian ----------------------------------------------------------
@jit
def torque(d: tuple[float, ...], P: np.ndarray) -> tuple[float, ...]:
    """controller._torque: (T1, T2, T3, T_phi, a, C, bz)."""
    qx, qy, qz, qp, qw, A, B, phi, theta = d
    f = P[FACTOR]
    a = P[C_PHI] * lam_over_sin(phi, A, P[PHI_L], P[PHI_U])
    C = P[C_TH] * ilam(theta, P[TH_L], P[TH_U])
    bz = P[C_TH] * lam_over_sin(theta, B, P[TH_L], P[TH_U])
    qp3 = math.pow(qp, 3.0)
    radial = a - f * qp3 * C
    tang = qz * qp3 * bz
    Tz = qz * qp3 * qp * bz
    T_phi = P[C_PHI] * lam(phi, P[PHI_L], P[PHI_U]) - f * qp3 * A * C
    return radial * qx + tang * qy, radial * qy - tang * qx, Tz, T_phi, a, C, bz


@jit
def accel_gain(rate: float, margin: float, v_low: float) -> float:
    """The acceleration gain d_acc (d_zacc): margin / rate above v_low, margin / v_low below, 0 at rest."""
    if rate > v_low:
        return margin / rate
    return margin / v_low if rate > 0.0 else 0.0


@jit
def damping_gains(d: tuple[float, ...], T_phi: float, Tz: float, w_phi: float, theta_dot: float,
                  wz_dot: float, P: np.ndarray) -> tuple[float, float]:
    """(d_phi, d_z) of controller.control: the switching curves and the acceleration/braking gains."""
    phi, theta = d[7], d[8]
    s_phi = -math.sqrt(maximum(P[VPHIMAX2] - P[TWO_TXY] * (P[PHI_L] - phi) / P[J1], 0.0))
    s_th = -math.sqrt(maximum(P[VTHMAX2] - P[TWO_TZ] * (P[TH_L] - theta) / P[J2], 0.0))
    phi_dot = -w_phi
    d_acc = accel_gain(phi_dot, P[TXY] - T_phi, P[V_PHI])
    d_dec = -(T_phi + P[TXY]) / phi_dot
    d_star = chi(phi_dot, s_phi, P[R_PHI] * s_phi, d_dec, d_acc)
    d_phi = chi2(phi, P[PHI_L], P[PHI_L_P], P[PHI_U_M], P[PHI_U], P[DPHI], d_star)
    Tz_abs = abs(Tz)
    tdz = wz_dot
    d_zacc = accel_gain(tdz, P[TZ] - Tz_abs, P[V_TH])
    if P[CORRECTED] == 1.0:
        d_zdec = (Tz_abs + P[TZ]) / maximum(-tdz, P[V_TH]) if tdz < 0.0 else 0.0
    elif tdz < -P[V_TH]:
        d_zdec = -(Tz_abs + P[TZ]) / tdz
    else:
        d_zdec = -(Tz_abs + P[TZ]) / P[V_TH] if tdz < 0.0 else 0.0
    dz_star = chi(theta_dot, s_th, P[R_TH] * s_th, d_zdec, d_zacc)
    d_z_theta = chi2(theta, P[TH_L], P[TH_L_P], P[TH_U_M], P[TH_U], P[DZ], dz_star)
    return d_phi, chi(phi, P[PHI_U_M], P[PHI_U], d_z_theta, P[DZ])


@jit
def control(d: tuple[float, ...], wx: float, wy: float, wz: float, P: np.ndarray) -> tuple[float, ...]:
    """controller.control at decomposition d and rate w: (tau1, tau2, tau3, Dxx, Dxy, Dyy, Dzz)."""
    qx, qy, qz, qp, qw, A, B, phi, theta = d
    T1, T2, T3, T_phi, _, _, _ = torque(d, P)
    if A > 0.0:
        ex, ey = qx / A, qy / A
    else:
        ex, ey = 1.0, 0.0
    w_phi = ex * wx + ey * wy
    w_perp = ey * wx - ex * wy
    sz = -1.0 if qz < 0.0 else 1.0
    qps = qp if qp > 0.0 else 1.0
    theta_dot = -sz * ((A / qps) * w_perp + wz)
    d_phi, d_z = damping_gains(d, T_phi, T3, w_phi, theta_dot, -sz * wz, P)
    dphi = P[DPHI]
    ux = d_phi * w_phi * ex + dphi * w_perp * ey
    uy = d_phi * w_phi * ey - dphi * w_perp * ex
    k_xy = kappa(ux * ux + uy * uy, -2.0 * (T1 * ux + T2 * uy), T1 * T1 + T2 * T2 - P[TXY2])
    u3 = d_z * wz
    k_z = kappa(u3 * u3, -2.0 * T3 * u3, T3 * T3 - P[TZ2])
    g_phi = k_xy * d_phi
    g_perp = k_xy * dphi
    Dxx = g_phi * ex * ex + g_perp * ey * ey
    Dxy = (g_phi - g_perp) * ex * ey
    Dyy = g_phi * ey * ey + g_perp * ex * ex
    return T1 - k_xy * ux, T2 - k_xy * uy, T3 - k_z * u3, Dxx, Dxy, Dyy, k_z * d_z


@jit
def jacobian(q1: float, q2: float, q3: float, q4: float, G: np.ndarray, P: np.ndarray) -> None:
    """controller.jacobian_T(q, coords="decomposition") into G (3, 5)."""
    d = decompose(q1, q2, q3, q4)
    qx, qy, qz, qp, qw, A, B, phi, theta = d
    _, _, _, _, a, C, bz = torque(d, P)
    f = P[FACTOR]
    qp2 = qp * qp
    qp3 = qp2 * qp
    da = P[C_PHI] * dratio(phi, A, qp, P[PHI_L], P[PHI_U])
    dbz = P[C_TH] * dratio(theta, B, qw, P[TH_L], P[TH_U])
    dC = -2.0 * bz
    radial = a - f * qp3 * C
    tb = qp3 * bz
    drad_dqp = da - 3.0 * f * qp2 * C
    dtang_dqp = 3.0 * qz * qp2 * bz
    drad_dqw = -f * qp3 * dC
    dtang_dqw = qz * qp3 * dbz
    G[0, 0], G[0, 1], G[0, 2] = radial, qz * tb, qy * tb
    G[0, 3], G[0, 4] = drad_dqp * qx + dtang_dqp * qy, drad_dqw * qx + dtang_dqw * qy
    G[1, 0], G[1, 1], G[1, 2] = -qz * tb, radial, -qx * tb
    G[1, 3], G[1, 4] = drad_dqp * qy - dtang_dqp * qx, drad_dqw * qy - dtang_dqw * qx
    G[2, 0], G[2, 1], G[2, 2] = 0.0, 0.0, qp * tb
    G[2, 3], G[2, 4] = 4.0 * qz * qp3 * bz, qz * qp3 * qp * dbz
