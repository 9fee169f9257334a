"""`SimBoard`: the MAVLink driver (`MavlinkBoard`) over the in-process plant of a `SimBench`.

Everything the driver does above the link is the driver's own code: parameters set and read back
(pipelined), commands and their acks, message-interval fall-backs, the motor stop, the battery and output
readings, references, listeners, tlogs. Only the link differs: the frames go into the plant's board and its
answers come back through a pymavlink parser in the same call, with no receive thread; and every wait runs
the bench's clock (board time) instead of blocking on the wall clock. So a procedure tested on a SimBoard
exercises the same driver as on the wire, and the same board (benchtool.plant.board) answers it.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.devices.board import MavlinkBoard
from benchtool.devices.board_link import NoHeartbeat
from benchtool.devices.board_params import BoardError
from benchtool.devices.board_watch import BoardWatch

if TYPE_CHECKING:
    from benchtool.simboard.bench import SimBench

__all__ = ["SIM_EPOCH_S", "SimBoard"]

#: The wall-clock stamp of board time 0 in a SimBoard's tlogs (2026-01-01T00:00:00Z): a fixed epoch, so a
#: simulated run writes the same bytes every time.
SIM_EPOCH_S = 1_767_225_600
#: Waits that the driver bounds by a wall-clock deadline run until the same deadline on the bench's clock:
#: the time left when a deadline is first seen (microseconds after the driver set it), rounded up to 0.1 s
#: (every timeout of the driver is a multiple of it), so the budget is the same on a busy host.
_BUDGET_RESOLUTION_S = 0.1


class _Wire:
    """pymavlink's `file` for the host's encoder: each packed frame goes to the plant at once."""

    def __init__(self, bench: SimBench) -> None:
        self.bench = bench

    def write(self, buf: bytes) -> None:
        self.bench.to_board(bytes(buf))


class _InProcessConnection:
    """What `BoardLink` uses of a pymavlink connection: `mav` (the encoder) and `close()`."""

    def __init__(self, bench: SimBench, source_system: int, source_component: int) -> None:
        self.mav = mavlink.MAVLink(_Wire(bench), srcSystem=source_system, srcComponent=source_component)
        self.mav.WIRE_PROTOCOL_VERSION = "2.0"

    def close(self) -> None:
        pass


class SimBoard(MavlinkBoard):
    """A `MavlinkBoard` whose link is a `SimBench` (see the module docstring)."""

    def __init__(self, bench: SimBench, *, motor_count: int = 4, url: str = "sim:benchtool-plant") -> None:
        super().__init__(url, motor_count=motor_count)
        self.bench = bench
        self._parser = mavlink.MAVLink(None, srcSystem=self.source_system, srcComponent=self.source_component)
        self._parser.robust_parsing = True
        self._hb_bench_s: float | None = None
        self._deadlines: dict[float, float] = {}  # a wall-clock deadline of the driver -> its bench time
        bench.on_board_bytes(self._receive)

    # -- the link -------------------------------------------------------------------------------------
    def connect(self, heartbeat_timeout_s: float = 5.0) -> None:
        self._mavlink = mavlink
        self._conn = _InProcessConnection(self.bench, self.source_system, self.source_component)
        self.watch = BoardWatch(self._mavlink, self.source_system, self.source_component)
        if self.tlog_path is not None:
            self.start_tlog(self.tlog_path)
        self.bench.start()
        self.bench.sched.every(1.0, self._gcs_heartbeat, ("gcs-heartbeat", id(self)), self.bench.t)
        if not self.bench.advance_to(self.bench.t + heartbeat_timeout_s,
                                     until=lambda: self._hb_wall is not None):
            self.close()
            raise NoHeartbeat(f"no heartbeat from {self.url} within {heartbeat_timeout_s:g} s")

    def close(self) -> None:
        self.bench.sched.cancel(("gcs-heartbeat", id(self)))
        self.stop_tlog()
        self._conn = None

    def _gcs_heartbeat(self, _t: float) -> None:
        if self._conn is not None:
            self._send("heartbeat", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _receive(self, data: bytes) -> None:
        if self._conn is None:
            return
        try:
            msgs = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
        for msg in msgs:
            msg._timestamp = SIM_EPOCH_S + self.bench.t
            self._tlog.write(struct.pack(">Q", round(msg._timestamp * 1e6)) + bytes(msg.get_msgbuf()))
            hb_before = self._hb_wall
            self._on_message(msg)
            if self._hb_wall is not hb_before:
                self._hb_bench_s = self.bench.t

    # -- waiting runs the bench -----------------------------------------------------------------------
    def _wait_until(self, ready: Callable[[], bool], deadline: float) -> bool:
        # one deadline may bound several waits (a pipelined parameter round): it maps to one bench time
        until = self._deadlines.get(deadline)
        if until is None:
            left = max(deadline - time.monotonic(), 0.0)
            until = self.bench.t + math.ceil(left / _BUDGET_RESOLUTION_S - 1e-6) * _BUDGET_RESOLUTION_S
            if len(self._deadlines) > 64:
                self._deadlines = {d: t for d, t in self._deadlines.items() if t > self.bench.t}
            self._deadlines[deadline] = until
        return self.bench.advance_to(until, until=ready)

    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float:
        def moved(since: float) -> Callable[[], bool]:
            return lambda: self._board_time_s >= t_s or self._board_time_s > since

        while self._board_time_s < t_s:
            last = self._board_time_s
            self.bench.advance_to(self.bench.t + stall_timeout_s, until=moved(last))
            if self._board_time_s <= last:
                raise BoardError(f"board time stalled at {last:.3f} s for {stall_timeout_s:g} s (link lost?)")
        return self._board_time_s

    @property
    def heartbeat_age_wall_s(self) -> float:
        """Bench time since the last vehicle heartbeat arrived (the link's silence, as on the wire)."""
        return math.inf if self._hb_bench_s is None else self.bench.t - self._hb_bench_s

    @property
    def plant(self) -> Any:
        """The far end (benchtool.plant.board.Board): its outputs, parameters and state, for tests."""
        return self.bench.plant
