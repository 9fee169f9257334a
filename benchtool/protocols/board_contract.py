"""The board contract: which parameters and messages an event-triggered-control board offers.

This is the single source of truth for `docs/board-contract.md`: the replay plant implements it, the
board driver and step runner configure it, and the reports decode it. A firmware author offering the
same on a real board (an ArduPilot custom controller, or a fork like the thesis's) makes benchtool work
against that board unchanged.

All MAVLink traffic is MAVLink 2, ardupilotmega dialect (pymavlink).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class RuleCode(IntEnum):
    """Value of the ETC_RULE parameter: which triggering rule the onboard controller evaluates."""

    PERIODIC = 0  # baseline: update at every sample
    DIRECT = 1  # (3.8)
    GUARANTEED = 2  # (3.12) with T* (3.13)
    LINEARISED = 3  # (3.17)
    HEURISTIC = 4  # (3.18) absolute: ||e|| > delta_e
    HEURISTIC_RELATIVE = 5  # (3.18) relative: ||e|| > delta_e ||x_k||


#: Rule names as used on the command line and in campaign files, and their codes.
RULE_NAMES: dict[str, RuleCode] = {
    "periodic": RuleCode.PERIODIC,
    "3.8": RuleCode.DIRECT,
    "3.12": RuleCode.GUARANTEED,
    "3.17": RuleCode.LINEARISED,
    "3.18": RuleCode.HEURISTIC,
    "3.18-relative": RuleCode.HEURISTIC_RELATIVE,
}


class VariantCode(IntEnum):
    """Value of ETC_VARIANT: the corrected model (default) or the thesis's printed forms."""

    CORRECTED = 0
    THESIS = 1


@dataclass(frozen=True)
class Param:
    name: str  # MAVLink param_id (at most 16 characters)
    default: float
    units: str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    integer: bool = False  # sent as MAV_PARAM_TYPE_INT32 rather than REAL32


def _p(*args, **kw) -> Param:
    return Param(*args, **kw)


#: The controller and rule parameters the board must offer (PARAM_REQUEST_LIST/READ, PARAM_SET).
#: Defaults are Table 5.1 (the one-axis stand) with the Table 3.1 theta values.
ETC_PARAMS: tuple[Param, ...] = (
    _p("ETC_RULE", 0, "enum RuleCode", "triggering rule", 0, 5, integer=True),
    _p("ETC_VARIANT", 0, "enum VariantCode", "0 corrected model, 1 thesis's printed forms", 0, 1,
       integer=True),
    _p("ETC_ALPHA", 0.1, "1", "alpha of rules (3.8) and (3.17)", 0.0, 1.0),
    _p("ETC_DELTA_E", 0.1, "1", "delta_e of rule (3.18) (absolute, or relative fraction)", 0.0, 10.0),
    _p("ETC_LOOP_HZ", 50, "Hz", "control loop (sampling) rate", 1, 1000, integer=True),
    _p("ETC_PHI_L", 0.17453292519943295, "rad", "phi_l: end of the linear region of Lambda_phi", 0.0, 3.2),
    _p("ETC_PHI_U", 3.0543261909900763, "rad", "phi_u: start of the descending region", 0.0, 3.2),
    _p("ETC_DPHI", 0.08726646259971647, "rad", "Delta_phi: blend width of chi2 in phi", 0.0, 1.0),
    _p("ETC_C_PHI", 0.817, "N.m/rad", "c_phi: potential gain in phi", 0.0, 100.0),
    _p("ETC_VPHI_MAX", 1.425, "rad/s", "v_phi_max: switching-curve speed at phi_l", 0.0, 100.0),
    _p("ETC_DELTA_PHI", 0.1999, "N.m.s/rad", "delta_phi: damping near equilibrium", 0.0, 100.0),
    _p("ETC_R_PHI", 0.5, "1", "r_phi: switching-curve interpolation factor", 0.0, 1.0),
    _p("ETC_V_PHI", 0.1, "rad/s", "v_phi: low-speed limit of the acceleration gain", 0.0, 10.0),
    _p("ETC_TH_L", 0.2617993877991494, "rad", "theta_l", 0.0, 3.2),
    _p("ETC_TH_U", 3.0543261909900763, "rad", "theta_u", 0.0, 3.2),
    _p("ETC_DTH", 0.08726646259971647, "rad", "Delta_theta", 0.0, 1.0),
    _p("ETC_C_TH", 0.109, "N.m/rad", "c_theta", 0.0, 100.0),
    _p("ETC_VTH_MAX", 0.624, "rad/s", "v_theta_max", 0.0, 100.0),
    _p("ETC_DELTA_Z", 0.0961, "N.m.s/rad", "delta_z", 0.0, 100.0),
    _p("ETC_R_TH", 0.75, "1", "r_theta", 0.0, 1.0),
    _p("ETC_V_TH", 0.1, "rad/s", "v_theta", 0.0, 10.0),
    _p("ETC_TAU_XY_MAX", 0.15, "N.m", "tau_xy_max: torque limit about x/y", 0.0, 100.0),
    _p("ETC_TAU_Z_MAX", 0.03, "N.m", "tau_z_max: torque limit about z", 0.0, 100.0),
    _p("ETC_J1", 0.0085, "kg.m^2", "design inertia J1 = Jx = Jy", 1e-6, 10.0),
    _p("ETC_J2", 0.014, "kg.m^2", "design inertia J2 = Jz", 1e-6, 10.0),
    _p("ETC_CT", 6.536e-3, "N/us", "c_T assumed by the mixer (thrust per us of pulse width)", 1e-6, 1.0),
    _p("ETC_CD", 6.536e-4, "N.m/us", "c_D assumed by the mixer (yaw torque per us)", 0.0, 1.0),
    _p("ETC_ARM_D", 0.31, "m", "d: motor-to-centre distance", 0.01, 5.0),
    _p("ETC_U_MIN", 100, "us", "lower end of the linear PWM window (above the 1000 us offset)", 0, 1000),
    _p("ETC_U_MAX", 600, "us", "upper end of the linear PWM window (above the 1000 us offset)", 0, 1000),
    _p("ETC_U_HOVER", 350, "us", "collective pulse width the mixer centres on (one-axis stand)", 0, 1000),
)

#: Stock ArduPilot parameters the board offers too, with the semantics ArduPilot gives them.
STOCK_PARAMS: tuple[Param, ...] = (
    _p("SYSID_THISMAV", 1, "1", "MAVLink system id", 1, 255, integer=True),
    _p("MOT_PWM_MIN", 1000, "us", "PWM sent for minimum throttle", 800, 2200, integer=True),
    _p("MOT_PWM_MAX", 2000, "us", "PWM sent for maximum throttle", 800, 2200, integer=True),
    _p("RC_OVERRIDE_TIME", 3.0, "s", "RC_CHANNELS_OVERRIDE timeout (0 disables, -1 never times out)",
       -1, 120),
    _p("SR0_EXTRA1", 50, "Hz", "ATTITUDE stream rate on the first link", 0, 400, integer=True),
    _p("SR0_EXTRA3", 2, "Hz", "SYS_STATUS/BATTERY_STATUS stream rate", 0, 50, integer=True),
    _p("BATT_CAPACITY", 2200, "mAh", "battery capacity", 0, 100000, integer=True),
    # the ground-station failsafe (ArduCopter events.cpp, failsafe_gcs_check at 3.3 Hz): enabled and no
    # HEARTBEAT from system SYSID_MYGCS for FS_GCS_TIMEOUT s -> on the ground (STABILIZE, zero throttle:
    # the stand) disarm at once. ArduPilot documents FS_GCS_TIMEOUT as 2-120 s but takes any value >= 0.
    _p("FS_GCS_ENABLE", 0, "enum", "ground-station failsafe: 0 off, 1-7 on (the action when flying; on the "
       "ground it disarms)", 0, 7, integer=True),
    _p("FS_GCS_TIMEOUT", 5.0, "s", "no heartbeat from SYSID_MYGCS this long triggers the failsafe",
       0.0, 120.0),
    _p("SYSID_MYGCS", 255, "1", "system id of the ground station whose heartbeat the failsafe watches",
       1, 255, integer=True),
    # the frame: on ArduCopter it sets the mixer and the motor test's numbering; on the stand the contract's
    # controller drives outputs 1-4 by their roles (below), so here it sets the motor test's numbering only
    # (benchtool.protocols.motor_order: test order, clockwise from front right on X frames)
    _p("FRAME_CLASS", 1, "enum", "frame class: 1 quad (the only class with the stand's four outputs)", 1, 1,
       integer=True),
    _p("FRAME_TYPE", 1, "enum", "quad frame type (0 PLUS, 1 X, 12 BF_X, 13 DJI_X, 14 CW_X, ...): the motor "
       "test's order", 0, 18, integer=True),
    _p("ANGLE_MAX", 4500, "cdeg", "roll/pitch reference at full stick of RC_CHANNELS_OVERRIDE (ArduCopter's "
       "default is 3000; 4500 gives the thesis's +-45 deg steps)", 1000, 8000, integer=True),
)

#: ArduPilot's magic number in param2 of MAV_CMD_COMPONENT_ARM_DISARM: force (arm past the checks, disarm
#: even if flying). The host sends it, the plant honours it.
FORCE_ARM_DISARM = 21196

#: The on-board Lua script's own switch (benchtool/firmware, docs/onboard-lua.md): it overrides nothing
#: unless this is 1 and the vehicle is armed. The replay plant does not offer it (its controller runs
#: whenever armed); `benchtool plant --onboard lua` runs the script with it held at 1.
ENABLE_PARAM = _p("ETC_ENABLE", 0, "1", "on-board script: 1 lets it drive the motors while armed, 0 stops it",
                  0, 1, integer=True)

#: The on-board script's STATUSTEXT when it stops driving the motors mid-run (benchtool_etc.lua, `release`;
#: "ETC: stopped: mode change", "... failsafe", "... motors shut down", "... host heartbeat lost") and when
#: it dies ("ETC: error, script stopped: ..."). A runner that hears one ends the run: the references it
#: sends afterwards reach no controller. "disarmed" is the script's word for a disarm, its normal end.
CONTROLLER_STOP_PREFIXES: tuple[str, ...] = ("ETC: stopped: ", "ETC: error")
CONTROLLER_STOP_ON_DISARM = "ETC: stopped: disarmed"

#: The forced update when the reference moves (REFERENCE_STEP_DEG) is the model's, not the wire's: see
#: benchtool.model.rules, which both on-board controllers (the Lua script and the plant's Python one) use.


ALL_PARAMS: tuple[Param, ...] = ETC_PARAMS + STOCK_PARAMS
PARAMS_BY_NAME: dict[str, Param] = {p.name: p for p in ALL_PARAMS}

# --- The event message ------------------------------------------------------------------------------
#: At every control-loop sample the board sends one DEBUG_FLOAT_ARRAY (common.xml, id 350) with
#: name = EVENT_NAME, array_id = the ETC_RULE code, time_usec = board time of the sample, and `data`
#: laid out as EVENT_FIELDS (unused slots are 0). `updated` is 1.0 when the rule triggered a control
#: update at that sample: counting those gives the trigger count exactly, and counting the messages
#: gives the baseline.
EVENT_MESSAGE = "DEBUG_FLOAT_ARRAY"
EVENT_NAME = "ETC"
EVENT_FIELDS: tuple[tuple[str, str], ...] = (
    ("updated", "1"),  # 1.0 at a control update, 0.0 when the held torque was kept
    ("sample", "1"),  # control-loop sample index since boot
    ("updates", "1"),  # control updates since boot
    ("V", "J"),  # Lyapunov function V(x) at this sample
    ("Vdot", "W"),  # V-dot at this sample with the held torque
    ("tau_x", "N.m"),  # held torque
    ("tau_y", "N.m"),
    ("tau_z", "N.m"),
    ("phi", "rad"),  # thrust-direction error angle
    ("theta", "rad"),  # yaw error angle
    ("err_roll", "rad"),  # roll error (reference - estimate)
    ("w_x", "rad/s"),  # body rates used by the controller
    ("w_y", "rad/s"),
    ("w_z", "rad/s"),
)
EVENT_INDEX: dict[str, int] = {name: i for i, (name, _) in enumerate(EVENT_FIELDS)}

# --- The event record in the board's DataFlash log (.bin) ----------------------------------------------
#: A board running the on-board script also writes every sample into its own log as message EVENT_LOG_NAME
#: (plus ArduPilot's TimeUS): one column per EVENT_FIELDS entry, in the same order, named as below
#: (ArduPilot's limits: 4-character name, labels under 58 characters, at most 14 fields). The report counts
#: triggers from these rows exactly as from the DEBUG_FLOAT_ARRAY messages of a tlog.
EVENT_LOG_NAME = "ETC"
EVENT_LOG_LABELS: tuple[str, ...] = (
    "Upd", "Smp", "NUpd", "V", "Vdot", "TX", "TY", "TZ", "Phi", "Th", "ERoll", "WX", "WY", "WZ",
)
#: DataFlash format letters: B uint8, I uint32, f float
EVENT_LOG_FORMAT = "BII" + "f" * (len(EVENT_FIELDS) - 3)
#: DataFlash unit letters (AP_Logger's table has no N.m: torques carry '-', their unit is EVENT_FIELDS')
_LOG_UNIT = {"1": "-", "J": "J", "W": "W", "N.m": "-", "rad": "r", "rad/s": "E"}
EVENT_LOG_UNITS = "".join(_LOG_UNIT[u] for _, u in EVENT_FIELDS)
EVENT_LOG_MULTS = "---" + "0" * (len(EVENT_FIELDS) - 3)

#: Firmware whose scripts cannot send DEBUG_FLOAT_ARRAY (no mavlink:send_chan): the on-board script sends one
#: NAMED_VALUE_FLOAT per sample with this name and the `updates` counter as its value instead.
EVENT_NAMED_FLOAT = "ETC_UPD"

# --- What the board streams ---------------------------------------------------------------------------
#: message -> (default rate in Hz, why it is there). ATTITUDE_TARGET echoes the reference the controller
#: is tracking, so a tlog recorded on the host carries the reference without relying on what was sent.
STREAMS: dict[str, tuple[float, str]] = {
    "HEARTBEAT": (1.0, "quadrotor, ArduPilot autopilot, armed state and mode"),
    "SYS_STATUS": (2.0, "battery voltage (mV) and current (cA), sensor health"),
    "BATTERY_STATUS": (2.0, "cell voltages (mV), current (cA), consumed (mAh), remaining (%)"),
    "ATTITUDE": (50.0, "roll/pitch/yaw (rad) and rates (rad/s), time_boot_ms"),
    "ATTITUDE_QUATERNION": (50.0, "scalar-first q1..q4 (w x y z) and rates"),
    "ATTITUDE_TARGET": (50.0, "the reference being tracked, scalar-first quaternion"),
    "SERVO_OUTPUT_RAW": (50.0, "servo1..8_raw (us), time_usec"),
    "SYSTEM_TIME": (1.0, "time_boot_ms: board time for pacing"),
    EVENT_MESSAGE: (50.0, "one per control-loop sample, see EVENT_FIELDS"),
}
