"""What the simulated board and its command handlers (plant/commands.py) share: the motor outputs, the motor
test's limits and state, the streams. Its own module so that the handlers need not import the board that
dispatches to them."""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M

MOTORS = 4
MOTOR_TEST_TIMEOUT_MAX_S = 600.0  # ArduCopter's MOTOR_TEST_TIMEOUT_SEC
RC_MIN_LIMIT_PWM, RC_MAX_LIMIT_PWM = 800, 2200  # ArduPilot's sanity limits for motor-test PWM

#: message id -> the name of the stream it belongs to (what SET_MESSAGE_INTERVAL can change)
STREAM_IDS: dict[int, str] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    M.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    M.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
    M.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "SERVO_OUTPUT_RAW",
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: "ATTITUDE_TARGET",
    M.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
}


@dataclass
class MotorTest:
    seq: int  # the motor's test order (A = 1), as ArduCopter numbers MAV_CMD_DO_MOTOR_TEST; never an output
    pwm_type: int
    value: float
    timeout_s: float
    count: int
    started_s: float
    pause: bool = False  # between motors of a multi-motor test: output minimum
