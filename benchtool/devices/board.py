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

The API (MavlinkBoard; `Board` is the Protocol the procedures type against):
- connect(heartbeat_timeout_s) -> None, raises NoHeartbeat (a BoardError); close(); a context manager.
- board_time_s, wait_board_time(t_s, stall_timeout_s) -> reached; heartbeat_age_s (board time),
  heartbeat_age_wall_s (monotonic); armed; latest(type), message_count(type), wait_message(type, timeout_s).
- get_param(name), set_param(name, value) (PARAM_SET, then the PARAM_VALUE read back must match, else
  ParamError), fetch_all_params() -> {name: value}.
- command_long(cmd, *params, wait_ack=True) -> MAV_RESULT | None; set_message_interval(msg, rate_hz) ->
  "interval" or the SRn_/MAVn_ parameter it fell back to.
- motor_test(motor, pwm_us, timeout_s) (MAV_CMD_DO_MOTOR_TEST, PWM type, board order), set_servo(ch, pwm),
  pwm_min() (MOT_PWM_MIN, read once), stop_motors() -> problems (never raises), arm(), disarm().
- battery() -> (voltage_V, current_A), attitude() -> Attitude, output_pwm(ch) -> (pwm_us, t_s) from
  SERVO_OUTPUT_RAW, send_attitude_target(q_xyzw | roll/pitch/yaw), rc_override({ch: pwm}), rc_release().

Design notes:
- A receive thread reads every message, keeps the latest of each type (`latest(type)`), and tracks the
  board's time: `board_time_s` is the `time_boot_ms` / `time_usec` of the latest message that carries one
  (the largest seen; a `time_usec` that looks like Unix time is ignored). Callers that must wait a duration
  wait on board time (`wait_board_time`), so an accelerated replay plant runs a sweep in a fraction of the
  wall time and a real board is paced by its own clock.
- `heartbeat_age_s` is measured on board time (the board keeps talking but stopped heartbeating) and
  `heartbeat_age_wall_s` on the host's monotonic clock (the link went silent, so board time froze too);
  a watchdog should look at both.
- The host sends a GCS HEARTBEAT at 1 Hz of wall time so the board sees a ground station.
- Sends are serialised by a lock; the receive thread never sends except its heartbeat.
- Every message received can be recorded in a .tlog (pymavlink's own logfile format: 8-byte big-endian
  wall-clock microseconds, then the raw MAVLink frame).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from benchtool.devices.board_params import BoardError, BoardParams, ParamError

__all__ = ["Attitude", "Board", "BoardError", "CommandRejected", "MavlinkBoard", "NoHeartbeat", "ParamError"]

UINT16_MAX = 65535
#: ArduPilot's magic number in param2 of MAV_CMD_COMPONENT_ARM_DISARM: force (disarm even if flying).
FORCE_ARM_DISARM = 21196.0
#: time_usec values above this are Unix time (after 1973), not time since boot.
_UNIX_USEC_THRESHOLD = 1e14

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


class NoHeartbeat(BoardError):
    pass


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


@runtime_checkable
class Board(Protocol):
    """What the procedures need from a board; `MavlinkBoard` is the real one."""

    @property
    def board_time_s(self) -> float: ...
    @property
    def heartbeat_age_s(self) -> float: ...
    @property
    def heartbeat_age_wall_s(self) -> float: ...
    def connect(self, heartbeat_timeout_s: float = 5.0) -> None: ...
    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float: ...
    def get_param(self, name: str, timeout_s: float = 2.0) -> float: ...
    def set_param(self, name: str, value: float, timeout_s: float = 2.0) -> float: ...
    def motor_test(self, motor: int, pwm_us: float, timeout_s: float = 1.0) -> None: ...
    def stop_motors(self) -> list[str]: ...
    def battery(self) -> tuple[float, float]: ...
    def pwm_min(self) -> float: ...
    def output_pwm(self, channel: int) -> tuple[float, float] | None: ...
    def close(self) -> None: ...


def _mavutil():
    """Import pymavlink's mavutil with MAVLink 2 selected (set before the import, as mavutil reads it)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    return mavutil


def _msg_board_time(msg: Any) -> float | None:
    d = msg.__dict__
    if "time_boot_ms" in d:
        return d["time_boot_ms"] * 1e-3
    if "time_usec" in d and 0 < d["time_usec"] < _UNIX_USEC_THRESHOLD:
        return d["time_usec"] * 1e-6
    return None


class MavlinkBoard(BoardParams):
    """A board over pymavlink. See the module docstring for the threading and timing model."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 255,
        baud: int = 115200,
        signing_key: bytes | None = None,
        tlog_path: str | os.PathLike | None = None,
        motor_count: int = 4,
        source_component: int = 190,  # MAV_COMP_ID_MISSIONPLANNER: a ground station
    ) -> None:
        self.url = url
        self.source_system = source_system
        self.source_component = source_component
        self.baud = baud
        self.signing_key = signing_key
        self.tlog_path = tlog_path
        self.motor_count = motor_count
        self.target_system = 0
        self.target_component = 0
        self._conn: Any = None
        self._mavlink: Any = None  # the dialect module selected at connect time
        self._cond = threading.Condition()
        self._send_lock = threading.RLock()  # re-entrant: a signal handler may stop motors mid-send
        self._latest: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._params: dict[str, tuple[float, int, int]] = {}  # name -> (value, type, receipt count)
        self._param_count = -1
        self._param_index: dict[int, str] = {}
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, receipt count)
        self._board_time_s = 0.0
        self._hb_board_s: float | None = None
        self._hb_wall: float | None = None
        self._armed = False
        self._running = False
        self._thread: threading.Thread | None = None
        self._rx_error: BaseException | None = None
        self._motors_used: set[int] = set()
        self._servos_used: set[int] = set()
        self._pwm_min: float | None = None

    # -- connection -----------------------------------------------------------------------------------
    def connect(self, heartbeat_timeout_s: float = 5.0) -> None:
        """Open the link, start the receive thread, wait for the vehicle's first heartbeat."""
        mavutil = _mavutil()
        try:
            conn = mavutil.mavlink_connection(
                self.url, baud=self.baud, source_system=self.source_system,
                source_component=self.source_component, dialect="ardupilotmega",
                **({"retries": 1} if self.url.startswith("tcp:") else {}),
            )
        except Exception as exc:  # serial.SerialException, OSError, ConnectionRefusedError...
            raise BoardError(f"cannot open board link {self.url!r}: {exc}") from exc
        self._mavlink = mavutil.mavlink
        self._conn = conn
        conn.mav.WIRE_PROTOCOL_VERSION = "2.0"
        if self.signing_key is not None:
            if len(self.signing_key) != 32:
                raise BoardError("signing key must be 32 bytes (MAVLink 2 signing)")
            conn.setup_signing(self.signing_key, sign_outgoing=True)
        if self.tlog_path is not None:
            conn.setup_logfile(os.fspath(self.tlog_path))
        self._running = True
        self._thread = threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + heartbeat_timeout_s
        with self._cond:
            while self._hb_wall is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._rx_error is not None:
                    self.close()
                    why = f" ({self._rx_error})" if self._rx_error else ""
                    raise NoHeartbeat(f"no heartbeat from {self.url} within {heartbeat_timeout_s:g} s{why}")
                self._cond.wait(min(left, 0.1))

    def close(self) -> None:
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        if self._conn is not None:
            try:
                if self._conn.logfile is not None:
                    self._conn.logfile.flush()
                    self._conn.logfile.close()
                    self._conn.logfile = None
                self._conn.close()
            except Exception:  # closing a dead link must not mask the real error
                pass
            self._conn = None

    def __enter__(self) -> MavlinkBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _rx_loop(self) -> None:
        last_hb_sent = 0.0
        mav = self._mavlink
        while self._running:
            now = time.monotonic()
            if now - last_hb_sent >= 1.0:
                last_hb_sent = now
                try:
                    with self._send_lock:
                        self._conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                except Exception:
                    pass  # an outbound failure shows up as heartbeat loss on the inbound side
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:  # link died: record it and let heartbeat_age_wall_s grow
                with self._cond:
                    self._rx_error = exc
                    self._cond.notify_all()
                if not self._running:
                    return
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            self._on_message(msg)

    def _on_message(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        mav = self._mavlink
        with self._cond:
            self._latest[mtype] = msg
            self._counts[mtype] = self._counts.get(mtype, 0) + 1
            t = _msg_board_time(msg)
            if t is not None:
                if t + 5.0 < self._board_time_s:  # the board rebooted: follow its clock
                    self._board_time_s = t
                else:
                    self._board_time_s = max(self._board_time_s, t)
            vehicle = mtype == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS
            if vehicle and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                if self.target_system == 0:
                    self.target_system = msg.get_srcSystem()
                    self.target_component = msg.get_srcComponent()
                if msg.get_srcSystem() == self.target_system:
                    self._hb_board_s = self._board_time_s
                    self._hb_wall = time.monotonic()
                    self._armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            elif mtype == "PARAM_VALUE":
                name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
                prev = self._params.get(name)
                self._params[name] = (msg.param_value, msg.param_type, (prev[2] + 1) if prev else 1)
                self._param_count = msg.param_count
                if 0 <= msg.param_index < msg.param_count:  # 65535: an answer to a read by name
                    self._param_index[msg.param_index] = name
            elif mtype == "COMMAND_ACK":
                prev_ack = self._acks.get(msg.command)
                self._acks[msg.command] = (msg.result, (prev_ack[1] + 1) if prev_ack else 1)
            self._cond.notify_all()

    def _require(self) -> Any:
        if self._conn is None:
            raise BoardError("board not connected (call connect() first)")
        return self._conn

    def _send(self, name: str, *args: Any) -> None:
        conn = self._require()
        with self._send_lock:
            getattr(conn.mav, f"{name}_send")(*args)

    # -- state ----------------------------------------------------------------------------------------
    @property
    def board_time_s(self) -> float:
        with self._cond:
            return self._board_time_s

    @property
    def heartbeat_age_s(self) -> float:
        """Board time since the last vehicle heartbeat (inf before the first)."""
        with self._cond:
            return math.inf if self._hb_board_s is None else self._board_time_s - self._hb_board_s

    @property
    def heartbeat_age_wall_s(self) -> float:
        """Host monotonic time since the last vehicle heartbeat (inf before the first)."""
        with self._cond:
            return math.inf if self._hb_wall is None else time.monotonic() - self._hb_wall

    @property
    def armed(self) -> bool:
        with self._cond:
            return self._armed

    def latest(self, mtype: str) -> Any | None:
        """The latest message of a type (pymavlink object), or None."""
        with self._cond:
            return self._latest.get(mtype)

    def message_count(self, mtype: str) -> int:
        with self._cond:
            return self._counts.get(mtype, 0)

    def wait_message(self, mtype: str, timeout_s: float = 2.0) -> Any:
        """Wait (wall time) for a message of `mtype` newer than the call; BoardError on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            start = self._counts.get(mtype, 0)
            while self._counts.get(mtype, 0) == start:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BoardError(f"no {mtype} from the board within {timeout_s:g} s")
                self._cond.wait(min(left, 0.1))
            return self._latest[mtype]

    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float:
        """Block until board time reaches `t_s`; BoardError if board time stops advancing for
        `stall_timeout_s` of wall time (the link is dead). Returns the board time reached."""
        with self._cond:
            last, last_wall = self._board_time_s, time.monotonic()
            while self._board_time_s < t_s:
                self._cond.wait(0.05)
                now = time.monotonic()
                if self._board_time_s > last:
                    last, last_wall = self._board_time_s, now
                elif now - last_wall > stall_timeout_s:
                    raise BoardError(f"board time stalled at {last:.3f} s for {stall_timeout_s:g} s"
                                     " (link lost?)")
            return self._board_time_s

    # -- commands -------------------------------------------------------------------------------------
    def command_long(self, command: int, *params: float, wait_ack: bool = True,
                     timeout_s: float = 1.0) -> int | None:
        """COMMAND_LONG; with `wait_ack` return MAV_RESULT (None when no ack came in time)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        with self._cond:
            n = self._acks.get(command, (0, 0))[1]
        self._send("command_long", self.target_system, self.target_component, command, 0, *p[:7])
        if not wait_ack:
            return None
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._acks.get(command, (0, 0))[1] == n:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.1))
            return self._acks[command][0]

    def _check(self, what: str, result: int | None) -> None:
        if result is None:
            raise CommandRejected(f"{what}: no COMMAND_ACK from the board")
        if result not in (self._mavlink.MAV_RESULT_ACCEPTED, self._mavlink.MAV_RESULT_IN_PROGRESS):
            raise CommandRejected(f"{what}: rejected by the board (MAV_RESULT {result})")

    def set_message_interval(self, message: str | int, rate_hz: float, link: int = 0) -> str:
        """Ask for `message` at `rate_hz` (0 stops it). Returns "interval" or the parameter it set."""
        mav = self._mavlink
        msg_id = message if isinstance(message, int) else getattr(mav, f"MAVLINK_MSG_ID_{message}")
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        result = self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        if result == mav.MAV_RESULT_ACCEPTED:
            return "interval"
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

    def motor_test(self, motor: int, pwm_us: float, timeout_s: float = 1.0, *, wait_ack: bool = False,
                   order: int | None = None) -> int | None:
        """MAV_CMD_DO_MOTOR_TEST, PWM throttle type, motor numbered as on the board (1-based).
        The board stops the motor after `timeout_s`: re-send well before that to keep it running."""
        mav = self._mavlink
        self._require()
        self._motors_used.add(int(motor))
        order = mav.MOTOR_TEST_ORDER_BOARD if order is None else order
        return self.command_long(mav.MAV_CMD_DO_MOTOR_TEST, motor, mav.MOTOR_TEST_THROTTLE_PWM, pwm_us,
                                 timeout_s, 1, order, wait_ack=wait_ack)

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
        """Every motor used (and 1..motor_count) to MOT_PWM_MIN at once, RC overrides released, disarm if
        armed. Never raises (it runs on the failure paths); returns the problems met, if any."""
        problems: list[str] = []
        if self._conn is None:
            return ["board not connected"]
        mav = self._mavlink
        pwm = self._pwm_min if self._pwm_min is not None else 1000.0  # no round trip before the first stop
        motors = sorted(self._motors_used | set(range(1, self.motor_count + 1)))
        for _ in range(2):  # twice: a datagram may be lost
            for m in motors:
                try:
                    self.command_long(mav.MAV_CMD_DO_MOTOR_TEST, m, mav.MOTOR_TEST_THROTTLE_PWM, pwm, 0.5, 1,
                                      mav.MOTOR_TEST_ORDER_BOARD, wait_ack=False)
                except Exception as exc:
                    problems.append(f"motor {m}: {exc}")
            for ch in sorted(self._servos_used):
                try:
                    self.set_servo(ch, pwm)
                except Exception as exc:
                    problems.append(f"servo {ch}: {exc}")
        try:
            self.rc_release()
        except Exception as exc:
            problems.append(f"rc release: {exc}")
        if self.armed:
            try:
                self.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_ARM_DISARM, wait_ack=False)
            except Exception as exc:
                problems.append(f"disarm: {exc}")
        return problems

    def arm(self, timeout_s: float = 3.0, force: bool = False) -> None:
        mav = self._mavlink
        self._check("arm", self.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                                             FORCE_ARM_DISARM if force else 0, timeout_s=timeout_s))
        self._wait_armed(True, timeout_s)

    def disarm(self, timeout_s: float = 3.0, force: bool = True) -> None:
        mav = self._mavlink
        self._check("disarm", self.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                FORCE_ARM_DISARM if force else 0, timeout_s=timeout_s))
        self._wait_armed(False, timeout_s)

    def _wait_armed(self, want: bool, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._armed != want:
                left = deadline - time.monotonic()
                if left <= 0:
                    state = "armed" if want else "disarmed"
                    raise BoardError(f"board did not report {state} in its heartbeat")
                self._cond.wait(min(left, 0.1))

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
                             body_rates: Sequence[float] | None = None) -> None:
        """SET_ATTITUDE_TARGET from a quaternion (x, y, z, w: sent scalar-first as MAVLink wants) or Euler
        angles (rad, ZYX). Body rates are ignored unless given."""
        if q_xyzw is None:
            r, p, y = (roll or 0.0) / 2, (pitch or 0.0) / 2, (yaw or 0.0) / 2
            cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
            cy, sy = math.cos(y), math.sin(y)
            q_wxyz = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
        else:
            x, yq, z, w = (float(v) for v in q_xyzw)
            q_wxyz = [w, x, yq, z]
        mask = 0 if body_rates is not None else 0b00000111  # bits 0-2: ignore body roll/pitch/yaw rate
        rates = list(body_rates) if body_rates is not None else [0.0, 0.0, 0.0]
        self._send("set_attitude_target", int(self.board_time_s * 1000) & 0xFFFFFFFF, self.target_system,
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
