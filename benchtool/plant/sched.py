"""A board-time scheduler: one-shot and periodic events in a heap, with cancellation by token."""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable

Callback = Callable[[float], None]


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
