"""The spec's property tests: D >= 0, T the exact gradient, T* bounds T, torque limits, continuity."""

import math

import numpy as np
import pytest

from benchtool.model import controller as C
from benchtool.model.params import TABLE_3_1
from benchtool.model.quaternion import from_axis_angle, quat_mul

from ._states import q_from_angles, random_states, w_from_rates

RNG = np.random.default_rng(2024)
VARIANTS = ("corrected", "thesis")


def test_D_is_positive_semidefinite_and_has_the_stated_eigenvalues():
    q, w = random_states(RNG, 10_000)
    out = C.control(q, w, TABLE_3_1)
    assert np.allclose(out.D, np.swapaxes(out.D, -1, -2), atol=0)
    eig = np.linalg.eigvalsh(out.D)
    assert eig.min() >= -1e-12
    expected = np.sort(
        np.stack((out.kappa_xy * out.d_phi, out.kappa_xy * TABLE_3_1.dphi, out.kappa_z * out.d_z), -1),
        axis=-1,
    )
    np.testing.assert_allclose(eig, expected, atol=1e-12)


def test_thesis_d_zdec_can_make_D_indefinite():
    """The printed middle branch of d_zdec is negative: some states must show it (the spec: 68 of 20,000)."""
    q, w = random_states(RNG, 20_000)
    eig = np.linalg.eigvalsh(C.control(q, w, TABLE_3_1.replace(variant="thesis")).D)
    assert np.count_nonzero(eig.min(axis=-1) < -1e-12) > 0


def _flow(q, w, t):
    """Exact error-quaternion flow for constant w: q(t) = exp(-1/2 [w,0] t) o q."""
    n = np.linalg.norm(w, axis=-1)
    return quat_mul(from_axis_angle(w / n[:, None], -n * t), q)


@pytest.mark.parametrize("variant", VARIANTS)
def test_T_is_minus_gradient_of_E_pot(variant):
    q, w = random_states(RNG, 2000, wmax=2.0)
    p = TABLE_3_1.replace(variant=variant)
    d = C.decompose(q)
    away = np.ones(len(q), bool)  # stay off the kinks of Lambda (E_pot is C1, its FD is exact only off them)
    for z, lim in ((d.phi, (p.phi_l, p.phi_u)), (d.theta, (p.th_l, p.th_u))):
        for b in lim:
            away &= np.abs(z - b) > 1e-3
    q, w = q[away], w[away]
    h = 1e-6
    dE = (C.potential_energy(_flow(q, w, h), p) - C.potential_energy(_flow(q, w, -h), p)) / (2 * h)
    TW = np.sum(C.artificial_torque(q, p) * w, axis=-1)
    scale = np.linalg.norm(C.artificial_torque(q, p), axis=-1) * np.linalg.norm(w, axis=-1)
    rel = np.abs(dE + TW) / scale
    if variant == "corrected":
        assert rel.max() < 1e-6
    else:  # factor 1 in T_tp: T is not the gradient (the spec: errors up to ~5 %)
        assert rel.max() > 1e-3


@pytest.mark.parametrize("variant", VARIANTS)
def test_T_star_bounds_T(variant):
    p = TABLE_3_1.replace(variant=variant)
    q, _ = random_states(RNG, 20_000)
    assert np.all(
        np.linalg.norm(C.t_star(q, p), axis=-1) >= np.linalg.norm(C.artificial_torque(q, p), axis=-1)
    )
    # componentwise too, by construction
    assert np.all(C.t_star(q, p) >= np.abs(C.artificial_torque(q, p)) - 1e-15)


@pytest.mark.parametrize("variant", VARIANTS)
def test_torque_limits_always_hold(variant):
    p = TABLE_3_1.replace(variant=variant)
    q, w = random_states(RNG, 20_000, wmax=20.0)
    tau = C.control(q, w, p).tau
    assert np.linalg.norm(tau[:, :2], axis=-1).max() <= p.txy * (1 + 1e-12)
    assert np.abs(tau[:, 2]).max() <= p.tz * (1 + 1e-12)


def _away_from_kinks(q, p, margin=1e-3):
    d = C.decompose(q)
    ok = (d.A > 1e-2) & (d.B > 1e-2)
    for z, lim in ((d.phi, (p.phi_l, p.phi_u)), (d.theta, (p.th_l, p.th_u))):
        for b in lim:
            ok &= np.abs(z - b) > margin
    return ok


@pytest.mark.parametrize("variant", VARIANTS)
def test_jacobian_decomposition_against_finite_differences(variant):
    p = TABLE_3_1.replace(variant=variant)
    q, _ = random_states(RNG, 400)
    q = q[_away_from_kinks(q, p)]
    c = C.decomposition_coords(q)
    G = C.jacobian_T(q, p)
    h = 1e-7
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        fd = (C.torque_from_coords(c + e, p) - C.torque_from_coords(c - e, p)) / (2 * h)
        np.testing.assert_allclose(G[..., j], fd, rtol=1e-5, atol=1e-7, err_msg=f"column {j}")
    # on the unit sphere the 5-coordinate form is the controller's T
    np.testing.assert_allclose(C.torque_from_coords(c, p), C.artificial_torque(q, p), rtol=1e-10, atol=1e-14)


def test_jacobian_quaternion_coordinates_along_the_sphere():
    p = TABLE_3_1
    q, _ = random_states(RNG, 400)
    q = q[_away_from_kinks(q, p)]
    G = C.jacobian_T(q, p, coords="quaternion")
    h = 1e-7
    for _ in range(4):
        t = RNG.normal(size=q.shape)
        t -= np.sum(t * q, axis=-1, keepdims=True) * q  # tangent: unit quaternions stay unit to first order
        fd = (C.artificial_torque(q + h * t, p) - C.artificial_torque(q - h * t, p)) / (2 * h)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", G, t), fd, rtol=1e-5, atol=1e-7)


def test_jacobian_small_angle_series():
    """Near phi = 0 and theta = 0 the partials switch to a series (finite differences are useless there: the
    third derivative grows like 1/sin^5). Check the series against the exact value
    d/dc [2 acos(c)/sqrt(1 - c^2)] = (2/s^3)(x cos x - sin x), x = acos c, summed as its Taylor series."""
    for s in (1e-5, 2e-4, 0.999e-3, 1.001e-3, 5e-3):
        x = math.asin(s)
        # x cos x - sin x = sum_k (-1)^k x^(2k+1) (1/(2k)! - 1/(2k+1)!), k >= 1
        series = sum(
            (-1) ** k * x ** (2 * k + 1) * (1 / math.factorial(2 * k) - 1 / math.factorial(2 * k + 1))
            for k in range(1, 8)
        )
        exact = 2.0 / s**3 * series
        got = float(C._dratio(np.array(2 * x), np.array(s), np.array(math.cos(x)), 1.0, 2.0))
        assert abs(got - exact) < 1e-8 * abs(exact), s


def test_helper_functions_are_continuous():
    p = TABLE_3_1
    eps = 1e-10
    for zl, zu in ((p.phi_l, p.phi_u), (p.th_l, p.th_u)):
        for b in (zl, zu):
            for fn in (C.lam, C.ilam):
                assert abs(fn(b + eps, zl, zu) - fn(b - eps, zl, zu)) < 1e-8
        assert abs(C.lam(math.pi, zl, zu)) < 1e-15
    for b in (0.3, 0.7):
        assert abs(C.chi(b + eps, 0.3, 0.7, 2.0, 5.0) - C.chi(b - eps, 0.3, 0.7, 2.0, 5.0)) < 1e-8
    for b in (0.1, 0.2, 0.8, 0.9):
        assert (
            abs(C.chi2(b + eps, 0.1, 0.2, 0.8, 0.9, 2.0, 5.0) - C.chi2(b - eps, 0.1, 0.2, 0.8, 0.9, 2.0, 5.0))
            < 1e-8
        )
    assert (
        C.chi2(0.5, 0.1, 0.2, 0.8, 0.9, 2.0, 5.0) == 5.0 and C.chi2(0.95, 0.1, 0.2, 0.8, 0.9, 2.0, 5.0) == 2.0
    )


def _boundary_pairs(p, n=40, eps=1e-9):
    """States on both sides of every branch boundary of the control law: (q-, w-), (q+, w+), label."""
    rng = np.random.default_rng(11)
    psi = rng.uniform(-math.pi, math.pi, n)
    sz = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    mid_phi = rng.uniform(p.phi_l + p.Dphi + 0.05, p.phi_u - p.Dphi - 0.05, n)
    mid_th = rng.uniform(p.th_l + p.Dth + 0.05, p.th_u - p.Dth - 0.05, n)
    rates = rng.uniform(-3, 3, (n, 3))
    out = []
    angle_bounds = (p.phi_l, p.phi_l + p.Dphi, p.phi_u - p.Dphi, p.phi_u)
    for b in angle_bounds:
        qm = q_from_angles(b - eps, psi, mid_th, sz)
        qp = q_from_angles(b + eps, psi, mid_th, sz)
        w = w_from_rates(b, psi, mid_th, rates[:, 0], rates[:, 1], rates[:, 2])
        out.append((qm, w, qp, w, f"phi={b:.4f}"))
    for b in (p.th_l, p.th_l + p.Dth, p.th_u - p.Dth, p.th_u):
        qm = q_from_angles(mid_phi, psi, b - eps, sz)
        qp = q_from_angles(mid_phi, psi, b + eps, sz)
        w = w_from_rates(mid_phi, psi, b, rates[:, 0], rates[:, 1], rates[:, 2])
        out.append((qm, w, qp, w, f"theta={b:.4f}"))
    q = q_from_angles(mid_phi, psi, mid_th, sz)
    # rate boundaries in phi_dot: s_phi, r s_phi, 0, v_phi
    s_phi = -np.sqrt(p.vphimax**2 - 2 * p.txy * (p.phi_l - mid_phi) / p.J1)
    phi_dot_bounds = (
        ("s_phi", s_phi),
        ("r s_phi", p.r_phi * s_phi),
        ("0", 0 * s_phi),
        ("v_phi", p.v_phi + 0 * s_phi),
    )
    for label, b in phi_dot_bounds:
        wm = w_from_rates(mid_phi, psi, mid_th, b - eps, rates[:, 1], rates[:, 2])
        wp = w_from_rates(mid_phi, psi, mid_th, b + eps, rates[:, 1], rates[:, 2])
        out.append((q, wm, q, wp, f"phi_dot={label}"))
    # theta_dot_z = -sz w_z: boundaries 0, +-v_theta
    for b in (0.0, p.v_th, -p.v_th):
        for_wz = lambda tdz: -sz * tdz  # noqa: E731
        wm = w_from_rates(mid_phi, psi, mid_th, rates[:, 0], rates[:, 1], for_wz(b - eps))
        wp = w_from_rates(mid_phi, psi, mid_th, rates[:, 0], rates[:, 1], for_wz(b + eps))
        out.append((q, wm, q, wp, f"theta_dot_z={b}"))
    # theta_dot = -sz((A/qp) b_perp + w_z): boundaries s_theta, r s_theta, set through b_perp
    s_th = -np.sqrt(p.vthmax**2 - 2 * p.tz * (p.th_l - mid_th) / p.J2)
    ratio = np.tan(mid_phi / 2)
    for label, b in (("s_theta", s_th), ("r s_theta", p.r_th * s_th)):
        bm = (-sz * (b - eps) - rates[:, 2]) / ratio
        bp = (-sz * (b + eps) - rates[:, 2]) / ratio
        wm = w_from_rates(mid_phi, psi, mid_th, rates[:, 0], bm, rates[:, 2])
        wp = w_from_rates(mid_phi, psi, mid_th, rates[:, 0], bp, rates[:, 2])
        out.append((q, wm, q, wp, f"theta_dot={label}"))
    return out


def test_tau_is_continuous_across_every_branch_boundary():
    p = TABLE_3_1
    for qm, wm, qp, wp, label in _boundary_pairs(p):
        jump = np.abs(C.control(qm, wm, p).tau - C.control(qp, wp, p).tau).max()
        assert jump < 1e-6, label


def test_thesis_d_zdec_jumps_at_minus_v_theta():
    """The printed branch is discontinuous in tau: the test above would catch it (it can fail)."""
    p = TABLE_3_1.replace(variant="thesis")
    jumps = {
        label: np.abs(C.control(qm, wm, p).tau - C.control(qp, wp, p).tau).max()
        for qm, wm, qp, wp, label in _boundary_pairs(p)
    }
    assert jumps[f"theta_dot_z={-p.v_th}"] > 1e-4


@pytest.mark.parametrize("variant", VARIANTS)
def test_degenerate_states_are_finite_and_quiet(variant):
    """Identity, phi = pi (q_z undefined), theta = pi, q4 < 0, tiny angles: finite outputs, no warnings."""
    import warnings

    p = TABLE_3_1.replace(variant=variant)
    qs = np.array(
        [
            [0, 0, 0, 1],
            [1, 0, 0, 0],
            [0, 0, 1, 0],
            [0, 1, 0, 0],
            [0.6, 0, 0.8, 0],
            [0, 0, 0, -1],
            [1e-12, 0, 0, 1],
            [0, 0, 1e-12, 1],
        ],
        dtype=float,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for w in (np.zeros(3), np.array([0.3, -0.2, 0.5])):
            for q in qs:
                out = C.control(q, w, p)
                for value in (
                    out.tau,
                    out.D,
                    C.t_star(q, p),
                    C.jacobian_T(q, p),
                    C.jacobian_T(q, p, "quaternion"),
                    C.potential_energy(q, p),
                    C.lyapunov_rate(q, w, out.tau, None, p),
                ):
                    assert np.all(np.isfinite(value)), (q, w)
    # the identity is the equilibrium: no torque at rest
    np.testing.assert_array_equal(C.control(qs[0], np.zeros(3), p).tau, np.zeros(3))
