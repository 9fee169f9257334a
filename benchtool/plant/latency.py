"""How late the plant acts on a command, in board time, seen by a plain pymavlink client.

The client reads the TCP socket dry before each command, so the board time it has seen is (to a tick or
two) the board time the plant has reached; then it times, in board time, until the effect shows in a
stream: the new reference in ATTITUDE_TARGET, the motor-test PWM in SERVO_OUTPUT_RAW (both 50 Hz by the
board contract, so the effect is due one stream period after the control tick that follows the command).
Used by tests/plant/test_latency.py and benchmarks/bench_plant.py.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Iterator

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.plant.launcher import start_plant

M = mavlink
STREAM_PERIOD_S = 0.02  # ATTITUDE_TARGET and SERVO_OUTPUT_RAW at their contract rate, 50 Hz


class RawClient:
    """pymavlink's parser on a plain socket: every byte read as soon as it is there."""

    def __init__(self, url: str):
        host, port = url.split(":")[1:]
        self.sock = socket.create_connection((host, int(port)))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink.MAVLink(_SockWriter(self.sock), srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.t_seen = -1.0  # the latest board time (s) stamped on anything received

    def pump(self, timeout_s: float = 0.05) -> list:
        """Everything that has arrived (waiting up to timeout_s for the first bytes), socket read dry."""
        out = []
        wait = timeout_s
        while select.select([self.sock], [], [], wait)[0]:
            data = self.sock.recv(1 << 20)
            if not data:
                break
            for msg in self.parser.parse_buffer(data) or []:
                t = _board_s(msg)
                if t is not None:
                    self.t_seen = max(self.t_seen, t)
                out.append(msg)
            wait = 0.0
        return out

    def close(self) -> None:
        self.sock.close()


class _SockWriter:
    def __init__(self, sock: socket.socket):
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


def _board_s(msg) -> float | None:
    if hasattr(msg, "time_boot_ms"):
        return msg.time_boot_ms / 1000.0
    if msg.get_type() == "SERVO_OUTPUT_RAW":
        return msg.time_usec / 1e6
    return None


def _forever(client: RawClient, wall_timeout_s: float = 10.0) -> Iterator:
    """Every message as it arrives, for `next(...)` with a condition; TimeoutError after wall_timeout_s."""
    deadline = time.monotonic() + wall_timeout_s
    while time.monotonic() < deadline:
        yield from client.pump()
    raise TimeoutError(f"nothing suitable within {wall_timeout_s} s of wall time")


def _quat(roll_deg: float) -> list[float]:
    r = math.radians(roll_deg) / 2
    return [math.cos(r), math.sin(r), 0.0, 0.0]


def _wait_effect(
    client: RawClient, sent_at: float, mtype: str, cond, *, wall_timeout_s: float = 10.0
) -> float:
    """Board seconds from `sent_at` until a message of mtype satisfying cond."""
    msg = next(m for m in _forever(client, wall_timeout_s) if m.get_type() == mtype and cond(m))
    return _board_s(msg) - sent_at


def _send_when_drained(client: RawClient, not_before_s: float, send) -> float:
    """Read until board time not_before_s, read the socket dry, send; returns the board time seen then."""
    while client.t_seen < not_before_s:
        client.pump()
    client.pump(0.0)
    send()
    return client.t_seen


def measure(speed: float, n_refs: int, hold_s: float, *, record: bool = True) -> dict[str, list[float]]:
    """Start a plant at `speed`, and return the board seconds from each command to its effect:
    "motor" (two motor tests on output 1, disarmed, seen in SERVO_OUTPUT_RAW) and "reference" (n_refs
    alternating +-45 deg SET_ATTITUDE_TARGETs, armed, seen in ATTITUDE_TARGET), hold_s board s apart;
    and "board_per_wall", [the board seconds per wall second the client saw while armed]."""
    with start_plant("--wait-client", speed=speed, record=record) as plant:
        client = RawClient(plant.mavlink_url)
        try:
            while client.t_seen < 0.1:
                client.pump()
            idle = next(m.servo1_raw for m in _forever(client) if m.get_type() == "SERVO_OUTPUT_RAW")
            motor: list[float] = []
            for pwm in (1150, 1230):  # disarmed: a motor test on output 1, then a re-send (new value)
                t0 = _send_when_drained(
                    client,
                    client.t_seen + hold_s,
                    lambda p=pwm: client.mav.command_long_send(
                        1, 1, M.MAV_CMD_DO_MOTOR_TEST, 0, 1, M.MOTOR_TEST_THROTTLE_PWM, p, 0.3, 0, 0, 0
                    ),
                )
                motor.append(_wait_effect(client, t0, "SERVO_OUTPUT_RAW", lambda m, p=pwm: m.servo1_raw == p))
            # the test times out, then the board may arm
            _wait_effect(client, 0.0, "SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == idle)
            client.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = next(m for m in _forever(client) if m.get_type() == "COMMAND_ACK")
            if ack.result != M.MAV_RESULT_ACCEPTED:  # armed, the controller runs: the costly case
                raise RuntimeError(f"the plant refused to arm: {ack}")
            ref: list[float] = []
            b0, w0 = client.t_seen, time.monotonic()
            for k in range(n_refs):
                deg = 45.0 if k % 2 == 0 else -45.0
                t0 = _send_when_drained(
                    client,
                    client.t_seen + hold_s,
                    lambda d=deg: client.mav.set_attitude_target_send(0, 1, 1, 0b111, _quat(d), 0, 0, 0, 0.5),
                )

                def shows(m, d=deg) -> bool:
                    return abs(math.degrees(2 * math.atan2(m.q[1], m.q[0])) - d) < 0.5

                ref.append(_wait_effect(client, t0, "ATTITUDE_TARGET", shows))
            board_per_wall = (client.t_seen - b0) / (time.monotonic() - w0)
        finally:  # (b0 is unset when it fails before arming: the rate must not mask that error)
            client.close()
    return {"motor": motor, "reference": ref, "board_per_wall": [board_per_wall]}
