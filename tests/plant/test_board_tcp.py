"""The board over TCP with plain pymavlink: heartbeats, parameters, commands, motor test, the step."""

from __future__ import annotations

import math
import struct

import pytest

from benchtool.plant.launcher import start_plant
from benchtool.protocols import board_contract as bc

from .conftest import M, board_ms, command, connect, euler_quat, recv, wait_board


@pytest.fixture(scope="module")
def plant():
    with start_plant(speed=10.0) as p:
        yield p


@pytest.fixture(scope="module")
def conn(plant):
    c = connect(plant.mavlink_url)
    yield c
    c.close()


def test_ready_line_names_a_free_tcp_port(plant):
    assert plant.mavlink_url.startswith("tcp:127.0.0.1:")
    assert int(plant.mavlink_url.rsplit(":", 1)[1]) > 0
    assert plant.describe()["J_roll_kgm2"] == pytest.approx(0.0145)


def test_heartbeat_is_a_disarmed_ardupilot_quadrotor_at_1hz_of_board_time(conn):
    beats = []
    times = []
    while len(beats) < 4:
        msg = recv(conn, ["HEARTBEAT", "SYSTEM_TIME"])
        if msg.get_type() == "SYSTEM_TIME":
            times.append(msg.time_boot_ms)
        elif times:
            beats.append((times[-1], msg))
    hb = beats[-1][1]
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # SYSTEM_TIME and HEARTBEAT are both 1 Hz streams: consecutive ones are 1000 ms of board time apart
    gaps = [b[0] - a[0] for a, b in zip(beats, beats[1:])]
    assert all(g == 1000 for g in gaps), gaps


def test_attitude_streams_at_50hz_of_board_time(conn):
    first = recv(conn, "ATTITUDE")
    msgs = wait_board(conn, first.time_boot_ms + 1000, collect=("ATTITUDE", "ATTITUDE_QUATERNION"))
    att = [m for m in msgs if m.get_type() == "ATTITUDE" and m.time_boot_ms <= first.time_boot_ms + 1000]
    assert len(att) == 50
    q = [m for m in msgs if m.get_type() == "ATTITUDE_QUATERNION"][-1]
    assert q.q1**2 + q.q2**2 + q.q3**2 + q.q4**2 == pytest.approx(1.0, abs=1e-6)


def test_every_parameter_is_listed_and_round_trips(conn):
    conn.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < len(bc.ALL_PARAMS):
        m = recv(conn, "PARAM_VALUE")
        got[m.param_id] = m
    assert set(got) == {p.name for p in bc.ALL_PARAMS}
    for p in bc.ALL_PARAMS:
        m = got[p.name]
        assert m.param_count == len(bc.ALL_PARAMS)
        assert m.param_index == bc.ALL_PARAMS.index(p)
        expect_type = M.MAV_PARAM_TYPE_INT32 if p.integer else M.MAV_PARAM_TYPE_REAL32
        assert m.param_type == expect_type
        if p.name != "SR0_EXTRA1":  # follows --attitude-rate
            assert m.param_value == pytest.approx(struct.unpack("<f", struct.pack("<f", p.default))[0])
    conn.mav.param_set_send(1, 1, b"ETC_ALPHA", 0.05, M.MAV_PARAM_TYPE_REAL32)
    m = recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "ETC_ALPHA")
    assert m.param_value == pytest.approx(0.05)
    conn.mav.param_request_read_send(1, 1, b"ETC_ALPHA", -1)
    m = recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "ETC_ALPHA")
    assert m.param_value == pytest.approx(0.05)
    # out of range: refused, the old value comes back
    conn.mav.param_set_send(1, 1, b"ETC_R_PHI", 7.0, M.MAV_PARAM_TYPE_REAL32)
    m = recv(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "ETC_R_PHI")
    assert m.param_value == pytest.approx(0.5)


def test_set_message_interval_changes_a_stream_and_unknown_commands_are_unsupported(conn):
    ack = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 100000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    first = recv(conn, "SERVO_OUTPUT_RAW")
    t0 = board_ms(first)
    msgs = wait_board(conn, t0 + 1000, collect=("SERVO_OUTPUT_RAW",))
    n = sum(1 for m in msgs if t0 < board_ms(m) <= t0 + 1000)
    assert n == 10
    assert command(conn, M.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == M.MAV_RESULT_UNSUPPORTED
    ack = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_do_set_servo_drives_aux_outputs_and_refuses_motors(conn):
    assert command(conn, M.MAV_CMD_DO_SET_SERVO, 6, 1700).result == M.MAV_RESULT_ACCEPTED
    recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo6_raw == 1700)
    assert command(conn, M.MAV_CMD_DO_SET_SERVO, 2, 1700).result == M.MAV_RESULT_FAILED


def test_motor_test_stops_at_its_timeout_and_a_resend_restarts_the_timer():
    with start_plant(speed=10.0) as plant:
        conn = connect(plant.mavlink_url)
        # motor 2 is test motor B: output 4 on the default quad X, as on ArduCopter
        ack = command(conn, M.MAV_CMD_DO_MOTOR_TEST, 2, M.MOTOR_TEST_THROTTLE_PWM, 1300, 2.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        on = recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo4_raw == 1300)
        assert (on.servo1_raw, on.servo2_raw, on.servo3_raw) == (1000, 1000, 1000)
        hb = recv(conn, "HEARTBEAT")
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # ArduCopter: a motor test arms the motors
        # re-send after ~1 s of board time with a new value: the 2 s restart from there
        wait_board(conn, board_ms(on) + 1000)
        ack = command(conn, M.MAV_CMD_DO_MOTOR_TEST, 2, M.MOTOR_TEST_THROTTLE_PWM, 1400, 2.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo4_raw == 1400)
        off = recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo4_raw == 1000, timeout_s=20)
        records = plant.records()
        conn.close()
    cmds = [
        r
        for r in records
        if r["kind"] == "rx"
        and r["msg"] == "COMMAND_LONG"
        and r["fields"]["command"] == M.MAV_CMD_DO_MOTOR_TEST
    ]
    assert len(cmds) == 2
    resend_t = cmds[1]["t_s"]
    stop = [r for r in records if r["kind"] == "outputs" and r["reason"] == "motor-test-timeout"]
    assert len(stop) == 1
    assert stop[0]["pwm_us"][:4] == [1000, 1000, 1000, 1000]
    assert stop[0]["t_s"] - resend_t == pytest.approx(2.0, abs=0.01)
    assert board_ms(off) / 1000.0 - stop[0]["t_s"] < 0.5


def _roll_after(conn, ref_deg: float, duration_ms: int):
    conn.mav.set_attitude_target_send(0, 1, 1, 0b111, euler_quat(math.radians(ref_deg)), 0, 0, 0, 0.5)
    start = recv(conn, "ATTITUDE")
    msgs = wait_board(conn, start.time_boot_ms + duration_ms, collect=("ATTITUDE", "ATTITUDE_TARGET"))
    return start.time_boot_ms, msgs


def test_a_minus_45_to_plus_45_step_settles_on_the_stand():
    with start_plant(speed=10.0) as plant:
        conn = connect(plant.mavlink_url)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        _roll_after(conn, -45.0, 4000)
        t0, msgs = _roll_after(conn, 45.0, 5000)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
        conn.close()
    att = [(m.time_boot_ms - t0, math.degrees(m.roll)) for m in msgs if m.get_type() == "ATTITUDE"]
    target = [m for m in msgs if m.get_type() == "ATTITUDE_TARGET"][-1]
    assert math.degrees(2 * math.atan2(target.q[1], target.q[0])) == pytest.approx(45.0, abs=1e-3)
    # started near -45, crossed 0, and from 3 s on stays within 5 degrees of +45
    assert att[0][1] < -35.0
    late = [r for t, r in att if t >= 3000]
    assert late and all(abs(r - 45.0) < 5.0 for r in late), (min(late), max(late))


def test_command_int_and_autopilot_version(conn):
    conn.mav.command_int_send(1, 1, 0, M.MAV_CMD_DO_SET_SERVO, 0, 0, 7, 1234, 0, 0, 0, 0, 0)
    ack = recv(conn, "COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_SERVO)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    recv(conn, "SERVO_OUTPUT_RAW", cond=lambda m: m.servo7_raw == 1234)
    assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    ver = recv(conn, "AUTOPILOT_VERSION")
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
