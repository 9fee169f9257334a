"""The saturating attitude controller of [28] exactly as `shared/design/controller.md` specifies it.

tau = T(q) - D(x) w with the artificial torque T (four parts), the damping matrix D (eq. 2.27) with its
switching curves, acceleration/braking gains and kappa saturation gains. q is the error quaternion
(scalar-last, conj(q_b) o q_d); it is normalised and sign-fixed (q4 >= 0) here. Everything broadcasts over
leading axes: q (..., 4), w (..., 3).

Variants (params.variant): "corrected" uses factor 2 in T_tp and T* and the continuous d_zdec branch;
"thesis" the printed forms (factor 1, the negative middle branch of d_zdec).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from benchtool.model.params import ControllerParams

Array = NDArray[np.float64]

_SMALL = 1e-3  # below this sin(angle/2) the ratios use their series (cancellation otherwise)


# --- helper functions ------------------------------------------------------------------------------
def lam(z: ArrayLike, zl: float, zu: float) -> Array:
    """Lambda(z; zl, zu): z up to zl, zl up to zu, then linearly to 0 at pi."""
    z = np.asarray(z, dtype=float)
    return np.where(z <= zl, z, np.where(z <= zu, zl, zl * (z - math.pi) / (zu - math.pi)))


def dlam(z: ArrayLike, zl: float, zu: float) -> Array:
    """d Lambda / dz (the side of each kink as Lambda's definition assigns it)."""
    z = np.asarray(z, dtype=float)
    return np.where(z <= zl, 1.0, np.where(z <= zu, 0.0, zl / (zu - math.pi)))


def ilam(z: ArrayLike, zl: float, zu: float) -> Array:
    """integral_0^z Lambda."""
    z = np.asarray(z, dtype=float)
    mid = 0.5 * zl * zl + zl * (z - zl)
    top = (
        0.5 * zl * zl + zl * (zu - zl) + zl * (0.5 * (z * z - zu * zu) - math.pi * (z - zu)) / (zu - math.pi)
    )
    return np.where(z <= zl, 0.5 * z * z, np.where(z <= zu, mid, top))


def _chi(z: Array, z1: Any, z2: Any, f1: Any, f2: Any) -> Array:
    # callers hold np.errstate: the unused blend may divide by zero where z1 == z2
    return np.where(z <= z1, f1, np.where(z <= z2, ((z2 - z) * f1 + (z - z1) * f2) / (z2 - z1), f2))


def chi(z: ArrayLike, z1: ArrayLike, z2: ArrayLike, f1: ArrayLike, f2: ArrayLike) -> Array:
    """f1 for z <= z1, linear blend on ]z1, z2], f2 for z > z2."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _chi(np.asarray(z, dtype=float), z1, z2, f1, f2)


def _chi2(z: Array, z1: float, z2: float, z3: float, z4: float, f1: Any, f2: Any) -> Array:
    return _chi(z, z1, z2, f1, _chi(z, z3, z4, f2, f1))


def chi2(z: ArrayLike, z1: float, z2: float, z3: float, z4: float, f1: ArrayLike, f2: ArrayLike) -> Array:
    """From f1 to f2 (on [z1, z2]) and back to f1 (on [z3, z4])."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _chi2(np.asarray(z, dtype=float), z1, z2, z3, z4, f1, f2)


def _lam_over_sin(angle: Array, s: Array, zl: float, zu: float) -> Array:
    """Lambda(angle)/sin(angle/2), with s = sin(angle/2) >= 0; the limit 2 at angle -> 0."""
    # angle = 2 asin(s) = 2 s + s^3/3 + ...  (small angles are in the linear region of Lambda)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s < _SMALL, 2.0 + s * s / 3.0, lam(angle, zl, zu) / s)


def _dratio(angle: Array, s: Array, c: Array, zl: float, zu: float) -> Array:
    """d/dc [Lambda(2 acos c)/sqrt(1 - c^2)] with s = sqrt(1 - c^2): -2 Lambda'/s^2 + Lambda c/s^3."""
    small = s < _SMALL
    with np.errstate(divide="ignore", invalid="ignore"):
        direct = -2.0 * dlam(angle, zl, zu) / (s * s) + lam(angle, zl, zu) * c / (s * s * s)
    return np.where(small, -2.0 / 3.0 - 4.0 * s * s / 15.0, direct)


# --- decomposition ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Decomposition:
    """q = q_xy o q_z with q_xy = [qx qy 0 qp], q_z = [0 0 qz qw]; A = sin(phi/2), B = sin(theta/2)."""

    qx: Array
    qy: Array
    qz: Array
    qp: Array
    qw: Array
    A: Array
    B: Array
    phi: Array
    theta: Array


def normalize_error(q: ArrayLike) -> Array:
    """Normalise and sign-fix (q4 >= 0, sgn(0) = +1) an error quaternion."""
    q = np.asarray(q, dtype=float)
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n = np.sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)  # = sqrt(sum(q * q)), in the same order
    s = np.where(q4 < 0.0, -1.0, 1.0)
    return q * (s / n)[..., None]


def decompose(q: ArrayLike) -> Decomposition:
    """The thrust-direction / yaw decomposition of the (normalised, sign-fixed) error quaternion."""
    qx, qy, qz, n, qw = _coords(q)  # n = 0 (phi = pi): q_z undefined, the identity is taken
    A = np.sqrt(qx * qx + qy * qy)
    B = np.abs(qz)
    phi = 2.0 * np.arctan2(A, n)
    theta = 2.0 * np.arctan2(B, qw)
    return Decomposition(qx, qy, qz, n, qw, A, B, phi, theta)


def _coords(q: ArrayLike) -> tuple[Array, Array, Array, Array, Array]:
    """(qx, qy, qz, qp, qw) exactly as decompose computes them, without the two angles (arctan2 is the
    costliest operation of a batched step, and rule (3.17) needs the coordinates at every sample)."""
    q = normalize_error(q)
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n = np.sqrt(q3 * q3 + q4 * q4)
    degenerate = n < 1e-300
    ns = np.where(degenerate, 1.0, n)
    qz = np.where(degenerate, 0.0, q3 / ns)
    qw = np.where(degenerate, 1.0, q4 / ns)
    return qw * q1 - qz * q2, qz * q1 + qw * q2, qz, n, qw


def decomposition_coords(q: ArrayLike) -> Array:
    """(qx, qy, qz, qp, qw) as an array (..., 5): the coordinates of Appendix A."""
    return np.stack(_coords(q), axis=-1)


def _factor(params: ControllerParams) -> float:
    return 2.0 if params.variant == "corrected" else 1.0


# --- artificial torque -----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Torque:
    T: Array  # (..., 3)
    T_phi: Array  # ||T_pp|| - ||T_tp||
    T_z: Array  # T_tz (signed)
    a: Array  # c_phi Lambda_phi / A
    C: Array  # c_theta ILambda_theta
    bz: Array  # c_theta Lambda_theta / B


def _torque(d: Decomposition, p: ControllerParams, factor: float) -> _Torque:
    a = p.c_phi * _lam_over_sin(d.phi, d.A, p.phi_l, p.phi_u)
    C = p.c_th * ilam(d.theta, p.th_l, p.th_u)
    bz = p.c_th * _lam_over_sin(d.theta, d.B, p.th_l, p.th_u)
    qp3 = d.qp**3
    radial = a - factor * qp3 * C  # coefficient of [qx, qy, 0]: T_pp + T_tp
    tang = d.qz * qp3 * bz  # coefficient of [qy, -qx, 0]: T_tperp
    Tz = d.qz * qp3 * d.qp * bz
    T = np.stack((radial * d.qx + tang * d.qy, radial * d.qy - tang * d.qx, Tz), axis=-1)
    T_phi = p.c_phi * lam(d.phi, p.phi_l, p.phi_u) - factor * qp3 * d.A * C
    return _Torque(T, T_phi, Tz, a, C, bz)


def artificial_torque(q: ArrayLike, params: ControllerParams) -> Array:
    """T(q) = T_pp + T_tp + T_tperp + T_tz (N.m), shape (..., 3)."""
    return _torque(decompose(q), params, _factor(params)).T


def potential_energy(q: ArrayLike, params: ControllerParams) -> Array:
    """E_pot = c_phi ILambda(phi) + cos^4(phi/2) c_theta ILambda(theta) (J); the same in both variants."""
    d = decompose(q)
    p = params
    return p.c_phi * ilam(d.phi, p.phi_l, p.phi_u) + d.qp**4 * p.c_th * ilam(d.theta, p.th_l, p.th_u)


def t_star(q: ArrayLike, params: ControllerParams) -> Array:
    """The element-wise bound T*(q) of (3.13); the middle term has T_tp's factor (2 corrected, 1 thesis)."""
    d = decompose(q)
    p = params
    f = _factor(p)
    tq = _torque(d, p, f)
    qp3 = d.qp**3
    mid = f * qp3 * p.c_th * d.theta * p.th_l
    side = np.abs(d.qz) * qp3 * tq.bz
    return np.stack(
        (
            np.abs(d.qx) * tq.a + np.abs(d.qx) * mid + side * np.abs(d.qy),
            np.abs(d.qy) * tq.a + np.abs(d.qy) * mid + side * np.abs(d.qx),
            np.abs(d.qz) * d.qp**4 * tq.bz,
        ),
        axis=-1,
    )


def torque_from_coords(c: ArrayLike, params: ControllerParams) -> Array:
    """T as the thesis writes it (3.10), a function of five independent coordinates (qx, qy, qz, qp, qw).

    A = sqrt(1 - qp^2), B = sqrt(1 - qw^2), phi = 2 acos(qp), theta = 2 acos(qw). On the unit sphere it equals
    `artificial_torque`; off it, it is the extension whose partials Appendix A gives (used to check them).
    """
    c = np.asarray(c, dtype=float)
    qx, qy, qz, qp, qw = (c[..., i] for i in range(5))
    p = params
    A = np.sqrt(np.maximum(1.0 - qp * qp, 0.0))
    B = np.sqrt(np.maximum(1.0 - qw * qw, 0.0))
    phi = 2.0 * np.arccos(np.clip(qp, -1.0, 1.0))
    theta = 2.0 * np.arccos(np.clip(qw, -1.0, 1.0))
    a = p.c_phi * _lam_over_sin(phi, A, p.phi_l, p.phi_u)
    C = p.c_th * ilam(theta, p.th_l, p.th_u)
    bz = p.c_th * _lam_over_sin(theta, B, p.th_l, p.th_u)
    f = _factor(p)
    radial = a - f * qp**3 * C
    tang = qz * qp**3 * bz
    return np.stack((radial * qx + tang * qy, radial * qy - tang * qx, qz * qp**4 * bz), axis=-1)


def jacobian_T(q: ArrayLike, params: ControllerParams, coords: str = "decomposition") -> Array:
    """Jacobian of T at q (Appendix A).

    coords="decomposition": partials with respect to (qx, qy, qz, qp, qw), shape (..., 3, 5), exactly
    Appendix A's (with T_tp's factor of the variant). coords="quaternion": with respect to the error
    quaternion's components (q1, q2, q3, q4) through the decomposition, shape (..., 3, 4).
    """
    if coords not in ("decomposition", "quaternion"):
        raise ValueError(f"coords: must be 'decomposition' or 'quaternion', got {coords!r}")
    d = decompose(q)
    p = params
    f = _factor(p)
    tq = _torque(d, p, f)
    qx, qy, qz, qp, qw = d.qx, d.qy, d.qz, d.qp, d.qw
    qp2 = qp * qp
    qp3 = qp2 * qp
    da = p.c_phi * _dratio(d.phi, d.A, qp, p.phi_l, p.phi_u)
    dbz = p.c_th * _dratio(d.theta, d.B, qw, p.th_l, p.th_u)
    dC = -2.0 * tq.bz
    radial = tq.a - f * qp3 * tq.C
    tb = qp3 * tq.bz
    zero = np.zeros_like(qx)
    drad_dqp = da - 3.0 * f * qp2 * tq.C
    dtang_dqp = 3.0 * qz * qp2 * tq.bz
    drad_dqw = -f * qp3 * dC
    dtang_dqw = qz * qp3 * dbz
    row1 = (radial, qz * tb, qy * tb, drad_dqp * qx + dtang_dqp * qy, drad_dqw * qx + dtang_dqw * qy)
    row2 = (-qz * tb, radial, -qx * tb, drad_dqp * qy - dtang_dqp * qx, drad_dqw * qy - dtang_dqw * qx)
    row3 = (zero, zero, qp * tb, 4.0 * qz * qp3 * tq.bz, qz * qp3 * qp * dbz)
    Jc = np.stack([np.stack(r, axis=-1) for r in (row1, row2, row3)], axis=-2)
    if coords == "decomposition":
        return Jc
    # chain rule through qp = n, qz = q3/n, qw = q4/n, qx = qw q1 - qz q2, qy = qz q1 + qw q2
    qn = normalize_error(q)
    q1, q2 = qn[..., 0], qn[..., 1]
    n = np.where(qp > 0.0, qp, 1.0)  # phi = pi: q_z undefined, any finite value serves
    dqz = np.stack((zero, zero, qw * qw / n, -qz * qw / n), axis=-1)
    dqw = np.stack((zero, zero, -qz * qw / n, qz * qz / n), axis=-1)
    dqp = np.stack((zero, zero, qz, qw), axis=-1)
    dqx = np.stack((qw, -qz, zero, zero), axis=-1) + q1[..., None] * dqw - q2[..., None] * dqz
    dqy = np.stack((qz, qw, zero, zero), axis=-1) + q1[..., None] * dqz + q2[..., None] * dqw
    dc = np.stack((dqx, dqy, dqz, dqp, dqw), axis=-2)  # (..., 5, 4)
    return Jc @ dc


# --- damping and the control law -------------------------------------------------------------------
@dataclass(frozen=True)
class ControlOutput:
    """Everything the control law computes at one state (arrays, broadcast shape of the inputs)."""

    tau: Array  # (..., 3) N.m, the commanded torque T - D w
    T: Array  # (..., 3) N.m, artificial torque
    D: Array  # (..., 3, 3) N.m.s/rad, damping matrix
    phi: Array  # rad, thrust-direction error
    theta: Array  # rad, yaw error
    kappa_xy: Array
    kappa_z: Array
    d_phi: Array
    d_z: Array


def _kappa(a: Array, b: Array, c: Array) -> Array:
    """min(1, k), k > 0 solving a k^2 + b k + c = 0 (c < 0), written -2c/(b + sqrt(b^2 - 4ac)) to avoid
    cancellation; 1 when a = 0 (no damping torque to scale)."""
    disc = np.maximum(b * b - 4.0 * a * c, 0.0)
    den = b + np.sqrt(disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(den > 0.0, -2.0 * c / den, np.inf)
    k = np.where(a > 0.0, k, 1.0)
    return np.clip(k, 0.0, 1.0)


def control(
    q: ArrayLike, w: ArrayLike, params: ControllerParams, decomposition: Decomposition | None = None
) -> ControlOutput:
    """The control law tau = T(q) - D(x) w at error quaternion q (..., 4) and body rate w (..., 3) rad/s.

    decomposition: decompose(q) when the caller has it already (the simulator does: it is the same
    computation, done once a sample)."""
    p = params
    w = np.asarray(w, dtype=float)
    d = decompose(q) if decomposition is None else decomposition
    f = _factor(p)
    tq = _torque(d, p, f)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = d.A > 0.0
        As = np.where(unit, d.A, 1.0)
        ex = np.where(unit, d.qx / As, 1.0)  # e_phi; any orthonormal pair at phi = 0
        ey = np.where(unit, d.qy / As, 0.0)
        # e_perp = [ey, -ex, 0]
        w_phi = ex * wx + ey * wy
        w_perp = ey * wx - ex * wy
        phi_dot = -w_phi
        sz = np.where(d.qz < 0.0, -1.0, 1.0)  # qz / sqrt(1 - qw^2), sgn(0) = +1
        qps = np.where(d.qp > 0.0, d.qp, 1.0)
        theta_dot = -sz * ((d.A / qps) * w_perp + wz)
        theta_dot_z = -sz * wz

        # switching curves (only used where phi > phi_l, theta > theta_l, where they are real)
        s_phi = -np.sqrt(np.maximum(p.vphimax**2 - 2.0 * p.txy * (p.phi_l - d.phi) / p.J1, 0.0))
        s_th = -np.sqrt(np.maximum(p.vthmax**2 - 2.0 * p.tz * (p.th_l - d.theta) / p.J2, 0.0))

        T_phi = tq.T_phi
        d_acc = np.where(
            phi_dot > p.v_phi,
            (p.txy - T_phi) / phi_dot,
            np.where(phi_dot > 0.0, (p.txy - T_phi) / p.v_phi, 0.0),
        )
        d_dec = -(T_phi + p.txy) / phi_dot
        d_star = _chi(phi_dot, s_phi, p.r_phi * s_phi, d_dec, d_acc)
        d_phi = _chi2(d.phi, p.phi_l, p.phi_l + p.Dphi, p.phi_u - p.Dphi, p.phi_u, p.dphi, d_star)

        Tz_abs = np.abs(tq.T_z)
        d_zacc = np.where(
            theta_dot_z > p.v_th,
            (p.tz - Tz_abs) / theta_dot_z,
            np.where(theta_dot_z > 0.0, (p.tz - Tz_abs) / p.v_th, 0.0),
        )
        if p.variant == "corrected":
            d_zdec = np.where(theta_dot_z < 0.0, (Tz_abs + p.tz) / np.maximum(-theta_dot_z, p.v_th), 0.0)
        else:  # the paper's printed middle branch, negative on [-v_theta, 0[
            d_zdec = np.where(
                theta_dot_z < -p.v_th,
                -(Tz_abs + p.tz) / theta_dot_z,
                np.where(theta_dot_z < 0.0, -(Tz_abs + p.tz) / p.v_th, 0.0),
            )
        dz_star = _chi(theta_dot, s_th, p.r_th * s_th, d_zdec, d_zacc)
        d_z_theta = _chi2(d.theta, p.th_l, p.th_l + p.Dth, p.th_u - p.Dth, p.th_u, p.dz, dz_star)
        d_z = _chi(d.phi, p.phi_u - p.Dphi, p.phi_u, d_z_theta, p.dz)

    # kappa_xy: ||T_xy - k u|| = tau_xy_max with u = D_xy w_xy
    ux = d_phi * w_phi * ex + p.dphi * w_perp * ey
    uy = d_phi * w_phi * ey - p.dphi * w_perp * ex
    Tx, Ty, Tz = tq.T[..., 0], tq.T[..., 1], tq.T[..., 2]
    k_xy = _kappa(ux * ux + uy * uy, -2.0 * (Tx * ux + Ty * uy), Tx * Tx + Ty * Ty - p.txy**2)
    u3 = d_z * wz
    k_z = _kappa(u3 * u3, -2.0 * Tz * u3, Tz * Tz - p.tz**2)

    tau = np.stack((Tx - k_xy * ux, Ty - k_xy * uy, Tz - k_z * u3), axis=-1)
    g_phi = k_xy * d_phi
    g_perp = k_xy * p.dphi
    Dxx = g_phi * ex * ex + g_perp * ey * ey
    Dxy = (g_phi - g_perp) * ex * ey
    Dyy = g_phi * ey * ey + g_perp * ex * ex
    zero = np.zeros_like(Dxx)
    D = np.stack(
        (
            np.stack((Dxx, Dxy, zero), axis=-1),
            np.stack((Dxy, Dyy, zero), axis=-1),
            np.stack((zero, zero, k_z * d_z), axis=-1),
        ),
        axis=-2,
    )
    return ControlOutput(tau, tq.T, D, d.phi, d.theta, k_xy, k_z, d_phi, d_z)


def damping(q: ArrayLike, w: ArrayLike, params: ControllerParams) -> Array:
    """D(x), shape (..., 3, 3)."""
    return control(q, w, params).D


def lyapunov(q: ArrayLike, w: ArrayLike, J: ArrayLike, params: ControllerParams) -> Array:
    """V(x) = 1/2 w'Jw + E_pot(q) (J)."""
    w = np.asarray(w, dtype=float)
    Jw = np.einsum("...ij,...j->...i", np.asarray(J, dtype=float), w)
    return 0.5 * np.sum(w * Jw, axis=-1) + potential_energy(q, params)


@functools.lru_cache(maxsize=64)
def _exact(params: ControllerParams) -> ControllerParams:
    return params if params.variant == "corrected" else params.replace(variant="corrected")


def lyapunov_rate(
    q: ArrayLike, w: ArrayLike, tau: ArrayLike, J: ArrayLike | None, params: ControllerParams
) -> Array:
    """V-dot (W) along the rigid body with applied torque tau: w'tau - T_exact(q)'w.

    d/dt 1/2 w'Jw = w'tau for any J (the gyroscopic term does no work), so J is not needed; the potential
    term uses the exact gradient (the corrected T) in both variants, because V-dot is a fact about V, not
    about the controller: with the thesis variant the continuous loop's V-dot is not exactly -w'Dw.
    """
    w = np.asarray(w, dtype=float)
    return np.sum(w * (np.asarray(tau, dtype=float) - artificial_torque(q, _exact(params))), axis=-1)


def lyapunov_terms(
    q: ArrayLike, w: ArrayLike, tau: ArrayLike, J: ArrayLike, params: ControllerParams
) -> tuple[Decomposition, Array, Array]:
    """(decomposition, V, V-dot) with one decomposition of q: what a simulator records at every sample."""
    p = params
    w = np.asarray(w, dtype=float)
    d = decompose(q)
    e_pot = p.c_phi * ilam(d.phi, p.phi_l, p.phi_u) + d.qp**4 * p.c_th * ilam(d.theta, p.th_l, p.th_u)
    J = np.asarray(J, dtype=float)
    w1, w2, w3 = w[..., 0], w[..., 1], w[..., 2]
    wJw = (
        J[..., 0, 0] * w1 * w1
        + J[..., 1, 1] * w2 * w2
        + J[..., 2, 2] * w3 * w3
        + (J[..., 0, 1] + J[..., 1, 0]) * w1 * w2
        + (J[..., 0, 2] + J[..., 2, 0]) * w1 * w3
        + (J[..., 1, 2] + J[..., 2, 1]) * w2 * w3
    )
    T = _torque(d, _exact(p), 2.0).T
    vdot = np.sum(w * (np.asarray(tau, dtype=float) - T), axis=-1)
    return d, 0.5 * wJw + e_pot, vdot
