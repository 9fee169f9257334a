"""Identification of J and bearing friction on data from an independent stand simulation."""

from __future__ import annotations

import numpy as np
import pytest

from benchtool.analysis.identify import identify_one_axis, lagged_torque_integral, torque_from_pwm

from .stand_sim import simulate_stand

J_TRUE = 0.0147


def test_noise_free_recovers_every_term_exactly():
    d = simulate_stand(J=J_TRUE, b=0.01, c=0.01, k=0.02, tau0=0.01, lag_s=0.03, duration_s=40)
    r = identify_one_axis(d["t_s"], d["roll_rad"], d["tau_Nm"], rate_rad_s=d["rate_rad_s"], coulomb=True,
                          gravity=True, bias=True, lag_s=None, smooth_rate_samples=0)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=0.005)
    assert r.viscous_Nm_s_rad == pytest.approx(0.01, rel=0.02)
    assert r.coulomb_Nm == pytest.approx(0.01, rel=0.02)
    assert r.gravity_Nm == pytest.approx(0.02, rel=0.02)
    assert r.bias_Nm == pytest.approx(0.01, rel=0.01)
    assert r.lag_s == pytest.approx(0.03, abs=0.001)


def test_no_lag_no_dry_friction_is_exact_to_the_simulators_step():
    # semi-implicit Euler makes the simulated J effectively J + b dt (1.4e-4 relative here), hence 1e-3
    d = simulate_stand(J=J_TRUE, b=0.004, duration_s=16)
    r = identify_one_axis(d["t_s"], d["roll_rad"], d["tau_Nm"], rate_rad_s=d["rate_rad_s"],
                          smooth_rate_samples=0)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=1e-3)
    assert r.viscous_Nm_s_rad == pytest.approx(0.004, rel=1e-3)
    assert r.residual_rms_Nm < 1e-9


def test_low_noise_recovers_J_and_friction_within_a_few_percent():
    d = simulate_stand(J=J_TRUE, b=0.01, c=0.01, k=0.02, tau0=0.01, lag_s=0.03, roll_noise=0.002,
                       rate_noise=0.005, seed=4, duration_s=40)
    r = identify_one_axis(d["t_s"], d["roll_rad"], d["tau_Nm"], rate_rad_s=d["rate_rad_s"], coulomb=True,
                          gravity=True, bias=True, lag_s=None)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=0.01)
    assert r.viscous_Nm_s_rad == pytest.approx(0.01, rel=0.06)
    assert r.coulomb_Nm == pytest.approx(0.01, rel=0.08)
    assert r.gravity_Nm == pytest.approx(0.02, rel=0.08)
    lo, hi = r.ci95["J_kg_m2"]
    assert lo < r.J_kg_m2 < hi


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plant_level_noise_J_within_2_percent_and_inside_its_interval(seed):
    # the replay plant's noise (0.3 deg roll, 0.02 rad/s rate) and friction, 40 s of 90 degree steps
    d = simulate_stand(J=J_TRUE, b=0.002, c=0.004, tau0=0.01, lag_s=0.03, roll_noise=0.005, rate_noise=0.02,
                       seed=seed, duration_s=40)
    r = identify_one_axis(d["t_s"], d["roll_rad"], d["tau_Nm"], rate_rad_s=d["rate_rad_s"], coulomb=True,
                          bias=True, lag_s=None)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=0.02)
    lo, hi = r.ci95["J_kg_m2"]
    assert lo <= J_TRUE <= hi
    assert r.bias_Nm == pytest.approx(0.01, abs=0.003)


def test_rate_differentiated_from_roll_when_not_logged():
    d = simulate_stand(J=J_TRUE, b=0.002, c=0.004, lag_s=0.03, roll_noise=0.005, seed=5, duration_s=40)
    r = identify_one_axis(d["t_s"], d["roll_rad"], d["tau_Nm"], coulomb=True, lag_s=0.03)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=0.03)
    assert any("differentiated" in n for n in r.notes)


def test_torque_on_its_own_clock_and_from_pwm():
    d = simulate_stand(J=J_TRUE, b=0.004, duration_s=16)
    # the same torque as two stand motors' pulse widths about a hover value, c_T = 6.536e-3 N/us, d = 0.31 m
    c_T, arm = 6.536e-3, 0.31
    delta = d["tau_Nm"] / (2 * arm * c_T)
    tau = torque_from_pwm(1350 + delta, 1350 - delta, c_T, arm)
    np.testing.assert_allclose(tau, d["tau_Nm"], atol=1e-15)
    # the torque's own time base (one sample longer than the attitude): the held torque is still exact
    r = identify_one_axis(d["t_s"][1:], d["roll_rad"][1:], tau, tau_t_s=d["t_s"],
                          rate_rad_s=d["rate_rad_s"][1:], smooth_rate_samples=0)
    assert r.J_kg_m2 == pytest.approx(J_TRUE, rel=1e-3)


def test_lagged_integral_against_the_closed_form():
    # a unit step at t = 0 through a lag T from y(0) = 0 (a zero sample first): int = t - T (1 - e^-t/T)
    t = np.array([-1.0, 0.0, 10.0])
    u = np.array([0.0, 1.0, 1.0])
    q = np.array([0.0, 0.01, 0.05, 0.3])
    got = lagged_torque_integral(t, u, q, 0.05) - lagged_torque_integral(t, u, [0.0], 0.05)
    np.testing.assert_allclose(got, q - 0.05 * (1 - np.exp(-q / 0.05)), atol=1e-15)


def test_bad_inputs_are_value_errors():
    d = simulate_stand(duration_s=4)
    with pytest.raises(ValueError, match="same length"):
        identify_one_axis(d["t_s"], d["roll_rad"][:-1], d["tau_Nm"])
    with pytest.raises(ValueError, match="too few"):
        identify_one_axis(d["t_s"][:5], d["roll_rad"][:5], d["tau_Nm"][:5])
    with pytest.raises(ValueError, match="increase"):
        identify_one_axis(d["t_s"][::-1], d["roll_rad"], d["tau_Nm"])
    still = np.zeros_like(d["t_s"])
    with pytest.raises(ValueError, match="motion"):
        identify_one_axis(d["t_s"], still, still, rate_rad_s=still)


def test_dataflash_log_is_read_as_att_imu_rcou(realdata):
    from benchtool.analysis.identify import one_axis_from_log
    from benchtool.records.logdata import read_log

    log = read_log(realdata / "ardupilot-test.BIN")
    s = one_axis_from_log(log, torque="pwm", c_T_N_per_us=6.5e-3, arm_d_m=0.3)
    att, rcou = log.messages["ATT"], log.messages["RCOU"]
    np.testing.assert_allclose(s.roll_rad, np.radians(att["Roll"].to_numpy(float)))  # ATT.Roll is in degrees
    # RCOU's channels are unsigned: subtract as floats (as uint16, C3 - C4 < 0 wraps to ~65000)
    c3, c4 = rcou["C3"].to_numpy(float), rcou["C4"].to_numpy(float)
    assert np.any(c3 < c4)
    np.testing.assert_allclose(s.tau_Nm, 0.3 * 6.5e-3 * (c3 - c4))
    assert s.clock == "board" and s.rate_rad_s is not None
