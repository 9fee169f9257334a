"""The board's ports: small Protocols by capability, so a procedure names only what it uses of a board.

`MavlinkBoard` implements every one of them; a second board kind (the in-process `benchtool.simboard`,
an on-board script, a future PX4 board) plugs in by implementing the ports a procedure asks for, with no
inheritance from the MAVLink driver (tests/devices/test_ports.py checks both structurally).

- `Clock`: board time and waiting on it (every duration of a procedure is measured on it);
- `Telemetry`: what the board reports (heartbeat ages, armed, the latest message of a type and counts, the
  battery, the attitude, the outputs it drives), plus a per-message listener hook;
- `Motors`: motor tests, servo outputs, arming, and the stop that every exit path calls;
- `Commands`: the command vocabulary (`mavlink`, the dialect module) and a command's answer: take an
  `ack_ticket` before sending, `wait_ack` for the board's result, `refusal` says what a result means;
- `Parameters`: get and set (read back), one or many, and the REAL32 value a board stores;
- `Streams`: message rates (MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL);
- `References`: attitude references (SET_ATTITUDE_TARGET) and RC overrides;
- `Files`: the record of everything received (a tlog per run);
- `Link`: the connection itself (url, ids, connect, close).

The composites below are the sets the procedures take: `MotorBoard` (the thrust sweep, a stop that waits for
the board's own account of its outputs), `PreflightBoard` (the step campaign's checks), `ReferenceBoard` (a
reference sender), `SessionBoard` (one bench session: also its `watch`, the board's refusals, failsafes and
other ground stations) and `BenchBoard` (a whole step run: every port).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from benchtool.devices.board import Attitude
    from benchtool.devices.board_watch import BoardWatch
    from benchtool.protocols.motor_order import MotorTestTarget

__all__ = [
    "BenchBoard", "Clock", "Commands", "Files", "Link", "MotorBoard", "Motors", "Parameters",
    "PreflightBoard", "ReferenceBoard", "References", "SessionBoard", "Streams", "Telemetry", "port_members",
    "port_mismatches",
]


@runtime_checkable
class Clock(Protocol):
    """Board time (s since boot, as the board stamps its messages) and waiting until it reaches a time."""

    @property
    def board_time_s(self) -> float: ...
    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float: ...


@runtime_checkable
class Telemetry(Clock, Protocol):
    """What the board reports. Message objects are pymavlink-shaped (attributes named as in the dialect)."""

    @property
    def heartbeat_age_s(self) -> float: ...
    @property
    def heartbeat_age_wall_s(self) -> float: ...
    @property
    def armed(self) -> bool: ...
    def latest(self, mtype: str) -> Any | None: ...
    def message_count(self, mtype: str) -> int: ...
    def wait_message(self, mtype: str, timeout_s: float = 2.0) -> Any: ...
    def add_listener(self, callback: Callable[[Any], None]) -> None: ...
    def remove_listener(self, callback: Callable[[Any], None]) -> None: ...
    def battery(self) -> tuple[float, float]: ...
    def attitude(self) -> Attitude | None: ...
    def output_pwm(self, channel: int) -> tuple[float, float] | None: ...


@runtime_checkable
class Motors(Protocol):
    """Motor outputs. `stop_motors` never raises (it runs on the failure paths) and returns the problems."""

    motor_count: int

    def motor_test(self, motor: int, pwm_us: float, timeout_s: float = 1.0) -> int | None: ...
    def motor_test_target(self, motor: int) -> MotorTestTarget: ...
    def set_servo(self, channel: int, pwm_us: float) -> int | None: ...
    def pwm_min(self) -> float: ...
    def stop_motors(self) -> list[str]: ...
    def arm(self, timeout_s: float = 3.0, force: bool = False) -> None: ...
    def disarm(self, timeout_s: float = 3.0, force: bool = True) -> None: ...


@runtime_checkable
class Commands(Protocol):
    """The command vocabulary and the board's answers to commands (COMMAND_ACK)."""

    @property
    def mavlink(self) -> Any: ...
    def ack_ticket(self, command: int) -> tuple[int, int]: ...
    def wait_ack(self, ticket: tuple[int, int], timeout_s: float = 1.0) -> int | None: ...
    def refusal(self, command: int, what: str, result: int | None) -> str | None: ...


@runtime_checkable
class Parameters(Protocol):
    """Board parameters; a set is confirmed by the value read back (ParamError otherwise)."""

    def get_param(self, name: str, timeout_s: float = 2.0) -> float: ...
    def set_param(self, name: str, value: float, timeout_s: float = 2.0) -> float: ...
    def get_params(self, names: Iterable[str], timeout_s: float = 3.0) -> dict[str, float]: ...
    def set_params(self, values: Mapping[str, float], timeout_s: float = 3.0) -> dict[str, float]: ...
    def wire_value(self, name: str, value: float) -> float: ...
    def fetch_all_params(self, timeout_s: float = 10.0) -> dict[str, float]: ...


@runtime_checkable
class Streams(Protocol):
    """Message rates (Hz; 0 off; None the board's default)."""

    def set_message_interval(self, message: str | int, rate_hz: float | None) -> str: ...
    def get_message_intervals(self, messages: Sequence[str], timeout_s: float = 1.0
                              ) -> dict[str, float | None]: ...


@runtime_checkable
class References(Protocol):
    """Attitude references: SET_ATTITUDE_TARGET (a quaternion or Euler angles, rad) or RC sticks (us)."""

    def send_attitude_target(self, q_xyzw: Sequence[float] | None = None, *, roll: float | None = None,
                             pitch: float | None = None, yaw: float | None = None,
                             stamp_s: float | None = None) -> None: ...
    def rc_override(self, channels: Mapping[int, int] | Iterable[int]) -> None: ...
    def rc_release(self) -> None: ...


@runtime_checkable
class Files(Protocol):
    """The record of everything received: one file at a time, swappable between two messages."""

    def start_tlog(self, path: str | os.PathLike) -> None: ...
    def stop_tlog(self) -> None: ...
    @property
    def tlog_file(self) -> str | None: ...


@runtime_checkable
class Link(Protocol):
    """The connection: where it goes, who answers, open and close."""

    url: str
    source_system: int
    target_system: int
    target_component: int

    def connect(self, heartbeat_timeout_s: float = 5.0) -> None: ...
    def close(self) -> None: ...


@runtime_checkable
class MotorBoard(Telemetry, Motors, Commands, Protocol):
    """Motors driven and watched, their commands confirmed: the thrust sweep, a stop and its confirmation."""


@runtime_checkable
class PreflightBoard(Telemetry, Motors, Parameters, Streams, Protocol):
    """What the step campaign's preflight checks read and set."""


@runtime_checkable
class ReferenceBoard(Clock, References, Protocol):
    """What a reference sender needs: the references and the board time to stamp them with."""


@runtime_checkable
class SessionBoard(Link, Telemetry, Motors, Parameters, Streams, Protocol):
    """One bench session: connect, change and restore streams, the board's failsafe set and put back, its
    refusals and other ground stations watched, stop the motors, close."""

    watch: BoardWatch | None


@runtime_checkable
class BenchBoard(Link, Telemetry, Motors, Commands, Parameters, Streams, References, Files, Protocol):
    """Every port: a whole step run."""


def port_members(port: type) -> list[str]:
    """The names a port asks for (its own and those of the ports it extends)."""
    names: set[str] = set()
    for cls in port.__mro__:
        if cls is object or cls is Protocol or not getattr(cls, "_is_protocol", False):
            continue
        names.update(n for n in vars(cls) if not n.startswith("_"))
        names.update(n for n in getattr(cls, "__annotations__", {}) if not n.startswith("_"))
    return sorted(names)


def port_mismatches(board: object, port: type) -> list[str]:
    """What keeps `board` (an instance) from implementing `port`, beyond the names `isinstance` checks: each
    method must accept every parameter of the port's by the same name and kind, with a default where the
    port has one, and ask for nothing more without a default. Empty when it fits."""
    import inspect

    problems: list[str] = []
    for name in port_members(port):
        if not hasattr(board, name):
            problems.append(f"{name}: missing")
            continue
        spec = inspect.getattr_static(port, name, None)
        if not callable(spec) or isinstance(spec, property):
            continue
        impl = getattr(board, name)
        if not callable(impl):
            problems.append(f"{name}: not callable")
            continue
        want = list(inspect.signature(spec).parameters.values())[1:]  # without self
        have = inspect.signature(impl).parameters
        for p in want:
            q = have.get(p.name)
            if q is None or (q.kind != p.kind and not (
                    p.kind is p.POSITIONAL_OR_KEYWORD and q.kind is q.POSITIONAL_OR_KEYWORD)):
                problems.append(f"{name}: no parameter {p.name} ({p.kind.description})")
            elif p.default is not p.empty and q.default is q.empty:
                problems.append(f"{name}: {p.name} needs a default")
        extra = [q.name for n, q in have.items() if n not in {p.name for p in want}
                 and q.default is q.empty and q.kind not in (q.VAR_POSITIONAL, q.VAR_KEYWORD)]
        if extra:
            problems.append(f"{name}: requires {', '.join(extra)} the port does not give")
    return problems
