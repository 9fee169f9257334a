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
