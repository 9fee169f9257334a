"""Fault scenarios, RC override with its timeout, the event message, and the scale pty."""

from __future__ import annotations

import math
import re
import time

import pytest
import serial

from benchtool.plant.launcher import start_plant
from benchtool.protocols import board_contract as bc

from .conftest import M, board_ms, command, connect, euler_quat, recv, wait_board

SPEED = 10.0


def _stream(conn, until_ms: int):
    """(board ms of the latest stamped message, message) for everything until board time until_ms."""
    out, last = [], 0
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        if hasattr(msg, "time_boot_ms") or hasattr(msg, "time_usec"):
            last = board_ms(msg)
        out.append((last, msg))
        if msg.get_type() == "ATTITUDE" and last > until_ms:
            return out
    pytest.fail("board time stalled")


def test_heartbeat_stop_stops_only_the_heartbeat():
    with start_plant("--wait-client", "--fault", "heartbeat-stop@3", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        msgs = _stream(conn, 5500)
        conn.close()
    beats = [t for t, m in msgs if m.get_type() == "HEARTBEAT"]
    assert beats and max(beats) < 3000  # the beat at 2 s arrived, none after 3 s
    assert any(t > 5000 for t, m in msgs if m.get_type() == "ATTITUDE")


def test_link_drop_silences_the_link_for_its_duration():
    with start_plant("--wait-client", "--fault", "link-drop@2+1", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        msgs = _stream(conn, 4000)
        conn.close()
    att = [m.time_boot_ms for _, m in msgs if m.get_type() == "ATTITUDE"]
    assert not [t for t in att if 2000 <= t < 3000]
    assert [t for t in att if 1900 <= t < 2000] and [t for t in att if 3000 <= t < 3100]


def test_battery_collapse_drops_the_reported_voltage():
    with start_plant("--wait-client", "--fault", "battery-collapse@2.5", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        msgs = _stream(conn, 4000)
        conn.close()
    volts = [(t, m.voltage_battery / 1000.0) for t, m in msgs if m.get_type() == "SYS_STATUS"]
    before = [v for t, v in volts if t < 2500]
    after = [v for t, v in volts if t > 2600]
    assert before and after
    assert min(before) > 12.3  # a full 3S pack at rest
    assert max(after) < 10.8  # 3 % charge: about 3.5 V a cell
    texts = [m.text for _, m in msgs if m.get_type() == "STATUSTEXT"]
    assert any("Battery" in t for t in texts)


def test_motor_failure_lets_the_stand_fall_to_the_other_motors_side():
    with start_plant("--wait-client", "--fault", "motor-fail@2.5:3", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        msgs = _stream(conn, 4500)
        conn.close()
    before = [math.degrees(m.roll) for t, m in msgs if m.get_type() == "ATTITUDE" and t < 2500]
    after = [math.degrees(m.roll) for t, m in msgs if m.get_type() == "ATTITUDE" and t > 4000]
    assert max(abs(r) for r in before) < 5.0
    assert max(after) < -30.0  # motor 4 alone rolls it negative (tau_x = d (F3 - F4))


def test_rc_override_sets_the_reference_and_times_out_to_level():
    with start_plant("--wait-client", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        conn.mav.param_set_send(1, 1, b"RC_OVERRIDE_TIME", 1.0, M.MAV_PARAM_TYPE_REAL32)
        recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "RC_OVERRIDE_TIME")
        conn.mav.rc_channels_override_send(1, 1, 2000, 65535, 65535, 65535, 65535, 65535, 65535, 65535)

        def roll_of(m):
            return math.degrees(2 * math.atan2(m.q[1], m.q[0]))

        tgt = recv(conn, "ATTITUDE_TARGET", cond=lambda m: abs(roll_of(m) - 45.0) < 1e-3)
        back = recv(conn, "ATTITUDE_TARGET", cond=lambda m: abs(roll_of(m)) < 1e-6)
        records = plant.records()
        conn.close()
    rx = [r for r in records if r["kind"] == "rx" and r["msg"] == "RC_CHANNELS_OVERRIDE"][0]
    timeout = [r for r in records if r["kind"] == "event" and r["what"] == "rc-override-timeout"][0]
    assert timeout["t_s"] - rx["t_s"] == pytest.approx(1.0, abs=1e-6)
    assert rx["t_s"] * 1000 <= tgt.time_boot_ms < back.time_boot_ms
    assert back.time_boot_ms / 1000 - timeout["t_s"] < 0.05


def test_event_message_at_every_sample_while_armed_and_its_update_count():
    with start_plant("--wait-client", speed=SPEED) as plant:
        conn = connect(plant.mavlink_url)
        wait_board(conn, 1500)
        assert conn.recv_match(type="DEBUG_FLOAT_ARRAY", blocking=False) is None  # disarmed: no controller
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        first = recv(conn, "DEBUG_FLOAT_ARRAY")
        msgs = wait_board(conn, board_ms(first) + 1000, collect=("DEBUG_FLOAT_ARRAY",))
        ev = [m for m in msgs if board_ms(m) <= board_ms(first) + 1000]
        assert len(ev) == 50 and all(m.name == bc.EVENT_NAME and m.array_id == 0 for m in ev)
        idx = bc.EVENT_INDEX
        assert all(m.data[idx["updated"]] == 1.0 for m in ev)  # periodic: every sample updates
        samples = [m.data[idx["sample"]] for m in ev]
        assert samples == [samples[0] + i for i in range(50)]
        # the heuristic rule (3.18) during a step: fewer updates, and the flags add up to the counter
        conn.mav.param_set_send(1, 1, b"ETC_RULE", float(bc.RuleCode.HEURISTIC), M.MAV_PARAM_TYPE_INT32)
        recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "ETC_RULE" and m.param_value == 4)
        conn.mav.set_attitude_target_send(0, 1, 1, 0b111, euler_quat(math.radians(30)), 0, 0, 0, 0.5)
        start = recv(conn, "DEBUG_FLOAT_ARRAY", cond=lambda m: m.array_id == int(bc.RuleCode.HEURISTIC))
        msgs = wait_board(conn, board_ms(start) + 3000, collect=("DEBUG_FLOAT_ARRAY",))
        conn.close()
    ev = [start] + msgs
    assert all(m.array_id == int(bc.RuleCode.HEURISTIC) for m in ev)
    flags = sum(m.data[idx["updated"]] for m in ev[1:])
    assert flags == ev[-1].data[idx["updates"]] - ev[0].data[idx["updates"]]
    assert 0 < flags < 0.8 * (len(ev) - 1)
    assert any(abs(m.data[idx["tau_x"]]) > 0.05 for m in ev)


_SICS_WEIGHT = re.compile(rb"^S [SD] +-?[0-9.]+ g\r\n$")


def _ask(port, cmd: bytes, *, line: bool = True, wait_s: float = 0.3) -> bytes:
    """Write a command; with line=True read up to the first CRLF (at most 3 s of wall time), otherwise
    whatever arrives within wait_s."""
    port.reset_input_buffer()
    port.write(cmd)
    if not line:
        time.sleep(wait_s)
        return port.read(port.in_waiting)
    out = b""
    deadline = time.monotonic() + 3.0
    while not out.endswith(b"\r\n") and time.monotonic() < deadline:
        out += port.read(1)
    return out


def test_scale_pty_answers_mt_sics_and_its_faults():
    with start_plant(
        "--wait-client",
        "--fault",
        "scale-silent@4+3",
        "--fault",
        "scale-garbage@9",
        speed=4.0,
        scale_protocol="mt-sics",
    ) as plant:
        conn = connect(plant.mavlink_url)
        port = serial.serial_for_url(plant.scale_port, baudrate=9600, timeout=2.0)
        try:
            reply = _ask(port, b"SI\r\n")
            assert _SICS_WEIGHT.match(reply), reply
            grams = float(reply.split()[2])
            assert grams == pytest.approx(plant.describe()["thrust_stand"]["rig_mass_g"], abs=1.0)
            assert _ask(port, b"Z\r\n") == b"Z A\r\n"
            wait_board(conn, 4300)
            assert _ask(port, b"SI\r\n", line=False) == b""
            wait_board(conn, 7300)
            assert _SICS_WEIGHT.match(_ask(port, b"SI\r\n"))
            wait_board(conn, 9300)
            port.reset_input_buffer()
            port.write(b"SI\r\n")
            junk = port.read(8)  # waits up to the port's 2 s timeout for the garbled answer
            assert junk and not _SICS_WEIGHT.match(junk)
        finally:
            port.close()
            conn.close()


def test_motor_test_thrust_reaches_the_scale_as_the_declared_truth_says():
    with start_plant("--wait-client", "--stand-motor", "2", speed=4.0, scale_protocol="mt-sics") as plant:
        truth = plant.describe()
        conn = connect(plant.mavlink_url)
        port = serial.serial_for_url(plant.scale_port, baudrate=9600, timeout=0.5)
        try:
            # output 2 (--stand-motor) is test motor C (3) of the default quad X
            ack = command(conn, M.MAV_CMD_DO_MOTOR_TEST, 3, M.MOTOR_TEST_THROTTLE_PWM, 1400, 10.0)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            on = recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo2_raw == 1400)
            wait_board(conn, board_ms(on) + 1000)  # 33 motor lag constants
            volts = recv(conn, "SYS_STATUS").voltage_battery / 1000.0
            reply = _ask(port, b"SI\r\n")
        finally:
            port.close()
            conn.close()
    assert _SICS_WEIGHT.match(reply), reply
    grams = float(reply.split()[2])
    m = truth["airframe"]["motors"]
    c_T = m["cT_ref_N_per_us"] * (1 + m["cT_per_volt"] * (volts - m["cT_ref_voltage_V"]))
    thrust_g = truth["motor_gain"][1] * c_T * 400.0 / 9.80665 * 1000.0
    stand = truth["thrust_stand"]
    assert stand["motor"] == 2
    assert grams == pytest.approx(stand["rig_mass_g"] + stand["lever_ratio"] * thrust_g, rel=0.005)


@pytest.mark.parametrize(
    "protocol, ask",
    [("hx711-lines", b""), ("a-and-d", b"Q\r\n"), ("sartorius", b"\x1bP\r\n"), ("mt-sics", b"S\r\n")],
)
def test_every_scale_protocol_is_wired_to_the_stand(protocol, ask):
    with start_plant(speed=2.0, scale_protocol=protocol) as plant:
        rig_g = plant.describe()["thrust_stand"]["rig_mass_g"]
        port = serial.serial_for_url(plant.scale_port, baudrate=9600, timeout=2.0)
        try:
            port.reset_input_buffer()
            port.write(ask)
            line = port.read_until(b"\n")
            if protocol == "hx711-lines":  # a stream: the first line may be cut by the buffer reset
                line = port.read_until(b"\n")
        finally:
            port.close()
    numbers = [float(x) for x in re.findall(rb"[-+]?\d+\.\d+", line)]
    assert line.endswith(b"\r\n") and numbers, line
    assert numbers[-1] == pytest.approx(rig_g, abs=1.0)
