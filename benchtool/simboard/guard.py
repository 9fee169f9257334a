"""`SimGuard`: the `SafetyGuard` with its watchdog on a `SimBench`'s clock instead of a thread.

The real guard's thread polls the watches every `poll_s` of wall time and trips from there, in the middle of
whatever the main thread waits on. Here the bench polls them every `poll_s` of board time, between the
plant's events, so a trip lands at the same board time on every run. Everything else (limits, `check`,
`command`, the stops, signals, the reasons) is the guard's own code.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable
from typing import Any

from benchtool.procedures.safety import SafetyGuard
from benchtool.simboard.bench import SimBench

__all__ = ["SimGuard"]


class SimGuard(SafetyGuard):
    def __init__(self, bench: SimBench, stops: Iterable[Callable[[], Any]] = (), **kw: Any) -> None:
        super().__init__(stops, **kw)
        self.bench = bench

    def __enter__(self) -> SimGuard:
        if self.install_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._on_signal)
        self._done.clear()
        self.bench.watch_guard(self)  # no thread: the bench runs the watchdog's rounds
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        self.bench.unwatch_guard(self)
        super().__exit__(exc_type, exc, tb)
