"""The thrust sweep and its safety stops on the in-process SimBench: no wire, no wall clock, same numbers
every run. (The wire tests of the same procedure stay in tests/calibration.)"""

from __future__ import annotations

import math

import pytest
from sweep_harness import run_sim_sweep

from benchtool.devices import ports
from benchtool.devices.scales import Scale
from benchtool.procedures.thrust_sweep import plan_sweep
from benchtool.simboard import SimBench

PLAN = plan_sweep(1100, 1400, 100, dwell_s=0.5)
#: the bench's watchdog period (SafetyGuard.poll_s), and the step of the host's board time in a sweep (its
#: fastest stream, SERVO_OUTPUT_RAW, at 20 Hz), with a margin for float sums
POLL_S = 0.01 + 1e-9
STAMP_S = 0.05 + 1e-9


def test_the_sim_board_implements_every_port():
    bench = SimBench()
    bench.board.connect()  # the dialect (`mavlink`) is known from then on, as on the wire
    assert isinstance(bench.board, ports.BenchBoard)
    assert ports.port_mismatches(bench.board, ports.BenchBoard) == []
    assert isinstance(bench.scale, Scale)


def test_a_sweep_measures_the_plants_true_thrust(tmp_path):
    run = run_sim_sweep(SimBench(seed=2), PLAN, tmp_path)
    assert run.guard.reason == "completed" and run.error is None
    steps = run.result["steps"]
    assert [s["pwm_us"] for s in steps] == [1100, 1200, 1300, 1400]
    assert all(s["settled"] for s in steps)
    truth = run.bench.truth
    gain = truth.motor_gain[truth.airframe["thrust_stand"]["motor"] - 1]
    for s in steps:
        expected = gain * truth.thrust_N(s["pwm_us"] - 1000.0, s["voltage_V"])
        assert s["thrust_N"] == pytest.approx(expected, abs=1e-3), s
    # raw.csv: every sample, the stop record, the motor back at MOT_PWM_MIN when the guard stopped it
    assert len(run.raw) == sum(1 for _ in run.raw.columns["t_s"]) > 300
    assert run.raw.stop == {"reason": "completed", "t_s": run.guard.tripped_at_s}
    assert run.at_stops[0] == (run.guard.tripped_at_s, [1000, 1000, 1000, 1000])


def test_the_same_seed_gives_the_same_numbers(tmp_path):
    a = run_sim_sweep(SimBench(seed=5), PLAN[:2], tmp_path / "a")
    b = run_sim_sweep(SimBench(seed=5), PLAN[:2], tmp_path / "b")
    assert a.result == b.result
    assert (tmp_path / "a" / "raw.csv").read_bytes() == (tmp_path / "b" / "raw.csv").read_bytes()
    c = run_sim_sweep(SimBench(seed=6), PLAN[:2], tmp_path / "c")
    assert c.result["steps"][0]["thrust_N"] != a.result["steps"][0]["thrust_N"]


def _stopped_at_once(run):
    """The guard's first stop ran at the trip, and the plant's motor outputs were at minimum right after."""
    t_trip = run.guard.tripped_at_s
    assert run.at_stops, "the guard ran no stop"
    t_stop, outputs = run.at_stops[0]
    assert outputs == [1000, 1000, 1000, 1000]
    assert run.guard.stop_times_s[0] == t_trip
    return t_trip, t_stop


def test_a_crossed_thrust_limit_stops_the_motor(tmp_path):
    run = run_sim_sweep(SimBench(seed=2), PLAN, tmp_path, limits=("thrust_N<=1.5",))
    assert run.guard.reason.startswith("limit thrust_N<=1.5 crossed: ")
    crossed = float(run.guard.reason.rsplit(": ", 1)[1])
    assert crossed > 1.5
    _stopped_at_once(run)
    # the crossing sample is the last one recorded at the 1300 us step; 1400 us was never commanded
    pwm, thrust = run.raw.columns["pwm_us"], run.raw.columns["thrust_N"]
    assert pwm[-1] == 1300 and 1400 not in set(pwm)
    assert thrust[-1] == pytest.approx(crossed, rel=1e-3)
    assert run.result == {}  # the sweep did not finish


def test_a_lost_heartbeat_stops_the_motor(tmp_path):
    run = run_sim_sweep(SimBench(seed=2, faults=["heartbeat-stop@3"]), PLAN, tmp_path, heartbeat_limit_s=2.0)
    assert run.guard.reason.startswith("heartbeat lost: ") and run.guard.reason.endswith(" s > 2 s")
    t_trip, t_stop = _stopped_at_once(run)
    assert t_stop == t_trip
    # the watchdog polls every 10 ms of bench time; the guard's clock is the host's board time, which moves
    # in steps of the fastest stream of a sweep (SERVO_OUTPUT_RAW at 20 Hz)
    last_heartbeat = run.bench.board._hb_board_s
    assert last_heartbeat < 3.0
    assert 2.0 < t_trip - last_heartbeat <= 2.0 + STAMP_S + POLL_S


def test_a_silent_scale_stops_the_motor(tmp_path):
    run = run_sim_sweep(SimBench(seed=2, faults=["scale-silent@3"]), PLAN, tmp_path)
    assert run.guard.reason.startswith("scale silent: ") and run.guard.reason.endswith(" s > 1 s")
    t_trip, _ = _stopped_at_once(run)
    last_sample = run.raw.columns["t_s"][-1]
    assert last_sample < 3.0
    assert 1.0 - STAMP_S < t_trip - last_sample <= 1.0 + POLL_S
    # the sweep's wait for a sample checks the guard between its slices (it keeps the motor test alive
    # meanwhile): it ends at the guard's trip, with no error of its own
    assert run.error is None


def test_an_exception_stops_the_motor(tmp_path):
    def progress(index, result, live):
        if index == 2 and live["thrust_N"] > 1.0:
            raise RuntimeError("disk full")

    run = run_sim_sweep(SimBench(seed=2), PLAN, tmp_path, progress=progress)
    assert run.guard.reason == "exception: RuntimeError: disk full"
    assert run.error == "RuntimeError: disk full"
    _stopped_at_once(run)
    assert not math.isnan(run.guard.tripped_at_s)


def test_a_stepped_ramps_hysteresis_bounds_the_motor_lag_from_above(tmp_path):
    """benchtool's ramp moves the PWM 2.5 us at each 10 Hz scale reading: a 0.1 s motor shows only
    d / (e^(T/tau) - 1) = 1.45 us of its 2.5 us continuous lag, so the hysteresis read as a continuous lag
    would bound tau at about 0.05 s, half the truth; read as a held command it gives the truth to within
    the idealisation (the steps alternate 2 and 3 us, the host's board time moves in 50 ms stamps): seen
    0.093 s."""
    from benchtool.analysis.thrust_ramp import hysteresis_tau_bound
    from benchtool.cli import fit as fit_cli
    from benchtool.plant.truth import DEFAULT_AIRFRAME

    text = DEFAULT_AIRFRAME.read_text()
    for old, new in (("lag_s = 0.030", "lag_s = 0.100"), ("capacity_mAh = 2200.0", "capacity_mAh = 22000.0")):
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "slow.toml").write_text(text)
    bench = SimBench(seed=0, airframe=str(tmp_path / "slow.toml"), scale_rate_hz=10.0)
    run = run_sim_sweep(bench, plan_sweep(1100, 1600, 50, mode="ramp", ramp_us_per_s=25, dwell_s=0.5),
                        tmp_path)
    assert run.guard.reason == "completed", run.error
    import contextlib
    import io
    import json

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert fit_cli.main([str(tmp_path / "raw.csv"), "--window", "100:600", "--ramp-bin", "50",
                             "--json"]) == 0
    result = json.loads(out.getvalue())
    ramp, hyst = result["ramp"], result["hysteresis"]
    c_T = result["c_T_N_per_us"]
    lag_us = hyst["mean_down_minus_up_N"] / (2 * c_T)
    assert ramp["samples_per_s"] == pytest.approx(10.0, rel=0.01)
    bound = hysteresis_tau_bound(lag_us, 25.0, ramp["samples_per_s"])
    assert 0.85 * 0.1 <= bound <= 1.3 * 0.1, (lag_us, bound)
    assert lag_us / 25.0 < 0.7 * 0.1  # the continuous reading of the same hysteresis: below the truth
    # the data's own step (idle to 1100 us) measures tau itself, and the fit says so
    assert ramp["motor_tau"]["tau_s"] == pytest.approx(0.1, rel=0.25)
