"""benchtool against real ArduCopter firmware (SITL on the plant's physics), unchanged tools.

The truth is what the firmware outputs: the servo frames the JSON backend receives (ServoLog / the
record's "outputs" lines), stamped in board (lockstep) time, so a busy machine slows the firmware, the
physics and the tools alike and the checks stay fair.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchtool.plant.launcher import start_plant
from benchtool.plant.server import PlantConfig
from benchtool.plant.sitl.plant import SitlOptions, sitl_plant

from .conftest import hang_host, stopped_after, wait_for

pytestmark = pytest.mark.sitl

STOP_WITHIN_BOARD_S = 0.5
PWM_MIN = 1000


def benchtool(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "benchtool", *argv], capture_output=True, text=True,
                          timeout=240, **kw)


def outputs(record: Path) -> list[tuple[float, list[int]]]:
    out = []
    for line in record.read_text().splitlines():
        d = json.loads(line)
        if d["kind"] == "outputs":
            out.append((d["t_s"], d["pwm_us"]))
    return out


def test_calibrate_and_fit_against_arducopter(sitl_binary, work):
    """ArduCopter's own MAV_CMD_DO_MOTOR_TEST drives the stand motor; fit recovers the plant's c_T. The stand
    motor is on output 4, which is motor-test motor 2 (B) of the quad X: calibrate --motor 2 sweeps it and
    watches output 4 (the numbering mix-up of an output-numbered tool would sweep output 2, off the scale)."""
    with start_plant("--firmware", f"sitl:{sitl_binary}", "--stand-motor", "4", speed=10.0,
                     scale_protocol="mt-sics") as plant:
        assert plant.ready["firmware"]["kind"] == "sitl"
        assert plant.mavlink_url.startswith("tcp:127.0.0.1:")
        truth = plant.describe()
        cal = benchtool("calibrate", "--board", plant.mavlink_url, "--scale", plant.scale_port,
                        "--scale-protocol", "mt-sics", "--motor", "2", "--pwm", "1200:1500:100",
                        "--dwell", "1s", "--limit", "thrust_N<=12", "--yes", "--json", "--out", str(work))
        assert cal.returncode == 0, cal.stderr
        changes = outputs(plant.record_path)
    fit = benchtool("fit", str(work), "--window", "auto", "--battery-bins", "1", "--out", str(work),
                    "--json")
    assert fit.returncode == 0, fit.stderr
    result = json.loads((work / "calibration.json").read_text())
    # a full pack under a light load: c_T between its 12.6 V and 12.0 V values, times motor 4's gain
    by_volt = {row["voltage_V"]: row["c_T_N_per_us"] for row in truth["c_T_vs_voltage"]}
    gain = truth["motor_gain"][3]
    assert gain * by_volt[12.0] * 0.98 <= result["c_T_N_per_us"] <= gain * by_volt[12.6] * 1.02
    # the firmware drove output 4 (test order B of quad X) through the sweep, and nothing else
    driven = {pwm[3] for _, pwm in changes}
    assert {1200, 1300, 1400, 1500} <= driven
    assert all(pwm[0:3] == [PWM_MIN] * 3 for _, pwm in changes if pwm[3] > PWM_MIN)
    # the record says which motor that was, read from the firmware's own FRAME_CLASS/FRAME_TYPE
    from benchtool.records.rawcsv import read_rawcsv

    assert read_rawcsv(work / "raw.csv").meta["board"]["motor_test"] == {
        "number": 2, "letter": "B", "frame": "QUAD/X", "outputs": [4], "frame_motors": 4}


@pytest.fixture(scope="module")
def slow_sitl(sitl_binary, sitl_dir):
    """One firmware at speed 1 for the safety paths (the tools react in wall time; board time is judged)."""
    folder = sitl_dir / "sitl-safety"
    folder.mkdir()
    cfg = PlantConfig(speed=1.0, scale_pty=True, scale_protocol="mt-sics", record=str(folder / "rec.jsonl"))
    with sitl_plant(cfg, SitlOptions(binary=str(sitl_binary), workdir=str(folder / "fw"))) as plant:
        yield plant


def _start_calibrate(plant, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "benchtool", "calibrate", "--board", f"tcp:127.0.0.1:{plant.mavlink_port}",
         "--scale", plant.scale_link.path, "--scale-protocol", "mt-sics", "--motor", "1",
         "--pwm", "1300:1400:100", "--dwell", "20s", "--yes", "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _motor_running(plant, proc: subprocess.Popen) -> float | None:
    if proc.poll() is not None:
        pytest.fail(f"calibrate ended before its motor ran: {proc.stderr.read()}")
    last = plant.backend.servo.last
    return plant.physics.t_s if last is not None and last[0] > PWM_MIN else None




@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_signal_stops_the_motor_on_the_firmware(slow_sitl, work, sig):
    plant = slow_sitl
    proc = _start_calibrate(plant, work)
    try:
        wait_for(lambda: _motor_running(plant, proc), "the motor test to run")
        t_signal = plant.physics.t_s
        proc.send_signal(sig)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert stopped_after(plant, t_signal) <= STOP_WITHIN_BOARD_S, proc.stderr.read()


def test_a_lost_host_stops_the_motor(slow_sitl, work):
    """The host hangs (no GCS heartbeat, no command: the tool SIGSTOPped): ArduCopter's own motor-test
    timeout (calibrate --motor-timeout 0.5s, re-sent while the host runs) stops the motor."""
    plant = slow_sitl
    proc = _start_calibrate(plant, work, "--motor-timeout", "0.5s")  # the least calibrate takes
    # the test's own timeout after the last keep-alive (at or before the hang), checked in the firmware's
    # 400 Hz loop: 0.5 s + one loop
    assert hang_host(plant, proc, lambda: _motor_running(plant, proc)) <= 0.5 + 0.0025 + 0.002


def test_a_crossed_limit_stops_the_motor(slow_sitl, work):
    plant = slow_sitl
    proc = _start_calibrate(plant, work, "--limit", "thrust_N<=1.5")  # 1300 us gives about 2 N
    try:
        proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    rows = list(csv.DictReader(line for line in (work / "raw.csv").open() if not line.startswith("#")))
    crossed = [float(r["t_s"]) for r in rows if r["phase"] != "tare" and float(r["thrust_N"]) > 1.5]
    assert crossed, "no sample above the limit"
    assert stopped_after(plant, crossed[0]) <= STOP_WITHIN_BOARD_S


def test_the_motor_test_numbers_motors_in_test_order(slow_sitl):
    """ArduCopter ignores param 6: motor 2 is test order B, which on quad X is output 4 (not output 2).
    Each of A-D drives the output benchtool's table says (benchtool.protocols.motor_order: the plant's)."""
    from pymavlink import mavutil

    from benchtool.protocols.motor_order import motor_test_target

    plant = slow_sitl
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{plant.mavlink_port}", source_system=255)
    try:
        assert conn.wait_heartbeat(timeout=30) is not None
        for motor in (2, 1, 3, 4):
            output = motor_test_target(1, 1, motor).output  # the bench file's FRAME_CLASS 1, FRAME_TYPE 1
            assert output is not None
            t0 = plant.physics.t_s
            conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_MOTOR_TEST, 0, motor,
                                       mavutil.mavlink.MOTOR_TEST_THROTTLE_PWM, 1250, 0.3, 1,
                                       mavutil.mavlink.MOTOR_TEST_ORDER_BOARD, 0)
            i_out = output - 1

            def driven(t0=t0, i_out=i_out) -> bool:
                return any(t >= t0 and pwm[i_out] == 1250 for t, pwm in plant.backend.servo.changes)

            wait_for(driven, f"output {output} at 1250 us for motor {motor}", 30)
            assert not any(t >= t0 and pwm[i] != PWM_MIN for t, pwm in plant.backend.servo.changes
                           for i in range(4) if i != i_out), motor
            wait_for(lambda i_out=i_out: plant.backend.servo.last[i_out] == PWM_MIN, "the test's timeout", 30)
    finally:
        conn.close()


def test_the_firmwares_battery_follows_the_physics(slow_sitl):
    """The JSON interface has no battery: the plant writes the physics' pack into SIM_BATT_VOLTAGE and
    BATT_AMP_OFFSET (benchtool.plant.sitl.battery_link), so the firmware's own monitor reports the sag and
    the current of a motor test, integrates the consumed charge, and returns to idle after it."""
    from pymavlink import mavutil

    plant = slow_sitl
    m = mavutil.mavlink
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{plant.mavlink_port}", source_system=255)

    def latest(mtype: str):
        msg = None
        while (x := conn.recv_match(type=mtype, blocking=False)) is not None:
            msg = x
        return msg or conn.recv_match(type=mtype, blocking=True, timeout=10)

    def board_matches_physics() -> bool:
        s = latest("SYS_STATUS")
        return (s is not None and abs(s.voltage_battery / 1000 - plant.physics.voltage_V) < 0.03
                and abs(s.current_battery / 100 - plant.physics.current_A) < 0.2)

    try:
        assert conn.wait_heartbeat(timeout=30) is not None
        conn.mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_EXTENDED_STATUS, 10, 1)
        wait_for(board_matches_physics, "the idle pack on the board", 30)
        idle_V, consumed0 = plant.physics.voltage_V, latest("BATTERY_STATUS").current_consumed
        conn.mav.command_long_send(1, 1, m.MAV_CMD_DO_MOTOR_TEST, 0, 1, m.MOTOR_TEST_THROTTLE_PWM, 1700, 3.0,
                                   1, 0, 0)
        wait_for(lambda: plant.physics.current_A > 3.0 and board_matches_physics(), "the loaded pack", 30)
        loaded = latest("SYS_STATUS")
        assert loaded.current_battery > 300 and loaded.voltage_battery / 1000 < idle_V - 0.1  # amps, sag
        wait_for(lambda: plant.backend.servo.last[0] == PWM_MIN, "the test's timeout", 30)
        wait_for(lambda: plant.physics.current_A < 1.0 and board_matches_physics(), "the pack at rest", 30)
        assert latest("BATTERY_STATUS").current_consumed > consumed0  # the firmware integrated the current
    finally:
        conn.close()
    assert plant.battery is not None and plant.battery.updates >= 3


def test_a_silent_board_is_stopped_by_the_tool(slow_sitl, work):
    """The board falls silent (the firmware frozen: no heartbeat, board time stands still); the tool's
    watchdog stops the motor, and the firmware acts on it as soon as it runs again; if the host has closed
    its link by then, the stops may be lost with it (the firmware's socket is reset before it reads them),
    and the motor test's own timeout (0.5 s, the least calibrate takes) stops the motor instead."""
    plant = slow_sitl
    proc = _start_calibrate(plant, work, "--motor-timeout", "0.5s")
    fw = plant.firmware.proc
    try:
        wait_for(lambda: _motor_running(plant, proc), "the motor test to run")
        fw.send_signal(signal.SIGSTOP)
        time.sleep(0.05)
        t_lost = plant.physics.t_s  # board time stands still while the firmware is stopped
        wait_for(lambda: proc.poll() is not None or None, "calibrate to give up on the board", 30)
    finally:
        fw.send_signal(signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
    err = proc.stderr.read()
    # the heartbeat watchdog, or the scale's (its stream runs on the frozen board time too): a stop either way
    assert proc.returncode != 0 and ("heartbeat" in err or "scale silent" in err), err
    wait_for(lambda: stopped_after(plant, t_lost) < float("inf"), "the outputs to reach minimum", 30)
    assert stopped_after(plant, t_lost) <= 0.5 + 0.0025 + 0.002  # either way, within a firmware loop
