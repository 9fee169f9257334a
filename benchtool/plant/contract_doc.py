"""Generate docs/board-contract.md from benchtool.protocols.board_contract (and say what the plant does).

    python -m benchtool.plant.contract_doc > docs/board-contract.md

A test checks that the committed file equals `render_board_contract()`.
"""

# ruff: noqa: E501  (markdown table rows are long lines)
from __future__ import annotations

from benchtool.protocols import board_contract as bc

_INTRO = """\
# The board contract

What a board must offer so that benchtool's calibration, step runner and reports work against it: the
replay plant (`benchtool plant`) implements it, and a firmware author can offer the same on a real board
(an ArduPilot custom controller, or a fork like the thesis's). All traffic is MAVLink 2, ardupilotmega
dialect, system id `SYSID_THISMAV` (default 1), component 1 (MAV_COMP_ID_AUTOPILOT1).

This file is generated from `benchtool/protocols/board_contract.py` by
`python -m benchtool.plant.contract_doc > docs/board-contract.md`; a test fails when it is out of date.

Every message carries board time (`time_boot_ms` or `time_usec`, since boot). Clients pace by it, never by
the wall clock: the replay plant may run it faster than real time (`--speed N`).
"""

_COMMANDS = f"""\
## Commands (COMMAND_LONG, answered by COMMAND_ACK)

| command | params | semantics |
|---|---|---|
| MAV_CMD_COMPONENT_ARM_DISARM (400) | p1 = 1 arm, 0 disarm; p2 = {bc.FORCE_ARM_DISARM} force | arming starts the onboard controller from a fresh update (the rule is reset); disarming an armed board puts every motor output to `MOT_PWM_MIN` at once; a disarm of a disarmed board is ACCEPTED and changes nothing, a running motor test included (as ArduCopter 4.5 SITL: the test's pulse outside 800-2200 us ends it), and so is a disarm of an armed board whose motor layer a motor test's end disarmed (below). Arming is refused (FAILED) while a motor test runs. |
| MAV_CMD_DO_MOTOR_TEST (209) | p1 motor (1-4), p2 throttle type (0 %, 1 PWM, 2 pilot = RC channel 3), p3 value, p4 timeout (s, at most 600), p5 motor count, p6 order | ArduCopter's semantics: the motor runs at the value until the timeout, then every motor goes to `MOT_PWM_MIN`; a re-send while the test runs updates the value and restarts the timer; with a count > 1 the output pauses for half the timeout and the next motor runs. PWM outside 800-2200 stops the test. As ArduCopter, p1 is the motor's *test order* (A = 1, clockwise from front right on X frames; the letters of a ground station's motor test), whatever p6 says, mapped to outputs by `FRAME_CLASS`/`FRAME_TYPE` (quad X: A-D = outputs 1, 4, 2, 3; `benchtool.protocols.motor_order`), and only the motor under test is written: switching to another motor leaves the previous one where it was (all at minimum when the test starts and during a pause). HEARTBEAT shows the motors armed during a test (as ArduCopter). A number the frame does not have is ACCEPTED and spins nothing (a host must read `FRAME_CLASS`/`FRAME_TYPE` to know). As ArduCopter 4.5 (its SITL, `motor_test.cpp`), ACCEPTED on an armed board too, and its end (timeout or the out-of-range pulse) then disarms the motor layer only, never the arming state: the heartbeat shows disarmed, the onboard controller drives on (the script's overrides win over the test), and a disarm is ACCEPTED and does nothing until a new motor test arms the motor layer again. A host that stops an armed board must send its disarm before any motor-test stop (benchtool's does). |
| MAV_CMD_SET_MESSAGE_INTERVAL (511) | p1 message id, p2 interval (us; 0 default, -1 off) | for the streams below; the event message can only be switched off (-1) or on (0) since it goes with the control loop |
| MAV_CMD_GET_MESSAGE_INTERVAL (510) | p1 message id | answered by MESSAGE_INTERVAL |
| MAV_CMD_REQUEST_MESSAGE (512) | p1 message id (p2 = index for PARAM_VALUE) | sends one of the stream messages, PARAM_VALUE or AUTOPILOT_VERSION right after the ACK |
| MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520) | | AUTOPILOT_VERSION (MAVLink 2, param float, SET_ATTITUDE_TARGET, COMMAND_INT) after the ACK |
| MAV_CMD_DO_SET_SERVO (183) | p1 output (5-8), p2 PWM (us) | outputs 1-4 are motors: refused (FAILED), as ArduPilot |

The same commands are accepted as COMMAND_INT (x, y, z as params 5-7). Any other command: MAV_RESULT_UNSUPPORTED.

**The ground-station failsafe** (`FS_GCS_ENABLE`, `FS_GCS_TIMEOUT`, `SYSID_MYGCS`, ArduCopter's semantics):
enabled, and no HEARTBEAT from system `SYSID_MYGCS` for `FS_GCS_TIMEOUT` s (checked at 3.3 Hz; never before
that system was first heard), the board clears RC overrides and, armed on the ground with zero throttle
(the stand), disarms at once (STATUSTEXT "GCS Failsafe - Disarming"). As ArduCopter, it is suspended during
a motor test (whose own timeout is the stop then) and live again after it.
`benchtool calibrate` and `benchtool step` enable it (1, 1 s) for their runs and put the values back after.
A real board must offer these three parameters with ArduPilot's meaning.

**One controller at a time (the replay plant's rule, not ArduPilot's).** While a motor test or an armed run
belongs to one ground station (the system id and link that started it), MAV_CMD_DO_MOTOR_TEST,
MAV_CMD_DO_SET_SERVO and arming from another system id, or the same id on another link, are answered
MAV_RESULT_DENIED, and their SET_ATTITUDE_TARGET / RC_CHANNELS_OVERRIDE are ignored; a disarm or a motor test's end-of-test pulse (PWM outside 800-2200 us) is accepted
from anyone. Real ArduPilot has no such lock: there only the host's check protects a run (benchtool refuses
to start while another ground station is on the link). A GCS HEARTBEAT from one link is routed to the
others (as ArduPilot routes broadcast messages), so each ground station can see the others.
"""  # the force-arm magic from the contract, its one home

_REFERENCES = """\
## References

- **SET_ATTITUDE_TARGET**: `q` (scalar-first w, x, y, z) is the reference attitude the controller tracks
  (body rates and thrust are ignored; bit 7 of `type_mask`, ATTITUDE_IGNORE, makes the message a no-op).
  It holds until replaced.
- **RC_CHANNELS_OVERRIDE**: channel 1 is the roll reference, channel 2 pitch: `(pwm - 1500) / 500 * ANGLE_MAX`
  (1000 us = -45 deg, 2000 us = +45 deg with the default `ANGLE_MAX` = 4500 cdeg). A value of 0 releases a
  channel (centred), 65535 leaves it unchanged. `RC_OVERRIDE_TIME` s after the last override message all
  overrides are released and, if the override was the last reference source, the reference returns to level
  (ArduPilot's semantics: 0 disables overrides, -1 never times out).
- The last reference received wins; **ATTITUDE_TARGET** echoes it (scalar-first `q`, `type_mask` = 7,
  `thrust` = `ETC_U_HOVER` / 1000 while armed) so a tlog carries the reference.
"""

_CONTROLLER = """\
## The onboard controller

At every control-loop sample (`ETC_LOOP_HZ`) while armed (a motor test included, as the script runs on through one) the board builds the error quaternion from its attitude estimate
and the reference, evaluates the rule `ETC_RULE` (shared/design/controller.md, the same code as
`benchtool.model.rules`), recomputes the torque tau = T - D w only when the rule fires and holds it otherwise,
and mixes the held torque (2.10)-(2.11) around the collective `ETC_U_HOVER` with the assumed `ETC_CT`,
`ETC_CD`, `ETC_ARM_D`, clipped to the linear window [`ETC_U_MIN`, `ETC_U_MAX`] us above `MOT_PWM_MIN`.
Outputs servo1..4 are motors 1-4 as numbered in the thesis's figure 2.1: tau_x = d c_T (u3 - u4),
tau_y = d c_T (u2 - u1), tau_z = c_D (u3 + u4 - u1 - u2); on the one-axis stand motors 3 and 4 drive roll
(positive roll, right side down, needs u3 > u4). Disarmed, and between motor tests, every motor output is
`MOT_PWM_MIN`.
Every ETC_ parameter can be set at any time (PARAM_SET); a change of the rule, alpha, delta_e or a controller
constant starts the rule from a fresh update. A PARAM_SET out of range (or one the model rejects, e.g. alpha
>= 1) is refused: the board answers PARAM_VALUE with the unchanged value and a STATUSTEXT warning.
"""

_SIGNING = """\
## Signing

With a signing key (the plant's `--signing-key`), the board signs what it sends and ignores every unsigned
(or badly signed) message it receives; it counts them (the plant's record file marks them
`"ignored": "unsigned"` and the `end` line gives `unsigned_ignored`).
"""


def _num(v: float | None) -> str:
    if v is None:
        return ""
    if isinstance(v, float) and not v.is_integer():
        return f"{v:.10g}"
    return f"{int(v)}" if float(v).is_integer() else f"{v:g}"


def _param_table(params: tuple[bc.Param, ...]) -> list[str]:
    rows = ["| name | default | units | range | type | meaning |", "|---|---|---|---|---|---|"]
    for p in params:
        rng = f"{_num(p.minimum)} .. {_num(p.maximum)}" if p.minimum is not None or p.maximum is not None else ""
        kind = "INT32" if p.integer else "REAL32"
        rows.append(f"| `{p.name}` | {_num(p.default)} | {p.units} | {rng} | {kind} | {p.description} |")
    return rows


def render_board_contract() -> str:
    out = [_INTRO, "## Parameters", ""]
    out += [
        "PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name or index) and PARAM_SET are answered by PARAM_VALUE",
        f"(`param_count` = {len(bc.ALL_PARAMS)}, `param_index` in the order below). Integer parameters have",
        "`param_type` MAV_PARAM_TYPE_INT32 and carry their value as a float, as ArduPilot does.",
        "",
        "### Controller and rule (ETC_)",
        "",
        *_param_table(bc.ETC_PARAMS),
        "",
        "`ETC_RULE` codes:",
        "",
        "| code | name on the command line | rule |",
        "|---|---|---|",
    ]
    names = {code: name for name, code in bc.RULE_NAMES.items()}
    for code in bc.RuleCode:
        out.append(f"| {int(code)} | `{names.get(code, '')}` | {code.name} |")
    out += ["", "`ETC_VARIANT` codes: " + ", ".join(f"{int(c)} {c.name}" for c in bc.VariantCode) + ".", ""]
    out += ["### Stock ArduPilot parameters", "", *_param_table(bc.STOCK_PARAMS), ""]
    out += [
        "## Streams",
        "",
        "| message | default rate (Hz) | content |",
        "|---|---|---|",
    ]
    for name, (hz, why) in bc.STREAMS.items():
        out.append(f"| {name} | {_num(hz)} | {why} |")
    out += [
        "",
        "ATTITUDE and ATTITUDE_QUATERNION follow `SR0_EXTRA1` (the plant's `--attitude-rate`, up to 400 Hz);",
        "SYS_STATUS and BATTERY_STATUS follow `SR0_EXTRA3`. STATUSTEXT reports arming, motor tests, refused",
        "parameters and battery faults. HEARTBEAT: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode",
        "81 (custom mode, stabilize, manual input) plus MAV_MODE_FLAG_SAFETY_ARMED when armed, custom_mode 0,",
        "system_status STANDBY or ACTIVE.",
        "",
        "## The event message",
        "",
        f"At every control-loop sample while armed the board sends one {bc.EVENT_MESSAGE} (common.xml, id 350) with",
        f'`name` = "{bc.EVENT_NAME}", `array_id` = the `ETC_RULE` code, `time_usec` = the board time of the',
        "sample, and `data` laid out as below (unused slots are 0). `updated` is 1.0 when the rule triggered a",
        "control update at that sample: counting those gives the trigger count exactly; counting the messages",
        "gives the baseline (one per sample).",
        "",
        "| index | field | units |",
        "|---|---|---|",
    ]
    for i, (name, units) in enumerate(bc.EVENT_FIELDS):
        out.append(f"| {i} | `{name}` | {units} |")
    out += [
        "",
        "### In the board's DataFlash log",
        "",
        "A board running benchtool's on-board Lua script (docs/onboard-lua.md) also writes every sample into its",
        f"own log as message `{bc.EVENT_LOG_NAME}` (after ArduPilot's `TimeUS`), the same fields in the same",
        f"order; `benchtool report` counts triggers from a .bin's `{bc.EVENT_LOG_NAME}` rows exactly as from the",
        "event messages of a tlog (source `dataflash-etc`). The script adds `ETC_ENABLE` (0 by default; 1 lets",
        "it drive the motors while armed), which the replay plant does not offer.",
        "",
        "| column | field | DataFlash format | unit id |",
        "|---|---|---|---|",
    ]
    for (name, _), label, fmt, unit in zip(bc.EVENT_FIELDS, bc.EVENT_LOG_LABELS, bc.EVENT_LOG_FORMAT,
                                           bc.EVENT_LOG_UNITS):
        out.append(f"| `{label}` | `{name}` | {fmt} | {unit} |")
    from benchtool.plant.sitl.contract_notes import ON_ARDUPILOT

    out += ["", _COMMANDS, _REFERENCES, _CONTROLLER, _SIGNING, ON_ARDUPILOT]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.stdout.write(render_board_contract())
