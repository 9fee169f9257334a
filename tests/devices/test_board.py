"""MavlinkBoard against a pymavlink-encoded fake board over loopback TCP."""

from __future__ import annotations

import pytest
from fakeboard_mavlink import FakeBoard
from pymavlink.dialects.v20 import ardupilotmega as mav

from benchtool.devices.board import BoardError, MavlinkBoard, NoHeartbeat, ParamError


@pytest.fixture
def board(fake, tmp_path):
    b = MavlinkBoard(fake.url, tlog_path=tmp_path / "x.tlog")
    b.connect(heartbeat_timeout_s=3)
    yield b
    b.close()


def test_board_time_params_battery(board, fake, tmp_path):
    assert board.target_system == 1
    board.wait_message("SYSTEM_TIME")  # the heartbeat carries no time: the next message does
    t0 = board.board_time_s
    assert t0 >= 1.0  # fake boots at 1000 ms
    reached = board.wait_board_time(t0 + 0.5)
    assert reached >= t0 + 0.5
    assert board.get_param("MOT_PWM_MIN") == 1100.0
    assert board.set_param("ETC_CT", 0.0071) == pytest.approx(0.0071, rel=1e-6)
    assert fake.params["ETC_CT"] == pytest.approx(0.0071, rel=1e-6)
    assert board.set_param("MOT_PWM_MIN", 1050) == 1050.0
    with pytest.raises(ParamError):
        board.get_param("NO_SUCH_PARAM", timeout_s=0.6)
    allp = board.fetch_all_params(timeout_s=3)
    assert set(allp) == set(fake.params)
    board.wait_message("SYS_STATUS")
    v, a = board.battery()
    assert (v, a) == pytest.approx((22.2, 12.34))
    assert board.heartbeat_age_s < 1.0 and board.heartbeat_age_wall_s < 1.0


def test_motor_test_and_stop(board, fake):
    board.motor_test(2, 1400, timeout_s=1.5, wait_ack=True)
    board.stop_motors()
    board.wait_board_time(board.board_time_s + 0.2)
    tests = [p for _, c, p in fake.commands if c == mav.MAV_CMD_DO_MOTOR_TEST]
    assert tests[0][:4] == [2, mav.MOTOR_TEST_THROTTLE_PWM, 1400, 1.5]
    stopped = {int(p[0]) for p in tests[1:] if p[2] == 1000}  # MOT_PWM_MIN never read: default 1000
    assert {1, 2, 3, 4} <= stopped
    # the order (docstring of stop_motors): a disarm first, one amid the per-motor stops (before the pulse
    # that ends the test), the end-of-test pulse, and a disarm last
    order = []
    for _, c, p in fake.commands:
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 0:
            order.append("disarm")
        elif c == mav.MAV_CMD_DO_MOTOR_TEST and p[2] == 1000:
            order.append("min")
        elif c == mav.MAV_CMD_DO_MOTOR_TEST and p[2] == 0:
            order.append("end")
    assert order == ["disarm"] + ["min"] * 8 + ["disarm", "end", "disarm"], order


def test_message_interval_fallback(fake):
    fake.accept_interval = False
    b = MavlinkBoard(fake.url)
    b.connect(3)
    try:
        assert b.set_message_interval("ATTITUDE", 25) == "SR0_EXTRA1"
        assert fake.params["SR0_EXTRA1"] == 25
    finally:
        b.close()


def test_no_heartbeat():
    fb = FakeBoard(heartbeat=False)
    try:
        with pytest.raises(NoHeartbeat, match="no heartbeat"):
            MavlinkBoard(fb.url).connect(heartbeat_timeout_s=0.5)
    finally:
        fb.close()


def test_bad_signing_key_opens_no_port(fake):
    with pytest.raises(BoardError, match="32 bytes"):
        MavlinkBoard(fake.url, signing_key=b"short").connect(heartbeat_timeout_s=1)
    b = MavlinkBoard(fake.url)  # the fake accepts one connection: the bad key must not have taken it
    b.connect(heartbeat_timeout_s=3)
    assert b.target_system == 1
    b.close()


def test_unwritable_tlog_closes_the_link(fake, tmp_path):
    b = MavlinkBoard(fake.url, tlog_path=tmp_path / "no-such-folder" / "x.tlog")
    with pytest.raises(FileNotFoundError):
        b.connect(heartbeat_timeout_s=1)
    assert b._conn is None  # the port is closed, not left open behind the error
