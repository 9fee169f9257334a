"""MavlinkBoard's public API for the procedures, against the pymavlink-encoded fake board: parameters many at
once (pipelined, only the missing asked again), the tlog swapped mid-link, listeners, message intervals."""

from __future__ import annotations

import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from benchtool.devices.board import MavlinkBoard, ParamError


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.fixture
def board(fake):
    b = MavlinkBoard(fake.url)
    b.connect(heartbeat_timeout_s=3)
    yield b
    b.close()


def _sets(fake) -> list[str]:
    return [m.param_id for m in list(fake.received) if m.get_type() == "PARAM_SET"]


def test_set_params_pipelined_and_only_the_lost_one_again(board, fake):
    fake.drop_once = {"ETC_CT"}  # its first PARAM_SET is lost
    got = board.set_params({"ETC_CT": 0.0072, "MOT_PWM_MIN": 1049.6, "BATT_CAPACITY": 3300})
    # integers go as the float of their rounded value (the fake's types: INT16, INT32), reals as REAL32
    assert got == {"ETC_CT": f32(0.0072), "MOT_PWM_MIN": 1050.0, "BATT_CAPACITY": 3300.0}
    assert fake.params["ETC_CT"] == f32(0.0072) and fake.params["MOT_PWM_MIN"] == 1050.0
    sets = _sets(fake)
    assert sets[:3] == ["ETC_CT", "MOT_PWM_MIN", "BATT_CAPACITY"]  # all sent before any answer was awaited
    assert sets[3:] == ["ETC_CT"]  # the next round asks only for what was not answered
    assert board.wire_value("MOT_PWM_MIN", 1049.6) == 1050.0


def test_get_params_and_the_name_of_a_missing_one(board, fake):
    fake.drop_once = {"SR0_EXTRA1"}
    assert board.get_params(["SR0_EXTRA1", "ETC_CT"]) == {"SR0_EXTRA1": 4.0, "ETC_CT": f32(0.006536)}
    with pytest.raises(ParamError, match="NO_SUCH") as e:
        board.get_params(["ETC_CT", "NO_SUCH"], timeout_s=0.6)
    assert e.value.name == "NO_SUCH"
    with pytest.raises(ParamError, match="NO_SUCH not acknowledged") as e:
        board.set_params({"ETC_CT": 0.007, "NO_SUCH": 1.0}, timeout_s=0.6)
    assert e.value.name == "NO_SUCH"


def _boot_ms(path) -> list[int]:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match(type="SYSTEM_TIME")) is not None:
        out.append(m.time_boot_ms)
    return out


def _receive(board, mtype: str, n: int) -> None:
    """Wait until n more messages of mtype have been received (each is logged before it is counted)."""
    for _ in range(n):
        board.wait_message(mtype)


def test_tlog_swapped_on_one_link_and_listeners(board, tmp_path):
    seen: list[str] = []
    board.add_listener(lambda msg: seen.append(msg.get_type()))
    board.start_tlog(tmp_path / "a.tlog")
    _receive(board, "SYSTEM_TIME", 12)  # counted in messages, not time: a loaded host delays the fake's clock
    board.start_tlog(tmp_path / "b.tlog")
    assert board.tlog_file == str(tmp_path / "b.tlog")
    _receive(board, "SYSTEM_TIME", 12)
    board.stop_tlog()
    assert board.tlog_file is None
    a, b = _boot_ms(tmp_path / "a.tlog"), _boot_ms(tmp_path / "b.tlog")
    assert len(a) >= 10 and len(b) >= 10
    assert max(a) < min(b)  # one after the other, nothing in both
    # listeners run after pymavlink has logged a message: once a later SYSTEM_TIME has been received, every
    # message the tlogs hold has been through the listener too
    board.wait_message("SYSTEM_TIME")
    assert "SYSTEM_TIME" in seen and "HEARTBEAT" in seen
    assert seen.count("SYSTEM_TIME") >= len(a) + len(b)

    def broken(msg):
        raise RuntimeError("listener bug")

    board.add_listener(broken)
    board.wait_message("SYSTEM_TIME")
    board.remove_listener(broken)
    assert board.listener_errors and "listener bug" in board.listener_errors[0]
    board.wait_message("SYSTEM_TIME")  # the link survived it


def test_message_intervals_read_back(board):
    assert board.set_message_interval("ATTITUDE", 25) == "interval"
    assert board.set_message_interval("DEBUG_FLOAT_ARRAY", None) == "interval"  # interval 0: default rate
    rates = board.get_message_intervals(["ATTITUDE", "SERVO_OUTPUT_RAW", "DEBUG_FLOAT_ARRAY"])
    # the fake answers what was set: 40000 us -> 25 Hz; never set: -1 (off); 0 ("default") is "not available"
    assert rates == {"ATTITUDE": pytest.approx(25.0), "SERVO_OUTPUT_RAW": 0.0, "DEBUG_FLOAT_ARRAY": None}
    assert board.mavlink.MAV_CMD_GET_MESSAGE_INTERVAL == mav.MAV_CMD_GET_MESSAGE_INTERVAL


def test_an_attitude_target_is_stamped_with_the_board_millisecond_it_was_given(board, monkeypatch):
    """Board time is the board's milliseconds times 1e-3; the stamp must be that millisecond again, for every
    one (4.007 s times 1000 is 4006.9999...: truncated, it went out a millisecond early)."""
    sent: list[tuple] = []
    monkeypatch.setattr(board, "_send", lambda name, *args: sent.append((name, *args)))
    ms = [4007, 4015, 126240, 299999, 2**32 + 5]  # the last wraps as time_boot_ms (uint32) does
    for k in ms:
        board.send_attitude_target(roll=0.1, stamp_s=k * 1e-3)
    assert [s[0] for s in sent] == ["set_attitude_target"] * len(ms)
    assert [s[1] for s in sent] == [4007, 4015, 126240, 299999, 5]
