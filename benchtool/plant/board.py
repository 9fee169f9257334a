"""The simulated board: MAVLink 2 (ardupilotmega) in and out, parameters, commands, streams, outputs.

Everything runs on board time `t` (seconds since boot), advanced by the event loop; messages carry it
(time_boot_ms, time_usec) so clients pace by it. The board contract (benchtool.protocols.board_contract,
docs/board-contract.md) says what a real board must offer; this is one implementation of it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.plant import commands
from benchtool.plant.board_constants import MOTORS, MotorTest
from benchtool.plant.faults import Fault
from benchtool.plant.firmware import Firmware
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.signing_state import shared_signing_state
from benchtool.protocols import board_contract as bc
from benchtool.protocols import motor_order
from benchtool.protocols.attitude import euler_to_quat, quat_to_euler

M = mavlink
COMPONENT = M.MAV_COMP_ID_AUTOPILOT1
MAX_STREAM_HZ = 1000.0
#: ArduCopter runs failsafe_gcs_check in its three_hz_loop (3.3 Hz)
FS_GCS_CHECK_PERIOD_S = 0.3


@dataclass
class BoardOptions:
    attitude_rate_hz: float = 50.0
    signing_key: bytes | None = None
    faults: list[Fault] = field(default_factory=list)
    sysid: int = 1


class _Out:
    """pymavlink writes packed messages here; the board forwards them unless the link is down."""

    def __init__(self, board: Board):
        self.board = board

    def write(self, buf: bytes) -> None:
        self.board._emit(bytes(buf))


class Board:
    def __init__(
        self,
        physics: Physics,
        sched: Scheduler,
        send: Callable[[bytes], None],
        recorder: Recorder,
        options: BoardOptions,
        onboard: object | None = None,
    ):
        self.physics = physics
        self.sched = sched
        self._send = send
        self.rec = recorder
        self.opt = options
        self.onboard = onboard  # benchtool.plant.onboard.Onboard, or None while the model is unavailable
        self.t = 0.0
        self.params: dict[str, float] = {p.name: float(p.default) for p in bc.ALL_PARAMS}
        self.params["SYSID_THISMAV"] = float(options.sysid)
        self.params["SR0_EXTRA1"] = float(round(options.attitude_rate_hz))
        self.mav = mavlink.MAVLink(_Out(self), srcSystem=options.sysid, srcComponent=COMPONENT)
        self.mav.robust_parsing = True
        if options.signing_key is not None:
            self.mav.signing.secret_key = options.signing_key
            self.mav.signing.link_id = 0
            # 10 us units since 2015-01-01, from the wall clock as ArduPilot does: receivers reject a
            # stream whose timestamps are far behind their own
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
            self.mav.signing.sign_outgoing = True
        self.parsers: dict[int, mavlink.MAVLink] = {}
        # one signing state for every link: a stream's timestamps must rise across connections (MAVLink 2's
        # replay rule), so a frame recorded on one TCP connection cannot be replayed on another
        self.signing_in = shared_signing_state(options.signing_key)
        self.rx_chan = 0  # the link channel of the message being handled (the lock below is per link)
        #: whoever started the running motor test or armed the board: (system id, link channel). Motor and
        #: arming commands from anyone else are DENIED until the board is disarmed (the plant's rule, a lab
        #: board's; ArduPilot has no such lock)
        self.owner: tuple[int, int] | None = None
        self.gcs_seen_s: float | None = None  # last HEARTBEAT from SYSID_MYGCS (board time)
        self.failsafe_gcs = False
        #: forward(chan, frame): send a frame to every link but `chan` (a board routes broadcast messages
        #: between its links, so one ground station sees another's heartbeat); None: a single link
        self.forward: Callable[[int, bytes], None] | None = None
        self.counters = {"rx": 0, "unsigned_ignored": 0, "bad_data": 0, "tx": 0, "tx_dropped_link": 0}
        # state
        self.armed = False  # ArduPilot's arming state (AP_Arming; what a script's arming:is_armed() reads)
        #: ArduCopter's motor layer disarmed while the arming state stays armed: what a motor test ending on
        #: an armed board leaves (motor_test_stop calls motors->armed(false) only). The heartbeat then shows
        #: disarmed, a script's overrides still drive the outputs, and a disarm is a no-op until a new motor
        #: test arms the motor layer again (seen on ArduCopter 4.5 SITL; commands.py, motor_test)
        self.motors_off_while_armed = False
        #: the Python model's stand-in for the script's latched "motors shut down" stop: set when it
        #: fires, cleared by a disarm (or ETC_ENABLE 0), as the script's latch is
        self._spool_stop_latched = False
        #: ArduCopter's flight mode in the HEARTBEAT: STABILIZE (0), always; a test may set another to see
        #: a tool refuse it (the plant has no modes of its own)
        self.custom_mode = 0
        self.motor_test: MotorTest | None = None
        self.outputs = [1000] * 4 + [0] * 4  # servo1..8 PWM (us)
        self.held_pwm = [1000.0] * MOTORS  # what the controller last commanded
        self.reference = (0.0, 0.0, 0.0)  # roll, pitch, yaw (rad) the controller tracks
        self.ref_quat = (1.0, 0.0, 0.0, 0.0)  # the same, scalar-first (MAVLink order)
        self.ref_source = "level"
        self.rc_override: dict[int, int] = {}
        self.rc_last_s: float | None = None
        self.heartbeat_stopped = False
        self.link_down = False
        self.scale_fault: Callable[[str | None], None] | None = None
        self.stream_hz: dict[str, float] = {}
        self.event_enabled = True
        # the parameter table (the stock-firmware option changes it) and the firmware (MAVFTP, reboot)
        self.param_specs: tuple[bc.Param, ...] = bc.ALL_PARAMS
        self.param_by_name: dict[str, bc.Param] = dict(bc.PARAMS_BY_NAME)
        self.firmware: Firmware | None = None
        self.boot_s = 0.0  # board time of the last boot: messages carry the time since it
        self._apply_outputs("boot")

    # --- time and startup ----------------------------------------------------------------------
    def start(self) -> None:
        # faults first: at equal board times they take effect before that instant's messages
        for fault in self.opt.faults:
            self.sched.at(fault.at_s, lambda t, f=fault: self._fault(f, True))
            if fault.duration_s is not None:
                self.sched.at(fault.at_s + fault.duration_s, lambda t, f=fault: self._fault(f, False))
        self.start_streams()
        self._schedule_control()
        self.sched.every(FS_GCS_CHECK_PERIOD_S, self._failsafe_gcs_check, "fs-gcs", FS_GCS_CHECK_PERIOD_S)
        self.statustext(M.MAV_SEVERITY_INFO, "benchtool plant: board ready")

    def start_streams(self) -> None:
        """Every stream at its default rate (at start, and after a reboot)."""
        rate = self.opt.attitude_rate_hz
        for name, (hz, _) in bc.STREAMS.items():
            if name == bc.EVENT_MESSAGE:
                continue
            if name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
                hz = rate
            elif name in ("SYS_STATUS", "BATTERY_STATUS"):
                hz = self.params["SR0_EXTRA3"]
            self.set_stream(name, hz)

    def set_stream(self, name: str, hz: float) -> None:
        """Stream `name` at hz (0 stops it). Phase: the next tick is one period from now."""
        hz = min(max(hz, 0.0), MAX_STREAM_HZ)
        self.stream_hz[name] = hz
        token = ("stream", name)
        if hz <= 0.0:
            self.sched.cancel(token)
            return
        period = 1.0 / hz
        start = math.floor(self.t / period + 1e-9) * period + period if self.t > 0 else 0.0
        self.sched.every(period, lambda t, n=name: self._stream(n, t), token, start)

    def _schedule_control(self) -> None:
        hz = max(1.0, self.params["ETC_LOOP_HZ"])
        period = 1.0 / hz
        start = math.floor(self.t / period + 1e-9) * period + period
        self.sched.every(period, self._control_sample, "control", start)

    # --- sending -------------------------------------------------------------------------------
    def _emit(self, buf: bytes) -> None:
        if self.link_down:
            self.counters["tx_dropped_link"] += 1
            return
        self.counters["tx"] += 1
        self._send(buf)

    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])
        self.rec.write("event", self.t, what="statustext", severity=severity, text=text)

    def _stream(self, name: str, t_board: float) -> None:
        t = t_board - self.boot_s  # what the board reports: time since its boot
        ms = int(t * 1000.0 + 1e-6) & 0xFFFFFFFF
        mav = self.mav
        ph = self.physics
        if name == "HEARTBEAT":
            if not self.heartbeat_stopped:
                self._heartbeat()
        elif name == "SYSTEM_TIME":
            mav.system_time_send(int(t * 1e6), ms)
        elif name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
            roll, pitch, yaw, p, q, r = ph.estimate()
            if name == "ATTITUDE":
                mav.attitude_send(ms, roll, pitch, yaw, p, q, r)
            else:
                w, x, y, z = euler_to_quat(roll, pitch, yaw)
                mav.attitude_quaternion_send(ms, w, x, y, z, p, q, r)
        elif name == "ATTITUDE_TARGET":
            thrust = (self.params["ETC_U_HOVER"] / 1000.0) if self.armed else 0.0
            mav.attitude_target_send(ms, 0b111, self.ref_quat, 0.0, 0.0, 0.0, thrust)
        elif name == "SERVO_OUTPUT_RAW":
            mav.servo_output_raw_send(int(t * 1e6) & 0xFFFFFFFF, 0, *self.outputs)
        elif name == "SYS_STATUS":
            sensors = 0b1111 | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_BATTERY
            mav.sys_status_send(
                sensors,
                sensors,
                sensors,
                150,
                int(ph.voltage_V * 1000),
                int(ph.current_A * 100),
                ph.battery_remaining_pct(),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        elif name == "BATTERY_STATUS":
            cells = int(self.physics.truth.s("battery", "cells"))
            cell_mv = int(ph.voltage_V / cells * 1000)
            volts = [cell_mv] * cells + [65535] * (10 - cells)
            mav.battery_status_send(
                0,
                M.MAV_BATTERY_FUNCTION_ALL,
                M.MAV_BATTERY_TYPE_LIPO,
                32767,
                volts,
                int(ph.current_A * 100),
                int(ph.consumed_As / 3.6),
                -1,
                ph.battery_remaining_pct(),
            )

    def _heartbeat(self) -> None:
        base = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        # ArduCopter reports the motor layer's armed state: a running motor test shows as armed, an arming
        # state whose motor layer a motor test's end disarmed does not
        if (self.armed and not self.motors_off_while_armed) or self.motor_test is not None:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.custom_mode,
                                status)

    def send_param(self, name: str) -> None:
        p = self.param_by_name[name]
        ptype = M.MAV_PARAM_TYPE_INT32 if p.integer else M.MAV_PARAM_TYPE_REAL32
        self.mav.param_value_send(
            name.encode(), self.params[name], ptype, len(self.param_specs), self.param_specs.index(p)
        )

    # --- receiving -----------------------------------------------------------------------------
    def on_data(self, chan: int, data: bytes) -> None:
        if self.link_down:
            return
        parser = self.parsers.get(chan)
        if parser is None:
            parser = mavlink.MAVLink(None, srcSystem=255, srcComponent=0)
            parser.robust_parsing = True
            if self.signing_in is not None:
                parser.signing = self.signing_in
            self.parsers[chan] = parser
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
        for msg in msgs:
            self.rx_chan = chan
            self.handle(msg)

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.counters["bad_data"] += 1
            return
        self.counters["rx"] += 1
        signed = bool(getattr(msg, "_signed", False))
        fields = {k: v for k, v in msg.to_dict().items() if k != "mavpackettype"}
        ignored = None
        if self.opt.signing_key is not None and not signed:
            self.counters["unsigned_ignored"] += 1
            ignored = "unsigned"
        elif hasattr(msg, "target_system") and msg.target_system not in (0, self.mav.srcSystem):
            ignored = "other-target"
        elif mtype in ("SET_ATTITUDE_TARGET", "RC_CHANNELS_OVERRIDE") and not self.may_drive(msg):
            ignored = "not-owner"
        rec = {
            "msg": mtype,
            "fields": fields,
            "src": [msg.get_srcSystem(), msg.get_srcComponent()],
            "signed": signed,
        }
        if ignored:
            rec["ignored"] = ignored
        self.rec.write("rx", self.t, **rec)
        if ignored:
            return
        gcs = msg.get_srcSystem() == int(self.params["SYSID_MYGCS"])
        if mtype in ("HEARTBEAT", "MANUAL_CONTROL") and gcs:
            self.gcs_seen_s = self.t  # ArduPilot: sysid_myggcs_seen() (GCS_Common handle_heartbeat)
        if mtype == "HEARTBEAT" and self.forward is not None:
            self.forward(self.rx_chan, bytes(msg.get_msgbuf()))
        on_rx = getattr(self.onboard, "on_rx", None)  # the Lua script's mavlink:receive_chan and last_seen
        if on_rx is not None:
            on_rx(msg)
        handler = getattr(self, "_on_" + mtype.lower(), None)
        if handler is not None:
            handler(msg)

    def _on_param_request_list(self, msg) -> None:
        for p in self.param_specs:
            self.send_param(p.name)

    def _on_param_request_read(self, msg) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.param_specs):
                self.send_param(self.param_specs[msg.param_index].name)
            return
        name = _param_name(msg.param_id)
        if name in self.param_by_name:
            self.send_param(name)

    def _on_param_set(self, msg) -> None:
        name = _param_name(msg.param_id)
        p = self.param_by_name.get(name)
        if p is None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {name}"[:50])
            return
        value = float(msg.param_value)
        if (
            not math.isfinite(value)
            or (p.minimum is not None and value < p.minimum)
            or (p.maximum is not None and value > p.maximum)
        ):
            self.statustext(M.MAV_SEVERITY_WARNING, f"{name}: {value:g} out of range"[:50])
        else:
            if p.integer:
                value = float(round(value))
            old = self.params[name]
            self.params[name] = value
            err = self.onboard.set_params(self.params) if (self.onboard and name.startswith("ETC_")) else None
            if err:
                self.params[name] = old
                self.statustext(M.MAV_SEVERITY_WARNING, f"{name}: {err}"[:50])
            else:
                self.rec.write("event", self.t, what="param", name=name, value=value, old=old)
                self._param_changed(name)
        self.send_param(name)

    def _param_changed(self, name: str) -> None:
        v = self.params[name]
        if name == "SR0_EXTRA1":
            for s in ("ATTITUDE", "ATTITUDE_QUATERNION"):
                self.set_stream(s, v)
        elif name == "SR0_EXTRA3":
            for s in ("SYS_STATUS", "BATTERY_STATUS"):
                self.set_stream(s, v)
        elif name == "SYSID_THISMAV":
            self.mav.srcSystem = int(v)
        elif name == "ETC_LOOP_HZ":
            self._schedule_control()
        if name in ("MOT_PWM_MIN", "MOT_PWM_MAX"):
            self._apply_outputs("param")

    def _on_file_transfer_protocol(self, msg) -> None:
        if self.firmware is not None:
            self.firmware.on_ftp(msg)

    def _on_set_attitude_target(self, msg) -> None:
        if msg.type_mask & 0b10000000:  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            return
        w, x, y, z = (float(v) for v in msg.q)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not n > 0.0:
            return
        self._set_reference(quat_to_euler(w / n, x / n, y / n, z / n), "attitude-target")

    def _on_rc_channels_override(self, msg) -> None:
        if self.params["RC_OVERRIDE_TIME"] == 0:  # ArduPilot: 0 disables overrides
            return
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):  # ArduPilot: "only accept control from
            return  # our gcs" (GCS_Common handle_rc_channels_override)
        for ch in range(1, 9):
            v = getattr(msg, f"chan{ch}_raw")
            if v == 65535:  # ignore this field
                continue
            if v == 0:  # release back to the radio
                self.rc_override.pop(ch, None)
            else:
                self.rc_override[ch] = int(v)
        self.rc_last_s = self.t
        self._rc_reference()
        timeout = self.params["RC_OVERRIDE_TIME"]
        if timeout > 0:
            self.sched.at(self.t + timeout, self._rc_timeout, "rc-timeout")

    def _rc_reference(self) -> None:
        angle_max = math.radians(self.params["ANGLE_MAX"] / 100.0)

        def stick(ch: int) -> float:
            v = self.rc_override.get(ch, 1500)
            return max(-1.0, min(1.0, (v - 1500) / 500.0)) * angle_max

        self._set_reference((stick(1), stick(2), 0.0), "rc-override")

    def _rc_timeout(self, t: float) -> None:
        self.rc_override.clear()
        self.rc_last_s = None
        self.rec.write("event", t, what="rc-override-timeout")
        if self.ref_source == "rc-override":
            self._set_reference((0.0, 0.0, 0.0), "level")

    def _set_reference(self, rpy: tuple[float, float, float], source: str) -> None:
        if rpy != self.reference or source != self.ref_source:
            self.rec.write(
                "event",
                self.t,
                what="reference",
                source=source,
                roll_rad=rpy[0],
                pitch_rad=rpy[1],
                yaw_rad=rpy[2],
            )
        self.reference = rpy
        self.ref_quat = euler_to_quat(*rpy)
        self.ref_source = source

    def _on_request_data_stream(self, msg) -> None:
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        sid = msg.req_stream_id
        if sid in (M.MAV_DATA_STREAM_ALL, M.MAV_DATA_STREAM_EXTRA1):
            self._set_param_quiet("SR0_EXTRA1", hz)
        if sid in (M.MAV_DATA_STREAM_ALL, M.MAV_DATA_STREAM_EXTENDED_STATUS, M.MAV_DATA_STREAM_EXTRA3):
            self._set_param_quiet("SR0_EXTRA3", hz)

    def _set_param_quiet(self, name: str, value: float) -> None:
        self.params[name] = float(value)
        self._param_changed(name)

    def _on_command_int(self, msg) -> None:
        self._on_command_long(commands.CommandIntAsLong(msg))

    def _on_command_long(self, msg) -> None:
        result = commands.dispatch(self, msg)
        if result is not None:
            self.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
            self.rec.write("event", self.t, what="command-ack", command=msg.command, result=result)

    # --- outputs -------------------------------------------------------------------------------
    def _apply_outputs(self, reason: str) -> None:
        """Compute servo1..4 from the board's state and hand them to the motors (records changes)."""
        pmin = int(self.params["MOT_PWM_MIN"])
        mt = self.motor_test
        if self.armed and self.params.get("ETC_ENABLE", 1.0) >= 1:
            # the script's overrides (set_output_pwm_chan_timeout) win over whatever ArduCopter writes: a
            # motor test on the armed board, or its motor layer disarmed by one
            motors = [int(round(v)) for v in self.held_pwm]
        elif mt is not None:
            # as ArduCopter's output_test_seq: only the motor under test is written, the others keep what they
            # had (all at minimum when the test starts and during a pause; a switch to another motor leaves
            # the previous one running)
            motors = [pmin] * MOTORS if mt.pause else list(self.outputs[:MOTORS])
            if not mt.pause:
                for out in self.motor_test_outputs(mt.seq):
                    motors[out - 1] = self._motor_test_pwm(mt)
        elif self.armed and not self.motors_off_while_armed:
            motors = [int(round(v)) for v in self.held_pwm]
        else:
            motors = [pmin] * MOTORS
        new = motors + self.outputs[MOTORS:]
        if new != self.outputs or reason == "boot":
            self.outputs = new
            self.rec.write("outputs", self.t, pwm_us=list(new), reason=reason)
        for i in range(MOTORS):
            self.physics.set_pwm(i, float(self.outputs[i]))

    def motor_test_outputs(self, test_number: int) -> tuple[int, ...]:
        """The outputs motor-test number `test_number` spins on the frame FRAME_CLASS/FRAME_TYPE set."""
        return motor_order.outputs_of_test(self.params["FRAME_CLASS"], self.params["FRAME_TYPE"], test_number)

    def _motor_test_pwm(self, mt: MotorTest) -> int:
        pmin, pmax = self.params["MOT_PWM_MIN"], self.params["MOT_PWM_MAX"]
        if mt.pwm_type == M.MOTOR_TEST_THROTTLE_PWM:
            return int(mt.value)
        if mt.pwm_type == M.MOTOR_TEST_THROTTLE_PILOT:
            return int(self.rc_override.get(3, pmin))
        if mt.value <= 100:  # percent (and compass-cal, which ArduCopter treats alike)
            return int(pmin + (pmax - pmin) * mt.value * 1e-2)
        return 0

    def set_servo(self, index: int, pwm: int) -> None:
        self.outputs[index] = pwm
        self.rec.write("outputs", self.t, pwm_us=list(self.outputs), reason="servo")

    # --- the control loop ----------------------------------------------------------------------
    def _control_sample(self, t: float) -> None:
        # The controller runs while armed only: disarmed, its outputs would go nowhere, and the sample
        # costs most of the plant's CPU at --speed 20 (calibration sweeps run disarmed, by motor test).
        # A motor test does not stop it: on ArduCopter the script runs on through one on an armed board.
        if self.onboard is None or not self.armed or self.params.get("ETC_ENABLE", 1.0) < 1:
            self._spool_stop_latched = False  # (a stock board's script: ETC_ENABLE 0 overrides nothing)
            return
        if (self.motors_off_while_armed or self._spool_stop_latched) and not self.onboard.reads_spool_state:
            # the shipped script stops on a shut-down motor layer ("ETC: stopped: motors shut down") and
            # stays stopped until a disarm, though a new motor test arms the motor layer again; the Python
            # model has no stops of its own, so the plant does it for it: every output at minimum
            if not self._spool_stop_latched:
                self.statustext(M.MAV_SEVERITY_WARNING, "ETC: stopped: motors shut down")
            self._spool_stop_latched = True
            self.held_pwm = [float(self.params["MOT_PWM_MIN"])] * MOTORS
            self._apply_outputs("control")
            return
        sample = self.onboard.sample(self.physics.estimate(), self.reference, self.params)
        self.held_pwm = list(sample.pwm_us)
        self._apply_outputs("control")
        if self.event_enabled and sample.event_fields is not None:  # None: the script is not engaged
            data = sample.event_fields
            self.mav.debug_float_array_send(
                int((t - self.boot_s) * 1e6), bc.EVENT_NAME.encode(), int(self.params["ETC_RULE"]), data
            )

    # --- who drives the motors, and the ground-station failsafe --------------------------------
    def requester(self, msg) -> tuple[int, int]:
        return (msg.get_srcSystem(), self.rx_chan)

    def may_drive(self, msg) -> bool:
        """False while a motor test or an armed run belongs to another ground station (system id or link)."""
        return self.owner is None or self.owner == self.requester(msg)

    def _failsafe_gcs_check(self, t: float) -> None:
        commands.failsafe_gcs_check(self, t)

    # --- faults --------------------------------------------------------------------------------
    def _fault(self, fault: Fault, on: bool) -> None:
        name = fault.name
        self.rec.write("event", self.t, what="fault", fault=fault.spec(), active=on)
        if name == "heartbeat-stop":
            self.heartbeat_stopped = on
        elif name == "link-drop":
            self.link_down = on
            if not on:
                self.parsers.clear()  # bytes that were in flight are gone
        elif name in ("scale-silent", "scale-garbage"):
            if self.scale_fault is not None:
                self.scale_fault(name.split("-", 1)[1] if on else None)
        elif name == "battery-collapse":
            self.physics.collapse_battery()
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Battery 1 is critical")
        elif name == "motor-fail":
            assert fault.arg is not None
            self.physics.fail_motor(fault.arg - 1)

    def summary(self) -> dict[str, object]:
        return {**self.counters, "armed": self.armed}


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
