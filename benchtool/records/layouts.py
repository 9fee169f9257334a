"""The signals a report needs, from whichever layout a log was written in.

ArduPilot changed its DataFlash messages many times between 3.1 and 4.7; every log carries its own FMT
messages (the reader decodes by them), so what changes is only which columns mean what. This module maps the
columns of each layout to one shape, by column name, never by version number:

- time: `TimeUS` (3.3 and later) or `TimeMS` (3.1, 3.2); types with neither take the last stamped message
  before them in the file (`fill_time_ms`);
- attitude loop: ATT `DesRoll`/`Roll`, `DesPitch`/`Pitch`, `DesYaw`/`Yaw` (centidegrees `c`/`C` before 4.5,
  float degrees after; the extra `ErrRP`, `ErrYaw`, `AEKF` columns are ignored);
- rate loop: RATE `RDes`/`R`, `PDes`/`P`, `YDes`/`Y` (deg/s, 3.3 and later), else PIDR/PIDP/PIDY
  `Tar`/`Act` (4.0 and later; the older PIDx carry only `Des`, no measured rate, and are not a loop pair).
  PIDx declare no unit (FMTU `s-----------`, as ArduCopter SITL V4.5 writes it): the rate PIDs run on the
  body rates in rad/s (AC_AttitudeControl), so rad/s is taken unless a log's FMTU says otherwise;
- servo outputs: RCOU `Chan1..` (3.1, 3.2), `Ch1..` or `C1..` (later), returned as `C1..`;
- battery: CURR and CUR2 (3.1 to 3.5; `Volt`/`Curr` in centivolts/centiamps when stored as int16 `h`),
  BAT (and BAT2 before 4.0) with or without an `Instance`/`Inst` column: one table per instance.

PX4 ULog topics (benchtool.records.ulog) map the same way: vehicle_attitude(_setpoint) quaternions for the
angle loop, vehicle_angular_velocity / vehicle_rates_setpoint for the rate loop, actuator_outputs,
battery_status. Pure numpy; frames may be DataFrames or dicts of numpy columns.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchtool.records.logtypes import n_rows

AXES = ("roll", "pitch", "yaw")
_ATT_COLUMNS = {"roll": ("DesRoll", "Roll"), "pitch": ("DesPitch", "Pitch"), "yaw": ("DesYaw", "Yaw")}
_RATE_COLUMNS = {"roll": ("RDes", "R"), "pitch": ("PDes", "P"), "yaw": ("YDes", "Y")}
_PID_TYPES = {"roll": "PIDR", "pitch": "PIDP", "yaw": "PIDY"}
_RCOU_PREFIXES = ("Chan", "Ch", "C")


@dataclass
class LoopPair:
    """One loop of one axis: its target and its measured value, each on its own time axis (s).

    Angles in rad and rates in rad/s when `unit` says so; a pair in the log's own unit otherwise (the response
    estimate is a ratio and does not need the unit)."""

    t_target: np.ndarray
    target: np.ndarray
    t_actual: np.ndarray
    actual: np.ndarray
    source: str
    unit: str = "rad"

    @property
    def samples(self) -> int:
        return int(min(self.t_target.size, self.t_actual.size))


@dataclass
class FlightSignals:
    """What a log offers beyond its raw messages, in one shape for every layout."""

    angle: dict[str, LoopPair] = field(default_factory=dict)  # axis -> attitude target / attitude
    rate: dict[str, LoopPair] = field(default_factory=dict)  # axis -> rate target / measured rate
    servo: dict[str, np.ndarray] | None = None  # t_s + C1..Cn (us)
    servo_source: str = ""
    #: one per battery instance: {"source", "t_s", "voltage_V", "current_A"}
    batteries: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _frame(log: Any, name: str):
    frame = log.messages.get(name)
    if frame is None or n_rows(frame) == 0:
        return None
    return frame


def _cols(frame: Any) -> list[str]:
    return list(frame.keys()) if isinstance(frame, dict) else [str(c) for c in frame.columns]


def _col(frame: Any, name: str) -> np.ndarray:
    values = frame[name]
    return np.asarray(values if isinstance(frame, dict) else values.to_numpy(), dtype=float)


def _time(frame: Any) -> np.ndarray:
    return _col(frame, "timestamp")


# --- time ------------------------------------------------------------------------------------------------
def fill_time_ms(log: Any) -> None:
    """Give a TimeMS-era DataFlash log (3.1, 3.2) its timestamps in place.

    The reader stamps messages from TimeUS; a type that has `TimeMS` instead gets TimeMS / 1e3, and a type
    with neither the last TimeMS-stamped message before it in the file (from the reader's byte offsets)."""
    if getattr(log, "kind", "") != "dataflash":
        return
    offsets = log.meta.get("offsets", {})
    stamped_pos, stamped_t = [], []
    untimed = []
    for name, frame in log.messages.items():
        cols = _cols(frame)
        if "TimeUS" in cols or n_rows(frame) == 0:
            continue
        if "TimeMS" in cols:
            t = _col(frame, "TimeMS") / 1e3
            _set_timestamp(log, name, t)
            if name in offsets:
                stamped_pos.append(np.asarray(offsets[name], dtype=np.int64))
                stamped_t.append(t)
        elif np.all(np.isnan(_time(frame))):
            untimed.append(name)
    if not stamped_pos or not untimed:
        return
    pos = np.concatenate(stamped_pos)
    order = np.argsort(pos, kind="stable")
    pos, t = pos[order], np.concatenate(stamped_t)[order]
    for name in untimed:
        if name not in offsets:
            continue
        k = np.searchsorted(pos, np.asarray(offsets[name], dtype=np.int64), side="right") - 1
        _set_timestamp(log, name, np.where(k >= 0, t[np.clip(k, 0, None)], np.nan))


def _set_timestamp(log: Any, name: str, t: np.ndarray) -> None:
    frame = log.messages[name]
    if isinstance(frame, dict):
        frame["timestamp"] = t
    else:
        frame["timestamp"] = t


# --- DataFlash -------------------------------------------------------------------------------------------
def _unit_scale(log: Any, msg: str, column: str, default: str) -> tuple[float, str]:
    """(factor to rad or rad/s, unit label) of an angle or rate column from the log's FMTU units."""
    unit = log.units.get(msg, {}).get(column, "") or default
    if unit in ("rad", "rad/s"):
        return 1.0, unit
    if unit in ("deg", "degheading", "cdeg", "deg/s"):
        return math.pi / 180.0, "rad/s" if unit.endswith("/s") else "rad"
    return 1.0, unit or "log units"


def _dataflash_angle(log: Any, out: FlightSignals) -> None:
    att = _frame(log, "ATT")
    if att is None:
        return
    cols = set(_cols(att))
    t = _time(att)
    for axis, (des, act) in _ATT_COLUMNS.items():
        if {des, act} <= cols:
            scale, _ = _unit_scale(log, "ATT", act, "deg")
            out.angle[axis] = LoopPair(t, _col(att, des) * scale, t, _col(att, act) * scale,
                                       f"ATT {des}/{act}", "rad")


def _dataflash_rate(log: Any, out: FlightSignals) -> None:
    rate = _frame(log, "RATE")
    if rate is not None:
        cols = set(_cols(rate))
        t = _time(rate)
        for axis, (des, act) in _RATE_COLUMNS.items():
            if {des, act} <= cols:
                scale, unit = _unit_scale(log, "RATE", act, "deg/s")
                out.rate[axis] = LoopPair(t, _col(rate, des) * scale, t, _col(rate, act) * scale,
                                          f"RATE {des}/{act}", unit)
    for axis, msg in _PID_TYPES.items():
        pid = _frame(log, msg)
        if axis in out.rate or pid is None:
            continue
        cols = set(_cols(pid))
        if {"Tar", "Act"} <= cols:
            t = _time(pid)
            scale, unit = _unit_scale(log, msg, "Act", "rad/s")  # (see the module's docstring)
            out.rate[axis] = LoopPair(t, _col(pid, "Tar") * scale, t, _col(pid, "Act") * scale,
                                      f"{msg} Tar/Act", unit)
        elif "Des" in cols and msg == "PIDR":
            out.notes.append(f"{msg} has Des but no Act (before 4.0): not a rate-loop pair")


def rcou_channels(columns: list[str]) -> dict[str, str]:
    """RCOU's servo columns (`Chan1`, `Ch1` or `C1`, by layout) -> `C1`, `C2`, ... in channel order."""
    for prefix in _RCOU_PREFIXES:
        found = {int(c[len(prefix):]): c for c in columns
                 if c.startswith(prefix) and c[len(prefix):].isdigit()}
        if found:
            return {f"C{k}": found[k] for k in sorted(found)}
    return {}


def _dataflash_servo(log: Any, out: FlightSignals) -> None:
    rcou = _frame(log, "RCOU")
    if rcou is None:
        return
    chans = rcou_channels(_cols(rcou))
    if chans:
        out.servo = {"t_s": _time(rcou), **{k: _col(rcou, c) for k, c in chans.items()}}
        first = next(iter(chans.values()))
        out.servo_source = f"RCOU {first}.. ({len(chans)} channels)"


def _battery_table(log: Any, name: str, frame: Any) -> list[dict[str, Any]]:
    cols = set(_cols(frame))
    if "Volt" not in cols:
        return []
    letters, columns = log.meta.get("formats", {}).get(name, ("", ()))
    fmt = dict(zip(columns, letters))
    # 3.1 to 3.2 CURR: int16 centivolts / centiamps (no FMTU then to say so)
    volt_div = 100.0 if fmt.get("Volt") == "h" else 1.0
    curr_div = 100.0 if fmt.get("Curr") == "h" else 1.0
    t = _time(frame)
    volt = _col(frame, "Volt") / volt_div
    curr = _col(frame, "Curr") / curr_div if "Curr" in cols else np.full(t.size, np.nan)
    inst_col = next((c for c in ("Instance", "Inst", "I") if c in cols), None)
    if inst_col is None:
        return [{"source": name, "t_s": t, "voltage_V": volt, "current_A": curr}]
    inst = _col(frame, inst_col).astype(int)
    return [
        {"source": f"{name} {inst_col}={k}", "t_s": t[inst == k], "voltage_V": volt[inst == k],
         "current_A": curr[inst == k]}
        for k in np.unique(inst)
    ]


def _dataflash_batteries(log: Any, out: FlightSignals) -> None:
    # CURR before CUR2, BAT before BAT2
    for name in sorted(log.messages, key=lambda n: (n[:3], n[-1].isdigit(), n)):
        if re.fullmatch(r"CURR|CUR\d|BAT\d?", name):
            out.batteries += _battery_table(log, name, log.messages[name])


# --- PX4 ULog --------------------------------------------------------------------------------------------
def _quat_euler(frame: Any, prefix: str) -> np.ndarray | None:
    names = [f"{prefix}[{i}]" for i in range(4)]
    if not set(names) <= set(_cols(frame)):
        return None
    w, x, y, z = (_col(frame, n) for n in names)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _ulog_angle(log: Any, out: FlightSignals) -> None:
    att, sp = _frame(log, "vehicle_attitude"), _frame(log, "vehicle_attitude_setpoint")
    if att is None or sp is None:
        return
    eul = _quat_euler(att, "q")
    des = _quat_euler(sp, "q_d")
    if des is None and {"roll_body", "pitch_body", "yaw_body"} <= set(_cols(sp)):  # PX4 before 1.9
        des = np.column_stack([_col(sp, f"{a}_body") for a in AXES])
    if eul is None or des is None:
        return
    for i, axis in enumerate(AXES):
        out.angle[axis] = LoopPair(_time(sp), des[:, i], _time(att), eul[:, i],
                                   "vehicle_attitude_setpoint / vehicle_attitude", "rad")


def _ulog_rate(log: Any, out: FlightSignals) -> None:
    sp = _frame(log, "vehicle_rates_setpoint")
    if sp is None or not {"roll", "pitch", "yaw"} <= set(_cols(sp)):
        return
    vel = _frame(log, "vehicle_angular_velocity")
    if vel is not None and {"xyz[0]", "xyz[1]", "xyz[2]"} <= set(_cols(vel)):
        source = "vehicle_rates_setpoint / vehicle_angular_velocity"
        actual = [_col(vel, f"xyz[{i}]") for i in range(3)]
    else:
        vel = _frame(log, "vehicle_attitude")  # PX4 before 1.10 logged the body rates there
        if vel is None or not {"rollspeed", "pitchspeed", "yawspeed"} <= set(_cols(vel)):
            return
        source = "vehicle_rates_setpoint / vehicle_attitude rates"
        actual = [_col(vel, f"{a}speed") for a in AXES]
    for i, axis in enumerate(AXES):
        out.rate[axis] = LoopPair(_time(sp), _col(sp, axis), _time(vel), actual[i], source, "rad/s")


def _ulog_servo(log: Any, out: FlightSignals) -> None:
    act = _frame(log, "actuator_outputs")
    if act is None:
        return
    chans = sorted((int(c[7:-1]), c) for c in _cols(act) if c.startswith("output[") and c.endswith("]"))
    n = int(_col(act, "noutputs").max()) if "noutputs" in _cols(act) else len(chans)
    chans = chans[: max(n, 0)]
    if chans:
        out.servo = {"t_s": _time(act), **{f"C{k + 1}": _col(act, c) for k, c in chans}}
        out.servo_source = f"actuator_outputs output[0..{len(chans) - 1}]"


def _ulog_batteries(log: Any, out: FlightSignals) -> None:
    for name in sorted(log.messages):
        if name != "battery_status" and not name.startswith("battery_status_"):
            continue
        frame = log.messages[name]
        cols = set(_cols(frame))
        volt = "voltage_v" if "voltage_v" in cols else "voltage_filtered_v"
        if volt not in cols:
            continue
        t = _time(frame)
        curr = _col(frame, "current_a") if "current_a" in cols else np.full(t.size, np.nan)
        out.batteries.append({"source": name, "t_s": t, "voltage_V": _col(frame, volt), "current_A": curr})


def flight_signals(log: Any) -> FlightSignals:
    """The loops, servo outputs and batteries of a DataFlash or ULog `LogData` (empty for other kinds)."""
    out = FlightSignals()
    kind = getattr(log, "kind", "")
    if kind == "dataflash":
        _dataflash_angle(log, out)
        _dataflash_rate(log, out)
        _dataflash_servo(log, out)
        _dataflash_batteries(log, out)
    elif kind == "ulog":
        _ulog_angle(log, out)
        _ulog_rate(log, out)
        _ulog_servo(log, out)
        _ulog_batteries(log, out)
    return out
