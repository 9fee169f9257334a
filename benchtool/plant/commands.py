"""COMMAND_LONG handling of the simulated board: arm/disarm, motor test, message intervals, servos.

Each handler returns a MAV_RESULT (the board sends the COMMAND_ACK), or None for no answer.
Semantics follow ArduCopter where it has them (motor_test.cpp, GCS_MAVLink); deviations are noted.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as M

from benchtool.plant.board_constants import (
    MOTOR_TEST_TIMEOUT_MAX_S,
    MOTORS,
    RC_MAX_LIMIT_PWM,
    RC_MIN_LIMIT_PWM,
    STREAM_IDS,
    MotorTest,
)
from benchtool.protocols import board_contract as bc

if TYPE_CHECKING:
    from benchtool.plant.board import Board

ARM_FORCE_MAGIC = bc.FORCE_ARM_DISARM
EVENT_MSG_ID = M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY


#: the commands that start motors: refused to a second ground station while the board belongs to the first
_MOTOR_COMMANDS = (M.MAV_CMD_DO_MOTOR_TEST, M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_COMPONENT_ARM_DISARM)


def dispatch(board: Board, msg) -> int | None:
    handler = _HANDLERS.get(msg.command)
    if handler is None:
        return M.MAV_RESULT_UNSUPPORTED
    if msg.command in _MOTOR_COMMANDS and not _is_stop(msg) and not board.may_drive(msg):
        assert board.owner is not None
        board.rec.write("event", board.t, what="denied-not-owner", command=msg.command,
                        src=list(board.requester(msg)), owner=list(board.owner))
        board.statustext(M.MAV_SEVERITY_WARNING, f"Denied: motors belong to system {board.owner[0]}")
        return M.MAV_RESULT_DENIED
    result = handler(board, msg)
    running = board.armed or board.motor_test is not None
    if result == M.MAV_RESULT_ACCEPTED and board.owner is None and running:
        board.owner = board.requester(msg)
    return result


def _is_stop(msg) -> bool:
    """Anyone may stop the motors: a disarm, or the motor test's end-of-test pulse (a PWM outside
    800-2200 us, which ends ArduCopter's test at once)."""
    if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return msg.param1 == 0
    return (msg.command == M.MAV_CMD_DO_MOTOR_TEST and int(msg.param2) == M.MOTOR_TEST_THROTTLE_PWM
            and not RC_MIN_LIMIT_PWM <= msg.param3 <= RC_MAX_LIMIT_PWM)


def arm_disarm(board: Board, msg) -> int:
    if msg.param1 == 1:
        if board.motor_test is not None:
            board.statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Motor test running")
            return M.MAV_RESULT_FAILED
        if board.onboard is None:
            board.statustext(M.MAV_SEVERITY_CRITICAL, "Arm: controller unavailable")
            return M.MAV_RESULT_FAILED
        if not board.armed:
            board.armed = True
            board.onboard.reset()
            board.held_pwm = list(board.onboard.idle_pwm(board.params))
            board.rec.write("event", board.t, what="arm", forced=msg.param2 == ARM_FORCE_MAGIC)
            board._apply_outputs("armed")
            board.statustext(M.MAV_SEVERITY_INFO, "Arming motors")
        return M.MAV_RESULT_ACCEPTED
    if msg.param1 == 0:
        # a disarm of a disarmed board is ACCEPTED and changes nothing, a running motor test included: seen
        # on ArduCopter 4.5 SITL (the test ran on at its PWM); the pulse outside 800-2200 us ends a test.
        # So is a disarm of an armed board whose motor layer a motor test's end disarmed: AP_Arming_Copter::
        # disarm returns at once when the motors are not armed (seen on SITL: the script drove on for 5 s)
        if board.armed and not board.motors_off_while_armed:
            stop_outputs(board, "disarmed")
        return M.MAV_RESULT_ACCEPTED
    return M.MAV_RESULT_DENIED


def stop_outputs(board: Board, reason: str) -> None:
    """Disarm and end any motor test: every motor output to MOT_PWM_MIN at once."""
    was = board.armed or board.motor_test is not None
    board.armed = False
    board.motors_off_while_armed = False
    board.motor_test = None
    board.owner = None
    board.sched.cancel("motor-test")
    board._apply_outputs(reason)
    if was:
        board.rec.write("event", board.t, what="disarm", reason=reason)
        board.statustext(M.MAV_SEVERITY_INFO, "Disarming motors")


def motor_test(board: Board, msg) -> int:
    """MAV_CMD_DO_MOTOR_TEST as ArduCopter: param 1 is the motor's test order (A = 1; param 6, the order,
    is never read), mapped to outputs by FRAME_CLASS/FRAME_TYPE (benchtool.protocols.motor_order); a
    re-send while a test runs updates the value and restarts the timer; at the timeout the output stops
    (or, with a motor count > 1, pauses for half the timeout and moves on to the next motor in test order).
    A number the frame does not have is ACCEPTED and spins nothing until its timeout, as on ArduCopter
    (seen on SITL): a host that wants to know must read FRAME_CLASS/FRAME_TYPE itself (benchtool calibrate
    does).

    ACCEPTED on an armed board too, as ArduCopter 4.5 does on the ground (mavlink_motor_test_check asks for
    landed, not disarmed; seen on its SITL). The test's end then disarms the motor layer only
    (motor_test_stop: motors->armed(false)), never the arming state: see Board.motors_off_while_armed. A
    new test arms the motor layer again (mavlink_motor_test_start: if !motors->armed(), armed(true))."""
    seq, ptype, value, timeout, count = msg.param1, msg.param2, msg.param3, msg.param4, msg.param5
    seq = int(seq)
    count = max(1, int(count))
    if board.motor_test is None:
        board.statustext(M.MAV_SEVERITY_INFO, "starting motor test")
        board.motors_off_while_armed = False
    timeout = min(max(float(timeout), 0.0), MOTOR_TEST_TIMEOUT_MAX_S)
    board.motor_test = MotorTest(seq, int(ptype), float(value), timeout, count, board.t)
    if not _motor_test_output(board, "motor-test"):
        return M.MAV_RESULT_ACCEPTED  # ArduCopter accepts, then stops at the first output
    board.sched.at(board.t + timeout, lambda t: _motor_test_timeout(board), "motor-test")
    return M.MAV_RESULT_ACCEPTED


def _motor_test_output(board: Board, reason: str) -> bool:
    mt = board.motor_test
    assert mt is not None
    if mt.pwm_type not in (
        M.MOTOR_TEST_THROTTLE_PERCENT,
        M.MOTOR_TEST_THROTTLE_PWM,
        M.MOTOR_TEST_THROTTLE_PILOT,
        M.MOTOR_TEST_COMPASS_CAL,
    ):
        end_motor_test(board, "motor-test-bad-type")
        return False
    if not mt.pause:
        pwm = board._motor_test_pwm(mt)
        if not RC_MIN_LIMIT_PWM <= pwm <= RC_MAX_LIMIT_PWM:
            end_motor_test(board, "motor-test-bad-pwm")
            return False
    board._apply_outputs(reason)
    return True


def _motor_test_timeout(board: Board) -> None:
    mt = board.motor_test
    if mt is None:
        return
    if mt.count > 1:
        if not mt.pause:  # output minimum for half the test time, then the next motor
            mt.pause = True
            board._apply_outputs("motor-test-pause")
            board.sched.at(board.t + 0.5 * mt.timeout_s, lambda t: _motor_test_timeout(board), "motor-test")
            return
        mt.pause = False
        mt.seq += 1
        mt.count -= 1
        mt.started_s = board.t
        if not board.motor_test_outputs(mt.seq) or not _motor_test_output(board, "motor-test"):
            end_motor_test(board, "motor-test-timeout")
            return
        board.sched.at(board.t + mt.timeout_s, lambda t: _motor_test_timeout(board), "motor-test")
        return
    end_motor_test(board, "motor-test-timeout")


def end_motor_test(board: Board, reason: str) -> None:
    """ArduCopter's motor_test_stop: "finished motor test" and the motor layer disarmed. On a disarmed board
    that is a full stop; on an armed one the arming state stays armed (Board.motors_off_while_armed)."""
    if board.motor_test is not None:
        board.statustext(M.MAV_SEVERITY_INFO, "finished motor test")
    if not board.armed:
        stop_outputs(board, reason)
        return
    board.motor_test = None
    board.motors_off_while_armed = True
    board.sched.cancel("motor-test")
    board.rec.write("event", board.t, what="motor-layer-disarmed", reason=reason, arming_state="armed")
    board._apply_outputs(reason)


def failsafe_gcs_check(board: Board, t: float) -> None:
    """ArduCopter's failsafe_gcs_check: off when disabled or the GCS was never heard; on after FS_GCS_TIMEOUT
    without its heartbeat, once; cleared when it is heard again. Off during a motor test too: ArduCopter's
    mavlink_motor_test_start sets failsafe_gcs to FS_GCS_DISABLED until motor_test_stop reloads it (checked on
    its SITL: a motor test ran on to its own timeout 5 s after the GCS went silent, then "GCS Failsafe")."""
    if board.params["FS_GCS_ENABLE"] == 0 or board.gcs_seen_s is None or board.motor_test is not None:
        return
    lost = t - board.gcs_seen_s > max(0.0, board.params["FS_GCS_TIMEOUT"])
    if lost and not board.failsafe_gcs:
        board.failsafe_gcs = True
        _failsafe_gcs_on(board, t)
    elif not lost and board.failsafe_gcs:
        board.failsafe_gcs = False
        board.rec.write("event", t, what="failsafe", failsafe="gcs", active=False)
        board.statustext(M.MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")


def _failsafe_gcs_on(board: Board, t: float) -> None:
    """failsafe_gcs_on_event: overrides cleared; disarmed: a warning only; armed on the ground in STABILIZE
    with zero throttle, which the stand always is (should_disarm_on_failsafe): disarm at once."""
    board.rc_override.clear()
    board.rc_last_s = None
    armed = board.armed
    board.rec.write("event", t, what="failsafe", failsafe="gcs", active=True, armed=armed,
                    last_gcs_heartbeat_s=board.gcs_seen_s)
    if not armed:
        board.statustext(M.MAV_SEVERITY_WARNING, "GCS Failsafe")
        return
    if not board.motors_off_while_armed:  # else its disarm is the no-op a GCS's is (arm_disarm)
        stop_outputs(board, "gcs-failsafe")
    board.statustext(M.MAV_SEVERITY_WARNING, "GCS Failsafe - Disarming")


def set_message_interval(board: Board, msg) -> int:
    msg_id, interval_us = int(msg.param1), msg.param2
    if msg_id == EVENT_MSG_ID:  # the event message goes with the control loop: on or off only
        if interval_us in (0, -1):
            board.event_enabled = interval_us == 0
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_DENIED
    name = STREAM_IDS.get(msg_id)
    if name is None:
        return M.MAV_RESULT_DENIED
    if interval_us == -1:
        hz = 0.0
    elif interval_us == 0:
        hz = _default_hz(board, name)
    elif interval_us > 0 and math.isfinite(interval_us):
        hz = 1e6 / interval_us
    else:
        return M.MAV_RESULT_DENIED
    board.set_stream(name, hz)
    return M.MAV_RESULT_ACCEPTED


def _default_hz(board: Board, name: str) -> float:
    if name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
        return board.params["SR0_EXTRA1"]
    if name in ("SYS_STATUS", "BATTERY_STATUS"):
        return board.params["SR0_EXTRA3"]
    return bc.STREAMS[name][0]


def get_message_interval(board: Board, msg) -> int:
    msg_id = int(msg.param1)
    name = STREAM_IDS.get(msg_id)
    if name is None and msg_id != EVENT_MSG_ID:
        return M.MAV_RESULT_DENIED
    if name is None:
        hz = board.params["ETC_LOOP_HZ"] if board.event_enabled else 0.0
    else:
        hz = board.stream_hz.get(name, 0.0)
    _after_ack(board, lambda: board.mav.message_interval_send(msg_id, int(1e6 / hz) if hz > 0 else -1))
    return M.MAV_RESULT_ACCEPTED


def send_autopilot_version(board: Board) -> None:
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    )
    # ArduCopter 4.5.0-official unless the plant's firmware options say otherwise
    version = board.firmware.version_word() if board.firmware is not None else (4 << 24) | (5 << 16) | 255
    board.mav.autopilot_version_send(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)


def _after_ack(board: Board, fn) -> None:
    """Send a requested message right after the COMMAND_ACK (as ArduPilot does): at the same board time."""
    board.sched.at(board.t, lambda t: fn())


def autopilot_capabilities(board: Board, msg) -> int:
    _after_ack(board, lambda: send_autopilot_version(board))
    return M.MAV_RESULT_ACCEPTED


def request_message(board: Board, msg) -> int:
    msg_id = int(msg.param1)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        _after_ack(board, lambda: send_autopilot_version(board))
        return M.MAV_RESULT_ACCEPTED
    name = STREAM_IDS.get(msg_id)
    if name is not None:
        _after_ack(board, lambda: board._stream(name, board.t))
        return M.MAV_RESULT_ACCEPTED
    index = int(msg.param2)
    if msg_id == M.MAVLINK_MSG_ID_PARAM_VALUE and 0 <= index < len(board.param_specs):
        _after_ack(board, lambda: board.send_param(board.param_specs[index].name))
        return M.MAV_RESULT_ACCEPTED
    return M.MAV_RESULT_DENIED


def set_servo(board: Board, msg) -> int:
    """DO_SET_SERVO: outputs 5-8 only; ArduPilot refuses channels assigned to motors."""
    ch, pwm = int(msg.param1), int(msg.param2)
    if 1 <= ch <= MOTORS:
        board.statustext(M.MAV_SEVERITY_WARNING, f"Servo {ch} is a motor output")
        return M.MAV_RESULT_FAILED
    if not 5 <= ch <= 8 or not 0 <= pwm <= 65535:
        return M.MAV_RESULT_DENIED
    board.set_servo(ch - 1, pwm)
    return M.MAV_RESULT_ACCEPTED


def reboot(board: Board, msg) -> int:
    """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (benchtool.plant.firmware)."""
    return board.firmware.reboot_command(msg) if board.firmware is not None else M.MAV_RESULT_UNSUPPORTED


_HANDLERS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_DO_MOTOR_TEST: motor_test,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_DO_SET_SERVO: set_servo,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: autopilot_capabilities,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: reboot,
}


class CommandIntAsLong:
    """COMMAND_INT seen as COMMAND_LONG (x, y, z as params 5-7), for the commands above."""

    def __init__(self, msg):
        self._msg = msg
        self.command = msg.command
        self.param1, self.param2, self.param3, self.param4 = msg.param1, msg.param2, msg.param3, msg.param4
        self.param5, self.param6, self.param7 = float(msg.x), float(msg.y), float(msg.z)

    def get_srcSystem(self) -> int:
        return self._msg.get_srcSystem()

    def get_srcComponent(self) -> int:
        return self._msg.get_srcComponent()
