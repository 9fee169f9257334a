"""The table5_2 campaign on the plant's board, in process: a host that speaks MAVLink to Board.on_data,
board time advanced by the test (no sockets, no wall clock)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.model.params import table_5_1
from benchtool.plant.board import Board, BoardOptions
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth
from benchtool.protocols import board_contract as bc
from benchtool.protocols.attitude import euler_to_quat

M = mavlink
#: (name, rule, alpha, delta_e) as procedures/campaigns/table5_2.toml
TABLE_5_2_RUNS = (
    ("periodic", "periodic", 0.1, 0.1),
    ("3.12", "3.12", 0.1, 0.1),
    ("3.17-0.1", "3.17", 0.1, 0.1),
    ("3.17-0.01", "3.17", 0.01, 0.1),
    ("3.18-0.1", "3.18", 0.1, 0.1),
    ("3.18-0.01", "3.18", 0.1, 0.01),
)


class _Wire:
    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, b: bytes) -> None:
        self.buf += b


class StandBench:
    def __init__(self, onboard: str, seed: int = 0) -> None:
        truth = load_truth(None, seed=seed)
        self.physics = Physics(truth, dt_s=0.001, seed=seed)
        self.sched = Scheduler()
        self.sent = bytearray()
        self.board = Board(self.physics, self.sched, self.sent.extend, Recorder(None), BoardOptions())
        if onboard == "lua":
            from benchtool.plant.lua_onboard import LuaOnboard

            self.board.onboard = LuaOnboard(self.board)
        else:
            from benchtool.plant.onboard import Onboard

            self.board.onboard = Onboard(self.board.params)
        self.wire = _Wire()
        self.host = mavlink.MAVLink(self.wire, srcSystem=255, srcComponent=190)
        self.events: list = []
        self.board.start()
        self.t = 0.0

    def _deliver(self) -> None:
        if self.wire.buf:
            data, self.wire.buf = bytes(self.wire.buf), bytearray()
            self.board.on_data(0, data)

    def _collect(self) -> None:
        if self.sent:
            data, self.sent[:] = bytes(self.sent), b""
            rx = mavlink.MAVLink(None)  # the board emits whole messages: a fresh parser per chunk
            rx.robust_parsing = True
            msgs = []
            m = rx.parse_char(data)
            while m is not None:
                msgs.append(m)
                m = rx.parse_char(b"")
            for msg in msgs:
                if msg.get_type() == bc.EVENT_MESSAGE:
                    self.events.append(msg)

    def advance(self, t_end: float) -> None:
        while True:
            nxt = self.sched.next_time()
            if nxt is None or nxt > t_end:
                break
            self.physics.advance_to(nxt)
            self.board.t = self.t = max(self.t, nxt)
            while (ev := self.sched.pop_due(nxt)) is not None:
                ev[1](ev[0])
        self.physics.advance_to(t_end)
        self.board.t = self.t = t_end
        self._collect()

    def set_param(self, name: str, value: float) -> None:
        p = bc.PARAMS_BY_NAME[name]
        ptype = M.MAV_PARAM_TYPE_INT32 if p.integer else M.MAV_PARAM_TYPE_REAL32
        self.host.param_set_send(1, 1, name.encode(), float(value), ptype)
        self._deliver()

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.host.command_long_send(1, 1, cmd, 0, *p)
        self._deliver()

    def hold(self, roll_deg: float, seconds: float, rate_hz: float = 20.0) -> None:
        """Send SET_ATTITUDE_TARGET at rate_hz and a heartbeat each second, for `seconds` of board time."""
        q = euler_to_quat(math.radians(roll_deg), 0.0, 0.0)
        end = self.t + seconds
        k = 0
        while self.t < end - 1e-9:
            if k % int(rate_hz) == 0:
                self.host.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.host.set_attitude_target_send(int(self.t * 1000), 1, 1, 0b111, q, 0.0, 0.0, 0.0, 0.5)
            self._deliver()
            self.advance(min(end, self.t + 1.0 / rate_hz))
            k += 1


def table_5_2_counts(onboard: str, seed: int = 0, window_s: float = 5.0) -> dict[str, int]:
    """Updates in the first window_s after the +45 deg step, per run of table5_2, from the event messages."""
    bench = StandBench(onboard, seed)
    for name, value in table_5_1(0.0145, 0.0265).to_board_params().items():
        bench.set_param(name, value)
    bench.set_param("ETC_CT", 6.536e-3)
    counts = {}
    for name, rule, alpha, delta_e in TABLE_5_2_RUNS:
        bench.set_param("ETC_RULE", float(bc.RULE_NAMES[rule]))
        bench.set_param("ETC_ALPHA", alpha)
        bench.set_param("ETC_DELTA_E", delta_e)
        bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        bench.hold(0.0, 2.0)  # the steps of procedures/campaigns/table5_2.toml
        bench.hold(-45.0, 5.0)
        t_step = bench.t
        first = len(bench.events)
        bench.hold(45.0, window_s)
        window = [e for e in bench.events[first:] if e.time_usec * 1e-6 >= t_step - 1e-9]
        counts[name] = sum(1 for e in window if e.data[bc.EVENT_INDEX["updated"]] > 0.5)
        assert abs(len(window) - window_s * 50) <= 1, (name, len(window))
        bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        bench.hold(0.0, 1.0)
    return counts
