"""One board session of a bench tool (`benchtool calibrate`'s thrust sweep, `benchtool step`'s campaign):
connect, change stream rates, and on the way out, on every exit path, motors to minimum, the streams put back
and the link closed.

    session = BoardSession(MavlinkBoard(url, tlog_path=...), heartbeat_timeout_s=5, handle_sigterm=True)
    session.open()                                   # BoardError (NoHeartbeat...) if the board is not there
    try:
        session.change_streams(SWEEP_STREAM_RATES)   # the rates before are read first, to be restored
        with SafetyGuard(...) as guard:               # the guard's own SIGINT/SIGTERM handling inside
            ...
    except SafetyStop as stop:                       # SIGTERM outside a guard (handle_sigterm)
        ...
    finally:
        session.close()                              # stop motors, restore streams, close; never raises

`handle_sigterm`: while the session is open and no `SafetyGuard` has taken the signals over, SIGTERM raises
`SafetyStop("SIGTERM")` in the main thread instead of killing the process, so the clean-up above still runs
(a SIGTERM during `close()` is ignored: the clean-up is bounded in time).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

from benchtool.devices.ports import SessionBoard
from benchtool.devices.streams import apply_rates, read_rates, restore_rates
from benchtool.procedures.safety import SafetyStop

__all__ = ["BoardSession"]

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
        self._old_sigterm: Any = None
        self._closed = False

    def open(self) -> BoardT:
        """Connect (BoardError if the board does not answer; nothing to clean up then)."""
        self.board.connect(heartbeat_timeout_s=self.heartbeat_timeout_s)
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
        finally:
            self.board.close()
            if self._old_sigterm is not None:
                signal.signal(signal.SIGTERM, self._old_sigterm)
                self._old_sigterm = None
