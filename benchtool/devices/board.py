"""The board: a small `Board` Protocol and `MavlinkBoard`, its pymavlink (MAVLink 2, ardupilotmega) driver.

How to use it (the thrust sweep and the step runner both build on this)::

    board = MavlinkBoard("tcp:127.0.0.1:5760", tlog_path="run.tlog")
    board.connect(heartbeat_timeout_s=5)          # BoardError if no heartbeat arrives
    board.set_message_interval("SYS_STATUS", 10)  # SET_MESSAGE_INTERVAL, else the SRn_/MAVn_ parameters
    t0 = board.board_time_s
    board.motor_test(1, 1300, timeout_s=1.0)      # MAV_CMD_DO_MOTOR_TEST, PWM type; re-send before timeout
    board.wait_board_time(t0 + 2.0)               # pace by the board's clock, never by wall-clock sleeps
    volts, amps = board.battery()
    board.stop_motors()                           # never raises: min PWM on every motor used, disarm
    board.close()

The API (MavlinkBoard, which implements every port of `benchtool.devices.ports`: the procedures type
against the ports they use):
- the link (`benchtool.devices.board_link.BoardLink`): connect(heartbeat_timeout_s) -> None, raises
  NoHeartbeat (a BoardError); close(); a context manager; board_time_s, wait_board_time(t_s, stall_timeout_s)
  -> reached; heartbeat_age_s (board time), heartbeat_age_wall_s (monotonic); armed; latest(type),
  message_count(type), wait_message(type, timeout_s); start_tlog(path) / stop_tlog() (everything received, one
  file at a time, swappable mid-link); add_listener(callback) / remove_listener(callback) (a per-message hook
  on the receive thread); mavlink (the dialect module).
- parameters (`benchtool.devices.board_params.BoardParams`): get_param(name), set_param(name, value)
  (PARAM_SET, then the PARAM_VALUE read back must match, else ParamError), get_params(names) and
  set_params({name: value}) -> read-back values (pipelined: one round trip for the lot), wire_value(name,
  value) (the REAL32 the board stores), fetch_all_params() -> {name: value}.
- command_long(cmd, *params, wait_ack=True) -> MAV_RESULT | None; ack_ticket(cmd) before a send, then
  wait_ack(ticket, timeout_s) -> MAV_RESULT | None (to wait outside a lock); refusal(cmd, what, result) ->
  None for ACCEPTED / IN_PROGRESS, else one line ("MAV_CMD_DO_MOTOR_TEST (motor 9 at 1,100 µs): DENIED");
  set_message_interval(msg, rate_hz) ->
  "interval" or the SRn_/MAVn_ parameter it fell back to (rate_hz None: the board's default rate);
  get_message_intervals(messages) -> {msg: Hz, 0 off, None unanswered} (MAV_CMD_GET_MESSAGE_INTERVAL);
  many streams at once, and putting back what a tool changed: `benchtool.devices.streams`.
- motor_test(motor, pwm_us, timeout_s) (MAV_CMD_DO_MOTOR_TEST, PWM type, `motor` in ArduCopter's test
  order A = 1, B = 2, ...; motor_test_target(motor) names the output it spins on the board's frame),
  set_servo(ch, pwm),
  pwm_min() (MOT_PWM_MIN, read once), stop_motors() -> problems (never raises), arm(), disarm().
- battery() -> (voltage_V, current_A), attitude() -> Attitude, output_pwm(ch) -> (pwm_us, t_s) from
  SERVO_OUTPUT_RAW, send_attitude_target(q_xyzw | roll/pitch/yaw), rc_override({ch: pwm}), rc_release().

Design notes:
- A receive thread reads every message, keeps the latest of each type (`latest(type)`), and tracks the
  board's time (see `board_link`). Callers that must wait a duration wait on board time (`wait_board_time`),
  so an accelerated replay plant runs a sweep in a fraction of the wall time and a real board is paced by
  its own clock.
- `heartbeat_age_s` is measured on board time (the board keeps talking but stopped heartbeating) and
  `heartbeat_age_wall_s` on the host's monotonic clock (the link went silent, so board time froze too);
  a watchdog should look at both.
- The host sends a GCS HEARTBEAT every 0.25 s of wall time or 0.2 s of board time, whichever comes first,
  so the board's ground-station failsafe (FS_GCS_*, on board time) sees it (see `board_link`).
- `watch` (`benchtool.devices.board_watch.BoardWatch`): motor commands refused or unanswered, other ground
  stations on the link, the board's failsafe announcements; the procedures' guards read it.
- Sends are serialised by a lock; the receive thread never sends except its heartbeat.
- Every message received can be recorded in a .tlog (pymavlink's own logfile format: 8-byte big-endian
  wall-clock microseconds, then the raw MAVLink frame).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from benchtool.devices.board_link import BoardLink, NoHeartbeat
from benchtool.devices.board_params import BoardError, BoardParams, ParamError
from benchtool.devices.board_watch import mav_cmd_name, mav_result_name
from benchtool.devices.ports import BenchBoard
from benchtool.protocols.attitude import euler_to_quat
from benchtool.protocols.board_contract import FORCE_ARM_DISARM  # param2: force (COMMAND_LONG floats it)
from benchtool.protocols.motor_order import MotorTestTarget, motor_test_target

__all__ = ["Attitude", "Board", "BoardError", "CommandRejected", "MavlinkBoard", "NoHeartbeat", "ParamError"]

UINT16_MAX = 65535

# ArduPilot stream groups (GCS_MAVLink, SRn_ parameters) for the message-interval fallback.
_STREAM_GROUP = {
    "RAW_IMU": "RAW_SENS", "SCALED_PRESSURE": "RAW_SENS",
    "SYS_STATUS": "EXT_STAT", "MEMINFO": "EXT_STAT", "GPS_RAW_INT": "EXT_STAT",
    "SERVO_OUTPUT_RAW": "RC_CHAN", "RC_CHANNELS": "RC_CHAN",
    "GLOBAL_POSITION_INT": "POSITION", "LOCAL_POSITION_NED": "POSITION",
    "ATTITUDE": "EXTRA1", "ATTITUDE_QUATERNION": "EXTRA1", "ATTITUDE_TARGET": "EXTRA1",
    "VFR_HUD": "EXTRA2",
    "BATTERY_STATUS": "EXTRA3", "SYSTEM_TIME": "EXTRA3", "AHRS": "EXTRA3",
    "DEBUG_FLOAT_ARRAY": "EXTRA1",
}


class CommandRejected(BoardError):
    pass


@dataclass(frozen=True)
class Attitude:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_rad_s: float
    pitchspeed_rad_s: float
    yawspeed_rad_s: float
    t_s: float  # board time of the ATTITUDE message


#: Every port of `benchtool.devices.ports` (the procedures type against the narrow ones they use).
Board = BenchBoard


class MavlinkBoard(BoardLink, BoardParams):
    """A board over pymavlink. See the module docstring for the threading and timing model."""

    def __init__(self, url: str, *, motor_count: int = 4, **link: Any) -> None:
        """`link`: the connection's keywords (`BoardLink`: source_system, baud, signing_key, tlog_path,
        source_component); `motor_count`: the motors `stop_motors` always sends to minimum."""
        super().__init__(url, **link)
        self.motor_count = motor_count
        self._motors_used: set[int] = set()
        self._servos_used: set[int] = set()
        self._pwm_min: float | None = None
        self._frame: tuple[float | None, float | None] | None = None

    # -- commands -------------------------------------------------------------------------------------
    def command_long(self, command: int, *params: float, wait_ack: bool = True,
                     timeout_s: float = 1.0) -> int | None:
        """COMMAND_LONG; with `wait_ack` return MAV_RESULT (None when no ack came in time)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        ticket = self.ack_ticket(command)
        if self.watch is not None:
            self.watch.sent(command)
        self._send("command_long", self.target_system, self.target_component, command, 0, *p[:7])
        if not wait_ack:
            return None
        return self.wait_ack(ticket, timeout_s)

    def ack_ticket(self, command: int) -> tuple[int, int]:
        """Take before sending `command`: `wait_ack(ticket)` then waits for an ack received after it."""
        with self._cond:
            return command, self._acks.get(command, (0, 0))[1]

    def wait_ack(self, ticket: tuple[int, int], timeout_s: float = 1.0) -> int | None:
        """The MAV_RESULT of the first COMMAND_ACK of the ticket's command received after it (None: none
        came within `timeout_s` of wall time)."""
        command, n = ticket
        with self._cond:
            if not self._wait_until(lambda: self._acks.get(command, (0, 0))[1] != n,
                                    time.monotonic() + timeout_s):
                return None
            return self._acks[command][0]

    def refusal(self, command: int, what: str, result: int | None) -> str | None:
        """None when `result` is ACCEPTED or IN_PROGRESS, else one line naming the command and the result:
        "MAV_CMD_DO_MOTOR_TEST (motor 9 at 1,100 us): DENIED"."""
        if result in (self._mavlink.MAV_RESULT_ACCEPTED, self._mavlink.MAV_RESULT_IN_PROGRESS):
            return None
        detail = f" ({what})" if what else ""
        return f"{mav_cmd_name(self._mavlink, command)}{detail}: {mav_result_name(self._mavlink, result)}"

    def _check(self, what: str, command: int, result: int | None) -> None:
        problem = self.refusal(command, what, result)
        if problem is not None:
            raise CommandRejected(problem)

    def set_message_interval(self, message: str | int, rate_hz: float | None, link: int = 0) -> str:
        """Ask for `message` at `rate_hz` (0 stops it; None: the board's default rate, interval 0, which also
        turns on a message that has no rate of its own, such as the event message). Returns "interval" or the
        SRn_/MAVn_ parameter it fell back to; BoardError if neither worked."""
        mav = self._mavlink
        msg_id = message if isinstance(message, int) else getattr(mav, f"MAVLINK_MSG_ID_{message}")
        interval_us = 0.0 if rate_hz is None else -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        result = self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        if result == mav.MAV_RESULT_ACCEPTED:
            return "interval"
        if rate_hz is None:  # a stream group's parameter has no "default"
            raise BoardError(f"board refused SET_MESSAGE_INTERVAL {message} at its default rate "
                             f"(result {result})")
        name = message if isinstance(message, str) else mav.mavlink_map[msg_id].msgname
        group = _STREAM_GROUP.get(name)
        if group is None:
            raise BoardError(f"board refused SET_MESSAGE_INTERVAL for {name} and it has no SRn_ stream group")
        # ArduPilot before 4.7 names them SRn_<group>; later ones MAVn_<group> (n counted from 1).
        for pname in (f"SR{link}_{group}", f"MAV{link + 1}_{group}"):
            try:
                self.set_param(pname, max(0, round(rate_hz)), timeout_s=1.0, retries=2)
                return pname
            except ParamError:
                continue
        raise BoardError(f"cannot set the rate of {name}: no SET_MESSAGE_INTERVAL and no SR{link}_{group}")

    def get_message_intervals(self, messages: Sequence[str], timeout_s: float = 1.0
                              ) -> dict[str, float | None]:
        """The rate (Hz) the board sends each message at, from MAV_CMD_GET_MESSAGE_INTERVAL (all asked back to
        back, then the MESSAGE_INTERVAL answers collected): 0.0 for a stream it reports off, None where it did
        not answer or reports the message not available."""
        mav = self._mavlink
        ids = {m: getattr(mav, f"MAVLINK_MSG_ID_{m}") for m in messages}
        with self._cond:
            before = {m: self._intervals.get(i, (0, 0))[1] for m, i in ids.items()}
        for i in ids.values():
            self.command_long(mav.MAV_CMD_GET_MESSAGE_INTERVAL, i, wait_ack=False)
        deadline = time.monotonic() + timeout_s
        out: dict[str, float | None] = {}
        with self._cond:
            def answered() -> bool:
                return all(self._intervals.get(i, (0, 0))[1] > before[m] for m, i in ids.items())

            self._wait_until(answered, deadline)
            for m, i in ids.items():
                got = self._intervals.get(i)
                if got is None or got[1] <= before[m] or got[0] == 0:  # 0: "not available"
                    out[m] = None
                else:
                    out[m] = 0.0 if got[0] < 0 else 1e6 / got[0]
        return out

    def motor_test(self, motor: int, pwm_us: float, timeout_s: float = 1.0, *, wait_ack: bool = False,
                   order: int | None = None) -> int | None:
        """MAV_CMD_DO_MOTOR_TEST, PWM throttle type, `motor` numbered as ArduCopter numbers it: the motor's
        test order (A = 1; `motor_test_target` says which output that is). Param 6 says so
        (MOTOR_TEST_ORDER_SEQUENCE), though ArduCopter never reads it. The board stops the motor after
        `timeout_s`: re-send well before that to keep it running."""
        mav = self._mavlink
        self._require()
        self._motors_used.add(int(motor))
        order = mav.MOTOR_TEST_ORDER_SEQUENCE if order is None else order
        return self.command_long(mav.MAV_CMD_DO_MOTOR_TEST, motor, mav.MOTOR_TEST_THROTTLE_PWM, pwm_us,
                                 timeout_s, 1, order, wait_ack=wait_ack)

    def motor_test_target(self, motor: int) -> MotorTestTarget:
        """What motor-test number `motor` spins on this board's frame (FRAME_CLASS/FRAME_TYPE, read once;
        a board without them gives a target whose outputs are unknown)."""
        if self._frame is None:
            try:
                got = self.get_params(["FRAME_CLASS", "FRAME_TYPE"], timeout_s=0.6, rounds=2)
                self._frame = (got["FRAME_CLASS"], got["FRAME_TYPE"])
            except BoardError:
                self._frame = (None, None)
        return motor_test_target(*self._frame, motor)

    def set_servo(self, channel: int, pwm_us: float, *, wait_ack: bool = False) -> int | None:
        """MAV_CMD_DO_SET_SERVO: the alternative to a motor test (needs a servo function that allows it)."""
        self._servos_used.add(int(channel))
        return self.command_long(self._mavlink.MAV_CMD_DO_SET_SERVO, channel, pwm_us, wait_ack=wait_ack)

    def pwm_min(self) -> float:
        """MOT_PWM_MIN, read once (1000 us if the board does not answer)."""
        if self._pwm_min is None:
            try:
                self._pwm_min = self.get_param("MOT_PWM_MIN", timeout_s=0.6, retries=2)
            except BoardError:
                self._pwm_min = 1000.0
            if self._pwm_min <= 0:  # ArduPilot: 0 means "use the RC3 range"; 1000 us is its usual bottom
                self._pwm_min = 1000.0
        return self._pwm_min

    def stop_motors(self) -> list[str]:
        """Every motor used (and 1..motor_count) to MOT_PWM_MIN at once, RC overrides released, disarm
        (first, amid the motor tests, and last). Never raises (it runs on the failure paths); returns the
        problems met."""
        problems: list[str] = []
        if self._conn is None:
            return ["board not connected"]
        mav = self._mavlink
        pwm = self._pwm_min if self._pwm_min is not None else 1000.0  # no round trip before the first stop
        motors = sorted(self._motors_used | set(range(1, self.motor_count + 1)))
        # The disarm goes first, and again last. First: on ArduCopter a motor test on an armed board is
        # accepted, and its end (the pulse below, or its timeout) disarms the motor layer only
        # (motor_test_stop: motors->armed(false)), never the arming state. A disarm after that returns at
        # once (AP_Arming_Copter::disarm: the motors are not armed), ACCEPTED, and the board stays armed: the
        # heartbeat says disarmed while the on-board script, which reads arming:is_armed(), drives on (seen
        # on SITL under load, when the firmware ran the pulse before the disarm: 5 s of board time, until a
        # re-sent stop's motor test armed the motor layer again and its disarm took). Last: a lost first one.
        self._disarm_now(problems)
        for _ in range(2):  # twice: a datagram may be lost
            for m in motors:
                try:
                    self.command_long(mav.MAV_CMD_DO_MOTOR_TEST, m, mav.MOTOR_TEST_THROTTLE_PWM, pwm, 0.5, 1,
                                      mav.MOTOR_TEST_ORDER_SEQUENCE, wait_ack=False)
                except Exception as exc:
                    problems.append(f"motor {m}: {exc}")
            for ch in sorted(self._servos_used):
                try:
                    self.set_servo(ch, pwm)
                except Exception as exc:
                    problems.append(f"servo {ch}: {exc}")
        # a disarm while those tests run: a board that another station's motor test left half disarmed
        # (arming state armed, motor layer off: its disarm does nothing) has its motor layer armed again by
        # them, so this disarm takes; ArduCopter runs the test on at minimum until the pulse below
        self._disarm_now(problems)
        # then end the test outright: a pulse outside 800-2200 us stops ArduCopter's motor test at once,
        # every output to minimum. Needed on ArduCopter: it tests one motor at a time and writes only the
        # motor of the latest command, so a burst of per-motor stops can leave the running one where it was
        try:
            self.command_long(mav.MAV_CMD_DO_MOTOR_TEST, motors[0], mav.MOTOR_TEST_THROTTLE_PWM, 0, 0, 1,
                              mav.MOTOR_TEST_ORDER_SEQUENCE, wait_ack=False)
        except Exception as exc:
            problems.append(f"motor test stop: {exc}")
        try:
            self.rc_release()
        except Exception as exc:
            problems.append(f"rc release: {exc}")
        self._disarm_now(problems)
        return problems

    def _disarm_now(self, problems: list[str]) -> None:
        """A forced disarm, not waited for. Always, not only when the host believes the board armed: the
        armed state comes from a 1 Hz heartbeat, so a stop in the second after an arm command would skip it
        while the board is armed and its script drives the motors (seen on SITL: the outputs ran 14.6 s,
        until the firmware's own auto-disarm). A disarm of a disarmed board is accepted, changes nothing."""
        try:
            self.command_long(self._mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_ARM_DISARM, wait_ack=False)
        except Exception as exc:
            problems.append(f"disarm: {exc}")

    def arm(self, timeout_s: float = 3.0, force: bool = False) -> None:
        mav = self._mavlink
        self._check("arm", mav.MAV_CMD_COMPONENT_ARM_DISARM,
                    self.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM_DISARM if force else 0,
                                      timeout_s=timeout_s))
        self._wait_armed(True, timeout_s)

    def disarm(self, timeout_s: float = 3.0, force: bool = True) -> None:
        mav = self._mavlink
        self._check("disarm", mav.MAV_CMD_COMPONENT_ARM_DISARM,
                    self.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_ARM_DISARM if force else 0,
                                      timeout_s=timeout_s))
        self._wait_armed(False, timeout_s)

    def _wait_armed(self, want: bool, timeout_s: float) -> None:
        with self._cond:
            if not self._wait_until(lambda: self._armed == want, time.monotonic() + timeout_s):
                raise BoardError(f"board did not report {'armed' if want else 'disarmed'} in its heartbeat")

    # -- telemetry ------------------------------------------------------------------------------------
    def battery(self) -> tuple[float, float]:
        """(voltage_V, current_A) from the newer of SYS_STATUS and BATTERY_STATUS; NaN where unknown."""
        with self._cond:
            ss, bs = self._latest.get("SYS_STATUS"), self._latest.get("BATTERY_STATUS")
        cands = []
        if ss is not None and ss.voltage_battery not in (0, UINT16_MAX):
            amps = ss.current_battery / 100.0 if ss.current_battery >= 0 else math.nan
            cands.append((ss._timestamp, ss.voltage_battery / 1000.0, amps))
        if bs is not None:
            cells = [v for v in bs.voltages if v not in (UINT16_MAX, 0)]
            cells += [v for v in getattr(bs, "voltages_ext", []) if v not in (0, UINT16_MAX)]
            if cells:
                amps = bs.current_battery / 100.0 if bs.current_battery >= 0 else math.nan
                cands.append((bs._timestamp, sum(cells) / 1000.0, amps))
        if not cands:
            return math.nan, math.nan
        _, v, a = max(cands, key=lambda c: c[0])
        return v, a

    def output_pwm(self, channel: int) -> tuple[float, float] | None:
        """(pwm_us, board time) the board reports driving on output `channel` (1-16), from the latest
        SERVO_OUTPUT_RAW; None if none came yet. The echo of a motor command, so callers can time a step
        from when the output really changed rather than from when the command was sent."""
        m = self.latest("SERVO_OUTPUT_RAW")
        if m is None or not 1 <= channel <= 16:
            return None
        pwm = getattr(m, f"servo{channel}_raw", None)
        if pwm is None:
            return None
        return float(pwm), m.time_usec * 1e-6

    def attitude(self) -> Attitude | None:
        m = self.latest("ATTITUDE")
        if m is None:
            return None
        return Attitude(m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed, m.time_boot_ms * 1e-3)

    def send_attitude_target(self, q_xyzw: Sequence[float] | None = None, *, roll: float | None = None,
                             pitch: float | None = None, yaw: float | None = None, thrust: float = 0.5,
                             body_rates: Sequence[float] | None = None, stamp_s: float | None = None) -> None:
        """SET_ATTITUDE_TARGET from a quaternion (x, y, z, w: sent scalar-first as MAVLink wants) or Euler
        angles (rad, ZYX). Body rates are ignored unless given. Stamped (time_boot_ms) with `stamp_s` of board
        time, by default the latest board time."""
        if q_xyzw is None:
            q_wxyz = list(euler_to_quat(roll or 0.0, pitch or 0.0, yaw or 0.0))
        else:
            x, yq, z, w = (float(v) for v in q_xyzw)
            q_wxyz = [w, x, yq, z]
        mask = 0 if body_rates is not None else 0b00000111  # bits 0-2: ignore body roll/pitch/yaw rate
        rates = list(body_rates) if body_rates is not None else [0.0, 0.0, 0.0]
        # rounded, not truncated: board time is a count of the board's milliseconds times 1e-3, and int()
        # of 4.007 * 1000 is 4006 (about 1 stamp in 170 went out a millisecond early)
        stamp_ms = round((self.board_time_s if stamp_s is None else stamp_s) * 1000) & 0xFFFFFFFF
        self._send("set_attitude_target", stamp_ms, self.target_system,
                   self.target_component, mask, q_wxyz, *rates, thrust)

    def rc_override(self, channels: Mapping[int, int] | Iterable[int]) -> None:
        """RC_CHANNELS_OVERRIDE: {channel (1-based): pwm_us} or a sequence from channel 1; others ignored."""
        chans = dict(channels) if isinstance(channels, Mapping) else dict(enumerate(channels, start=1))
        # chan1-8: UINT16_MAX = ignore; chan9-18: 0 = ignore (MAVLink common.xml).
        raw = [UINT16_MAX] * 8 + [0] * 10
        for ch, pwm in chans.items():
            if not 1 <= ch <= 18:
                raise BoardError(f"RC channel {ch} out of range 1..18")
            raw[ch - 1] = int(pwm)
        self._send("rc_channels_override", self.target_system, self.target_component, *raw)

    def rc_release(self) -> None:
        """Give channels 1-18 back to the RC receiver (0 releases 1-8, UINT16_MAX-1 releases 9-18)."""
        self._send("rc_channels_override", self.target_system, self.target_component,
                   *([0] * 8 + [UINT16_MAX - 1] * 10))
