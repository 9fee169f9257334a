"""The board side of a step run: preflight checks, parameters set and read back, references, echoes, stops.

Small functions over the public API of `benchtool.devices.board.MavlinkBoard` (its tlog switched per run,
a listener for the ATTITUDE_TARGET echo, parameters set and read back in one round trip each).
`step_campaign` strings them into runs.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.devices.board import BoardError, ParamError
from benchtool.devices.ports import MotorBoard, Parameters, PreflightBoard, ReferenceBoard, Streams, Telemetry
from benchtool.devices.streams import CONTRACT_RATES, apply_rates
from benchtool.procedures.bench_session import PreflightError
from benchtool.protocols.attitude import quat_to_euler
from benchtool.protocols.board_contract import (
    CONTROLLER_STOP_ON_DISARM,
    ENABLE_PARAM,
    ETC_PARAMS,
    EVENT_MESSAGE,
    EVENT_NAME,
    PARAMS_BY_NAME,
    STOCK_PARAMS,
)

if TYPE_CHECKING:  # types only: the campaign's plan is built from this module's step kinds
    from benchtool.devices.board_watch import BoardWatch
    from benchtool.procedures.campaign import Campaign, Plan

__all__ = ["PreflightError"]  # (defined with the session, which raises it too) and the functions below

#: RC override: 1500 us is level and +-500 us is +-RC_ANGLE_MAX_DEG (ArduPilot's ANGLE_MAX default, 45 deg).
RC_ANGLE_MAX_DEG = 45.0


# --- preflight --------------------------------------------------------------------------------------------

#: ArduCopter's flight modes (HEARTBEAT custom_mode) a stand run may start in. In the others ArduCopter acts
#: on the references itself (GUIDED, GUIDED_NOGPS) or raises the throttle to hold an altitude or a position
#: (ALT_HOLD, LOITER, POSHOLD, ...), beneath the script's overrides and after any stop (docs/onboard-lua.md).
STAND_MODES = ("STABILIZE", "ACRO")


def require_stand_mode(board: Telemetry, timeout_s: float = 3.0) -> str | None:
    """The flight mode of an ArduCopter board, or PreflightError when it is not one of STAND_MODES; None
    for another autopilot or vehicle type (its modes are its own), or no vehicle heartbeat within
    `timeout_s` (another ground station's may be the latest)."""
    hb = board.latest("HEARTBEAT")
    deadline = time.monotonic() + timeout_s
    while hb is None or hb.type == mavlink.MAV_TYPE_GCS:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        try:
            hb = board.wait_message("HEARTBEAT", timeout_s=left)
        except BoardError:
            return None
    modes = mavutil.mode_mapping_bynumber(hb.type)
    if hb.autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA or modes is not mavutil.mode_mapping_acm:
        return None
    name = modes.get(hb.custom_mode, f"mode {hb.custom_mode}")
    if name not in STAND_MODES:
        raise PreflightError(f"the board is in {name} (custom_mode {hb.custom_mode}): a stand run starts in "
                             "STABILIZE or ACRO, where ArduCopter neither acts on the references nor raises "
                             "the throttle; switch the mode")
    return name


#: The arm and the way back to level, added to a run's reference steps for how long it is armed.
DISARM_DELAY_MARGIN_S = 3.0


def preflight_board(board: PreflightBoard, campaign: Campaign, echo: Callable[[str], None]) -> dict[str, Any]:
    """Board-level checks (once per campaign): what was measured, or PreflightError naming what is off."""
    out: dict[str, Any] = {"heartbeat_age_s": board.heartbeat_age_s}
    limits = campaign.safety
    try:
        offered = board.fetch_all_params(timeout_s=10.0)
    except BoardError as exc:
        hint = ""
        if board.message_count("PARAM_VALUE") == 0:  # it talks but never answers: it ignores what we send
            hint = " (the board answers no request: does it require MAVLink signing, --signing-key?)"
        raise PreflightError(f"cannot read the board's parameter list: {exc}{hint}") from exc
    missing = [p.name for p in ETC_PARAMS if p.name not in offered]
    if missing:
        raise PreflightError(f"board lacks {len(missing)} of {len(ETC_PARAMS)} board-contract parameters: "
                             f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
    out["params_offered"] = len(offered)
    require_stand_mode(board)
    # stock ArduCopter disarms by itself after DISARM_DELAY s "landed" at zero throttle, which a stand always
    # is (its default is 10 s; the SITL bench file sets 0): it would disarm every run longer than that
    delay = offered.get("DISARM_DELAY")
    armed_s = campaign.reference.duration_s + DISARM_DELAY_MARGIN_S
    if delay is not None and 0 < delay < armed_s:
        raise PreflightError(f"DISARM_DELAY is {delay:g} s: ArduCopter disarms a landed board at zero "
                             f"throttle after that, and a stand always is; each run is armed for about "
                             f"{armed_s:g} s: set DISARM_DELAY 0 (no auto-disarm) for the stand")
    out["mot_pwm_min_us"] = board.pwm_min()  # read now: the stop path must not wait for a round trip
    out["stock_params_missing"] = [p.name for p in STOCK_PARAMS if p.name not in offered]
    # stock ArduPilot running benchtool's on-board script: its switch, which the session turns on and back
    out["onboard_switch"] = ENABLE_PARAM.name if ENABLE_PARAM.name in offered else None

    out["streams"] = request_streams(board)
    rates = measure_rates(board, ("ATTITUDE", EVENT_MESSAGE), window_s=1.0, stall_s=limits.link_timeout_s * 2)
    out["attitude_rate_hz"] = rate_hz = rates["ATTITUDE"]
    out["event_rate_hz"] = rates[EVENT_MESSAGE]
    if not rate_hz >= limits.min_attitude_rate_hz:
        raise PreflightError(f"ATTITUDE arrives at {rate_hz:.1f} Hz (board time), below the "
                             f"{limits.min_attitude_rate_hz:g} Hz the campaign needs")
    # (the event message comes with each control-loop sample, which a board may run only while armed: its
    # rate is checked over each run, see event_check)
    volts = _wait_battery(board, timeout_s=max(2.0, limits.link_timeout_s * 2))
    out["battery_V"] = volts
    if not volts >= limits.min_battery_V:
        raise PreflightError(f"battery at {volts:.2f} V, below the {limits.min_battery_V:g} V threshold")
    echo(f"preflight: {len(offered)} parameters offered, ATTITUDE {rate_hz:.1f} Hz, battery {volts:.2f} V")
    return out


def stand_within_limit(board: Telemetry, limit_deg: float) -> None:
    """Before the runner arms: the frame's latest attitude within the campaign's angle limit, or
    PreflightError saying where it rests. A balanced stand stays where it stopped, often coasted onto its
    stops past the limit: armed there, the run would start at a limit, with the motors armed for nothing.
    No ATTITUDE yet (the preflight measured its rate, so hardly): the guard's limit watch stands alone."""
    att = board.attitude()
    if att is None:
        return
    for axis, value in (("roll", math.degrees(att.roll_rad)), ("pitch", math.degrees(att.pitch_rad))):
        if not abs(value) <= limit_deg:
            raise PreflightError(f"the stand rests at {axis} {value:+.1f} deg, beyond the campaign's "
                                 f"{limit_deg:g} deg angle limit: level the frame before the run")


def request_streams(board: Streams) -> dict[str, str]:
    """Every stream of the board contract at its contract rate, and the event message on: a tool run before
    (a thrust sweep) may have changed them, and the report needs them all. Says how each was set."""
    return apply_rates(board, {m: hz for m, hz in CONTRACT_RATES.items() if m != "HEARTBEAT"})


def event_check(board: Telemetry, n0: int, t0_s: float, loop_hz: float) -> dict[str, Any]:
    """The event message's rate since (count n0, board time t0_s), against one per control-loop sample; a
    warning when it falls short (the trigger counts of the report need every sample)."""
    dt = board.board_time_s - t0_s
    rate = (board.message_count(EVENT_MESSAGE) - n0) / dt if dt > 0 else 0.0
    out: dict[str, Any] = {"event_rate_hz": round(rate, 2)}
    if rate < 0.9 * loop_hz:
        out["warning"] = (f"the board's event message ({EVENT_MESSAGE} {EVENT_NAME!r}) came at "
                          f"{rate:.1f} Hz, not at every control-loop sample ({loop_hz:g} Hz): trigger "
                          "counts will be inferred")
    return out


def measure_rates(board: Telemetry, messages: tuple[str, ...], *, window_s: float, stall_s: float
                  ) -> dict[str, float]:
    """Messages of each type per second of board time over `window_s` of board time."""
    try:
        board.wait_message(messages[0], timeout_s=stall_s)
        n0 = {m: board.message_count(m) for m in messages}
        t0 = board.board_time_s
        t1 = board.wait_board_time(t0 + window_s, stall_timeout_s=stall_s)
    except BoardError as exc:
        raise PreflightError(f"no {messages[0]} stream: {exc}") from exc
    return {m: (board.message_count(m) - n0[m]) / max(t1 - t0, 1e-9) for m in messages}


def _wait_battery(board: Telemetry, timeout_s: float) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        volts, _ = board.battery()
        if not math.isnan(volts):
            return volts
        time.sleep(0.02)
    raise PreflightError(f"no battery voltage (SYS_STATUS/BATTERY_STATUS) within {timeout_s:g} s")


def set_and_verify(board: Parameters, parameters: dict[str, float], timeout_s: float = 3.0
                   ) -> dict[str, float]:
    """Set every parameter (PARAM_SET, pipelined), then read each back afresh (PARAM_REQUEST_READ) and compare
    at REAL32 precision. Returns the values read back; PreflightError names the first parameter the board
    refused or reads back differently."""
    try:
        board.set_params(parameters, timeout_s=timeout_s)
    except ParamError as exc:
        n = exc.name or ""
        spec = PARAMS_BY_NAME.get(n)
        rng = f" (board contract range [{spec.minimum:g}, {spec.maximum:g}] {spec.units})" if spec else ""
        raise PreflightError(f"board refused {n} = {parameters.get(n, math.nan):g}: {exc}{rng}") from exc
    try:
        read_back = board.get_params(parameters, timeout_s=timeout_s)
    except ParamError as exc:
        raise PreflightError(f"cannot read back {exc.name}: {exc}") from exc
    for n, got in read_back.items():
        if not math.isclose(got, board.wire_value(n, parameters[n]), rel_tol=1e-6, abs_tol=1e-9):
            raise PreflightError(f"parameter {n}: set {parameters[n]:g}, board reads back {got:g}")
    return read_back


# --- references -------------------------------------------------------------------------------------------

def rc_pwm(angle_deg: float, angle_max_deg: float = RC_ANGLE_MAX_DEG) -> int:
    """RC stick PWM for an angle: 1500 us level, +-500 us at +-angle_max_deg (board's ANGLE_MAX), clamped."""
    return int(round(1500 + 500 * max(-1.0, min(1.0, angle_deg / angle_max_deg))))


class ReferenceSender:
    """Sends one attitude reference: SET_ATTITUDE_TARGET, or RC_CHANNELS_OVERRIDE sticks 1 (roll), 2 (pitch)
    scaled by the board's ANGLE_MAX (yaw is a rate stick in ArduPilot, so RC references carry no yaw)."""

    def __init__(self, board: ReferenceBoard, via: str, rc_angle_max_deg: float = RC_ANGLE_MAX_DEG) -> None:
        self.board = board
        self.via = via
        self.rc_angle_max_deg = rc_angle_max_deg
        self.echo: EchoWatch | None = None  # the board's echo of what was sent (attach_echo_watch)
        #: the board time of the latest send (the stamp it carried, at most): the pacing keeps two references
        #: out of one board-time millisecond across steps, not only within one
        self.last_board_s = -math.inf

    def __call__(self, roll_deg: float, pitch_deg: float, yaw_deg: float, at_board_s: float | None = None
                 ) -> None:
        """Send it now; `at_board_s`: the board time to stamp it with (the pacing's "now"), by default the
        latest board time when it goes out."""
        if self.via == "rc":
            self.board.rc_override({1: rc_pwm(roll_deg, self.rc_angle_max_deg),
                                    2: rc_pwm(pitch_deg, self.rc_angle_max_deg)})
        else:
            self.board.send_attitude_target(roll=math.radians(roll_deg), pitch=math.radians(pitch_deg),
                                            yaw=math.radians(yaw_deg), stamp_s=at_board_s)
        self.last_board_s = self.board.board_time_s if at_board_s is None else at_board_s


def rc_reference_check(board: Parameters, plan: Plan) -> float:
    """ANGLE_MAX of the board in degrees; PreflightError if a reference cannot be sent as RC sticks."""
    try:
        angle_max = board.get_param("ANGLE_MAX") / 100.0
    except BoardError:
        angle_max = RC_ANGLE_MAX_DEG  # ArduPilot boards all have it; assume the thesis's 45 deg otherwise
    for run in plan.runs:
        for s in run.reference:
            if max(abs(s.roll_deg), abs(s.pitch_deg)) > angle_max + 1e-9:
                raise PreflightError(f"run {run.id}: reference {s.roll_deg:g}/{s.pitch_deg:g} deg is beyond "
                                     f"the board's ANGLE_MAX ({angle_max:g} deg), the RC stick's full travel")
            if s.yaw_deg != 0:
                raise PreflightError(f"run {run.id}: yaw reference {s.yaw_deg:g} deg cannot be sent by RC "
                                     "override (a yaw stick commands a rate); use --reference-via "
                                     "attitude_target")
    return angle_max


class LinkWatch:
    """Wall time since the last ATTITUDE arrived (the 50 Hz stream is the link's pulse)."""

    def __init__(self, board: Telemetry) -> None:
        self.board = board
        self.count = board.message_count("ATTITUDE")
        self.when = time.monotonic()

    def age_s(self) -> float:
        n = self.board.message_count("ATTITUDE")
        now = time.monotonic()
        if n != self.count:
            self.count, self.when = n, now
        return now - self.when


#: Board time an armed run may go without an event message (the controller's pulse: one per control-loop
#: sample) before it is stopped as having no controller: a script that died before the campaign or never
#: engaged. Counted from the run's first sight of the armed heartbeat, which can come at the very arming,
#: and ArduCopter holds its motors shut down for 2 s after arming (ARMING_DELAY_MS: the spool state the
#: script waits out, seen on SITL: engaged 2.005 s after "Arming motors"), so it must be well above 2 s.
#: Generous too against a firmware that runs its script late on a loaded host (SITL under two CPU burners
#: missed about 1 sample in 5, never a second's worth).
EVENT_SILENCE_S = 4.0


class ControllerWatch:
    """A guard condition: the board's controller still drives the run. It names the controller's own stop (its
    STATUSTEXT, board_contract.CONTROLLER_STOP_PREFIXES: a mode change, a failsafe, the motors shut down, the
    script's death), a disarm the run did not make (the heartbeat says disarmed after it said armed: a
    pilot's switch, another station's command, the end of a motor test) and an armed board whose event
    message stopped or never came (EVENT_SILENCE_S, or three control-loop periods if longer). Without it
    the run went on sending references that reached no controller, and could be recorded completed with a
    short trigger count, or none."""

    def __init__(self, board: Telemetry, watch: BoardWatch | None, *, loop_hz: float = 50.0,
                 attitude_rate_hz: float = 50.0) -> None:
        self.board = board
        self.watch = watch
        self.silence_s = max(EVENT_SILENCE_S, 3.0 / loop_hz)
        # ATTITUDE messages the silence must span: 80 % of the rate the preflight measured. Board time alone
        # is not enough: it jumps over datagrams lost together, and the first message after them would make
        # a controller that is running look silent
        self.attitudes_needed = 0.8 * attitude_rate_hz * self.silence_s
        self._n0 = len(watch.controller_stops) if watch is not None else 0
        self._seen_armed = False
        # (event messages, board time the count last moved, ATTITUDE messages then)
        self._pulse: tuple[int, float, int] | None = None
        self.disarming = False  # the run's own Disarm step: its disarm is the end, not a stop

    def __call__(self) -> str | None:
        if self.watch is not None:
            for text in self.watch.controller_stops[self._n0:]:
                if text != CONTROLLER_STOP_ON_DISARM:  # a disarm is told by the heartbeat, below
                    return f"the on-board controller stopped: {text}"
        if self.board.armed:
            self._seen_armed = True
        elif self._seen_armed and not self.disarming:
            return "the board disarmed during the run (its heartbeat says so; the run did not disarm it)"
        if self._seen_armed and not self.disarming:
            return self._silence()
        return None

    def _silence(self) -> str | None:
        # the event message, or its fallback on firmware whose scripts cannot send it (EVENT_NAMED_FLOAT)
        n = self.board.message_count(EVENT_MESSAGE) + self.board.message_count("NAMED_VALUE_FLOAT")
        now = self.board.board_time_s
        attitudes = self.board.message_count("ATTITUDE")
        if self._pulse is None or n != self._pulse[0]:
            self._pulse = (n, now, attitudes)
            return None
        quiet = now - self._pulse[1]
        if quiet > self.silence_s and attitudes - self._pulse[2] >= self.attitudes_needed:
            return (f"no event message from the armed board for {quiet:.1f} s of board time: its controller "
                    f"is not running ({EVENT_MESSAGE} {EVENT_NAME!r} comes with every control-loop sample)")
        return None


class EchoWatch:
    """A pymavlink message hook (runs in the driver's receive thread, on every message): the board time of the
    first ATTITUDE_TARGET, stamped at or after `since`, that shows the expected reference (to 0.5 deg)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._expect: tuple[float, float, float] | None = None
        self.first_s: float | None = None

    def expect(self, roll_deg: float, pitch_deg: float, since_board_s: float) -> None:
        with self._lock:
            self._expect = (roll_deg, pitch_deg, since_board_s)
            self.first_s = None

    def __call__(self, msg: Any) -> None:
        if msg.get_type() != "ATTITUDE_TARGET":
            return
        with self._lock:
            if self._expect is None:
                return
            roll_deg, pitch_deg, since = self._expect
            t = msg.time_boot_ms * 1e-3
            roll, pitch = (math.degrees(a) for a in quat_to_euler(*msg.q)[:2])
            if t >= since and max(abs(roll - roll_deg), abs(pitch - pitch_deg)) < 0.5:
                self.first_s = t
                self._expect = None


def attach_echo_watch(board: Telemetry) -> EchoWatch:
    watch = EchoWatch()
    board.add_listener(watch)
    return watch


def motors_at_minimum_since(board: MotorBoard, t_board_s: float) -> bool:
    """True when a SERVO_OUTPUT_RAW stamped after `t_board_s` shows every motor output at or below MOT_PWM_MIN
    (the board's own account of its outputs, not what was commanded)."""
    m = board.latest("SERVO_OUTPUT_RAW")
    if m is None or m.time_usec * 1e-6 < t_board_s:
        return False
    pmin = board.pwm_min()
    outs = [getattr(m, f"servo{i}_raw") for i in range(1, board.motor_count + 1)]
    return all(o <= pmin for o in outs)
