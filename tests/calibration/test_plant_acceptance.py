"""Acceptance against the replay plant (accelerated): c_T against the plant's truth over the hx711 scale
protocol, the rotor model's ramp against its step sweep, and every stop path ending with the motor at minimum
within 0.5 s of board time in the plant's own command record. (c_T per battery level and the auto window
against the truth's linear window: tests/simboard/test_sim_calibration.py, deterministic on the SimBench.)

The truth is `describe()`: c_T(V) = cT_ref (1 + k (V - V_ref)) at the terminal voltage, times the stand
motor's gain. A through-origin least-squares slope of F = c_T(V) u over a window is exactly c_T at the
u²-weighted mean terminal voltage (c_T is linear in V), which the fit reports as loaded_voltage_V: that is
what is compared.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from benchtool.plant.launcher import start_plant
from benchtool.records.rawcsv import read_rawcsv

SPEED = 10.0  # the stop paths: 0.5 s of board time is 50 ms of wall time for the host to react in
FAST = 20.0  # the accuracy runs
PLANT_ARGS = ("--physics-hz", "250", "--attitude-rate", "5", "--wait-client")
PWM_MIN = 1000.0  # the plant's MOT_PWM_MIN
#: board time (from the client's connection, --wait-client) of the faults timed into a running sweep.
#: The sweep starts after the preflight (it listens 1.2 s of wall time for other ground stations: 12 s at
#: speed 10) and the tare: at 18 s on an idle host, at 19-21.5 s with two CPU burners (the host's round
#: trips take longer), so a fault at 26 s left 0.45 s of wall time; at 36 s 1.4 s. Never after the sweep's
#: end: 25 levels of at least the settle window (0.6 s) and the dwell end after 16 + 25 x 1.1 = 43.5 s.
FAULT_AT_S = 36.0


def truth_c_T(truth: dict, voltage_V: float) -> float:
    m = truth["airframe"]["motors"]
    gain = truth["motor_gain"][truth["airframe"]["thrust_stand"]["motor"] - 1]
    return gain * m["cT_ref_N_per_us"] * (1 + m["cT_per_volt"] * (voltage_V - m["cT_ref_voltage_V"]))


def calibrate_argv(plant, out: Path, *extra: str, protocol: str = "mt-sics") -> list[str]:
    return [sys.executable, "-m", "benchtool", "calibrate", "--board", plant.mavlink_url, "--scale",
            plant.scale_port, "--scale-protocol", protocol, "--motor", "1", "--yes", "--json",
            "--out", str(out), "--scale-store", str(out.parent / "scales.json"), *extra]


def run_calibrate(plant, out: Path, *extra: str, protocol: str = "mt-sics") -> subprocess.CompletedProcess:
    return subprocess.run(calibrate_argv(plant, out, *extra, protocol=protocol), capture_output=True,
                          text=True, timeout=120)


def motor1_outputs(plant) -> list[tuple[float, float]]:
    return [(r["t_s"], r["pwm_us"][0]) for r in plant.records() if r["kind"] == "outputs"]


def sweep_span(plant) -> tuple[float | None, float | None]:
    """Board times motor 1 first left and last returned to minimum (for a failed "running at the fault")."""
    outs = motor1_outputs(plant)
    high = [t for t, p in outs if p > PWM_MIN]
    return (high[0] if high else None), (high[-1] if high else None)


def motor_at(plant, t_s: float) -> float:
    """Motor 1's output at board time t_s, from the plant's record."""
    return [p for t, p in motor1_outputs(plant) if t <= t_s][-1]


def assert_stopped_within(plant, t_trip: float, limit_s: float = 0.5) -> float:
    """The motor's output is at minimum no later than t_trip + limit_s and stays there. Returns when."""
    outs = motor1_outputs(plant)
    assert any(p > PWM_MIN for _, p in outs), "the motor never ran"
    last_high = max(t for t, p in outs if p > PWM_MIN)
    t_min = min((t for t, p in outs if t >= last_high and p <= PWM_MIN), default=None)
    assert t_min is not None, "the motor was left above minimum"
    assert t_min <= t_trip + limit_s, f"motor at minimum {t_min - t_trip:.3f} s after the trip"
    return t_min


def last_rx_s(records) -> float:
    """Board time of the last message the plant received from a client."""
    return max(r["t_s"] for r in records if r["kind"] == "rx")


def wait_for_stop(plant, timeout_s: float = 30.0) -> float:
    """Wait (wall) until the plant's record shows motor 1 back at minimum after it ran; the board time of the
    client's last message then."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        outs = motor1_outputs(plant)
        if outs and any(p > PWM_MIN for _, p in outs) and outs[-1][1] <= PWM_MIN:
            return last_rx_s(plant.records())
        time.sleep(0.05)
    raise AssertionError("the board never stopped the motor by itself")


def wait_rows(raw: Path, pred, timeout_s: float = 60.0) -> list[dict]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if raw.exists():
            lines = [ln for ln in raw.read_text().splitlines() if ln and not ln.startswith("#")]
            rows = list(csv.DictReader(lines))
            if rows and pred(rows):
                return rows
        time.sleep(0.05)
    raise AssertionError("the sweep never got there")


def test_hx711_path(tmp_path, capsys):
    with start_plant("--scale-pty", "--scale-protocol", "hx711-lines", *PLANT_ARGS, speed=FAST) as plant:
        out = tmp_path / "hx"
        proc = run_calibrate(plant, out, "--pwm", "1100:1600:100", "--dwell", "0.5s", protocol="hx711-lines")
        assert proc.returncode == 0, proc.stderr
        truth = plant.describe()
    (level,) = fit_json(capsys, out / "raw.csv", "--window", "100:600")["levels"]
    assert level["c_T_N_per_us"] == pytest.approx(truth_c_T(truth, level["loaded_voltage_V"]), rel=0.02)


def fit_json(capsys, out: Path, *args: str) -> dict:
    """`benchtool fit ... --json` in-process (no interpreter start-up per fit)."""
    from benchtool.cli import fit as fit_cli

    rc = fit_cli.main([str(out), *args, "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def test_rotor_ramp_and_step_sweeps_agree_within_the_hysteresis(tmp_path, capsys, rotor_airframe):
    """The rotor model: a step sweep and a ramp sweep (25 us/s) of the same motor; with the same window and
    options (the ramp binned at the step sweep's 50 us) their c_T agree within the hysteresis the ramp
    reports (down minus up, positive: the motor's lag; as c_T, the most a thrust difference that large can
    move the slope), through the origin over [100, 600] and affine over the step sweep's auto window; the
    lag bounds the motor's time constant near the truth."""
    airframe = rotor_airframe
    truths = {}
    # a whole second per step: through the origin a curved rotor's c_T depends on which levels it is fitted
    # at, so every level must give a plateau (three settled samples; the scale reads ten times a second)
    for name, extra in (("steps", ("--pwm", "1050:1750:50", "--dwell", "1s", "--settle-window", "0.4s")),
                        ("ramp", ("--pwm", "1100:1750:50", "--sweep", "ramp", "--ramp-rate", "25",
                                  "--dwell", "0.5s"))):
        with start_plant("--scale-pty", "--scale-protocol", "mt-sics", "--airframe", str(airframe),
                         *PLANT_ARGS, speed=FAST, seed=0) as plant:
            # 3 s of board time without a reading, not 1: at speed 20 the default is 50 ms of this host's
            # time, and a busy CI machine stalled it 55 ms once (the silent-scale stop has its own tests)
            proc = run_calibrate(plant, tmp_path / name, *extra, "--scale-silence", "3")
            assert proc.returncode == 0, proc.stderr
            truths[name] = plant.describe()
    truth = truths["steps"]
    assert truth["thrust_model"] == "rotor" and truths["ramp"]["motor_gain"] == truth["motor_gain"]
    # far from linear: through the origin no auto window passes, and the refusal names the closest one
    from benchtool.cli import fit as fit_cli

    assert fit_cli.main([str(tmp_path / "steps"), "--window", "auto"]) == 2
    err = capsys.readouterr().err
    assert "closest: [" in err and err.count("\n") == 1
    lo, hi = fit_json(capsys, tmp_path / "steps", "--window", "auto", "--affine")["window_us"]
    gain = truth["motor_gain"][0]
    for args in (("--window", "100:600"), ("--window", f"{lo:g}:{hi:g}", "--affine")):
        step = fit_json(capsys, tmp_path / "steps", *args)
        assert step["levels"][0]["n"] == (11 if args[1] == "100:600" else (hi - lo) / 50 + 1)
        ramp = fit_json(capsys, tmp_path / "ramp", *args, "--ramp-bin", "50")
        r = ramp["ramp"]
        # the hysteresis's sign is the host's: on the wire its command latency puts the down ramp above the
        # up ramp; with none (tests/simboard/test_sim_ramp_vs_steps.py) the down ramp reads 0.1 % low
        assert ramp["hysteresis"]["pairs"] >= 3, r  # 5 seen (12 in process)
        band = r["c_T_hysteresis_N_per_us"]  # the most the reported hysteresis can move c_T
        # within the hysteresis, plus 0.3 % for the host: on a busy machine its command latency shifts the
        # ramp's PWM against the scale's readings by a few board-time ticks (seen: 0.28 % against a band of
        # 0.24 % under load 8, never more than the band on an idle machine)
        slack = 0.003 * step["c_T_N_per_us"]
        assert abs(ramp["c_T_N_per_us"] - step["c_T_N_per_us"]) <= band + slack, (step["c_T_N_per_us"], r)
        # a band that says something: 0.5-3 % in the runs seen idle, 7.7 % once at load average 7; the
        # tight bound (2 %) is the in-process test's
        assert band < 0.15 * step["c_T_N_per_us"]
        if args[1] == "100:600":  # the truth: the curve's through-origin slope at the 50 us levels
            table = truth["c_T_vs_voltage"]
            v = step["levels"][0]["loaded_voltage_V"]
            want = gain * np.interp(v, [t["voltage_V"] for t in table[::-1]],
                                    [t["c_T_N_per_us"] for t in table[::-1]])
            assert step["c_T_N_per_us"] == pytest.approx(want, rel=0.02)
    # a bound: from the first step (its first reading already settled) and from the hysteresis (as if all of
    # it were lag, read a hold after each 1 us command); the host's command latency only loosens both, so
    # it is never well below the truth (before the hold was counted the hysteresis gave 0.003 s for 0.03)
    assert 0.5 * truth["motor_lag_s"] <= r["motor_tau"]["tau_upper_s"] <= 5.0 * truth["motor_lag_s"]
    # never faster than asked; slower when the host stalled (the ramp pauses rather than jumps)
    assert 0.6 * 25 <= r["rate_us_per_s"]["up"] <= 25 * 1.01


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_signals(tmp_path, capsys, how):
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / how
        proc = subprocess.Popen(calibrate_argv(plant, out, "--pwm", "1100:1700:50", "--dwell", "1s"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            rows = wait_rows(out / "raw.csv", lambda rs: float(rs[-1]["pwm_us"]) >= 1300)
            t_before = float(rows[-1]["t_s"])  # board time of a sample taken before the signal
            proc.send_signal(getattr(signal, how))
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        raw = read_rawcsv(out / "raw.csv")  # readable in every case, SIGKILL included
        assert len(raw) > 10
        if how == "SIGKILL":
            assert raw.stop is None
            assert fit_json(capsys, out / "raw.csv", "--window", "100:600")["c_T_N_per_us"] > 0
            # no one on the host stopped it: the board did, by its ground-station failsafe (1 s without our
            # heartbeat, checked at 3.3 Hz) or the motor test's 1 s timeout. Counted from the last message the
            # plant had from us (at or before the kill): within 1.5 s of board time
            t_last = wait_for_stop(plant)
            t_min = assert_stopped_within(plant, t_last, limit_s=1.0 + 0.3 + 0.01)
            print(f"SIGKILL: motor at minimum {t_min - t_last:.3f} s of board time after the host's last "
                  "message")
            return
        assert proc.returncode == (130 if how == "SIGINT" else 1), err
        assert err.strip().count("\n") == 0  # one line
        assert raw.stop["reason"] == how
        assert_stopped_within(plant, t_before)
        assert raw.stop["t_s"] - t_before < 0.5
        assert_streams_restored(plant, out)
        assert_failsafe_restored(plant)


@pytest.mark.parametrize("fault,reason", [("heartbeat-stop", "heartbeat lost"),
                                          ("scale-silent", "scale silent")])
def test_watchdogs(tmp_path, fault, reason):
    t_fault = FAULT_AT_S  # inside the sweep, on a busy host too
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", "--fault", f"{fault}@{t_fault:g}",
                     *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / fault
        proc = run_calibrate(plant, out, "--pwm", "1100:1700:25", "--dwell", "1s")
        assert proc.returncode == 1, proc.stderr
        assert "stopped:" in proc.stderr and proc.stderr.strip().count("\n") == 0
        assert motor_at(plant, t_fault) > PWM_MIN, "the sweep was not running at the fault"
        stop = read_rawcsv(out / "raw.csv").stop
        assert stop["reason"].startswith(reason)
        # detected within the 1 s of silence (+ one heartbeat period, + the plant's scheduling)
        assert stop["t_s"] <= t_fault + 1.0 + 0.25 + 0.3
        assert_stopped_within(plant, stop["t_s"])
        # from the fault itself: 1 s of silence + 0.5 s, the bound the help states (+ the host's 10 ms
        # watchdog poll and scheduling, 0.3 s of board time at speed 10)
        t_min = assert_stopped_within(plant, t_fault, limit_s=1.5 + 0.3)
        print(f"{fault}: motor at minimum {t_min - t_fault:.3f} s of board time after the fault")
        assert_streams_restored(plant, out)
        if fault == "heartbeat-stop":  # the last heartbeat said armed (a motor test): the failsafe stays on
            restored = json.loads((out / "run.json").read_text())["gcs_failsafe"]["restored"]
            assert restored == "kept enabled: the board's last heartbeat says armed"
        else:
            assert_failsafe_restored(plant)


def test_limit(tmp_path):
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / "limit"
        proc = run_calibrate(plant, out, "--pwm", "1100:1700:50", "--dwell", "0.5s",
                             "--limit", "thrust_N<=1.5")
        assert proc.returncode == 1
        raw = read_rawcsv(out / "raw.csv")
        assert raw.stop["reason"].startswith("limit thrust_N<=1.5 crossed")
        cols = raw.columns
        t_cross = min(t for t, f, ph in zip(cols["t_s"], cols["thrust_N"], cols["phase"], strict=True)
                      if f > 1.5 and ph != "tare")
        assert_stopped_within(plant, t_cross)
        assert_streams_restored(plant, out)
        assert_failsafe_restored(plant)


def test_exception_path(tmp_path, monkeypatch):
    """An exception inside the sweep (the disk fills up), run in-process: one line, exit 1, motor stopped."""
    from benchtool.cli import calibrate
    from benchtool.records import rawcsv

    real_row = rawcsv.RawCsvWriter.row
    state = {"n": 0, "t": None}

    def row(self, **values):
        state["n"] += 1
        if float(values.get("pwm_us", 0)) >= 1300:
            state["t"] = values["t_s"]
            raise OSError(28, "No space left on device")
        return real_row(self, **values)

    monkeypatch.setattr(rawcsv.RawCsvWriter, "row", row)
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / "exc"
        rc = calibrate.main(["--board", plant.mavlink_url, "--scale", plant.scale_port, "--scale-protocol",
                             "mt-sics", "--pwm", "1100:1600:100", "--dwell", "0.5s", "--yes",
                             "--out", str(out), "--scale-store", str(tmp_path / "s.json")])
        assert rc == 1
        stop = read_rawcsv(out / "raw.csv").stop
        assert stop["reason"].startswith("exception: OSError")
        assert_stopped_within(plant, state["t"])
        assert_streams_restored(plant, out)
        assert_failsafe_restored(plant)


def test_no_heartbeat_and_no_scale(tmp_path):
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", "--fault", "heartbeat-stop@0", *PLANT_ARGS,
                     speed=SPEED) as plant:
        proc = run_calibrate(plant, tmp_path / "nohb", "--heartbeat-timeout", "1")
        assert proc.returncode == 1 and "no heartbeat" in proc.stderr
        assert proc.stderr.strip().count("\n") == 0
    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", "--fault", "scale-silent@0", *PLANT_ARGS,
                     speed=SPEED) as plant:
        proc = run_calibrate(plant, tmp_path / "noscale", "--scale-timeout", "1")
        assert proc.returncode == 1 and "sent no reading" in proc.stderr
        outs = motor1_outputs(plant)  # the boot record at least: an empty list would pass vacuously
        assert outs and not any(p > PWM_MIN for _, p in outs)  # the motor never left minimum
        assert_streams_restored(plant)  # changed before the scale was found silent: put back all the same


def _intervals_sent(plant, msg_id: int) -> list[float]:
    """The intervals (us) of every SET_MESSAGE_INTERVAL for `msg_id` the plant received, in order."""
    return [f["param2"] for r in plant.records() if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"
            for f in [r["fields"]] if f["command"] == 511 and int(f["param1"]) == msg_id]


def assert_failsafe_restored(plant) -> None:
    """The preflight enabled the board's ground-station failsafe (1, 1 s) and the end put back the plant's
    defaults (0, 5 s), as the plant's record shows."""
    for name, values in (("FS_GCS_ENABLE", [1.0, 0.0]), ("FS_GCS_TIMEOUT", [1.0, 5.0])):
        assert [r["value"] for r in plant.records() if r["kind"] == "event" and r.get("what") == "param"
                and r["name"] == name] == values, name


def assert_streams_restored(plant, out: Path | None = None) -> None:
    """ATTITUDE and the event message were turned off for the sweep and put back as they were before it
    (ATTITUDE at the plant's 5 Hz, the event message on), as the plant received it and as run.json says."""
    assert _intervals_sent(plant, 30)[-2:] == [-1, pytest.approx(1e6 / 5)]
    assert _intervals_sent(plant, 350)[-2:] == [-1, 0]
    if out is not None:
        restored = json.loads((out / "run.json").read_text())["stream_rates_restored"]
        assert restored["ATTITUDE"] == restored["DEBUG_FLOAT_ARRAY"] == "interval"


def test_streams_restored_after_a_calibration(tmp_path):
    """The sweep turns ATTITUDE and the event message off; afterwards they come again, ATTITUDE at the rate
    it had before (the plant's --attitude-rate 5, not the contract's 50) and the event message at every
    control-loop sample once armed."""
    from benchtool.devices.board import MavlinkBoard
    from benchtool.protocols.board_contract import EVENT_MESSAGE, EVENT_NAME

    with start_plant("--scale-pty", "--scale-protocol", "mt-sics", *PLANT_ARGS, speed=FAST) as plant:
        out = tmp_path / "restore"
        proc = run_calibrate(plant, out, "--pwm", "1100:1200:100", "--dwell", "0.3s")
        assert proc.returncode == 0, proc.stderr
        summary = json.loads(proc.stdout.strip().splitlines()[-1])
        assert summary["stream_rates_restored"]["ATTITUDE"] == "interval"
        assert json.loads((out / "run.json").read_text())["stream_rates_restored"] == \
            summary["stream_rates_restored"]
        assert _intervals_sent(plant, 30) == [-1, pytest.approx(1e6 / 5)]  # ATTITUDE off, then back to 5 Hz
        assert _intervals_sent(plant, 350) == [-1, 0]  # DEBUG_FLOAT_ARRAY off, then on (its default rate)
        board = MavlinkBoard(plant.mavlink_url)
        board.connect(heartbeat_timeout_s=5)
        try:
            loop_hz = board.get_param("ETC_LOOP_HZ")
            board.wait_message("ATTITUDE", timeout_s=5)
            n0, t0 = board.message_count("ATTITUDE"), board.board_time_s
            t1 = board.wait_board_time(t0 + 2.0)
            attitude_hz = (board.message_count("ATTITUDE") - n0) / (t1 - t0)
            board.arm()
            board.wait_message(EVENT_MESSAGE, timeout_s=5)
            event = board.latest(EVENT_MESSAGE)
            e0, t0 = board.message_count(EVENT_MESSAGE), board.board_time_s
            t1 = board.wait_board_time(t0 + 1.0)
            event_hz = (board.message_count(EVENT_MESSAGE) - e0) / (t1 - t0)
            board.disarm()
        finally:
            board.stop_motors()
            board.close()
    assert attitude_hz == pytest.approx(5.0, rel=0.2)
    assert event.name.rstrip("\x00") == EVENT_NAME
    assert event_hz == pytest.approx(loop_hz, rel=0.1)


if os.environ.get("BENCHTOOL_SKIP_PLANT"):
    pytestmark = pytest.mark.skip("BENCHTOOL_SKIP_PLANT set")
