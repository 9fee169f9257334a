"""BoardSession against the pymavlink-encoded fake board: the rates before are read and put back, SIGTERM
outside a safety guard is a SafetyStop, the motors go to minimum and the handler is restored on close."""

from __future__ import annotations

import os
import signal
import time

import pytest
from fakeboard_mavlink import FakeBoard
from pymavlink.dialects.v20 import ardupilotmega as mav

from benchtool.devices.board import MavlinkBoard
from benchtool.procedures.bench_session import BoardSession
from benchtool.procedures.safety import SafetyStop


def _motor_stops(fb: FakeBoard, want: set[int], timeout_s: float = 3.0) -> set[int]:
    """The motors the fake board has seen a minimum-PWM motor test for. stop_motors does not wait for
    acknowledgements, so the last commands may still be in flight when close() returns: wait for them."""
    deadline = time.monotonic() + timeout_s
    while True:
        stops = {int(p[0]) for _, c, p in list(fb.commands)
                 if c == mav.MAV_CMD_DO_MOTOR_TEST and p[2] == 1000}
        if stops >= want or time.monotonic() > deadline:
            return stops
        time.sleep(0.01)


def test_session_restores_streams_and_turns_sigterm_into_a_stop():
    fb = FakeBoard()
    try:
        fb.intervals[mav.MAVLINK_MSG_ID_ATTITUDE] = 20000  # 50 Hz before the session
        before_handler = signal.getsignal(signal.SIGTERM)
        session = BoardSession(MavlinkBoard(fb.url), heartbeat_timeout_s=3, handle_sigterm=True)
        session.open()
        try:
            rates = session.change_streams({"ATTITUDE": 0.0, "SYS_STATUS": 10.0})
            assert rates == {"ATTITUDE": "interval", "SYS_STATUS": "interval"}
            assert fb.intervals[mav.MAVLINK_MSG_ID_ATTITUDE] == -1
            session.change_streams({"ATTITUDE": 5.0})  # a second change: the rate to restore stays the first
            with pytest.raises(SafetyStop, match="SIGTERM"):
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(2)  # the handler raises in this thread long before
        finally:
            session.close()
        # the fake answers -1 (off) for a stream never set: SYS_STATUS was off before, and is again
        assert session.streams_before == {"ATTITUDE": 50.0, "SYS_STATUS": 0.0}
        assert session.streams_restored == {"ATTITUDE": "interval", "SYS_STATUS": "interval"}
        assert fb.intervals[mav.MAVLINK_MSG_ID_ATTITUDE] == 20000
        assert fb.intervals[mav.MAVLINK_MSG_ID_SYS_STATUS] == -1
        assert signal.getsignal(signal.SIGTERM) is before_handler
        assert _motor_stops(fb, {1, 2, 3, 4}) == {1, 2, 3, 4}
        session.close()  # twice is harmless
    finally:
        fb.close()


def test_close_stops_the_motors_when_its_predicate_cannot_tell():
    fb = FakeBoard()
    try:
        def broken(_board):
            raise ConnectionError("link gone")

        session = BoardSession(MavlinkBoard(fb.url), heartbeat_timeout_s=3, stop_on_close=broken)
        session.open()
        session.close()
        assert session.stop_problems == ["stop_on_close: ConnectionError: link gone"]
        assert _motor_stops(fb, {1, 2, 3, 4}) == {1, 2, 3, 4}
    finally:
        fb.close()
