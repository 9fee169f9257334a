"""One board session of a bench tool (`benchtool calibrate`'s thrust sweep, `benchtool step`'s campaign):
connect, change stream rates, and on the way out, on every exit path, motors to minimum, the streams put back
and the link closed.

    session = BoardSession(MavlinkBoard(url, tlog_path=...), heartbeat_timeout_s=5, handle_sigterm=True)
    session.open()                                   # BoardError (NoHeartbeat...) if the board is not there
    try:
        session.require_sole_controller(allow=False) # PreflightError naming another ground station
        session.enable_gcs_failsafe()                # FS_GCS_* set and read back; restored by close()
        session.change_streams(SWEEP_STREAM_RATES)   # the rates before are read first, to be restored
        with SafetyGuard(...) as guard:               # the guard's own SIGINT/SIGTERM handling inside
            session.guard_board(guard)                # refused motor commands, board failsafe, other GCS
            ...
    except SafetyStop as stop:                       # SIGTERM outside a guard (handle_sigterm)
        ...
    finally:
        session.close()                              # stop motors, restore streams, close; never raises

The board-side stop for a lost host (`enable_gcs_failsafe`): ArduPilot's ground-station failsafe, enabled
(FS_GCS_ENABLE 1) with FS_GCS_TIMEOUT 1 s: if this host dies or the link drops for good, the board sees no
heartbeat from SYSID_MYGCS for 1 s and, armed on the ground with zero throttle (the stand), disarms: every
motor at minimum within FS_GCS_TIMEOUT + one 3.3 Hz check (1.3 s) of board time. ArduCopter suspends it
during a motor test, whose own timeout is then the board's stop (the thrust sweep keeps that short). The
host's heartbeat must come from SYSID_MYGCS: checked. `close()` puts the user's values back, unless the
board's last heartbeat says armed (then the failsafe stays on, and `failsafe["restored"]` says so).

One controller at a time (`require_sole_controller`): while another ground station is on the link (its
heartbeats, which a board routes between links, or acks of commands this host did not send) the run
does not start, and the session does not touch the motors on the way out (they may be the other's).

`handle_sigterm`: while the session is open and no `SafetyGuard` has taken the signals over, SIGTERM raises
`SafetyStop("SIGTERM")` in the main thread instead of killing the process, so the clean-up above still runs
(a SIGTERM during `close()` is ignored: the clean-up is bounded in time).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

from benchtool.devices.board import BoardError
from benchtool.devices.ports import SessionBoard
from benchtool.devices.streams import apply_rates, read_rates, restore_rates
from benchtool.procedures.safety import SafetyGuard, SafetyStop

__all__ = ["FS_GCS_ENABLE", "FS_GCS_TIMEOUT_S", "OTHER_GCS_LISTEN_S", "BoardSession", "PreflightError"]

#: what `enable_gcs_failsafe` sets: enabled (on the ground it disarms whatever the action) with a 1 s timeout
#: (ArduPilot documents 2-120 s but takes any value >= 0; 1 s keeps host loss -> motors at minimum <= 1.5 s)
FS_GCS_ENABLE = 1
FS_GCS_TIMEOUT_S = 1.0
#: wall time from the connection before the link is judged free of other ground stations: a ground station
#: heartbeats at 1 Hz
OTHER_GCS_LISTEN_S = 1.2
#: wall time close() waits for a heartbeat to report the board disarmed before it restores the failsafe
ARMED_STATE_WAIT_S = 1.5


class PreflightError(Exception):
    """The board is not fit for the run (or not ours to drive); the message says what is off."""


#: the board kind a session holds (`open` hands back the same object, with all its other capabilities)
BoardT = TypeVar("BoardT", bound=SessionBoard)


def _always(_board: SessionBoard) -> bool:
    return True


class BoardSession(Generic[BoardT]):
    def __init__(self, board: BoardT, *, heartbeat_timeout_s: float = 5.0, handle_sigterm: bool = False,
                 stop_on_close: Callable[[BoardT], bool] = _always) -> None:
        self.board = board
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.handle_sigterm = handle_sigterm
        self.stop_on_close = stop_on_close
        self.streams_before: dict[str, float | None] = {}  # what change_streams found, to be restored
        self.streams_restored: dict[str, str] = {}  # how each was put back (close)
        self.stop_problems: list[str] = []
        self.failsafe: dict[str, Any] = {}  # what enable_gcs_failsafe found, set, and how close restored it
        self.onboard_switch: dict[str, Any] = {}  # the same for the on-board script's ETC_ENABLE
        self.other_gcs: dict[str, Any] = {}  # what require_sole_controller saw
        self._connected_wall = math.nan
        self._old_sigterm: Any = None
        self._closed = False

    def open(self) -> BoardT:
        """Connect (BoardError if the board does not answer; nothing to clean up then)."""
        self.board.connect(heartbeat_timeout_s=self.heartbeat_timeout_s)
        self._connected_wall = time.monotonic()
        if self.handle_sigterm and threading.current_thread() is threading.main_thread():
            self._old_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm)
        return self.board

    @staticmethod
    def _on_sigterm(signum: int, frame: Any) -> None:
        raise SafetyStop("SIGTERM")

    def change_streams(self, rates: Mapping[str, float | None]) -> dict[str, str]:
        """Set these stream rates (see `benchtool.devices.streams`), having read first what they were (the
        first change of each message only, so `close` restores the rates from before the session)."""
        new = [m for m in rates if m not in self.streams_before]
        if new:
            self.streams_before.update(read_rates(self.board, new))
        return apply_rates(self.board, rates)

    # -- one controller at a time, and the board-side stop ----------------------------------------------
    def require_sole_controller(self, *, allow: bool = False) -> dict[str, Any]:
        """Listen OTHER_GCS_LISTEN_S from the connection, then PreflightError naming another ground station on
        the link, unless `allow` (then it is only recorded). From a refusal on, `close()` leaves the motors
        alone: they may be running for the other ground station."""
        wait = OTHER_GCS_LISTEN_S - (time.monotonic() - self._connected_wall)
        if wait > 0:
            time.sleep(wait)
        watch = self.board.watch
        others = list(watch.others) if watch is not None else []
        self.other_gcs = {"seen": others, "allowed": allow}
        if others and not allow:
            self.stop_on_close = lambda _board: False
            raise PreflightError(f"another ground station is on the link: {others[0]} (close it, or pass "
                                 "--allow-other-gcs)")
        return self.other_gcs

    def enable_gcs_failsafe(self, timeout_s: float = 2.0,
                            failsafe_timeout_s: float = FS_GCS_TIMEOUT_S) -> dict[str, Any]:
        """FS_GCS_ENABLE / FS_GCS_TIMEOUT (= `failsafe_timeout_s`, board time) read, set and read back
        (PreflightError if the board lacks them, takes other values, or watches another system id than this
        host's heartbeat comes from)."""
        board = self.board
        names = ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS")
        try:
            before = board.get_params(names, timeout_s=timeout_s)
        except BoardError as exc:
            raise PreflightError(f"cannot read the board's ground-station failsafe settings: {exc}") from exc
        if int(before["SYSID_MYGCS"]) != board.source_system:
            raise PreflightError(f"the board's SYSID_MYGCS is {before['SYSID_MYGCS']:g} but this host sends "
                                 f"as system {board.source_system}: its ground-station failsafe would never "
                                 "see this host's heartbeat")
        want = {"FS_GCS_ENABLE": float(FS_GCS_ENABLE), "FS_GCS_TIMEOUT": float(failsafe_timeout_s)}
        self.failsafe = {"before": {n: before[n] for n in want}, "set": want}
        try:
            board.set_params(want, timeout_s=timeout_s)
            read_back = board.get_params(want, timeout_s=timeout_s)
        except BoardError as exc:
            raise PreflightError(f"cannot enable the board's ground-station failsafe: {exc}") from exc
        self.failsafe["read_back"] = read_back
        for n, v in want.items():
            if not math.isclose(read_back[n], board.wire_value(n, v), rel_tol=1e-6):
                raise PreflightError(f"parameter {n}: set {v:g}, board reads back {read_back[n]:g}")
        return self.failsafe

    def enable_onboard_controller(self, name: str, timeout_s: float = 2.0) -> dict[str, Any]:
        """The on-board script's switch (`name`, ETC_ENABLE) read, set to 1 and read back; `close` puts the
        value found back on every exit path it survives, so that a board flown later is not left with a
        script that drives the motors whenever it is armed. PreflightError if it cannot be set."""
        board = self.board
        try:
            before = board.get_params((name,), timeout_s=timeout_s)[name]
            self.onboard_switch = {"name": name, "before": before, "set": 1.0}
            board.set_params({name: 1.0}, timeout_s=timeout_s)
            got = board.get_params((name,), timeout_s=timeout_s)[name]
        except BoardError as exc:
            raise PreflightError(f"cannot turn the on-board script on ({name} 1): {exc}") from exc
        self.onboard_switch["read_back"] = got
        if got != 1.0:
            raise PreflightError(f"parameter {name}: set 1, board reads back {got:g}")
        return self.onboard_switch

    def _restore_onboard_switch(self) -> None:
        sw = self.onboard_switch
        if not sw or sw.get("before") == 1.0:
            return
        try:
            self.board.set_params({sw["name"]: sw["before"]}, timeout_s=1.0, rounds=2)
            sw["restored"] = "ok"
        except Exception as exc:  # close() must not raise
            sw["restored"] = f"failed: {type(exc).__name__}: {exc}"

    def guard_board(self, guard: SafetyGuard, *, allow_other_gcs: bool = False) -> None:
        """Conditions on `guard` from what the board says from now on: a motor command refused or unanswered
        ("MAV_CMD_DO_MOTOR_TEST: DENIED"), the board's own failsafe ("board failsafe: GCS Failsafe -
        Disarming"), and unless allowed another ground station commanding the board (its acks; a station
        that only listens, heartbeating, does not stop a run that has started)."""
        watch = self.board.watch
        if watch is None:
            return
        n_fail, n_fs, n_other = len(watch.failures), len(watch.failsafes), len(watch.commanders)
        guard.watch_condition(lambda: watch.failures[n_fail] if len(watch.failures) > n_fail else None)
        guard.watch_condition(watch.overdue)
        guard.watch_condition(lambda: f"board failsafe: {watch.failsafes[n_fs]}"
                              if len(watch.failsafes) > n_fs else None)
        if not allow_other_gcs:
            guard.watch_condition(lambda: f"another ground station on the link: {watch.commanders[n_other]}"
                                  if len(watch.commanders) > n_other else None)

    def _restore_failsafe(self) -> None:
        before = self.failsafe.get("before")
        if not before or "read_back" not in self.failsafe:
            return
        silent = self.board.heartbeat_age_wall_s
        if silent > 1.0:  # no heartbeat to tell the armed state, and every request would time out
            self.failsafe["restored"] = f"not restored: no heartbeat for {silent:.1f} s"
            return
        deadline = time.monotonic() + ARMED_STATE_WAIT_S  # the heartbeat after the stop says disarmed
        while self.board.armed and time.monotonic() < deadline:
            time.sleep(0.02)
        if self.board.armed:  # leaving an armed board behind: its failsafe is the last stop left
            self.failsafe["restored"] = "kept enabled: the board's last heartbeat says armed"
            return
        try:
            self.board.set_params(before, timeout_s=1.0, rounds=2)
            self.failsafe["restored"] = "ok"
        except Exception as exc:  # close() must not raise
            self.failsafe["restored"] = f"failed: {type(exc).__name__}: {exc}"

    def close(self) -> None:
        """Motors to minimum (when `stop_on_close`), the changed streams restored, the link closed. Never
        raises; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self._old_sigterm is not None:  # the clean-up is bounded: let it finish
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            try:
                stop = self.stop_on_close(self.board)
            except Exception as exc:  # a predicate on a dead link might raise: unknown means stop
                self.stop_problems = [f"stop_on_close: {type(exc).__name__}: {exc}"]
                stop = True
            if stop:
                try:
                    self.stop_problems += self.board.stop_motors()
                except Exception as exc:  # it should not raise; close() must not either
                    self.stop_problems.append(f"stop_motors: {type(exc).__name__}: {exc}")
            if self.streams_before:
                self.streams_restored = restore_rates(self.board, self.streams_before)
            self._restore_onboard_switch()  # after the stop: 0 hands the outputs back to ArduPilot
            self._restore_failsafe()
        finally:
            self.board.close()
            if self._old_sigterm is not None:
                signal.signal(signal.SIGTERM, self._old_sigterm)
                self._old_sigterm = None
