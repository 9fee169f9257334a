"""The simulator engine: sampling, zero-order hold, records, batch = scalar, the continuous case."""

import math

import numpy as np
import pytest

from benchtool.model.controller import lyapunov, lyapunov_rate
from benchtool.model.params import TABLE_3_1
from benchtool.model.rules import make_rule
from benchtool.sim.core import RigidBodyPlant, default_substeps, settling_time, simulate, summary
from benchtool.sim.scenarios import TABLE_3_2_Q0, TABLE_3_2_W0, RunSpec, perturbed_inertias, run


@pytest.fixture(scope="module")
def continuous():
    """The continuous case, emulated by the periodic rule at 1 kHz (corrected)."""
    return run(RunSpec(rule="periodic", rate_hz=1000.0))


def test_periodic_rule_updates_at_every_sample(continuous):
    assert continuous.updates == continuous.samples == 2500
    assert continuous.updated.all()


def test_continuous_case_phi_below_one_degree_from_about_1_2_s(continuous):
    t_settle = settling_time(continuous.t, continuous.phi, math.radians(1.0))
    assert 1.0 <= t_settle <= 1.4
    assert np.degrees(continuous.phi[0]) == pytest.approx(170.0, abs=0.1)
    assert np.degrees(continuous.theta[0]) == pytest.approx(10.5, abs=0.2)  # q0 as printed gives 10.5 deg
    assert np.all(continuous.Vdot <= 1e-12)  # the continuous loop: V-dot = -w'Dw <= 0


def test_record_frame_and_V(continuous):
    df = continuous.to_frame()
    for col in (
        "t_s",
        "q1",
        "q4",
        "w_x_rad_s",
        "w_z_rad_s",
        "phi_rad",
        "theta_rad",
        "tau_x_Nm",
        "tau_z_Nm",
        "V_J",
        "Vdot_W",
        "updated",
    ):
        assert col in df.columns
    q = df[["q1", "q2", "q3", "q4"]].to_numpy()
    w = df[["w_x_rad_s", "w_y_rad_s", "w_z_rad_s"]].to_numpy()
    np.testing.assert_allclose(df["V_J"], lyapunov(q, w, TABLE_3_1.J_hat, TABLE_3_1), rtol=1e-12)
    # V-dot is the derivative of V along the run: over each hold interval the torque is tau_k, so integrate
    # w'tau_k - T'w from t_k to t_(k+1)- (trapezoid, 1 ms) and compare with the change of V
    V, Vd, t = df["V_J"].to_numpy(), df["Vdot_W"].to_numpy(), df["t_s"].to_numpy()
    tau = df[["tau_x_Nm", "tau_y_Nm", "tau_z_Nm"]].to_numpy()
    Vd_end = lyapunov_rate(q[1:], w[1:], tau[:-1], None, TABLE_3_1)
    integral = np.sum(0.5 * (Vd[:-1] + Vd_end) * np.diff(t))
    assert integral == pytest.approx(V[-1] - V[0], rel=1e-5)
    # the first sample is the scenario's initial state
    np.testing.assert_allclose(q[0], TABLE_3_2_Q0 / np.linalg.norm(TABLE_3_2_Q0), atol=1e-15)
    np.testing.assert_allclose(w[0], TABLE_3_2_W0)


def test_zero_order_hold_between_updates():
    res = run(RunSpec(rule="3.18", delta_e=0.3, rate_hz=100.0, duration_s=1.0))
    tau = res.tau
    upd = np.flatnonzero(res.updated)
    assert 1 < len(upd) < res.samples
    for a, b in zip(upd, list(upd[1:]) + [res.samples]):
        assert np.all(tau[a:b] == tau[a])  # held exactly until the next update


def test_torque_limits_hold_along_a_run(continuous):
    assert np.hypot(continuous.tau[:, 0], continuous.tau[:, 1]).max() <= TABLE_3_1.txy * (1 + 1e-12)
    assert np.abs(continuous.tau[:, 2]).max() <= TABLE_3_1.tz * (1 + 1e-12)


def test_batch_equals_scalar_runs():
    rng = np.random.default_rng(3)
    Js = perturbed_inertias(TABLE_3_1.J_hat, 3, 0.1, rng)
    # different inertias and different initial rates per run
    x0 = np.stack([RigidBodyPlant.initial_state(TABLE_3_2_Q0, TABLE_3_2_W0 * s) for s in (1.0, 0.5, -1.0)])
    batch = simulate(
        RigidBodyPlant(Js),
        TABLE_3_1,
        make_rule("3.17", TABLE_3_1, batch_shape=(3,)),
        x0,
        100.0,
        1.0,
        full=False,
    )
    for i in range(3):
        one = simulate(
            RigidBodyPlant(Js[i]), TABLE_3_1, make_rule("3.17", TABLE_3_1), x0[i], 100.0, 1.0, full=False
        )
        assert one.updates == batch.updates[i]
        np.testing.assert_allclose(one.final_state, batch.final_state[i], rtol=1e-12, atol=1e-15)
    assert len(set(batch.updates.tolist())) > 1  # the perturbations matter


def test_perturbed_inertias():
    J_hat = TABLE_3_1.J_hat
    Js = perturbed_inertias(J_hat, 200, 0.1, np.random.default_rng(1))
    np.testing.assert_array_equal(Js[0], J_hat)
    dJ = Js - J_hat
    assert np.abs(dJ).max() <= 0.1 * J_hat[0, 0]
    assert np.abs(dJ).max() > 0.08 * J_hat[0, 0]
    np.testing.assert_array_equal(Js, np.swapaxes(Js, 1, 2))
    assert np.linalg.eigvalsh(Js).min() > 0
    np.testing.assert_array_equal(Js, perturbed_inertias(J_hat, 200, 0.1, np.random.default_rng(1)))


def test_substeps_and_validation():
    assert default_substeps(100.0) == 10 and default_substeps(1000.0) == 1 and default_substeps(50.0) == 20
    assert default_substeps(3000.0) == 1
    plant = RigidBodyPlant(TABLE_3_1.J_hat)
    x0 = RigidBodyPlant.initial_state(TABLE_3_2_Q0, TABLE_3_2_W0)
    with pytest.raises(ValueError, match="rate_hz"):
        simulate(plant, TABLE_3_1, make_rule("periodic", TABLE_3_1), x0, 0.0, 1.0)
    with pytest.raises(ValueError, match="scenario"):
        run(RunSpec(scenario="nope"))


def test_summary_keys_and_batch_lists():
    res = run(RunSpec(rule="3.18", runs=3, duration_s=1.0), full=False)
    s = summary(res)
    assert s["samples"] == 100 and isinstance(s["updates"], list) and len(s["updates"]) == 3
    assert s["updates"] == res.updates.tolist()


def test_stand_step_reaches_the_target():
    res = run(RunSpec(scenario="stand-step", rule="periodic"))
    df = res.to_frame()
    assert res.samples == 250
    assert df["roll_rad"].iloc[0] == pytest.approx(math.radians(-45))
    assert df["roll_rad"].iloc[-1] == pytest.approx(math.radians(45), abs=math.radians(0.1))
    assert np.all(df["tau_y_Nm"] == 0) and np.all(df["tau_z_Nm"] == 0)
    assert df["tau_x_Nm"].abs().max() <= TABLE_3_1.txy * (1 + 1e-12)
