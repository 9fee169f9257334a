"""The ports of benchtool/devices/ports.py: MavlinkBoard implements every one (names and signatures)."""

from __future__ import annotations

import pytest

from benchtool.devices import ports
from benchtool.devices.board import MavlinkBoard

ALL_PORTS = [ports.Clock, ports.Telemetry, ports.Motors, ports.Commands, ports.Parameters, ports.Streams,
             ports.References, ports.Files, ports.Link, ports.MotorBoard, ports.PreflightBoard,
             ports.ReferenceBoard, ports.SessionBoard, ports.BenchBoard]


@pytest.fixture
def board():
    board = MavlinkBoard("udpout:127.0.0.1:9")  # never connected: construction opens nothing
    # the dialect, as connect() selects it: before that `mavlink` raises BoardError, which isinstance's
    # attribute probe (hasattr) would not catch
    from pymavlink.dialects.v20 import ardupilotmega

    board._mavlink = ardupilotmega
    return board


@pytest.mark.parametrize("port", ALL_PORTS, ids=lambda p: p.__name__)
def test_mavlink_board_implements_every_port(board, port):
    assert isinstance(board, port)
    assert ports.port_mismatches(board, port) == []


def test_motors_port_has_set_servo_and_the_stop():
    assert {"set_servo", "motor_test", "stop_motors", "pwm_min", "motor_count"} <= set(
        ports.port_members(ports.Motors))


def test_ports_split_by_capability():
    assert ports.port_members(ports.Clock) == ["board_time_s", "wait_board_time"]
    assert set(ports.port_members(ports.Clock)) < set(ports.port_members(ports.Telemetry))
    assert not set(ports.port_members(ports.Motors)) & set(ports.port_members(ports.Parameters))
    assert set(ports.port_members(ports.BenchBoard)) == set().union(
        *(ports.port_members(p) for p in (ports.Link, ports.Telemetry, ports.Motors, ports.Commands,
                                          ports.Parameters, ports.Streams, ports.References, ports.Files)))


def test_a_board_without_a_capability_is_told_apart():
    class NoServo:
        motor_count = 4

        def motor_test(self, motor, pwm_us, timeout_s=1.0): ...
        def motor_test_target(self, motor): ...
        def pwm_min(self): ...
        def stop_motors(self): ...
        def arm(self, timeout_s=3.0, force=False): ...
        def disarm(self, timeout_s=3.0, force=True): ...

    assert not isinstance(NoServo(), ports.Motors)
    assert ports.port_mismatches(NoServo(), ports.Motors) == ["set_servo: missing"]


def test_a_signature_that_does_not_fit_is_named():
    class Wrong:
        @property
        def board_time_s(self):
            return 0.0

        def wait_board_time(self, when, stall_timeout_s):  # renamed and without its default
            return when

    assert isinstance(Wrong(), ports.Clock)  # isinstance sees names only: hence port_mismatches
    assert ports.port_mismatches(Wrong(), ports.Clock) == [
        "wait_board_time: no parameter t_s (positional or keyword)",
        "wait_board_time: stall_timeout_s needs a default",
        "wait_board_time: requires when the port does not give"]
