"""SITL's JSON physics interface, answered with benchtool's stand physics (benchtool.plant.physics).

ArduPilot SITL (`--model JSON:127.0.0.1`) sends one servo packet per physics frame over UDP to
127.0.0.1:9002+10N (magic 18458, frame rate, frame count, 16 PWM values) and waits for one line of JSON
with the vehicle state. Lockstep: the firmware's clock advances by our reply's `timestamp`, so board time
*is* the physics time here, and the firmware runs as fast as we answer (up to its --speedup).

Two rules this build needs (../shared/ardupilot-sitl/README.md): no space after a colon in the JSON
(its parser reads `"gyro":[x,y,z]` with sscanf), and every packet answered, a re-sent one (same frame
count, sent again after 1 s without an answer) included, or the firmware waits for ever.

The servo frames received are the firmware's true outputs: `ServoLog` keeps each change (and the
--record file gets an "outputs" line per change), which is what the safety tests read.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
from dataclasses import dataclass, field
from typing import Any

from benchtool.plant.physics import G, Physics
from benchtool.plant.record import Recorder

SERVO_MAGIC_16 = 18458
SERVO_MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PWM16 = struct.Struct("<16H")
_PWM32 = struct.Struct("<32H")
MOTORS = 4
RECORDED_OUTPUTS = 8  # servo1..8, as the plant's "outputs" lines


class ServoPacketError(ValueError):
    """Not a SITL servo packet (wrong size or magic)."""


@dataclass(frozen=True)
class ServoPacket:
    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


def decode_servo_packet(data: bytes) -> ServoPacket:
    """SITL's binary servo output: magic, frame_rate, frame_count, 16 (or 32) PWM values in us."""
    if len(data) < _HEADER.size:
        raise ServoPacketError(f"servo packet of {len(data)} bytes")
    magic, rate, count = _HEADER.unpack_from(data)
    if magic == SERVO_MAGIC_16 and len(data) >= _HEADER.size + _PWM16.size:
        pwm = _PWM16.unpack_from(data, _HEADER.size)
    elif magic == SERVO_MAGIC_32 and len(data) >= _HEADER.size + _PWM32.size:
        pwm = _PWM32.unpack_from(data, _HEADER.size)
    else:
        raise ServoPacketError(f"servo packet magic {magic} with {len(data)} bytes")
    return ServoPacket(rate, count, pwm)


def encode_servo_packet(frame_rate: int, frame_count: int, pwm: list[int]) -> bytes:
    """The firmware's side of the exchange (tests and benchmarks play the firmware with it)."""
    return _HEADER.pack(SERVO_MAGIC_16, frame_rate, frame_count) + _PWM16.pack(*(list(pwm) + [0] * 16)[:16])


def state_json(t_s: float, roll: float, rate: float) -> bytes:
    """The vehicle state as SITL reads it: one line, no spaces after colons (its sscanf parser).

    The one-axis stand: attitude (roll, 0, 0), body rates (p, 0, 0), at the origin and at rest. The
    accelerometer reads the specific force of a body at rest, -g rotated into the body frame (FRD: z up
    reads -9.81 level); the IMU sits on the roll axis, so the stand's rotation adds no acceleration.
    """
    s, c = math.sin(roll), math.cos(roll)
    return (
        f'\n{{"timestamp":{t_s:.6f},"imu":{{"gyro":[{rate:.7f},0,0],'
        f'"accel_body":[0,{-G * s:.6f},{-G * c:.6f}]}},"position":[0,0,0],'
        f'"attitude":[{roll:.7f},0,0],"velocity":[0,0,0]}}\n'
    ).encode()


@dataclass
class ServoLog:
    """Every change of the firmware's outputs 1-8 as received: (board time s, (pwm1..pwm8))."""

    changes: list[tuple[float, tuple[int, ...]]] = field(default_factory=list)
    last: tuple[int, ...] | None = None
    keep: int = 20000  # the most recent changes kept in memory (the record file keeps all)

    def update(self, t_s: float, pwm: tuple[int, ...]) -> bool:
        out = pwm[:RECORDED_OUTPUTS]
        if out == self.last:
            return False
        self.last = out
        self.changes.append((t_s, out))
        if len(self.changes) > self.keep:
            del self.changes[: self.keep // 2]
        return True


class JsonBackend:
    """One JSON physics exchange per servo packet: outputs into the physics, a step, the state back.

    `scale` (a ScaleEmulator or None) is polled on board time every `scale_poll_s`; `scale_send` writes
    what it says. Pure of sockets apart from `serve_socket`, so tests drive `handle()` directly.
    """

    def __init__(
        self,
        physics: Physics,
        recorder: Recorder | None = None,
        *,
        scale: Any = None,
        scale_send: Any = None,
        scale_poll_s: float = 0.0025,
    ):
        self.physics = physics
        self.rec = recorder
        self.scale = scale
        self.scale_send = scale_send
        self.scale_poll_s = scale_poll_s
        self._next_poll = 0.0
        self.servo = ServoLog()
        self.frames = 0  # packets answered (re-sends included)
        self.resends = 0
        self.bad_packets = 0
        self.last_count: int | None = None
        self.frame_rate = 0
        #: the firmware's clock: the sum of its frame periods (the physics follows to within one fixed step,
        #: whatever the ratio of SIM_RATE_HZ to the physics rate)
        self.t_s = physics.t_s
        self._reply = state_json(0.0, physics.roll, physics.rate)

    def handle(self, data: bytes) -> bytes | None:
        """The reply to one datagram (None for a datagram that is no servo packet)."""
        try:
            pkt = decode_servo_packet(data)
        except ServoPacketError:
            self.bad_packets += 1
            return None
        self.frames += 1
        if pkt.frame_count == self.last_count:  # a re-send: same answer, no time passes
            self.resends += 1
            return self._reply
        if self.last_count is not None and pkt.frame_count < self.last_count and self.rec is not None:
            self.rec.write("event", self.t_s, what="firmware-restart", frame_count=pkt.frame_count)
        self.last_count = pkt.frame_count
        self.frame_rate = pkt.frame_rate
        ph = self.physics
        pwm = pkt.pwm
        if self.servo.update(self.t_s, pwm) and self.rec is not None:
            self.rec.write("outputs", self.t_s, pwm_us=list(pwm[:RECORDED_OUTPUTS]), reason="firmware")
        for i in range(MOTORS):
            ph.set_pwm(i, float(pwm[i]) if pwm[i] > 0 else 1000.0)  # 0: output not driven
        rate_hz = pkt.frame_rate if pkt.frame_rate > 0 else 1.0 / ph.dt_s
        self.t_s += 1.0 / rate_hz
        ph.advance_to(self.t_s)
        if self.scale is not None:
            self._poll_scale()
        self._reply = state_json(self.t_s, ph.roll, ph.rate)
        return self._reply

    def _poll_scale(self) -> None:
        t = self.t_s
        while self._next_poll <= t:
            out = self.scale.poll(self._next_poll)
            if out and self.scale_send is not None:
                self.scale_send(out)
            self._next_poll += self.scale_poll_s

    def serve_socket(self, sock: socket.socket, budget: int = 64) -> int:
        """Answer up to `budget` waiting packets on a non-blocking UDP socket; returns how many."""
        n = 0
        while n < budget:
            try:
                data, addr = sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP "port unreachable" of a reply to a firmware that has gone
                break
            n += 1
            reply = self.handle(data)
            if reply is not None:
                with contextlib.suppress(OSError):  # the firmware went away between packet and answer
                    sock.sendto(reply, addr)
        return n

    def summary(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "resends": self.resends,
            "bad_packets": self.bad_packets,
            "frame_rate_hz": self.frame_rate,
            "output_changes": len(self.servo.changes),
        }
