import numpy as np
import pytest

from benchtool.model import dynamics as dyn
from benchtool.model.quaternion import IDENTITY, from_euler, to_euler


def _spd(rng):
    A = rng.normal(size=(3, 3)) * 0.003
    return np.diag([8.5e-3, 9e-3, 14e-3]) + A @ A.T


def test_euler_equations_diagonal():
    J = np.diag([1.0, 2.0, 3.0])
    w = np.array([0.3, -0.5, 0.7])
    tau = np.array([0.1, 0.2, -0.3])
    _, dw = dyn.rigid_body_derivative(IDENTITY, w, tau, J)
    expected = np.array(
        [(2 - 3) * w[1] * w[2] + 0.1, ((3 - 1) * w[2] * w[0] + 0.2) / 2, ((1 - 2) * w[0] * w[1] - 0.3) / 3]
    )
    np.testing.assert_allclose(dw, expected, rtol=1e-15)
    _, dw0 = dyn.rigid_body_derivative(IDENTITY, w, tau, J, gyroscopic=False)
    np.testing.assert_allclose(dw0, tau / np.diag(J))


def test_free_rotation_conserves_energy_and_momentum():
    """tau = 0: 1/2 w'Jw and |J w| conserved to 1e-8 over 10 s (8 random SPD J in a batch, 2 ms RK4)."""
    rng = np.random.default_rng(5)
    J = np.stack([_spd(rng) for _ in range(8)])
    x = np.concatenate((np.tile(IDENTITY, (8, 1)), rng.uniform(-2, 2, (8, 3))), axis=1)
    E0, L0 = dyn.kinetic_energy(x[:, 4:], J), dyn.angular_momentum_norm(x[:, 4:], J)
    for _ in range(5000):
        x = dyn.rk4_step(x, np.zeros(3), 2e-3, J)
    assert np.max(np.abs(dyn.kinetic_energy(x[:, 4:], J) - E0) / E0) < 1e-8
    assert np.max(np.abs(dyn.angular_momentum_norm(x[:, 4:], J) - L0) / L0) < 1e-8


def test_constant_torque_about_principal_axis():
    J = np.diag([8.5e-3, 8.5e-3, 14e-3])
    x = np.concatenate((IDENTITY, [0, 0, 0]))
    for _ in range(100):
        x = dyn.rk4_step(x, [0.01, 0, 0], 1e-3, J, substeps=2)
    alpha = 0.01 / 8.5e-3
    np.testing.assert_allclose(x[4], alpha * 0.1, rtol=1e-12)
    np.testing.assert_allclose(to_euler(x[:4])[0], 0.5 * alpha * 0.1**2, rtol=1e-10)


def test_batch_equals_scalar():
    rng = np.random.default_rng(1)
    Js = np.stack([_spd(rng) for _ in range(4)])
    xs = np.concatenate((np.tile(from_euler(0.1, 0.2, 0.3), (4, 1)), rng.normal(size=(4, 3))), axis=1)
    tau = rng.normal(size=(4, 3)) * 0.01
    batch = dyn.rk4_step(xs, tau, 1e-3, Js, substeps=3)
    for i in range(4):
        np.testing.assert_array_equal(batch[i], dyn.rk4_step(xs[i], tau[i], 1e-3, Js[i], substeps=3))


def test_stand_viscous_decay_and_pendulum():
    stand = dyn.OneAxisStand(J_roll=0.02, viscous_Nms=0.01)
    r, p = 0.0, 1.0
    for _ in range(1000):
        r, p = stand.step(r, p, 0.0, 1e-3)
    np.testing.assert_allclose(p, np.exp(-0.01 / 0.02 * 1.0), rtol=1e-10)
    # CoM below the cable: small-angle pendulum with omega^2 = m g |l| / J
    pend = dyn.OneAxisStand(J_roll=0.02, mass_kg=1.0, com_offset_m=-0.01)
    om = np.sqrt(9.80665 * 0.01 / 0.02)
    r, p = 1e-4, 0.0
    t_end = 2 * np.pi / om
    n = 2000
    for _ in range(n):
        r, p = pend.step(r, p, 0.0, t_end / n)
    np.testing.assert_allclose(r, 1e-4, rtol=1e-6)


def test_stand_coulomb_opposes_motion_and_validation():
    stand = dyn.OneAxisStand(J_roll=0.02, coulomb_Nm=0.01)
    assert stand.accel(0.0, 1.0, 0.0) < 0 < stand.accel(0.0, -1.0, 0.0)
    with pytest.raises(ValueError, match="J_roll"):
        dyn.OneAxisStand(J_roll=0.0)


def _rk4_by_components(x, tau, J, Ji, gyroscopic, dt, substeps):
    """RK4 with _deriv on tuples of components (the form the compiled engine runs), normalised."""
    from benchtool.model.dynamics import _deriv, _rows

    s = tuple(x[..., i].copy() for i in range(7))
    t = tuple(tau[..., i] for i in range(3))
    Jr, Jir = _rows(J), _rows(Ji)
    h = dt / substeps
    for _ in range(substeps):
        k1 = _deriv(s, t, Jr, Jir, gyroscopic)
        k2 = _deriv(tuple(a + 0.5 * h * b for a, b in zip(s, k1)), t, Jr, Jir, gyroscopic)
        k3 = _deriv(tuple(a + 0.5 * h * b for a, b in zip(s, k2)), t, Jr, Jir, gyroscopic)
        k4 = _deriv(tuple(a + h * b for a, b in zip(s, k3)), t, Jr, Jir, gyroscopic)
        s = tuple(a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                  for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4))
    n = np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + s[3] * s[3])
    return np.stack([c / n for c in s[:4]] + list(s[4:]), axis=-1)


@pytest.mark.parametrize("gyroscopic", [True, False])
def test_stacked_step_is_the_component_derivative_to_the_last_bit(gyroscopic):
    rng = np.random.default_rng(4)
    n = 64
    J = np.diag([0.02, 0.02, 0.03]) + rng.uniform(-0.002, 0.002, (n, 3, 3))
    J = 0.5 * (J + np.swapaxes(J, 1, 2))
    x = rng.normal(size=(n, 7))
    x[:, :4] /= np.linalg.norm(x[:, :4], axis=1, keepdims=True)
    tau = 0.1 * rng.normal(size=(n, 3))
    for substeps in (1, 10):
        ref = _rk4_by_components(x, tau, J, np.linalg.inv(J), gyroscopic, 0.01, substeps)
        got = dyn.RigidBodyRK4(J, gyroscopic).step(x, tau, 0.01, substeps)
        assert np.array_equal(got, ref)
        one = dyn.RigidBodyRK4(J[5], gyroscopic, np.linalg.inv(J)[5])  # unbatched
        one = one.step(x[5], tau[5], 0.01, substeps)
        assert np.array_equal(one, ref[5])
