"""The safety guard: every way a run can end stops the motors at once, and the reason is recorded.

Usage (the thrust sweep and the step runner)::

    guard = SafetyGuard(stops=[board.stop_motors], clock=lambda: board.board_time_s)
    guard.watch("heartbeat", lambda: max(board.heartbeat_age_s, board.heartbeat_age_wall_s), 1.0)
    guard.watch("scale", scale_age_s, 1.0)             # a silent scale
    guard.add_limits(["thrust_N<=8", "current_A<=30", "voltage_V>=19.8", "|roll_rad|<=0.6"])
    with guard:
        for step in plan:
            guard.command(board.motor_test, 1, step.pwm_us, 1.0)  # refused once the guard has tripped
            guard.update(thrust_N=f, current_A=i, voltage_V=v)    # checks the limits now
            guard.check()                                         # raises SafetyStop if a watchdog tripped
    record(guard.reason)   # "completed", "SIGINT", "SIGTERM", "exception: ...", "heartbeat lost ...", ...

What trips it, and what happens:
- leaving the `with` block normally ("completed"), by an exception ("exception: Type: message"), by Ctrl-C
  ("SIGINT") or SIGTERM ("SIGTERM"; handlers installed on entry in the main thread and restored on exit);
- a watchdog thread polling every `poll_s` of wall time (10 ms): a watched age above its limit
  ("heartbeat lost: 1.2 s > 1 s"), or a watched condition that names a problem (`watch_condition`: a
  refused motor command, the board's own failsafe, another ground station);
- `update()` with a value crossing a limit ("limit thrust_N<=8 crossed: 8.31").
On a trip the stop callbacks run at once, from whichever thread noticed (the watchdog does not wait for the
main loop), under a re-entrant lock that `command()` also takes, so no motor command slips out after a stop.
Later the main thread sees `SafetyStop` (from `check()`, `command()` or the signal handler) and unwinds;
`__exit__` runs the stops once more (cheap, and covers a lost datagram). The first reason wins. Stop callbacks
must not raise; if they do, the error is kept in `stop_errors`.
"""

from __future__ import annotations

import math
import operator
import re
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt,
}
_LIMIT_RE = re.compile(r"^\s*(\|?)([A-Za-z_][A-Za-z0-9_]*)(\|?)\s*(<=|>=|<|>)\s*([-+0-9.eE]+)\s*$")


class SafetyStop(Exception):
    """Raised in the main thread when the guard tripped; `reason` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Limit:
    """`name op bound` must hold ("thrust_N<=8": thrust must stay at or below 8 N); `|name|` uses |value|."""

    name: str
    op: str
    bound: float
    absolute: bool = False

    @classmethod
    def parse(cls, text: str) -> Limit:
        m = _LIMIT_RE.match(text)
        if not m or (m.group(1) != m.group(3)):
            raise ValueError(f"bad limit {text!r} (expected e.g. thrust_N<=8, voltage_V>=19.8,"
                             " |roll_rad|<=0.6)")
        try:
            bound = float(m.group(5))
        except ValueError:
            raise ValueError(f"bad limit {text!r}: {m.group(5)!r} is not a number") from None
        return cls(m.group(2), m.group(4), bound, absolute=bool(m.group(1)))

    def __str__(self) -> str:
        name = f"|{self.name}|" if self.absolute else self.name
        return f"{name}{self.op}{self.bound:g}"

    def holds(self, value: float) -> bool:
        if math.isnan(value):  # unknown is not a crossing (the silent-sensor watchdogs cover "unknown")
            return True
        return _OPS[self.op](abs(value) if self.absolute else value, self.bound)


class SafetyGuard:
    def __init__(
        self,
        stops: Iterable[Callable[[], Any]] = (),
        *,
        clock: Callable[[], float] | None = None,
        poll_s: float = 0.01,
        install_signals: bool = True,
        on_trip: Callable[[str], None] | None = None,
    ) -> None:
        self._stops: list[Callable[[], Any]] = list(stops)
        self._watches: list[tuple[str, Callable[[], float], float]] = []
        self._conditions: list[Callable[[], str | None]] = []
        self.limits: list[Limit] = []
        self.clock = clock
        self.poll_s = poll_s
        self.install_signals = install_signals
        self.on_trip = on_trip
        self.reason: str | None = None
        self.tripped_at_s: float | None = None  # on `clock` (board time) when given, else monotonic
        self.stop_times_s: list[float] = []
        self.stop_errors: list[str] = []
        self.values: dict[str, float] = {}
        self._lock = threading.RLock()
        self._tripped = threading.Event()
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        self._old_handlers: dict[int, Any] = {}

    # -- configuration --------------------------------------------------------------------------------
    def watch(self, name: str, age_s: Callable[[], float], max_age_s: float = 1.0) -> None:
        """Trip when `age_s()` (seconds since `name` was last heard) exceeds `max_age_s`."""
        self._watches.append((name, age_s, max_age_s))

    def watch_condition(self, problem: Callable[[], str | None]) -> None:
        """Trip with the reason `problem()` returns as soon as it returns one (None: all is well)."""
        self._conditions.append(problem)

    def add_limits(self, limits: Iterable[str | Limit]) -> None:
        for lim in limits:
            self.limits.append(lim if isinstance(lim, Limit) else Limit.parse(lim))

    # -- state ----------------------------------------------------------------------------------------
    @property
    def tripped(self) -> bool:
        return self._tripped.is_set()

    def _now(self) -> float:
        if self.clock is not None:
            try:
                return float(self.clock())
            except Exception:
                pass
        return time.monotonic()

    def run_stops(self) -> None:
        with self._lock:
            for fn in self._stops:
                try:
                    problems = fn()
                    if problems:
                        self.stop_errors.extend(str(p) for p in problems)
                except Exception as exc:  # keep stopping the others
                    self.stop_errors.append(f"{getattr(fn, '__name__', fn)}: {type(exc).__name__}: {exc}")
            self.stop_times_s.append(self._now())

    def trip(self, reason: str) -> None:
        """Stop the motors now and record `reason` (the first reason is kept)."""
        with self._lock:
            first = not self._tripped.is_set()
            if first:
                self.reason = reason
                self.tripped_at_s = self._now()
                self._tripped.set()
            self.run_stops()
        if first and self.on_trip is not None:
            try:
                self.on_trip(reason)
            except Exception as exc:
                self.stop_errors.append(f"on_trip: {exc}")

    def check(self) -> None:
        """Evaluate the watches now; raise SafetyStop if the guard has tripped (by anything)."""
        self._poll_once()
        if self._tripped.is_set():
            raise SafetyStop(self.reason or "stopped")

    def update(self, **values: float) -> None:
        """Feed the latest readings; a crossed limit trips the guard (and raises SafetyStop)."""
        self.values.update(values)
        for lim in self.limits:
            if lim.name in values and not lim.holds(float(values[lim.name])):
                self.trip(f"limit {lim} crossed: {values[lim.name]:.4g}")
        self.check()

    def command(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """Run a motor command unless the guard has tripped (atomically with respect to a trip)."""
        with self._lock:
            if self._tripped.is_set():
                raise SafetyStop(self.reason or "stopped")
            return fn(*args, **kw)

    # -- watchdog -------------------------------------------------------------------------------------
    def _poll_once(self) -> None:
        if self._tripped.is_set():
            return
        for name, age_fn, max_age in self._watches:
            try:
                age = float(age_fn())
            except Exception as exc:
                self.trip(f"{name} watchdog failed: {type(exc).__name__}: {exc}")
                return
            if age > max_age:
                what = "lost" if name == "heartbeat" else "silent"
                self.trip(f"{name} {what}: {age:.2f} s > {max_age:g} s")
                return
        for problem in self._conditions:
            try:
                reason = problem()
            except Exception as exc:
                reason = f"condition watch failed: {type(exc).__name__}: {exc}"
            if reason:
                self.trip(reason)
                return

    def _watchdog(self) -> None:
        while not self._done.wait(self.poll_s):
            self._poll_once()

    def _on_signal(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        self.trip(name)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SafetyStop(name)

    # -- context manager ------------------------------------------------------------------------------
    def __enter__(self) -> SafetyGuard:
        if self.install_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._on_signal)
        self._done.clear()
        self._thread = threading.Thread(target=self._watchdog, name="safety-watchdog", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        if exc_type is None:
            self.trip("completed")
        elif isinstance(exc, SafetyStop):
            self.trip(exc.reason)
        elif isinstance(exc, KeyboardInterrupt):
            self.trip("SIGINT")
        else:
            self.trip(f"exception: {exc_type.__name__}: {exc}")
        if len(self.stop_times_s) < 2:
            self.run_stops()  # once more on the way out: a stop datagram may have been lost
        self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for sig, old in self._old_handlers.items():
            signal.signal(sig, old)
        self._old_handlers.clear()
