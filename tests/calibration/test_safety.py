"""SafetyGuard: every exit path runs the stops once tripped, with the right reason."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from benchtool.procedures.safety import Limit, SafetyGuard, SafetyStop


class Recorder:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self) -> list[str]:
        self.calls += 1
        return []


def test_completion_and_exception():
    rec = Recorder()
    with SafetyGuard([rec]) as g:
        pass
    assert g.reason == "completed" and rec.calls == 2  # the stop, then once more on the way out
    rec2 = Recorder()
    with pytest.raises(ZeroDivisionError), SafetyGuard([rec2]) as g2:
        raise ZeroDivisionError("boom")
    assert g2.reason.startswith("exception: ZeroDivisionError") and rec2.calls == 2


def test_limits_parse_and_trip():
    assert Limit.parse("thrust_N<=8") == Limit("thrust_N", "<=", 8.0)
    assert Limit.parse("|roll_rad|<=0.6").absolute
    with pytest.raises(ValueError):
        Limit.parse("thrust<<3")
    rec = Recorder()
    g = SafetyGuard([rec], install_signals=False)
    g.add_limits(["thrust_N<=8", "voltage_V>=19.8"])
    with pytest.raises(SafetyStop), g:
        g.update(thrust_N=7.9, voltage_V=22.0)
        assert not g.tripped
        g.update(voltage_V=19.7)
    assert g.reason.startswith("limit voltage_V>=19.8 crossed") and rec.calls == 2  # at the trip, on exit
    with pytest.raises(SafetyStop):
        g.command(lambda: None)  # refused after a trip


def test_watchdog_trips_from_its_thread():
    rec = Recorder()
    age = {"v": 0.0}
    tripped = threading.Event()
    g = SafetyGuard([rec], install_signals=False, on_trip=lambda r: tripped.set())
    g.watch("scale", lambda: age["v"], 1.0)
    with pytest.raises(SafetyStop), g:
        age["v"] = 1.5
        assert tripped.wait(2.0)  # the stop happened without the main thread's help
        assert rec.calls == 1
        g.check()
    assert g.reason == "scale silent: 1.50 s > 1 s"
    assert rec.calls == 2 and len(g.stop_times_s) == 2  # the watchdog's stop, and the exit's


@pytest.mark.parametrize("sig,exc", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, SafetyStop)])
def test_signals(sig, exc):
    rec = Recorder()
    before = signal.getsignal(sig)
    with pytest.raises(exc), SafetyGuard([rec]) as g:
        os.kill(os.getpid(), sig)
        threading.Event().wait(1.0)  # the handler interrupts this
    assert g.reason == sig.name and rec.calls == 2  # in the handler, and on exit
    assert signal.getsignal(sig) == before
