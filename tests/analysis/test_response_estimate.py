"""The response estimate on analytic loops: a second-order closed loop with a delay, and a first-order one,
whose step metrics are known in closed form; resampling (10 and 400 Hz, jitter, gaps, repeated stamps) and
the cases where no number may be given."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import brentq

from benchtool.analysis.response_estimate import estimate_response, resample_pair
from benchtool.records.dataflash_writer import Loop, pilot_input

FINE_HZ = 2000.0


def exact_second_order(zeta: float, wn: float, delay: float) -> dict[str, float]:
    """Closed forms and root finding on the analytic step (not the code under test); 5 % settling band."""
    wd = wn * math.sqrt(1 - zeta**2)

    def f(t: float) -> float:
        return 1 - math.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * math.sin(wd * t + math.acos(zeta))

    tp = math.pi / wd
    dense = np.arange(0.0, 20.0 / (zeta * wn), 1e-5)
    u = 1 - np.exp(-zeta * wn * dense) / math.sqrt(1 - zeta**2) * np.sin(wd * dense + math.acos(zeta))
    ts = float(dense[np.flatnonzero(np.abs(u - 1) > 0.05)[-1] + 1])
    return {
        "overshoot_pct": 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
        "rise_time_s": brentq(lambda x: f(x) - 0.9, 0, tp) - brentq(lambda x: f(x) - 0.1, 0, tp),
        "settling_time_s": delay + ts,
        "delay_s": delay + brentq(lambda x: f(x) - 0.5, 0, tp),
    }


def flight(loop: Loop, seconds: float = 60.0, seed: int = 1, hold=(0.3, 1.5), amplitude=0.5):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1 / FINE_HZ)
    r = pilot_input(t, rng, amplitude, hold)
    return t, r, loop.respond(t, r)


def sample(t, r, y, hz, rng=None, noise=0.0):
    ts = np.arange(t[0], t[-1], 1 / hz)
    y_s = np.interp(ts, t, y)
    if rng is not None and noise:
        y_s = y_s + rng.normal(0, noise, ts.size)
    return ts, np.interp(ts, t, r), y_s


def assert_close(est, exact, rel=0.10, skip=()):
    assert est.reason is None, est.reason
    for name, value in exact.items():
        if name in skip:
            continue
        got = getattr(est, name)
        assert got == pytest.approx(value, rel=rel), f"{name}: {got} vs {value}"


@pytest.fixture(scope="module")
def second_order():
    loop = Loop(0.6, 12.0, 0.02)
    return loop, flight(loop), exact_second_order(0.6, 12.0, 0.02)


@pytest.mark.parametrize("hz", [400.0, 50.0])
def test_second_order_loop_numbers_within_5_percent(second_order, hz):
    _, (t, r, y), exact = second_order
    ts, x, ys = sample(t, r, y, hz, np.random.default_rng(3), noise=0.002)
    est = estimate_response(ts, x, ts, ys, loop="angle")
    assert_close(est, exact, rel=0.05)
    assert est.windows_total > 50 and est.windows_used >= 0.9 * est.windows_total
    assert est.final_value == pytest.approx(1.0, abs=0.02)
    assert est.mean.shape == est.spread.shape == est.t_s.shape
    assert all(est.per_window[m]["windows"] > 0.9 * est.windows_used for m in est.per_window)
    d = est.to_dict()
    assert {"rise_time_s", "overshoot_pct", "settling_time_s", "delay_s", "windows_used",
            "windows_total"} <= set(d)


def test_first_order_loop_has_no_overshoot_and_tau_ln9_rise():
    tau = 0.05
    t = np.arange(0.0, 40.0, 1 / FINE_HZ)
    r = pilot_input(t, np.random.default_rng(5), 1.0, (0.1, 0.6))
    b, a = signal.bilinear([1.0], [tau, 1.0], FINE_HZ)
    y = signal.lfilter(b, a, r)
    ts, x, ys = sample(t, r, y, 400.0)
    est = estimate_response(ts, x, ts, ys, loop="rate", unit="rad/s", min_excitation=0.01)
    assert_close(est, {"rise_time_s": tau * math.log(9), "delay_s": tau * math.log(2),
                       "settling_time_s": tau * math.log(20)}, rel=0.05)
    assert est.overshoot_pct < 1.0


def test_jitter_gaps_and_repeated_stamps(second_order):
    _, (t, r, y), exact = second_order
    rng = np.random.default_rng(7)
    ts = np.sort(np.arange(t[0], t[-1], 1 / 50.0) + rng.uniform(-0.006, 0.006, int((t[-1] - t[0]) * 50) + 1)
                 [: np.arange(t[0], t[-1], 1 / 50.0).size])
    keep = (ts < 20.0) | (ts > 23.0)  # a dropped log block of 3 s
    ts = ts[keep]
    dup = ts[::25]  # every 25th message logged twice with the same stamp
    t_all = np.concatenate([ts, dup])
    x, ys = np.interp(t_all, t, r), np.interp(t_all, t, y)
    est = estimate_response(t_all, x, t_all, ys, loop="angle")
    assert est.gaps == 2  # the block is missing from both series
    assert est.duplicates == 2 * dup.size
    assert_close(est, exact, rel=0.10)
    seg = resample_pair(t_all, x, t_all, ys)
    assert len(seg.pieces) == 2 and seg.pieces[0][0][-1] < 20.0 < 23.0 <= seg.pieces[1][0][0]


def test_quiet_windows_are_left_out_and_counted(second_order):
    loop, _, exact = second_order
    t, r, y = flight(loop, seconds=40.0, seed=2)
    quiet = t > 20.0  # the pilot lets go of the stick: no excitation
    r = np.where(quiet, r[np.searchsorted(t, 20.0)], r)
    y = loop.respond(t, r)
    ts, x, ys = sample(t, r, y, 100.0)
    est = estimate_response(ts, x, ts, ys, loop="angle")
    assert 0.4 * est.windows_total < est.windows_low_excitation < 0.6 * est.windows_total
    assert est.windows_used + est.windows_low_excitation == est.windows_total
    assert_close(est, exact, rel=0.05)


def test_ten_hz_log_of_a_fast_loop_is_refused_with_the_nyquist_reason(second_order):
    _, (t, r, y), _ = second_order
    ts, x, ys = sample(t, r, y, 10.0)
    est = estimate_response(ts, x, ts, ys, loop="angle")
    assert est.reason is not None and "Nyquist" in est.reason and "10 Hz" in est.reason
    assert math.isnan(est.rise_time_s)
    assert "rise_time_s" not in est.to_dict() and est.to_dict()["reason"] == est.reason


def test_ten_hz_log_of_a_slow_loop_is_measured():
    loop = Loop(0.7, 2.0, 0.0)  # bandwidth ~0.3 Hz: 10 Hz is ample
    t, r, y = flight(loop, seconds=200.0, hold=(1.0, 4.0))
    ts, x, ys = sample(t, r, y, 10.0)
    est = estimate_response(ts, x, ts, ys, loop="angle", window_s=8.0, response_s=4.0)
    assert_close(est, exact_second_order(0.7, 2.0, 0.0), rel=0.10)


def test_target_at_10_hz_and_measurement_at_400_hz_use_the_slower_rate(second_order):
    _, (t, r, y), _ = second_order
    tx, x, _ = sample(t, r, y, 10.0)
    ty, _, ys = sample(t, r, y, 400.0)
    seg = resample_pair(tx, x, ty, ys)
    assert seg.fs_hz == pytest.approx(10.0)
    assert seg.rate_actual_hz == pytest.approx(400.0)


@pytest.mark.parametrize(
    ("seconds", "needle"), [(1.5, "stretch without a gap"), (0.001, "too few samples")]
)
def test_too_little_data_gives_a_reason(second_order, seconds, needle):
    _, (t, r, y), _ = second_order
    n = int(seconds * FINE_HZ) + 10
    ts, x, ys = sample(t[:n], r[:n], y[:n], 50.0)
    est = estimate_response(ts, x, ts, ys, loop="angle")
    assert est.reason is not None and needle in est.reason
    assert est.windows_used == 0


def test_a_constant_target_has_no_excitation():
    ts = np.arange(0, 30, 0.01)
    est = estimate_response(ts, np.zeros(ts.size), ts, np.zeros(ts.size), loop="angle")
    assert "too little excitation" in est.reason
    assert est.windows_total > 0 and est.windows_used == 0


def test_a_loop_ringing_past_the_response_length_says_why_it_has_no_settling_time():
    t, r, y = flight(Loop(0.15, 12.0), seconds=40.0)
    ts, x, ys = sample(t, r, y, 100.0)
    est = estimate_response(ts, x, ts, ys, loop="angle")
    assert est.reason is None and math.isnan(est.settling_time_s)
    d = est.to_dict()
    assert "5% band" in d["reasons"]["settling_time_s"] and math.isfinite(d["rise_time_s"])
