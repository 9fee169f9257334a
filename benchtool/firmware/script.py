"""The on-board Lua script benchtool ships for stock ArduPilot, rendered from the board contract.

`render_script()` returns the Lua source of SCRIPT_NAME: the template `benchtool_etc.lua` beside this module
with its generated block filled from `benchtool.protocols.board_contract` (the ETC_ names, defaults and
order, the event layout, the DataFlash message) and from pymavlink's message definitions (ids and payload
layouts of HEARTBEAT, SET_ATTITUDE_TARGET and DEBUG_FLOAT_ARRAY). One source of truth: nothing in the
template repeats a name or a number the contract holds. `etc_defaults_parm()` is the ArduPilot .parm text of
the ETC_ defaults. See docs/onboard-lua.md.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.model import rules
from benchtool.model.params import BOARD_NAMES, VARIANTS
from benchtool.protocols import board_contract as bc

#: The file name on the board (APM/scripts/SCRIPT_NAME).
SCRIPT_NAME = "benchtool_etc.lua"
#: The board directory scripts load from.
SCRIPT_DIR = "APM/scripts"
#: param:add_table key (0-200, unique among the board's scripts) and the prefix of the names it adds.
PARAM_TABLE_KEY = 87
PARAM_PREFIX = "ETC_"
#: The SCR_HEAP_SIZE (bytes) the script needs at least. Measured in a LUA_32BITS VM (docs/onboard-lua.md):
#: 50 KB compiled, 64 KB live while engaged, 2.5 KB of garbage per sample; 100 KB leaves the collector room.
#: ArduPilot's default is 43 KB on small boards (too small), 100 KB on F7-class, 200 KB on H7 and SITL:
#: raise the parameter to this, never lower it.
SCR_HEAP_SIZE = 102400
#: ArduPilot's default SCR_VM_I_COUNT (AP_Scripting.cpp): the instructions one run of the update function may
#: take before ArduPilot stops the script ("exceeded time limit").
SCR_VM_I_COUNT_DEFAULT = 10000
#: No message from the host (SYSID_MYGCS) for this long: the script stops its overrides (issue 18). With the
#: board's GCS failsafe on (FS_GCS_ENABLE), the failsafe's FS_GCS_TIMEOUT plus HOST_MARGIN_MS when longer: the
#: script's watch backs the failsafe up and must not fire first (the SITL step tests pass
#: `--gcs-failsafe-timeout 10` at --speed 10, where 1.5 s of board time is 0.15 s of a loaded host's and the
#: script stopped mid-run; 4 s, 0.45 s of host time, was seen to be too short under two CPU burners).
HOST_TIMEOUT_MS = 1500
HOST_MARGIN_MS = 500
#: NAMED_VALUE_FLOAT the script sends when the firmware cannot send DEBUG_FLOAT_ARRAY (value: updates).
NAMED_FLOAT_NAME = bc.EVENT_NAMED_FLOAT

_CONTROLLER_FIELDS = tuple(BOARD_NAMES)  # the controller constants, as the model names them
#: ControllerParams fields that must be > 0 (benchtool.model.params validates the same)
_POSITIVE = ("c_phi", "c_th", "vphimax", "vthmax", "dphi", "dz", "v_phi", "v_th", "J1", "J2", "txy", "tz",
             "Dphi", "Dth")
_RX_MESSAGES = ("HEARTBEAT", "SET_ATTITUDE_TARGET", "RC_CHANNELS_OVERRIDE")  # liveness and the reference

# struct letter -> Lua string.pack letter (little-endian throughout)
_PACK = {"B": "B", "b": "b", "H": "I2", "h": "i2", "I": "I4", "i": "i4", "f": "f", "d": "d"}


def _suffix(name: str) -> str:
    if not name.startswith(PARAM_PREFIX):
        raise ValueError(f"{name}: not an {PARAM_PREFIX} parameter")
    return name[len(PARAM_PREFIX):]


def script_params(variant: str = "corrected") -> tuple[bc.Param, ...]:
    """The parameters the script adds, in its table order: ETC_ENABLE, then the contract's ETC_ list.

    `variant` sets the default of ETC_VARIANT ("corrected" or "thesis")."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: must be one of {', '.join(VARIANTS)}, got {variant!r}")
    out = [bc.ENABLE_PARAM]
    for p in bc.ETC_PARAMS:
        if p.name == "ETC_VARIANT":
            p = bc.Param(p.name, float(VARIANTS.index(variant)), p.units, p.description, p.minimum, p.maximum,
                         p.integer)
        out.append(p)
    if len(out) > 63:  # ArduPilot: at most 63 parameters per table
        raise ValueError(f"{len(out)} parameters: a script table holds at most 63")
    return tuple(out)


def _lua_num(v: float) -> str:
    return repr(float(v)) if not float(v).is_integer() else str(int(v))


def _lua_str(s: str) -> str:
    return '"' + "".join(c if c.isalnum() or c in "_,.-+ " else f"\\{ord(c)}" for c in s) + '"'


def _struct_to_lua(fmt: str) -> tuple[str, list[int]]:
    """A pymavlink struct format as a Lua pack format; also the Lua value count of each struct item.

    uint64 ("Q") becomes two 32-bit halves ("i4I4": low, high), since ArduPilot's Lua integers are 32-bit."""
    out, counts = ["<"], []
    for count, letter in re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<")):
        n = int(count) if count else 1
        if letter == "s":
            out.append(f"c{n}")
            counts.append(1)
        elif letter == "Q":
            out += ["i4I4"] * n
            counts += [2] * n
        else:
            out += [_PACK[letter]] * n
            counts += [1] * n
    return "".join(out), counts


def _message(name: str):
    return mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]


def _sat_layout() -> dict[str, int | str]:
    """SET_ATTITUDE_TARGET: the Lua unpack format and 1-based positions of the fields the script reads."""
    cls = _message("SET_ATTITUDE_TARGET")
    fmt, _ = _struct_to_lua(cls.unpacker.format)
    pos, index = {}, 1
    for name in cls.ordered_fieldnames:
        pos[name] = index
        n = cls.array_lengths[cls.fieldnames.index(name)] or 1
        index += n
    return {"format": fmt, "q": pos["q"], "target_system": pos["target_system"],
            "type_mask": pos["type_mask"]}


@cache
def _template() -> str:
    return resources.files("benchtool.firmware").joinpath("benchtool_etc.lua").read_text(encoding="utf-8")


def _generated(variant: str) -> str:
    params = script_params(variant)
    lines = [
        f"local PARAM_TABLE_KEY = {PARAM_TABLE_KEY}",
        f"local PARAM_PREFIX = {_lua_str(PARAM_PREFIX)}",
        "-- {name without prefix, default} in table order (board_contract.ENABLE_PARAM, ETC_PARAMS)",
        "local PARAM_DEFS = {",
    ]
    lines += [f"  {{ {_lua_str(_suffix(p.name))}, {_lua_num(p.default)} }}, -- {p.units}: {p.description}"
              for p in params]
    lines.append("}")
    lines.append("-- controller constant (benchtool.model.params field) -> parameter name without prefix")
    lines.append("local CONTROLLER_NAMES = {")
    lines += [f"  {f} = {_lua_str(_suffix(BOARD_NAMES[f]))}," for f in _CONTROLLER_FIELDS]
    lines.append("}")
    lines.append("local POSITIVE = { " + ", ".join(_lua_str(f) for f in _POSITIVE) + " }")
    key_params = [_suffix(BOARD_NAMES[f]) for f in _CONTROLLER_FIELDS]
    key_params += ["VARIANT", "RULE", "ALPHA", "DELTA_E"]
    lines.append("local CONTROLLER_KEY_PARAMS = { " + ", ".join(_lua_str(k) for k in key_params) + " }")
    lines.append("local ALL_PARAM_NAMES = { " + ", ".join(_lua_str(_suffix(p.name)) for p in params) + " }")
    for code in bc.RuleCode:
        lines.append(f"local RULE_{code.name} = {int(code)}")
    lines.append(f"local HB_TIMEOUT_MS = {HOST_TIMEOUT_MS}")
    lines.append(f"local HB_MARGIN_MS = {HOST_MARGIN_MS}")
    # |q_ref_k . q_ref| below this: the reference moved more than the model's REFERENCE_STEP_DEG since the
    # last update (benchtool.model.rules: the plant's Python controller uses the same number)
    lines.append(f"local REF_STEP_COS = {rules.REFERENCE_STEP_COS!r}")
    # DataFlash
    lines += [
        f"local LOG_NAME = {_lua_str(bc.EVENT_LOG_NAME)}",
        f"local LOG_LABELS = {_lua_str(','.join(bc.EVENT_LOG_LABELS))}",
        f"local LOG_FORMAT = {_lua_str(bc.EVENT_LOG_FORMAT)}",
        f"local LOG_UNITS = {_lua_str(bc.EVENT_LOG_UNITS)}",
        f"local LOG_MULTS = {_lua_str(bc.EVENT_LOG_MULTS)}",
    ]
    # MAVLink
    dfa = _message(bc.EVENT_MESSAGE)
    dfa_fmt, _ = _struct_to_lua(dfa.unpacker.format)
    name_len = dfa.array_lengths[dfa.fieldnames.index("name")]
    data_len = dfa.array_lengths[dfa.fieldnames.index("data")]
    padded = bc.EVENT_NAME + "\0" * (name_len - len(bc.EVENT_NAME))
    sat = _sat_layout()
    lines += [
        f"local HEARTBEAT_ID = {_message('HEARTBEAT').id}",
        f"local SAT_ID = {_message('SET_ATTITUDE_TARGET').id}",
        "local RX_IDS = { " + ", ".join(str(_message(m).id) for m in _RX_MESSAGES) + " } -- "
        + ", ".join(_RX_MESSAGES),
        f"local SAT_FORMAT = {_lua_str(str(sat['format']))} -- payload after mavlink_message_t's header",
        f"local SAT_Q, SAT_TARGET_SYSTEM, SAT_TYPE_MASK = {sat['q']}, {sat['target_system']}, "
        f"{sat['type_mask']}",
        f"local DFA_ID = {dfa.id}",
        f"local DFA_FORMAT = {_lua_str(dfa_fmt)}",
        f"local DFA_DATA_LEN = {data_len}",
        f"local EVENT_NAME_PADDED = {_lua_str(padded)}",
        f"local NAMED_FLOAT = {_lua_str(NAMED_FLOAT_NAME)}",
    ]
    return "\n".join(lines)


def render_script(variant: str = "corrected") -> str:
    """The Lua source of SCRIPT_NAME; `variant` is ETC_VARIANT's default ("corrected" or "thesis")."""
    from benchtool import __version__

    text = _template()
    text = text.replace("@@GENERATED@@", _generated(variant))
    text = text.replace("@@NAME@@", SCRIPT_NAME).replace("@@VERSION@@", __version__)
    return text


def etc_defaults_parm(variant: str = "corrected") -> str:
    """An ArduPilot .parm file (NAME,VALUE per line) of the script's parameters at their defaults."""
    lines = [f"# {SCRIPT_NAME}: defaults of its parameters (board_contract.py; docs/board-contract.md)"]
    lines.append("# ETC_ENABLE = 0: the script overrides nothing until set to 1 (propellers off first)")
    for p in script_params(variant):
        value = str(int(p.default)) if p.integer else f"{p.default:.9g}"
        lines.append(f"{p.name},{value}")
    return "\n".join(lines) + "\n"
