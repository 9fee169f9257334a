"""A host that stalls longer than the motor-test timeout: the board stops the motor by itself (as it
should), and the sweep must neither average nor fit the readings of the stopped or spinning-up motor.

Seen on the wire (tests/calibration/test_plant_acceptance.py, the rotor ramp at the plant's speed 20, two
CPU burners): the host read no sample for 1.25 s of board time (62 ms of its own), the motor test timed out,
the next ramp reading was 0.00 N at 1,739 us, and it went into the down ramp's bin, which moved that
direction's c_T by 20 %. Here the stall is exact: the host's scale read waits `STALL_S` of board time once,
at `t_stall_s`, sending nothing (no keep-alive), as a process starved of CPU does.
"""

from __future__ import annotations

import numpy as np
import pytest
from sweep_harness import run_sim_sweep

from benchtool.analysis.thrust_input import read_benchtool
from benchtool.procedures.thrust_sweep import LAPSE_RECOVERY_S, SweepConfig, plan_sweep
from benchtool.simboard import SimBench

STALL_S = 1.3  # longer than the default motor-test timeout (1 s)


def stall_the_host(bench: SimBench, at_s: list[float]) -> list[float]:
    """Before the first scale read at or after each time in `at_s`, the host stalls STALL_S of board time.
    Returns the board times the stalls began (filled as they happen)."""
    scale, began = bench.scale, []
    read = scale.wait_sample

    def stalled_read(*args, **kwargs):
        if at_s and bench.t >= at_s[0]:
            at_s.pop(0)
            began.append(bench.t)
            bench.sleep(STALL_S)
        return read(*args, **kwargs)

    scale.wait_sample = stalled_read
    return began


def rows(run, phase: str | None = None) -> dict[str, np.ndarray]:
    c = run.raw.columns
    keep = np.ones(len(c["t_s"]), bool) if phase is None else np.array([p == phase for p in c["phase"]])
    return {k: np.asarray(v)[keep] for k, v in c.items()}


def test_a_ramp_reading_after_the_motor_test_timed_out_is_flagged_and_left_out_of_the_fit(tmp_path):
    bench = SimBench(seed=1)
    plan = plan_sweep(1100, 1500, 50, mode="ramp", dwell_s=1.0, ramp_us_per_s=50.0)
    began = stall_the_host(bench, [12.0])
    run = run_sim_sweep(bench, plan, tmp_path, scale_silence_s=3.0)
    assert run.guard.reason == "completed" and run.error is None
    assert len(began) == 1 and run.result["motor_test_lapses"] == 1
    lapsed = rows(run, "lapsed")
    # the board did stop the motor: the first reading after the stall is of a stopped motor
    assert lapsed["thrust_N"][0] < 0.05 * float(np.max(rows(run)["thrust_N"]))
    # flagged from the first reading after the stall for LAPSE_RECOVERY_S, never settled
    t = lapsed["t_s"]
    assert t[0] >= began[0] + STALL_S - 0.2 and t[-1] <= t[0] + LAPSE_RECOVERY_S + 1e-6
    assert not any(lapsed["settled"])
    # every ramp reading is of a running motor: above 1,150 us none below 20 % of the top (150 of 500 us
    # of a near-linear motor is 30 %), where a stopped motor reads zero
    ramp = rows(run, "ramp")
    assert float(np.min(ramp["thrust_N"][ramp["pwm_us"] > 1150])) > 0.2 * float(np.max(ramp["thrust_N"]))
    data = read_benchtool(tmp_path / "raw.csv")
    assert data.read["left_out_lapsed"] == len(t) and not np.isin(data.t_s, t).any()


def test_a_dwell_does_not_average_the_stopped_motor(tmp_path):
    plan = plan_sweep(1100, 1400, 100, dwell_s=3.0)
    calm = run_sim_sweep(SimBench(seed=4), plan, tmp_path / "calm", scale_silence_s=3.0)
    dwell = rows(calm, "dwell")
    bench = SimBench(seed=4)
    stall_the_host(bench, [float(dwell["t_s"][dwell["step"] == 2][0]) + 1.0])  # 1 s into step 2's dwell
    run = run_sim_sweep(bench, plan, tmp_path / "stalled", scale_silence_s=3.0)
    assert run.guard.reason == "completed" and run.result["motor_test_lapses"] == 1
    for a, b in zip(calm.result["steps"], run.result["steps"], strict=True):
        assert b["thrust_N"] == pytest.approx(a["thrust_N"], rel=0.01), (a, b)  # 1 %: the battery moved on
    assert len(rows(run, "lapsed")["t_s"]) > 0


def test_three_timeouts_in_one_sweep_stop_it_with_one_line(tmp_path):
    bench = SimBench(seed=2)
    plan = plan_sweep(1100, 1400, 100, dwell_s=3.0)
    stall_the_host(bench, [6.0, 9.0, 12.0])
    run = run_sim_sweep(bench, plan, tmp_path, scale_silence_s=3.0, config=SweepConfig())
    assert run.guard.reason.startswith("the board's motor test timed out 3 times"), run.guard.reason
    assert "\n" not in run.guard.reason
    assert run.at_stops and run.at_stops[0][1] == [1000, 1000, 1000, 1000]


def test_a_scale_slower_than_the_motor_test_timeout_keeps_the_motor_running(tmp_path):
    """A 0.5 Hz scale (a slow load-cell amplifier, --scale-silence 3): 2 s between readings, twice the motor
    test's timeout. The keep-alive goes out between readings, so the board never stops the motor and no
    reading is flagged (before, the keep-alive went only with a reading: every one lapsed, and the third
    lapse ended the sweep; the 1.5 s read timeout alone would have ended it first)."""
    bench = SimBench(seed=4, scale_rate_hz=0.5)
    sent: list[tuple[float, float]] = []  # (board time, PWM) of every motor test the host sent
    motor_test = bench.board.motor_test

    def recorded(motor, pwm, *args, **kwargs):
        sent.append((bench.t, pwm))
        return motor_test(motor, pwm, *args, **kwargs)

    bench.board.motor_test = recorded
    plan = plan_sweep(1200, 1400, 200, dwell_s=4.0)
    config = SweepConfig(motor=1, scale_silence_s=3.0)
    run = run_sim_sweep(bench, plan, tmp_path, scale_silence_s=3.0, config=config)
    assert run.guard.reason == "completed" and run.error is None
    assert run.result["motor_test_lapses"] == 0 and not len(rows(run, "lapsed")["t_s"])
    gaps = np.diff(rows(run)["t_s"])
    assert np.median(gaps) == pytest.approx(2.0, abs=0.1)  # the scale's own rate, not a faster one
    # while the motor ran above idle, the motor test went out at least once per quarter of its timeout
    driven = [t for t, pwm in sent if pwm > 1000]
    assert len(driven) > 20 and max(np.diff(driven)) <= config.motor_timeout_s / 4 + 0.05
    steps = {round(s["pwm_us"]): s for s in run.result["steps"]}
    assert steps[1400]["thrust_N"] > steps[1200]["thrust_N"] > 0
