"""UDP, pty, signing, replay, bad input and clean stops, each against a real plant process."""

from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.plant.launcher import start_plant

from .conftest import M, board_ms, command, connect, recv, wait_board

KEY = bytes(range(32))


def _param_read(conn, name: bytes):
    conn.mav.param_request_read_send(1, 1, name, -1)
    return recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == name.decode())


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_udpin_answers_the_client_that_wrote_to_it():
    with start_plant(speed=5.0, mavlink="udpin:127.0.0.1:0") as plant:
        assert plant.mavlink_url.startswith("udpout:127.0.0.1:")
        conn = connect(plant.mavlink_url)
        assert _param_read(conn, b"ETC_LOOP_HZ").param_value == 50
        conn.close()


def test_udpout_sends_to_a_listening_client():
    port = _free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    try:
        with start_plant(speed=5.0, mavlink=f"udpout:127.0.0.1:{port}") as plant:
            assert plant.mavlink_url == f"udpin:127.0.0.1:{port}"
            assert conn.wait_heartbeat(timeout=10) is not None
            assert _param_read(conn, b"MOT_PWM_MIN").param_value == 1000
    finally:
        conn.close()


def test_mavlink_pty_is_a_serial_board():
    with start_plant("--mavlink-pty", speed=5.0, mavlink=None) as plant:
        assert plant.mavlink_pty and plant.mavlink_url == plant.mavlink_pty
        conn = connect(plant.mavlink_url, baud=115200)
        assert _param_read(conn, b"ETC_RULE").param_type == M.MAV_PARAM_TYPE_INT32
        conn.close()


def test_signed_board_ignores_an_unsigned_arm_and_obeys_a_signed_one():
    with start_plant("--signing-key", KEY.hex(), speed=5.0) as plant:
        plain = connect(plant.mavlink_url)  # pymavlink reads signed frames without a key
        plain.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        t = board_ms(recv(plain, "ATTITUDE"))
        msgs = wait_board(plain, t + 1500, collect=("COMMAND_ACK", "HEARTBEAT"))
        assert not [m for m in msgs if m.get_type() == "COMMAND_ACK"]
        assert all(
            not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for m in msgs if m.get_type() == "HEARTBEAT"
        )
        plain.close()
        signed = connect(plant.mavlink_url)
        signed.setup_signing(KEY, sign_outgoing=True)
        assert command(signed, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        hb = recv(signed, "HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb._signed  # the board signs what it sends
        records = plant.records()
        signed.close()
    arms = [r for r in records if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"]
    assert arms[0]["ignored"] == "unsigned" and arms[0]["signed"] is False
    assert arms[-1]["signed"] is True and "ignored" not in arms[-1]


def _write_tlog(path, n: int = 120) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    frames = []
    with path.open("wb") as f:
        for i in range(n):
            if i % 10 == 0:
                msg = mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 81, 0, 3)
            else:
                msg = mav.attitude_encode(i * 20, 0.001 * i, -0.002 * i, 0.5, 0.1, 0.0, 0.0)
            buf = bytes(msg.pack(mav))
            mav.seq = (mav.seq + 1) % 256
            frames.append(buf)
            f.write(struct.pack(">Q", 1_700_000_000_000_000 + i * 20_000) + buf)
    return frames


def test_replayed_tlog_reaches_the_client_message_for_message(tmp_path):
    log = tmp_path / "flight.tlog"
    frames = _write_tlog(log)
    with start_plant("--replay", str(log), speed=4.0) as plant:
        conn = mavutil.mavlink_connection(plant.mavlink_url, source_system=255)
        got = []
        while len(got) < len(frames):
            msg = conn.recv_match(blocking=True, timeout=10)
            assert msg is not None, f"replay stalled after {len(got)} messages"
            got.append(bytes(msg.get_msgbuf()))
        plant.stop()  # the record is complete once the plant has ended
        records = plant.records()
        conn.close()
    assert got == frames
    ev = {r["what"]: r for r in records if r["kind"] == "event" and r["what"].startswith("replay-")}
    # original timing: the last frame went out 119 x 20 ms of board time after the first
    assert ev["replay-end"]["t_s"] - ev["replay-start"]["t_s"] == pytest.approx(
        (len(frames) - 1) * 0.02, abs=1e-6
    )


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "benchtool", "plant", *args],
        capture_output=True,
        text=True,
        timeout=30,
        stdin=subprocess.DEVNULL,
    )


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        r = _cli("--mavlink", f"tcpin:127.0.0.1:{busy.getsockname()[1]}")
    finally:
        busy.close()
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "in use" in r.stderr
    r = _cli("--scale-pty", "--scale-protocol", "ohaus")
    assert r.returncode == 2 and "ohaus" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    (tmp_path / "junk.tlog").write_text("not a log\n")
    r = _cli("--replay", str(tmp_path / "junk.tlog"))
    assert r.returncode == 2 and "tlog" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sigterm_stops_cleanly_motors_to_minimum_and_the_port_closes():
    with start_plant(speed=5.0) as plant:
        conn = connect(plant.mavlink_url)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo3_raw != 1000)
        plant.proc.send_signal(signal.SIGTERM)
        assert plant.proc.wait(10) == 0
        records = plant.records()
        conn.close()
        port = int(plant.mavlink_url.rsplit(":", 1)[1])
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
    last_out = [r for r in records if r["kind"] == "outputs"][-1]
    assert last_out["reason"] == "shutdown" and last_out["pwm_us"][:4] == [1000] * 4
    assert records[-1]["kind"] == "end"


def test_a_fault_at_zero_precedes_the_first_heartbeat_on_a_pty():
    with start_plant("--mavlink-pty", "--fault", "heartbeat-stop@0", speed=5.0, mavlink=None) as plant:
        conn = mavutil.mavlink_connection(plant.mavlink_url, source_system=255)
        msgs = wait_board(conn, 2500, collect=("HEARTBEAT", "ATTITUDE"))
        conn.close()
    assert not [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert [m for m in msgs if m.get_type() == "ATTITUDE"]
