"""The fault paths the host does not control, against the replay plant (accelerated), each timed from the
fault in the plant's own record: the host killed or its link lost for good (the board's ground-station
failsafe), a motor test the board refuses, a motor that makes no thrust, and a second ground station."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_plant_acceptance import (
    FAULT_AT_S,
    PLANT_ARGS,
    PWM_MIN,
    SPEED,
    assert_stopped_within,
    calibrate_argv,
    motor1_outputs,
    motor_at,
    run_calibrate,
    sweep_span,
    wait_rows,
)

from benchtool.plant.launcher import start_plant
from benchtool.records.rawcsv import read_rawcsv

SCALE = ("--scale-pty", "--scale-protocol", "mt-sics")


def events(plant, what: str) -> list[dict]:
    return [r for r in plant.records() if r["kind"] == "event" and r.get("what") == what]


def params_set(plant, name: str) -> list[float]:
    return [r["value"] for r in events(plant, "param") if r["name"] == name]


def test_link_lost_for_good_the_board_stops_the_motor_itself(tmp_path):
    """Nothing reaches the board from FAULT_AT_S on: the motor test's own timeout (--motor-timeout, 1 s
    after the last keep-alive, which was at or before the fault) stops the motor. ArduCopter suspends the
    ground-station failsafe during a motor test (its SITL showed it), so the failsafe fires only after, on a
    disarmed board."""
    t_fault = FAULT_AT_S  # inside the sweep, on a busy host too
    with start_plant(*SCALE, "--fault", f"link-drop@{t_fault:g}", *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / "drop"
        proc = run_calibrate(plant, out, "--pwm", "1100:1700:25", "--dwell", "1s")
        assert proc.returncode == 1, proc.stderr
        assert proc.stderr.strip().count("\n") == 0
        plant.stop()
        # seen once under two CPU burners (session 6): say when the sweep ran, on the board's clock
        assert motor_at(plant, t_fault) > PWM_MIN, ("the sweep was not running at the fault",
                                                    sweep_span(plant))
        t_min = assert_stopped_within(plant, t_fault, limit_s=1.0 + 0.01)
        (stop,) = [r for r in plant.records() if r["kind"] == "outputs" and r["t_s"] == t_min]
        assert stop["reason"] == "motor-test-timeout", stop
        print(f"link lost: motor at minimum {t_min - t_fault:.3f} s of board time after the fault")
        fs = [e for e in events(plant, "failsafe") if e["active"]]
        assert fs and fs[0]["armed"] is False and fs[0]["t_s"] >= t_min  # afterwards, a warning only
        # the preflight enabled it (and read it back); nothing could restore it over a dead link
        assert params_set(plant, "FS_GCS_ENABLE")[:1] == [1.0]
        assert params_set(plant, "FS_GCS_TIMEOUT")[:1] == [1.0]
        run = json.loads((out / "run.json").read_text())
        assert run["gcs_failsafe"]["read_back"] == {"FS_GCS_ENABLE": 1.0, "FS_GCS_TIMEOUT": 1.0}
        assert run["gcs_failsafe"]["restored"].startswith("not restored: no heartbeat for")


def test_failsafe_is_enabled_for_the_run_and_the_user_s_setting_restored(tmp_path):
    with start_plant(*SCALE, *PLANT_ARGS, speed=20.0) as plant:
        out = tmp_path / "ok"
        proc = run_calibrate(plant, out, "--pwm", "1100:1200:100", "--dwell", "0.3s")
        assert proc.returncode == 0, proc.stderr
        plant.stop()
        assert params_set(plant, "FS_GCS_ENABLE") == [1.0, 0.0]
        assert params_set(plant, "FS_GCS_TIMEOUT") == [1.0, 5.0]
        assert not [e for e in events(plant, "failsafe") if e.get("armed")]  # never fired on a live host
    meta = read_rawcsv(out / "raw.csv").meta
    assert meta["board"]["gcs_failsafe"]["before"] == {"FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0}
    assert json.loads(proc.stdout.strip().splitlines()[-1])["gcs_failsafe_restored"] == "ok"


def test_a_motor_the_frame_lacks_stops_the_run_before_anything_moves(tmp_path):
    """calibrate reads the board's FRAME_CLASS/FRAME_TYPE: motor 9 of a quad X is refused by the host before
    any motor test (ArduCopter would accept it and spin nothing). A board's refusal of a motor test (DENIED)
    stopping the run is tests/simboard/test_sim_motor_numbering.py's."""
    with start_plant(*SCALE, *PLANT_ARGS, speed=SPEED) as plant:
        proc = run_calibrate(plant, tmp_path / "m9", "--motor", "9", "--pwm", "1100:1300:100",
                             "--dwell", "0.5s")
        assert proc.returncode == 1
        line = proc.stderr.strip()
        assert line.count("\n") == 0, line
        assert "motor 9: QUAD/X has motor-test numbers 1-4 (A-D), no motor 9" in line, line
        spins = [r for r in plant.records() if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"
                 and r["fields"]["command"] == mav.MAV_CMD_DO_MOTOR_TEST and r["fields"]["param3"] > PWM_MIN]
        assert spins == []  # nothing but the stops (PWM at minimum, then the out-of-range end)
        assert json.loads(proc.stdout.strip().splitlines()[-1])["steps"] == 0
        assert not any(p > PWM_MIN for _, p in motor1_outputs(plant))


def test_a_dead_motor_stops_the_sweep(tmp_path):
    t_fault = FAULT_AT_S  # inside the sweep, on a busy host too
    with start_plant(*SCALE, "--fault", f"motor-fail@{t_fault:g}:1", *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / "dead"
        proc = run_calibrate(plant, out, "--pwm", "1100:1700:25", "--dwell", "0.5s")
        assert proc.returncode == 1
        raw = read_rawcsv(out / "raw.csv")
        reason = raw.stop["reason"]
        assert reason.startswith("no thrust at ") and reason.endswith(
            " µs: motor not turning, or the scale is not under it"), reason
        assert reason in proc.stderr and proc.stderr.strip().count("\n") == 0
        assert motor_at(plant, t_fault) > PWM_MIN
        assert_stopped_within(plant, raw.stop["t_s"])
        # two levels after the failure at most (each: settle + dwell), not the rest of the sweep
        assert raw.stop["t_s"] - t_fault < 2 * (6.0 + 0.5) + 1.0


class OtherStation:
    """A plain pymavlink ground station as system 254: heartbeats at 1 Hz of wall time, as QGC does."""

    def __init__(self, url: str, sysid: int = 254) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=190)
        self.conn.wait_heartbeat(timeout=10)
        self.next = 0.0

    def pump(self) -> None:
        now = time.monotonic()
        if now >= self.next:
            # on a 1 s cadence (not 1 s after a late beat: the tool listens 1.2 s for other stations, and a
            # busy host's late wake-ups would add up to more than its 0.2 s margin)
            self.next = self.next + 1.0 if now < self.next + 0.5 else now + 1.0
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def close(self) -> None:
        self.conn.close()


def test_another_ground_station_refuses_the_run_unless_allowed_and_is_denied_the_motor(tmp_path):
    with start_plant(*SCALE, *PLANT_ARGS, speed=SPEED) as plant:
        other = OtherStation(plant.mavlink_url)
        try:
            out = tmp_path / "refused"
            proc = subprocess.Popen(calibrate_argv(plant, out, "--pwm", "1100:1300:100"),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            while proc.poll() is None:
                other.pump()
                time.sleep(0.02)
            err = proc.stderr.read()
            assert proc.returncode == 1
            assert err.strip().count("\n") == 0
            assert "another ground station is on the link: system 254 component 190" in err, err
            assert not out.exists() or not any(out.iterdir()) or (out / "board.tlog").stat().st_size > 0
            assert not any(p > PWM_MIN for _, p in motor1_outputs(plant))
            # the refused run sent no motor command at all (the motors may be the other station's)
            assert not [r for r in plant.records() if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"
                        and r["src"] == [255, 190] and r["fields"]["command"] == mav.MAV_CMD_DO_MOTOR_TEST]

            out = tmp_path / "allowed"
            proc = subprocess.Popen(calibrate_argv(plant, out, "--pwm", "1100:1400:100", "--dwell", "0.5s",
                                                   "--allow-other-gcs"),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            pushed = False
            while proc.poll() is None:
                other.pump()
                if not pushed and (out / "raw.csv").exists():
                    rows = wait_rows(out / "raw.csv", lambda rs: float(rs[-1]["pwm_us"]) >= 1200)
                    assert rows
                    other.conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_MOTOR_TEST, 0, 1,
                                                     mav.MOTOR_TEST_THROTTLE_PWM, 1900, 5, 1, 0, 0)
                    pushed = True
                time.sleep(0.02)
            assert proc.returncode == 0, proc.stderr.read()
        finally:
            other.close()
        plant.stop()
        denied = events(plant, "denied-not-owner")
        assert pushed and denied and denied[0]["src"][0] == 254 and denied[0]["owner"][0] == 255
        assert max(p for _, p in motor1_outputs(plant)) <= 1400  # the plan's top, never the other's 1900
    meta = read_rawcsv(out / "raw.csv").meta
    assert meta["parameters"]["allow_other_gcs"] is True
    assert "system 254" in meta["board"]["other_ground_stations"]["seen"][0]


def test_two_calibrates_on_one_board(tmp_path):
    """A second calibrate (the same system id, another connection) refuses at its preflight and touches
    nothing; the first completes unharmed."""
    with start_plant(*SCALE, *PLANT_ARGS, speed=SPEED) as plant:
        first_out, second_out = tmp_path / "first", tmp_path / "second"
        first = subprocess.Popen(calibrate_argv(plant, first_out, "--pwm", "1100:1700:50", "--dwell", "2s"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_rows(first_out / "raw.csv", lambda rs: float(rs[-1]["pwm_us"]) >= 1100)
            second = subprocess.run(calibrate_argv(plant, second_out, "--pwm", "1100:1200:100"),
                                    capture_output=True, text=True, timeout=60)
            _, err = first.communicate(timeout=120)
        finally:
            if first.poll() is None:
                first.kill()
        assert second.returncode == 1 and "another ground station is on the link" in second.stderr
        assert first.returncode == 0, err
    raw = read_rawcsv(first_out / "raw.csv")
    assert raw.stop["reason"] == "completed" and "dwell" in set(raw.columns["phase"])


@pytest.mark.parametrize("flag", ["--motor-timeout 600", "--motor-timeout -1", "--motor-timeout nan",
                                  "--motor-timeout 2s"])
def test_dry_run_refuses_what_the_real_run_refuses(flag, capsys):
    from benchtool.cli import calibrate

    assert calibrate.main(["--dry-run", *flag.split()]) == 2
    assert "--motor-timeout" in capsys.readouterr().err


def test_a_failed_run_leaves_no_empty_folder(tmp_path):
    out = tmp_path / "a" / "b"
    proc = subprocess.run([sys.executable, "-m", "benchtool", "calibrate", "--board", "tcp:127.0.0.1:9",
                           "--scale", "loop://", "--scale-protocol", "mt-sics", "--yes", "--out", str(out),
                           "--heartbeat-timeout", "0.5"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert not (tmp_path / "a").exists()


def test_a_board_watching_another_gcs_system_is_refused(tmp_path):
    """SYSID_MYGCS 254: the board's failsafe would never see benchtool's heartbeat (it sends as 255)."""
    from benchtool.devices.board import MavlinkBoard

    with start_plant(*SCALE, *PLANT_ARGS, speed=SPEED) as plant:
        other = MavlinkBoard(plant.mavlink_url)
        other.connect()
        other.set_param("SYSID_MYGCS", 254)
        other.close()
        proc = run_calibrate(plant, tmp_path / "sysid", "--pwm", "1100:1200:100")
        assert proc.returncode == 1
        assert "SYSID_MYGCS is 254 but this host sends as system 255" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0
        assert not any(p > PWM_MIN for _, p in motor1_outputs(plant))


def test_a_hung_sweep_loop_is_stopped_by_the_motor_test_timeout(tmp_path, monkeypatch):
    """The host's main loop hangs (here: writing a row blocks for 2 s of wall time) while its receive thread
    keeps heartbeating, so the board's failsafe sees a live host: the motor test's own timeout (1 s after the
    last keep-alive) stops the motor."""
    from benchtool.cli import calibrate
    from benchtool.records import rawcsv

    real_row = rawcsv.RawCsvWriter.row
    hung = {"done": False}

    def row(self, **values):
        if float(values.get("pwm_us", 0)) >= 1300 and not hung["done"]:
            hung["done"] = True
            time.sleep(2.0)
        return real_row(self, **values)

    monkeypatch.setattr(rawcsv.RawCsvWriter, "row", row)
    with start_plant(*SCALE, *PLANT_ARGS, speed=SPEED) as plant:
        out = tmp_path / "hung"
        calibrate.main(["--board", plant.mavlink_url, "--scale", plant.scale_port, "--scale-protocol",
                        "mt-sics", "--pwm", "1100:1400:100", "--dwell", "0.5s", "--yes", "--out", str(out),
                        "--scale-store", str(tmp_path / "s.json")])
        plant.stop()
        records = plant.records()
    assert hung["done"]
    timeouts = [r for r in records if r["kind"] == "outputs" and r["reason"] == "motor-test-timeout"]
    assert timeouts, "the motor test never timed out"
    t_stop = timeouts[0]["t_s"]
    keepalives = [r["t_s"] for r in records if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"
                  and r["fields"]["command"] == mav.MAV_CMD_DO_MOTOR_TEST and r["t_s"] <= t_stop]
    assert t_stop - keepalives[-1] <= 1.0 + 0.01  # --motor-timeout 1 s after the last keep-alive
    assert timeouts[0]["pwm_us"][:4] == [PWM_MIN] * 4
    print(f"hung loop: motor at minimum {t_stop - keepalives[-1]:.3f} s after the last keep-alive")
