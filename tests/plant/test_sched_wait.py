"""`wait_until`: sleep to SPIN_S before an absolute deadline, poll until it, return early on input (a fake
clock and a fake selector: no wall-clock waiting)."""

from __future__ import annotations

from benchtool.plant.sched import wait_until


class FakeSelector:
    """`select(timeout)` advances a fake clock: by the timeout, plus `late` on every real sleep (a busy
    host wakes a sleeper late), by `poll_cost` on a poll; input arrives at `input_at`."""

    def __init__(self, late: float = 0.0, poll_cost: float = 1e-5, input_at: float | None = None):
        self.now, self.late, self.poll_cost, self.input_at = 0.0, late, poll_cost, input_at
        self.timeouts: list[float] = []

    def clock(self) -> float:
        return self.now

    def select(self, timeout: float):
        self.timeouts.append(timeout)
        step = timeout + self.late if timeout > 0 else self.poll_cost
        if self.input_at is not None and self.now + step >= self.input_at:
            self.now = max(self.now, self.input_at)
            return [("key", 1)]
        self.now += step
        return []


def test_sleeps_to_the_spin_margin_then_polls_to_the_deadline():
    sel = FakeSelector()
    assert wait_until(0.01, sel.select, spin_s=0.0005, clock=sel.clock) == []
    assert abs(sel.timeouts[0] - 0.0095) < 1e-12  # one sleep, to 0.5 ms before the deadline
    assert set(sel.timeouts[1:]) == {0.0} and len(sel.timeouts) > 10  # then polls only
    assert 0.01 <= sel.now < 0.01 + 1e-5  # ends at the deadline, within one poll


def test_a_late_wake_up_within_the_margin_still_meets_the_deadline():
    sel = FakeSelector(late=0.0004)  # the sleeper woke 0.4 ms late
    wait_until(0.01, sel.select, spin_s=0.0005, clock=sel.clock)
    assert 0.01 <= sel.now < 0.01 + 1e-5


def test_plain_sleep_is_as_late_as_the_host():
    sel = FakeSelector(late=0.0004)
    wait_until(0.01, sel.select, spin_s=0.0, clock=sel.clock)
    assert sel.timeouts == [0.01] and abs(sel.now - 0.0104) < 1e-12


def test_input_returns_at_once_while_sleeping_and_while_spinning():
    for input_at in (0.003, 0.0098):
        sel = FakeSelector(input_at=input_at)
        assert wait_until(0.01, sel.select, spin_s=0.0005, clock=sel.clock) == [("key", 1)]
        assert sel.now == input_at


def test_a_past_deadline_returns_without_waiting():
    sel = FakeSelector()
    sel.now = 1.0
    assert wait_until(0.5, sel.select, clock=sel.clock) == [] and sel.timeouts == []
