"""A board-time scheduler: one-shot and periodic events in a heap, with cancellation by token; and
`wait_until`, which waits for an absolute wall-clock deadline (or input), optionally sleeping only to
`spin_s` before it and polling the rest.

A sleep wakes late by the kernel's timer slack plus however long the scheduler takes to run the woken
process. The spin hides a late wake-up shorter than `spin_s`, at up to `spin_s` of CPU per wait.
benchmarks/bench_clock.py measured both against each other in the same runs (400 Hz, a 2-core host shared
with other work, load average ~8): with the normal policy neither met 1 ms, the spin no better than the
plain sleep (p99 period error 3.4-4.3 ms without CPU burners, 11-14 ms with two) at ten times its CPU (0.1-0.2
cores against 0.01); under SCHED_FIFO both did, the plain sleep at 0.06 ms p99 for 0.01-0.02 cores, the spin
at 0.013-0.016 ms for 0.2. What a punctual clock needs on a busy host is the CPU when it is due, which only a
real-time policy gives (`chrt -f 10 benchtool plant ...`). So the plant sleeps to its absolute deadlines
(board time start + k * period, mapped to the wall clock: lateness never accumulates) without spinning
(PLANT_SPIN_S), and the spin stays here, measured, for hosts where it would pay.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

Callback = Callable[[float], None]
Ready = TypeVar("Ready", bound=Sequence)
#: how long before a deadline the wait stops sleeping and polls instead (s), when asked to spin
SPIN_S = 0.0005
#: the plant's: no spin (it bought nothing without a real-time policy and ~45 us with one, for 0.2 cores)
PLANT_SPIN_S = 0.0


def wait_until(
    deadline: float,
    wait: Callable[[float], Ready],
    *,
    spin_s: float = SPIN_S,
    clock: Callable[[], float] = time.monotonic,
) -> Ready | list:
    """Wait until `clock()` reaches `deadline` or `wait` reports something ready, whichever comes first.

    `wait(timeout)` is a selector's `select`: it blocks up to `timeout` seconds and returns what is ready
    (empty when nothing). It is called once with `deadline - spin_s - now` when the deadline is further
    than `spin_s` away, then with 0 (a poll) until the deadline. Returns the first non-empty result, or []
    at the deadline. `spin_s=0` is a plain sleep to the deadline.
    """
    left = deadline - clock()
    if left > spin_s:  # one sleep (a selector retries its own interruptions), to spin_s before the deadline
        ready = wait(left - spin_s)
        if ready:
            return ready
    while clock() < deadline:
        ready = wait(0.0)
        if ready:
            return ready
    return []


class Scheduler:
    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Callback, object]] = []
        self._seq = itertools.count()
        self._live: dict[object, int] = {}  # token -> generation; stale entries are skipped

    def at(self, t_s: float, fn: Callback, token: object | None = None) -> None:
        """Run fn(t) at board time t. Scheduling with a token cancels what that token had pending."""
        gen = next(self._seq)
        if token is not None:
            self._live[token] = gen
        heapq.heappush(self._heap, (t_s, gen, fn, token))

    def cancel(self, token: object) -> None:
        self._live.pop(token, None)

    def every(self, period_s: float, fn: Callback, token: object, start_s: float) -> None:
        """Run fn at start, start + period, ... until the token is cancelled or rescheduled.

        Times are start + k * period (no drift from accumulated additions). The next tick is queued
        before fn runs, so fn may itself cancel or reschedule its token."""

        def make(k: int) -> Callback:
            def tick(t: float) -> None:
                self.at(start_s + (k + 1) * period_s, make(k + 1), token)
                fn(t)

            return tick

        self.at(start_s, make(0), token)

    def next_time(self) -> float | None:
        while self._heap:
            t, gen, _, token = self._heap[0]
            if token is not None and self._live.get(token) != gen:
                heapq.heappop(self._heap)
                continue
            return t
        return None

    def pop_due(self, t_s: float) -> tuple[float, Callback] | None:
        """The earliest live event due at or before t_s, removed from the heap."""
        while self._heap and self._heap[0][0] <= t_s:
            t, gen, fn, token = heapq.heappop(self._heap)
            if token is not None and self._live.get(token) != gen:
                continue
            return t, fn
        return None
