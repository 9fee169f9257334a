"""Step metrics against analytic responses: second-order underdamped and first-order, both directions.

The expected values come from the closed forms (overshoot exp(-pi zeta / sqrt(1 - zeta^2)), peak time
pi / w_d, first-order rise tau ln 9 and settling tau ln 50) or from root-finding on the analytic response
itself (rise and settling of the second-order system), never from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from benchtool.analysis.step_metrics import metrics_for_steps, segment_steps, step_info


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + phi)


def second_order_exact(zeta: float, wn: float) -> dict[str, float]:
    wd = wn * math.sqrt(1 - zeta**2)
    f = lambda x: float(second_order(np.array([x]), zeta, wn)[0])  # noqa: E731
    t_peak = math.pi / wd
    t10 = brentq(lambda x: f(x) - 0.1, 0.0, t_peak)
    t90 = brentq(lambda x: f(x) - 0.9, 0.0, t_peak)
    # |y - 1| has its local maxima exp(-zeta wn k pi / wd) at t_k = k pi / wd: the last one above 2 % precedes
    # the settling instant, which is the crossing of the band between t_k and t_{k+1}.
    k = 1
    while math.exp(-zeta * wn * (k + 1) * math.pi / wd) > 0.02:
        k += 1
    tk, tk1 = k * math.pi / wd, (k + 1) * math.pi / wd
    t_settle = brentq(lambda x: abs(f(x) - 1.0) - 0.02, tk, tk1 - 1e-9 * tk1) if abs(f(tk) - 1) > 0.02 else tk
    return {
        "overshoot_pct": 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
        "peak_time_s": t_peak,
        "rise_time_s": t90 - t10,
        "settling_time_s": t_settle,
    }


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


CASES = [(-45.0, 45.0), (45.0, -45.0), (0.0, 1.0), (10.0, -30.0)]


@pytest.mark.parametrize("zeta,wn", [(0.3, 6.0), (0.6, 4.0), (0.15, 10.0)])
@pytest.mark.parametrize("y0,y1", CASES)
def test_second_order_both_directions_with_offset(zeta, wn, y0, y1):
    exact = second_order_exact(zeta, wn)
    t = np.arange(0.0, 6.0, 1.0 / 200.0)
    y = y0 + (y1 - y0) * second_order(t, zeta, wn)
    m = step_info(t + 3.0, y, y_final=y1, ref_start=y0)  # the step at t = 3 s: times are relative to it
    for key, value in exact.items():
        assert _rel(getattr(m, key), value) < 0.01, (key, getattr(m, key), value)
    assert abs(m.peak - (y0 + (y1 - y0) * (1 + exact["overshoot_pct"] / 100))) < 0.01 * abs(y1 - y0)
    assert m.settled and not m.reasons.get("settling_time_s")
    assert abs(m.ss_error) < 0.02 * abs(y1 - y0)
    assert m.step_size == pytest.approx(y1 - y0)


def test_iae_first_order_exact():
    # IAE of a first-order step = |dy| tau (1 - exp(-T/tau)) over [0, T].
    tau, T, dy = 0.4, 4.0, 90.0
    t = np.linspace(0.0, T, 4001)
    y = -45.0 + dy * (1 - np.exp(-t / tau))
    m = step_info(t, y, 45.0)
    assert _rel(m.iae, dy * tau * (1 - math.exp(-T / tau))) < 1e-3


@pytest.mark.parametrize("y0,y1", CASES)
def test_first_order_at_50_hz(y0, y1):
    tau = 0.5
    t = np.arange(0.0, 5.0, 0.02)
    y = y0 + (y1 - y0) * (1 - np.exp(-t / tau))
    m = step_info(t, y, y1)
    assert _rel(m.rise_time_s, tau * math.log(9)) < 0.01
    assert _rel(m.settling_time_s, tau * math.log(50)) < 0.01
    assert m.overshoot_pct == 0.0
    assert m.undershoot_pct == 0.0


def test_python_control_pitfall_offset_matters():
    # Measured from zero, a -45 -> +45 first-order step would "rise" from 4.5 to 40.5 deg: here the rise
    # is 10-90 % of the way from -45, i.e. from -36 to +36 deg.
    tau = 0.3
    t = np.linspace(0.0, 3.0, 3001)
    y = -45 + 90 * (1 - np.exp(-t / tau))
    m = step_info(t, y, 45.0)
    assert _rel(m.rise_time_s, tau * math.log(9)) < 1e-3


def test_never_settled_is_nan_with_reason():
    t = np.linspace(0.0, 2.0, 201)
    y = -45 + 80 * (1 - np.exp(-t / 0.2))  # stops at +35 against a +45 reference
    m = step_info(t, y, 45.0)
    assert math.isnan(m.settling_time_s) and not m.settled
    assert "never settled" in m.reasons["settling_time_s"]
    assert math.isnan(m.rise_time_s)  # 90 % of the way is +36: never reached
    assert "never reached" in m.reasons["rise_time_s"]
    assert m.ss_error == pytest.approx(10.0, abs=0.1)


def test_entering_band_at_the_very_end_is_not_settled():
    t = np.linspace(0.0, 1.0, 101)
    y = np.where(t < 0.985, 40.0, 45.0)  # two samples inside the band at the end
    m = step_info(t, y, 45.0, y_init=-45.0)
    assert math.isnan(m.settling_time_s)
    assert "only 2 sample" in m.reasons["settling_time_s"]


def test_sustained_oscillation_never_settles():
    t = np.linspace(0.0, 5.0, 1001)
    y = 45 + 10 * np.sin(2 * np.pi * 2 * t)
    m = step_info(t, y, 45.0, y_init=-45.0)
    assert not m.settled


def test_too_few_samples():
    m = step_info(np.array([0.0, 0.1]), np.array([0.0, 1.0]), 1.0)
    assert math.isnan(m.rise_time_s) and "only 2" in m.reasons["rise_time_s"]


def test_segment_and_measure_two_steps():
    dt = 0.02
    t = np.arange(0.0, 10.0, dt)
    ref = np.where(t < 1.0, 0.0, np.where(t < 5.0, -45.0, 45.0))
    zeta, wn = 0.4, 5.0
    y = np.zeros_like(t)
    for t0, a, b in ((1.0, 0.0, -45.0), (5.0, -45.0, 45.0)):
        sel = t >= t0
        y[sel] = a + (b - a) * second_order(t[sel] - t0, zeta, wn)
    steps, note = segment_steps(t, ref, min_step=1.0, tol=0.25)
    assert [(s.r0, s.r1) for s in steps] == [(0.0, -45.0), (-45.0, 45.0)]
    assert steps[0].t0_s == pytest.approx(1.0) and steps[1].t0_s == pytest.approx(5.0)
    metrics = metrics_for_steps(t, y, steps)
    exact = second_order_exact(zeta, wn)
    for m in metrics:
        assert _rel(m.overshoot_pct, exact["overshoot_pct"]) < 0.01
        assert _rel(m.settling_time_s, exact["settling_time_s"]) < 0.01
        assert _rel(m.rise_time_s, exact["rise_time_s"]) < 0.01


def test_continuous_reference_has_no_steps():
    t = np.arange(0.0, 20.0, 0.02)
    ref = 20 * np.sin(0.7 * t)
    steps, note = segment_steps(t, ref, min_step=1.0, tol=0.25)
    assert steps == [] and "not a step log" in note
    steps, note = segment_steps(t, np.full_like(t, 3.0), min_step=1.0, tol=0.25)
    assert steps == [] and "never changes" in note
