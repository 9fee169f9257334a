"""MavlinkBoard against the replay plant: signing, the tlog, stream rates, and what the plant received
(its --record) for attitude targets, RC overrides, motor tests and the stop."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from benchtool.devices.board import MavlinkBoard, NoHeartbeat, ParamError
from benchtool.plant.launcher import start_plant

KEY = bytes(range(32))


def rx(plant, msg: str) -> list[dict]:
    return [r["fields"] for r in plant.records()
            if r["kind"] == "rx" and r["msg"] == msg and not r.get("ignored")]


def test_signed_link_tlog_and_commands(tmp_path):
    with start_plant("--signing-key", KEY.hex(), "--wait-client", speed=5) as plant:
        tlog = tmp_path / "b.tlog"
        b = MavlinkBoard(plant.mavlink_url, signing_key=KEY, tlog_path=tlog)
        b.connect(heartbeat_timeout_s=5)
        try:
            assert b.get_param("MOT_PWM_MIN") == 1000.0
            assert b.set_param("ETC_CT", 0.00701) == pytest.approx(0.00701, rel=1e-6)
            assert b.set_message_interval("SYS_STATUS", 10) == "interval"
            b.send_attitude_target(roll=0.3, pitch=0.0, yaw=0.0, thrust=0.4)
            b.send_attitude_target((0.0, 0.0, math.sin(0.25), math.cos(0.25)))
            b.rc_override({3: 1200})
            b.motor_test(2, 1150, timeout_s=1.0, wait_ack=True)
            assert b.stop_motors() == []
            b.wait_board_time(b.board_time_s + 0.5)
        finally:
            b.close()
        sat = rx(plant, "SET_ATTITUDE_TARGET")
        assert sat[0]["q"] == pytest.approx([math.cos(0.15), math.sin(0.15), 0, 0], abs=1e-6)  # w, x, y, z
        assert sat[1]["q"] == pytest.approx([math.cos(0.25), 0, 0, math.sin(0.25)], abs=1e-6)
        assert sat[0]["thrust"] == pytest.approx(0.4)
        rc = rx(plant, "RC_CHANNELS_OVERRIDE")
        assert rc[0]["chan3_raw"] == 1200 and rc[0]["chan1_raw"] == 65535
        assert rc[-1]["chan1_raw"] == 0  # released by stop_motors
        tests = [(f["param1"], f["param3"]) for f in rx(plant, "COMMAND_LONG") if f["command"] == 209]
        assert tests[0] == (2, 1150) and {(m, 1000.0) for m in (1, 2, 3, 4)} <= set(tests[1:])
        outs = [r["pwm_us"] for r in plant.records() if r["kind"] == "outputs"]
        assert outs[-1][:4] == [1000, 1000, 1000, 1000]
    # the tlog holds what was received, readable by pymavlink
    log = mavutil.mavlink_connection(str(tlog))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "PARAM_VALUE", "COMMAND_ACK"} <= types


def test_unsigned_is_ignored_by_a_signing_board():
    with start_plant("--signing-key", KEY.hex(), "--wait-client", speed=5) as plant:
        b = MavlinkBoard(plant.mavlink_url)
        b.connect(heartbeat_timeout_s=5)  # heartbeats flow either way
        try:
            with pytest.raises(ParamError):
                b.get_param("MOT_PWM_MIN", timeout_s=0.6)
        finally:
            b.close()


def test_connect_refused_is_a_clear_error():
    with pytest.raises(Exception, match="cannot open board link|no heartbeat") as e:
        MavlinkBoard("tcp:127.0.0.1:9").connect(heartbeat_timeout_s=0.5)
    assert isinstance(e.value, NoHeartbeat) or "cannot open" in str(e.value)
