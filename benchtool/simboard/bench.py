"""A simulated bench in one process: the plant's board, physics and onboard controller, and a scale, on one
board-time clock that advances only when the host waits (no sockets, no threads, no sleeps).

    bench = SimBench(seed=3, faults=["heartbeat-stop@4"])
    board, scale = bench.board, bench.scale        # SimBoard (every port of devices/ports.py), SimScale
    board.connect()                                # board time runs while a caller waits on it
    board.motor_test(1, 1400, 2.0)
    board.wait_board_time(1.0)                     # the plant's events and physics up to 1.0 s, in order
    scale.wait_sample().grams

How time passes: each wait of the host (`wait_board_time`, a parameter or command answer, `wait_message`,
`scale.wait_sample`, `bench.sleep`) runs the plant's scheduled events in board-time order with the physics
integrated up to each, exactly as `benchtool.plant.server.Plant._tick` does, just not paced by the wall
clock. Whatever the host sends is handled at once, at the current board time, and the answers arrive
before the send returns (a link with no latency). So a run is a pure function of its seed, its faults and
what the host does: the same numbers every time, on any machine, however busy.

`bench.monotonic()` / `bench.sleep(s)` stand in for the host's wall clock (board time here), so code that
measures wall time (link watchdogs, wait-for-confirmation loops) runs on the same clock; and
`bench.watch_guard(guard)` polls a `SafetyGuard`'s watchdogs every `guard.poll_s` of board time, where its
own thread would poll every `poll_s` of wall time (see `SimGuard`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from benchtool.plant.board import Board, BoardOptions
from benchtool.plant.faults import Fault, parse_fault
from benchtool.plant.onboard import Onboard
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.scale_emulator import ScaleEmulator
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth

__all__ = ["SimBench"]


class SimBench:
    """The plant (`benchtool.plant`) without its event loop: `advance_to` runs it on demand."""

    def __init__(self, *, seed: int = 0, airframe: str | None = None, faults: Iterable[str | Fault] = (),
                 attitude_rate_hz: float = 50.0, physics_hz: float = 1000.0, soc: float | None = None,
                 stand_motor: int | None = None, scale_rate_hz: float = 80.0, scale_noise_g: float = 0.05,
                 sysid: int = 1, motor_count: int = 4) -> None:
        overrides = {("thrust_stand", "motor"): stand_motor} if stand_motor is not None else {}
        self.truth = load_truth(airframe, seed=seed, overrides=overrides)
        self.physics = Physics(self.truth, dt_s=1.0 / physics_hz, seed=seed, soc=soc)
        self.sched = Scheduler()
        self.t = 0.0
        self.faults = [f if isinstance(f, Fault) else parse_fault(f) for f in faults]
        self._to_host: list[bytes] = []
        self.plant = Board(self.physics, self.sched, self._to_host.append, Recorder(None),
                           BoardOptions(attitude_rate_hz, None, list(self.faults), sysid))
        self.plant.onboard = Onboard(self.plant.params)
        self.scale_emulator = ScaleEmulator("hx711-lines", self.physics.stand_load_g, seed=seed,
                                            rate_hz=scale_rate_hz, noise_g=scale_noise_g)
        self.plant.scale_fault = self.scale_emulator.set_fault
        self._receivers: list[Callable[[bytes], None]] = []
        self._started = False
        # imported here: board.py and scale.py import this module for its type
        from benchtool.simboard.board import SimBoard
        from benchtool.simboard.scale import SimScale

        self.board = SimBoard(self, motor_count=motor_count)
        self.scale = SimScale(self, rate_hz=scale_rate_hz)

    # -- the clock ------------------------------------------------------------------------------------
    def start(self) -> None:
        """Boot the board (its streams and faults scheduled); the first wait does it if nobody did."""
        if not self._started:
            self._started = True
            self.plant.start()
            self._deliver()

    def monotonic(self) -> float:
        """The host's stand-in for `time.monotonic()`: board time."""
        return self.t

    def sleep(self, seconds: float) -> None:
        """The host's stand-in for `time.sleep()`: board time passes."""
        self.advance_to(self.t + max(seconds, 0.0))

    def advance_to(self, t_s: float, until: Callable[[], bool] | None = None) -> bool:
        """Run every event due up to `t_s` in order (the physics integrated to each), stopping early after an
        instant at which `until()` became true. Returns whether `until()` held (True without `until`)."""
        self.start()
        ph = self.physics
        while True:
            if until is not None and until():
                return True
            nxt = self.sched.next_time()
            if nxt is None or nxt > t_s:
                break
            ph.advance_to(nxt)
            self._set_time(max(self.t, nxt))
            while (ev := self.sched.pop_due(nxt)) is not None:  # every event of this instant, in order
                t_ev, fn = ev
                fn(t_ev)
            self._deliver()
        if t_s > self.t:
            ph.advance_to(t_s)
            self._set_time(t_s)
        return until() if until is not None else True

    def _set_time(self, t: float) -> None:
        self.t = t
        self.plant.t = t

    # -- the wire, in process -------------------------------------------------------------------------
    def to_board(self, data: bytes) -> None:
        """Bytes from the host, handled now; the answers reach the host before this returns."""
        self.start()
        self.plant.on_data(0, data)
        self._deliver()

    def on_board_bytes(self, receiver: Callable[[bytes], None]) -> None:
        self._receivers.append(receiver)

    def _deliver(self) -> None:
        while self._to_host:
            data = self._to_host.pop(0)
            for receiver in self._receivers:
                receiver(data)

    # -- the safety guard's watchdog on this clock ----------------------------------------------------
    def watch_guard(self, guard: Any) -> None:
        """Poll `guard`'s watchdogs every `guard.poll_s` of board time (its thread polls every `poll_s` of
        wall time); a `SimGuard` does this itself."""
        token = ("guard", id(guard))

        def poll(_t: float) -> None:
            if guard.tripped:
                self.sched.cancel(token)
                return
            guard._poll_once()  # the body of the guard's watchdog thread, one round

        self.sched.every(guard.poll_s, poll, token, self.t + guard.poll_s)

    def unwatch_guard(self, guard: Any) -> None:
        self.sched.cancel(("guard", id(guard)))

    def describe(self) -> dict[str, Any]:
        return {"truth": self.truth.describe(), "faults": [f.spec() for f in self.faults], "t_s": self.t}
