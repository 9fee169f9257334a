"""ControllerWatch, the guard condition that the board's controller still drives the run, on a fake board
whose counts, board time and armed state the test sets (no link, no clock)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from benchtool.devices.board_watch import BoardWatch  # noqa: E402
from benchtool.procedures.step_board import ControllerWatch  # noqa: E402
from benchtool.protocols.board_contract import EVENT_MESSAGE  # noqa: E402


class FakeTelemetry:
    def __init__(self) -> None:
        self.armed = False
        self.board_time_s = 0.0
        self.counts = {EVENT_MESSAGE: 0, "ATTITUDE": 0, "NAMED_VALUE_FLOAT": 0}

    def message_count(self, mtype: str) -> int:
        return self.counts.get(mtype, 0)

    def stream(self, seconds: float, *, events: bool, attitude_hz: float = 50.0) -> None:
        n = round(seconds * attitude_hz)
        self.counts["ATTITUDE"] += n
        if events:
            self.counts[EVENT_MESSAGE] += n
        self.board_time_s += seconds


def text(w: BoardWatch, s: str) -> None:
    w.on_statustext(M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, s.encode()))


def test_the_scripts_stop_names_itself_and_its_disarm_is_no_stop():
    board, w = FakeTelemetry(), BoardWatch(M, 255, 190)
    text(w, "ETC: stopped: mode change")  # before the run: not this run's
    watch = ControllerWatch(board, w)
    board.armed = True
    assert watch() is None
    text(w, "ETC: stopped: disarmed")  # a stale one of the last run's end, arriving late
    assert watch() is None
    text(w, "ETC: stopped: failsafe")
    assert watch() == "the on-board controller stopped: ETC: stopped: failsafe"


def test_a_disarm_counts_only_after_the_board_was_seen_armed_and_not_the_runs_own():
    board = FakeTelemetry()
    watch = ControllerWatch(board, None)
    assert watch() is None  # before the arm
    board.armed = True
    assert watch() is None
    board.armed = False
    assert watch() == "the board disarmed during the run (its heartbeat says so; the run did not disarm it)"
    own = ControllerWatch(board, None)
    board.armed = True
    assert own() is None
    own.disarming = True
    board.armed = False
    assert own() is None


def test_no_event_message_while_armed_trips_but_a_lost_burst_does_not():
    board = FakeTelemetry()
    watch = ControllerWatch(board, None)
    board.armed = True
    for _ in range(10):
        board.stream(0.5, events=True)
        assert watch() is None
    # the link lost 5 s of board time at once (datagrams dropped together): two ATTITUDE arrive after it
    board.board_time_s += 5.0
    board.counts["ATTITUDE"] += 2
    assert watch() is None
    # then the stream flows, without events: the controller is not running
    board.stream(2.0, events=False)
    assert watch() is None  # 7 s quiet on the board's clock, but only 102 ATTITUDE of the 160 needed
    board.stream(1.1, events=False)  # 157
    assert watch() is None
    board.stream(0.1, events=False)  # 162: 3.2 s of the stream over 8.2 s of board time
    reason = watch()
    assert reason is not None and reason.startswith("no event message from the armed board for 8.2 s")
    # the fallback counts as the pulse too (firmware whose scripts cannot send DEBUG_FLOAT_ARRAY)
    fallback = ControllerWatch(board, None)
    for _ in range(10):
        board.counts["NAMED_VALUE_FLOAT"] += 25
        board.stream(0.5, events=False)
        assert fallback() is None


def test_arducopters_two_second_arming_delay_is_no_silence():
    """ArduCopter holds the motors shut down for 2 s after arming, and the script engages only then: seen
    armed at the very arming, the run must not stop before the first event."""
    board = FakeTelemetry()
    watch = ControllerWatch(board, None)
    board.armed = True
    for _ in range(25):  # 2.5 s armed, no event yet
        board.stream(0.1, events=False)
        assert watch() is None
    board.stream(0.1, events=True)
    assert watch() is None


def test_a_slow_control_loop_gets_three_periods_and_a_slow_stream_more_time():
    assert ControllerWatch(FakeTelemetry(), None, loop_hz=0.5).silence_s == 6.0
    slow = ControllerWatch(FakeTelemetry(), None, loop_hz=50.0, attitude_rate_hz=20.0)
    assert slow.silence_s == 4.0 and slow.attitudes_needed == 64.0
