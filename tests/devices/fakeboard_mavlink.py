"""A minimal far-end board for driver tests, built on pymavlink's own encoder (not on the driver).

It speaks MAVLink 2 over a TCP socket on 127.0.0.1: heartbeats, SYSTEM_TIME (board time advancing by
`dt_s` of board time per tick), SYS_STATUS, parameters (read/set/list; a name in `drop_once` has its first
request ignored, as a lost datagram), message intervals (set, and get answered by MESSAGE_INTERVAL) and
COMMAND_LONG acks; it records every command received with the board time it arrived at.
"""

from __future__ import annotations

import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


class _Sock:
    def __init__(self, s: socket.socket) -> None:
        self.s = s

    def write(self, b: bytes) -> None:
        self.s.sendall(b)


class FakeBoard:
    def __init__(self, *, dt_s: float = 0.02, heartbeat: bool = True, accept_interval: bool = True) -> None:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.url = f"tcp:127.0.0.1:{self.port}"
        self.params = {"MOT_PWM_MIN": 1100.0, "SR0_EXTRA1": 4.0, "ETC_CT": 0.006536, "BATT_CAPACITY": 2200.0}
        self.ptypes = {"MOT_PWM_MIN": mav.MAV_PARAM_TYPE_INT16, "SR0_EXTRA1": mav.MAV_PARAM_TYPE_INT16,
                       "ETC_CT": mav.MAV_PARAM_TYPE_REAL32, "BATT_CAPACITY": mav.MAV_PARAM_TYPE_INT32}
        self.t_ms = 1000
        self.dt_s = dt_s
        self.heartbeat = heartbeat
        self.accept_interval = accept_interval
        self.commands: list[tuple[float, int, list[float]]] = []
        self.received: list[object] = []
        self.drop_once: set[str] = set()
        self.intervals: dict[int, int] = {}  # message id -> interval_us set by SET_MESSAGE_INTERVAL
        self.armed = False
        self._stop = False
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def close(self) -> None:
        self._stop = True
        self._th.join(2)
        self.srv.close()

    def _send_param(self, m, name: str) -> None:
        names = sorted(self.params)
        m.param_value_send(name.encode(), self.params[name], self.ptypes[name], len(names), names.index(name))

    def _run(self) -> None:
        self.srv.settimeout(5)
        try:
            c, _ = self.srv.accept()
        except OSError:
            return
        c.setblocking(False)
        m = mav.MAVLink(_Sock(c), srcSystem=1, srcComponent=1)
        m.robust_parsing = True
        tick = 0
        gone = False  # the host closed: what it sent before is still read and recorded, then we stop
        while not self._stop:
            tick += 1
            self.t_ms += int(self.dt_s * 1000)
            try:
                if self.heartbeat and tick % 10 == 1:
                    base = mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                    m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, 0, 4)
                m.system_time_send(0, self.t_ms)
                if tick % 5 == 0:
                    m.sys_status_send(0, 0, 0, 500, 22200, 1234, -1, 0, 0, 0, 0, 0, 0)
            except OSError:
                gone = True
            try:
                data = c.recv(4096)
            except BlockingIOError:
                data = b""
            except OSError:
                break
            for msg in (m.parse_buffer(data) or []) if data else []:
                try:
                    self._handle(m, msg)  # records the command before it answers
                except OSError:
                    gone = True
            if gone and not data:
                break
            time.sleep(0.005)
        c.close()

    def _handle(self, m, msg) -> None:
        self.received.append(msg)
        t = msg.get_type()
        if t in ("PARAM_REQUEST_READ", "PARAM_SET") and msg.param_id in self.drop_once:
            self.drop_once.discard(msg.param_id)
            return
        if t == "PARAM_REQUEST_READ":
            name = msg.param_id
            if msg.param_index >= 0:
                name = sorted(self.params)[msg.param_index]
            if name in self.params:
                self._send_param(m, name)
        elif t == "PARAM_REQUEST_LIST":
            for name in sorted(self.params):
                self._send_param(m, name)
        elif t == "PARAM_SET":
            if msg.param_id in self.params:
                v = msg.param_value
                if self.ptypes[msg.param_id] != mav.MAV_PARAM_TYPE_REAL32:
                    v = float(round(v))
                self.params[msg.param_id] = v
                self._send_param(m, msg.param_id)
        elif t == "COMMAND_LONG":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            self.commands.append((self.t_ms / 1000, msg.command, p))
            result = mav.MAV_RESULT_ACCEPTED
            if msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                if self.accept_interval:
                    self.intervals[int(msg.param1)] = int(msg.param2)
                else:
                    result = mav.MAV_RESULT_UNSUPPORTED
            if msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
            m.command_ack_send(msg.command, result)
            if msg.command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
                m.message_interval_send(int(msg.param1), self.intervals.get(int(msg.param1), -1))
