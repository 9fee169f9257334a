"""The bench parameter file benchtool writes for ArduCopter SITL (`bench.parm`), generated from code.

Each entry says why the bench needs it; docs/sitl.md's table is generated from BENCH_PARAMS
(`python -m benchtool.plant.sitl.bench_params --markdown`) and a test keeps the two in step.
Values that depend on the plant's options (physics rate, stream rate, battery) are filled in by
`bench_params()`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class BenchParam:
    name: str
    value: float
    why: str


def _quad_outputs() -> list[BenchParam]:
    out = [
        BenchParam(f"SERVO{i}_FUNCTION", 32 + i,
                   f"output {i} is Motor{i} (ArduPilot's function {32 + i}): outputs 1-4 are the motors, as "
                   "in the board contract")
        for i in range(1, 5)
    ]
    out += [BenchParam(f"SERVO{i}_FUNCTION", 0, f"output {i} unused (no servo on the stand)")
            for i in (5, 6, 7, 8)]
    return out


def _rc_ranges() -> list[BenchParam]:
    """What ArduPilot's autotest defaults give the simulated receiver: calibrated 1000-2000 us sticks."""
    out = []
    for ch in range(1, 5):
        out += [
            BenchParam(f"RC{ch}_MIN", 1000, f"RC channel {ch} calibrated 1000-2000 us (the motor test's "
                       "non-PWM throttle types require a calibrated receiver)"),
            BenchParam(f"RC{ch}_MAX", 2000, f"RC channel {ch} upper end"),
            BenchParam(f"RC{ch}_TRIM", 1500 if ch != 3 else 1000,
                       f"RC channel {ch} centre"
                       + (" (throttle: its trim is its minimum)" if ch == 3 else "")),
        ]
    return out


def bench_params(
    *,
    frame_hz: float = 500.0,
    attitude_rate_hz: float = 50.0,
    battery_capacity_mAh: float = 2200.0,
    battery_voltage_V: float = 12.4,
    sysid: int = 1,
) -> list[BenchParam]:
    """The parameters of bench.parm, in file order."""
    return [
        BenchParam("FRAME_CLASS", 1, "quadcopter: four motor outputs"),
        BenchParam("FRAME_TYPE", 1, "X: the motor test's order A-D is outputs 1, 4, 2, 3 (ArduCopter numbers "
                   "MAV_CMD_DO_MOTOR_TEST motors in this test order, never by output)"),
        *_quad_outputs(),
        BenchParam("ARMING_CHECK", 0, "a stand on a table cannot pass the GPS, EKF-position and movement "
                   "checks"),
        BenchParam("DISARM_DELAY", 0, "no auto-disarm: ArduCopter disarms after 10 s 'landed' at zero "
                   "throttle, "
                   "which a stand always is"),
        BenchParam("MOT_SPIN_ARM", 0, "armed motors idle at MOT_PWM_MIN, not at 10 % (the stand's idle "
                   "motors "
                   "stay still; the controller alone moves the rolling pair)"),
        BenchParam("MOT_PWM_MIN", 1000, "the board contract's minimum pulse (ArduCopter's 0 means "
                   "'RC3_MIN')"),
        BenchParam("MOT_PWM_MAX", 2000, "the board contract's maximum pulse"),
        BenchParam("FS_THR_ENABLE", 0, "no RC receiver on the stand: no throttle failsafe"),
        BenchParam("FS_GCS_ENABLE", 1, "a lost ground station (no HEARTBEAT for FS_GCS_TIMEOUT) disarms the "
                   "vehicle on the ground: the firmware's own stop when the host dies"),
        BenchParam("FS_GCS_TIMEOUT", 2, "seconds of board time without a GCS HEARTBEAT before that failsafe"),
        BenchParam("FS_EKF_ACTION", 0, "an EKF without position on a stand is no reason to change mode"),
        *[BenchParam(f"FLTMODE{i}", 0, f"flight mode {i}: STABILIZE (the only mode a stand arms in)")
          for i in range(1, 7)],
        *_rc_ranges(),
        BenchParam("ANGLE_MAX", 4500, "full stick of RC_CHANNELS_OVERRIDE is +-45 deg, the thesis's steps "
                   "(ArduCopter's default is 3000)"),
        BenchParam("RC_OVERRIDE_TIME", 3, "RC_CHANNELS_OVERRIDE holds 3 s after the last message "
                   "(ArduPilot's "
                   "default, stated: the step runner re-sends within it)"),
        BenchParam("SR0_EXTRA1", round(attitude_rate_hz), "ATTITUDE stream on the tools' link (SERIAL0), Hz"),
        BenchParam("SR0_EXTRA3", 2, "SYS_STATUS and BATTERY_STATUS stream, Hz (the contract's rate)"),
        BenchParam("SR0_RC_CHAN", 10, "SERVO_OUTPUT_RAW and RC_CHANNELS, Hz (tools ask for more by "
                   "SET_MESSAGE_INTERVAL)"),
        BenchParam("SR0_EXT_STAT", 2, "SYS_STATUS and friends, Hz"),
        BenchParam("SR0_POSITION", 0, "no position stream: the stand does not move"),
        BenchParam("SR0_RAW_SENS", 0, "no raw IMU stream (the DataFlash log keeps it)"),
        BenchParam("SR0_EXTRA2", 0, "no VFR_HUD stream"),
        BenchParam("LOG_DISARMED", 1, "DataFlash logging from boot, so the board's log holds motor tests and "
                   "the whole session, not only armed time"),
        BenchParam("SCR_ENABLE", 1, "Lua scripting on: scripts/*.lua in the firmware folder run at boot"),
        BenchParam("SCR_HEAP_SIZE", 204800, "200 kB of Lua heap for the on-board controller"),
        BenchParam("BATT_MONITOR", 4, "analog voltage and current: SITL simulates the pack it reads"),
        BenchParam("BATT_CAPACITY", round(battery_capacity_mAh), "the airframe's pack capacity, mAh"),
        BenchParam("SIM_BATT_VOLTAGE", round(battery_voltage_V, 3),
                   "the simulated pack's voltage: the physics' terminal voltage at start; the plant then "
                   "writes the physics' voltage here as it changes (SITL reads it at every frame)"),
        BenchParam("BATT_AMP_PERVLT", 17.0, "SITL's current sensor scale (A per volt on the current pin)"),
        BenchParam("BATT_AMP_OFFSET", 0.0, "0 A at start; the plant then writes -I / BATT_AMP_PERVLT here, "
                   "the physics' current I (the JSON interface has no current: the pin reads 0 V)"),
        BenchParam("SIM_RATE_HZ", round(frame_hz), "JSON exchanges per board second, each advancing "
                   "benchtool's physics by its fixed 1 ms steps: above ArduCopter's 400 Hz loop, and half "
                   "the lockstep round trips of 1000 Hz (on a busy host the round trip sets the speed)"),
        BenchParam("SYSID_THISMAV", sysid, "MAVLink system id"),
    ]


def format_param_file(params: list[BenchParam]) -> str:
    lines = ["# bench.parm: written by benchtool (benchtool.plant.sitl.bench_params); see docs/sitl.md"]
    for p in params:
        value = f"{p.value:g}" if isinstance(p.value, float) else str(p.value)
        lines.append(f"{p.name} {value}")
    return "\n".join(lines) + "\n"


def write_param_file(path: Path, params: list[BenchParam]) -> Path:
    path.write_text(format_param_file(params), encoding="utf-8")
    return path


def markdown_table(params: list[BenchParam] | None = None) -> str:
    """The table docs/sitl.md shows (default options)."""
    rows = ["| parameter | value | why |", "|---|---|---|"]
    for p in params if params is not None else bench_params():
        value = f"{p.value:g}" if isinstance(p.value, float) else str(p.value)
        rows.append(f"| `{p.name}` | {value} | {p.why} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(markdown_table() if "--markdown" in sys.argv else format_param_file(bench_params()))
