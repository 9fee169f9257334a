"""What the host learns from the board's traffic beyond the state it keeps: refused or unanswered motor
commands, other ground stations on the link, and the board's own failsafes. `BoardLink` feeds it from its
receive thread (`on_ack`, `on_heartbeat`, `on_statustext`) and `MavlinkBoard.command_long` from the sending
thread (`sent`).

- Refusals: a COMMAND_ACK for a command that moves a motor (MAV_CMD_DO_MOTOR_TEST, DO_SET_SERVO,
  COMPONENT_ARM_DISARM) other than ACCEPTED / IN_PROGRESS is a `failure` ("MAV_CMD_DO_MOTOR_TEST: DENIED");
  a motor command sent after the latest ack of its kind and unanswered for `NO_ACK_S` of wall time is
  `overdue` ("...: no answer"). Acks carry no sequence number: any ack of the command answers the sends
  before it, so a lost ack (a radio link) is forgiven once a later one comes.
- Other ground stations: a GCS HEARTBEAT (a board routes them between its links; it never echoes ours back),
  a COMMAND_ACK addressed to another (system, component), or one for a command this host has no send of
  outstanding (another ground station with the same ids). Each is one line in `others`; the two kinds of
  ack, evidence of another station commanding the board, are in `commanders` too.
- Board failsafes: a STATUSTEXT with "Failsafe" in it (ArduPilot's announce_failsafe: "GCS Failsafe -
  Disarming", "Battery Failsafe"...), kept in `failsafes`.
- The on-board controller's own stops: its STATUSTEXT ("ETC: stopped: mode change", "ETC: error, script
  stopped: ...", board_contract.CONTROLLER_STOP_PREFIXES), every one in `controller_stops` in order (a
  disarm's "ETC: stopped: disarmed" each time: the reader tells a run's own disarm from another's).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from benchtool.protocols.board_contract import CONTROLLER_STOP_PREFIXES

__all__ = ["NO_ACK_S", "BoardWatch", "mav_result_name"]

#: a motor command with no COMMAND_ACK after this much wall time is "no answer"
NO_ACK_S = 1.5
_MAX_LINES = 50


def mav_result_name(mavlink: Any, result: int | None) -> str:
    """DENIED, FAILED, UNSUPPORTED... (MAV_RESULT without its prefix); "no answer" for None."""
    if result is None:
        return "no answer"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"MAV_RESULT {result}"


def mav_cmd_name(mavlink: Any, command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


class BoardWatch:
    def __init__(self, mavlink: Any, system: int, component: int) -> None:
        self.mav = mavlink
        self.system = system
        self.component = component
        self.motor_commands = {mavlink.MAV_CMD_DO_MOTOR_TEST, mavlink.MAV_CMD_DO_SET_SERVO,
                               mavlink.MAV_CMD_COMPONENT_ARM_DISARM}
        self._ok = {mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS}
        self._lock = threading.Lock()
        self._pending: dict[int, deque[float]] = {}  # sends awaiting an ack (to tell acks we never asked for)
        self._unanswered_since: dict[int, float] = {}  # the first send after the latest ack, per command
        self.failures: list[str] = []
        self.others: list[str] = []
        self.commanders: list[str] = []
        self.failsafes: list[str] = []
        self.controller_stops: list[str] = []

    def _note(self, lines: list[str], text: str) -> None:
        if text not in lines and len(lines) < _MAX_LINES:
            lines.append(text)

    # -- fed by the link ------------------------------------------------------------------------------
    def sent(self, command: int, now_wall: float | None = None) -> None:
        with self._lock:
            now = time.monotonic() if now_wall is None else now_wall
            self._pending.setdefault(command, deque()).append(now)
            self._unanswered_since.setdefault(command, now)

    def on_ack(self, msg: Any, now_wall: float | None = None) -> None:
        now = time.monotonic() if now_wall is None else now_wall
        name = mav_cmd_name(self.mav, msg.command)
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        with self._lock:
            if target[0] != 0 and target != (self.system, self.component):
                self._commander(f"system {target[0]} component {target[1]} commands the board (COMMAND_ACK "
                                f"for its {name})")
                return
            queue = self._pending.get(msg.command)
            if not queue:
                self._commander(f"a COMMAND_ACK for {name} that this host did not send (another ground "
                                f"station as system {self.system} component {self.component})")
                return
            queue.popleft()
            while queue and now - queue[0] > NO_ACK_S:  # their acks were lost: this one came after them
                queue.popleft()
            self._unanswered_since.pop(msg.command, None)
            if msg.command in self.motor_commands and msg.result not in self._ok:
                self._note(self.failures, f"{name}: {mav_result_name(self.mav, msg.result)}")

    def _commander(self, text: str) -> None:
        self._note(self.others, text)
        self._note(self.commanders, text)

    def on_heartbeat(self, msg: Any) -> None:
        if msg.type == self.mav.MAV_TYPE_GCS:
            with self._lock:
                self._note(self.others, f"system {msg.get_srcSystem()} component {msg.get_srcComponent()} "
                                        "sends ground-station heartbeats")

    def on_statustext(self, msg: Any) -> None:
        text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
        if "failsafe" in text.lower() and "cleared" not in text.lower():
            with self._lock:
                self._note(self.failsafes, text)
        if text.startswith(CONTROLLER_STOP_PREFIXES):
            with self._lock:
                self.controller_stops.append(text)  # repeats count: each is a stop

    # -- read by the procedures -----------------------------------------------------------------------
    def overdue(self, now_wall: float | None = None) -> str | None:
        """"MAV_CMD_DO_MOTOR_TEST: no answer" when a motor command has waited NO_ACK_S for its ack."""
        now = time.monotonic() if now_wall is None else now_wall
        with self._lock:
            for command, since in self._unanswered_since.items():
                if command in self.motor_commands and now - since > NO_ACK_S:
                    return f"{mav_cmd_name(self.mav, command)}: no answer within {NO_ACK_S:g} s"
        return None
