"""Writing DataFlash logs: FMT messages, then bodies laid out by them, as stock ArduPilot 3.1-4.7 does.

Tests and benchmarks need logs of every layout without shipping anyone's flights, so this module writes them:
`STOCK_LAYOUTS` holds, per firmware version, the FMT (format letters, column names) of the messages a report
reads (ATT, RATE, PIDR/PIDP/PIDY, RCOU, CURR/BAT, PARM, MSG); `write_flight` fills them with a known closed
loop (the measured angle and rate are second-order responses of their targets, with an optional delay), so
the response estimate has a truth to be checked against. Bodies are packed per type with one numpy dtype and
interleaved by time, so a 100 MB log takes seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from benchtool.records.dataflash import FMT_LENGTH, FMT_TYPE, FORMAT_TO_NUMPY

_HEAD = (0xA3, 0x95)


@dataclass(frozen=True)
class Layout:
    name: str
    format: str
    columns: tuple[str, ...]


def _layouts(**msgs: tuple[str, str]) -> dict[str, Layout]:
    return {name: Layout(name, fmt, tuple(cols.split(","))) for name, (fmt, cols) in msgs.items()}


_RATE_13 = ("Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut")
_PID_OLD = ("Qffffff", "TimeUS,Des,P,I,D,FF,AFF")
_CURR_33 = ("Qfffffcf", "TimeUS,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res")
#: PIDx from 4.5: DFF added, Limit folded into Flags (as ArduCopter SITL V4.5.0-dev writes it)
_PID_45 = ("QffffffffffB", "TimeUS,Tar,Act,Err,P,I,D,FF,DFF,Dmod,SRate,Flags")
_C14 = ("Q" + "H" * 14, "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)))

#: version -> message name -> layout, as the firmware's FMT messages declare them (the fields a report reads;
#: PIDR stands for PIDR, PIDP and PIDY, CURR/BAT for every instance). Checked against: 4.5 = the FMTs of the
#: ArduCopter SITL V4.5.0-dev build in ../shared/ardupilot-sitl (tests/sitl checks every run, and the FMTU
#: units of the columns a report scales); 4.0 BAT and 4.1 PIDx = ArduPilot's LogStructure.h of those years;
#: 4.7 ATT (floats, no ErrRP/ErrYaw) and RATE = the master branch's AP_AHRS and AC_AttitudeControl
#: LogStructure.h. The others are from ArduPilot's history as remembered, unchecked: a real log of that
#: version that disagrees is the truth (the reader decodes by the log's own FMTs whatever this says).
STOCK_LAYOUTS: dict[str, dict[str, Layout]] = {
    "3.1": _layouts(
        PARM=("Nf", "Name,Value"), MSG=("Z", "Message"),
        ATT=("IccccCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw"),
        RCOU=("Ihhhhhhhh", "TimeMS," + ",".join(f"Chan{i}" for i in range(1, 9))),
        CURR=("IhIhhhf", "TimeMS,ThrOut,ThrInt,Volt,Curr,Vcc,CurrTot"),
    ),
    "3.2": _layouts(
        PARM=("Nf", "Name,Value"), MSG=("Z", "Message"),
        ATT=("IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        RCOU=("Ihhhhhhhh", "TimeMS," + ",".join(f"Chan{i}" for i in range(1, 9))),
        CURR=("IhIhhhf", "TimeMS,ThrOut,ThrInt,Volt,Curr,Vcc,CurrTot"),
    ),
    "3.3": _layouts(
        PARM=("QNf", "TimeUS,Name,Value"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        RATE=_RATE_13, PIDR=_PID_OLD,
        RCOU=("Q" + "h" * 12, "TimeUS," + ",".join(f"Ch{i}" for i in range(1, 13))),
        CURR=_CURR_33, CUR2=_CURR_33,
    ),
    "3.6": _layouts(
        PARM=("QNf", "TimeUS,Name,Value"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        RATE=_RATE_13, PIDR=_PID_OLD, RCOU=_C14,
        BAT=_CURR_33, BAT2=_CURR_33,
    ),
    "4.0": _layouts(
        PARM=("QNf", "TimeUS,Name,Value"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        RATE=_RATE_13, PIDR=("Qffffffff", "TimeUS,Tar,Act,Err,P,I,D,FF,Dmod"), RCOU=_C14,
        BAT=("QBfffffcf", "TimeUS,Instance,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res"),
    ),
    "4.1": _layouts(
        PARM=("QNf", "TimeUS,Name,Value"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
        RATE=_RATE_13, PIDR=("QfffffffffB", "TimeUS,Tar,Act,Err,P,I,D,FF,Dmod,SRate,Limit"),
        RCOU=_C14, BAT=("QBfffffcfB", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct"),
    ),
    "4.5": _layouts(
        PARM=("QNff", "TimeUS,Name,Value,Default"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
        RATE=("Q" + "f" * 13, _RATE_13[1] + ",AOutSlew"),
        PIDR=_PID_45, RCOU=_C14,
        BAT=("QBfffffcfBB", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H"),
    ),
    "4.7": _layouts(
        PARM=("QNff", "TimeUS,Name,Value,Default"), MSG=("QZ", "TimeUS,Message"),
        ATT=("QffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF"),
        RATE=("Q" + "f" * 13, _RATE_13[1] + ",AOutSlew"),
        PIDR=_PID_45,
        RCOU=_C14, BAT=("QBfffffcfBBB", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H,SH"),
    ),
}
#: FMTU units of the angle and rate columns (3.5 and later logs carry FMTU; older logs carry none)
_UNITS = {"ATT": {"DesRoll": "d", "Roll": "d", "DesPitch": "d", "Pitch": "d", "DesYaw": "h", "Yaw": "h"},
          "RATE": {c: "k" for c in ("RDes", "R", "PDes", "P", "YDes", "Y")},
          "PIDR": {}}  # PIDx declare no unit (FMTU s-----------, as the firmware writes them): rad/s
_UNIT_LABELS = {"d": "deg", "h": "degheading", "k": "deg/s", "-": ""}


def numpy_dtype(fmt: str) -> np.dtype:
    parts = [("h1", "u1"), ("h2", "u1"), ("type", "u1")]
    for i, ch in enumerate(fmt):
        np_type = FORMAT_TO_NUMPY[ch][0]
        parts.append((f"f{i}", np_type, (32,)) if ch == "a" else (f"f{i}", np_type))
    return np.dtype(parts)


def encode(mtype: int, fmt: str, columns: dict[str, np.ndarray] | list[np.ndarray], n: int) -> np.ndarray:
    """`n` messages of one type as an (n, length) uint8 array; scaled letters (c, C, e, E, L) take the value
    before scaling, as the firmware computes it (degrees for `c` centidegrees)."""
    dtype = numpy_dtype(fmt)
    rec = np.zeros(n, dtype=dtype)
    rec["h1"], rec["h2"], rec["type"] = _HEAD[0], _HEAD[1], mtype
    values = list(columns.values()) if isinstance(columns, dict) else list(columns)
    for i, (ch, v) in enumerate(zip(fmt, values)):
        divisor = FORMAT_TO_NUMPY[ch][1]
        target = rec[f"f{i}"]
        if ch in "nNZ":
            target[:] = np.asarray(v, dtype=target.dtype)
        elif divisor is not None:
            target[:] = np.rint(np.asarray(v, dtype=float) * divisor).astype(target.dtype)
        elif target.dtype.kind in "iu":
            target[:] = np.rint(np.asarray(v, dtype=float)).astype(target.dtype)
        else:
            target[:] = v
    return rec.view(np.uint8).reshape(n, dtype.itemsize)


def fmt_message(mtype: int, layout: Layout) -> bytes:
    if len(",".join(layout.columns)) > 64 or len(layout.format) > 16 or len(layout.name) > 4:
        raise ValueError(f"{layout.name}: name, format or columns too long for a FMT message")
    length = numpy_dtype(layout.format).itemsize
    row = encode(FMT_TYPE, "BBnNZ", [[mtype], [length], [layout.name.encode()], [layout.format.encode()],
                                      [",".join(layout.columns).encode()]], 1)
    assert row.shape[1] == FMT_LENGTH
    return row.tobytes()


@dataclass
class DataFlashWriter:
    """Collects typed messages with their times and writes them interleaved by time after the FMTs."""

    layouts: dict[str, Layout]
    _types: dict[str, int] = field(default_factory=dict)
    _chunks: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    head: bytearray = field(default_factory=bytearray)

    def __post_init__(self) -> None:
        fmt_layout = Layout("FMT", "BBnNZ", ("Type", "Length", "Name", "Format", "Columns"))
        self.head += fmt_message(FMT_TYPE, fmt_layout)
        for k, name in enumerate(self.layouts):
            self._types[name] = 129 + k
            self.head += fmt_message(129 + k, self.layouts[name])

    def type_of(self, name: str) -> int:
        return self._types[name]

    def add(self, name: str, t_s: np.ndarray, columns: dict[str, np.ndarray | float | int]) -> None:
        """Messages of `name` at times `t_s`; the time column (TimeUS / TimeMS) is filled from `t_s`,
        a column missing from `columns` is zero, a scalar is repeated."""
        lay = self.layouts[name]
        t_s = np.asarray(t_s, dtype=float)
        n = t_s.size
        values = []
        for col, ch in zip(lay.columns, lay.format):
            if col == "TimeUS":
                values.append(np.rint(t_s * 1e6))
            elif col == "TimeMS":
                values.append(np.rint(t_s * 1e3))
            else:
                v = columns.get(col, 0)
                values.append(np.broadcast_to(np.asarray(v), (n,)) if ch not in "nNZ" or np.ndim(v) == 0
                              else np.asarray(v))
        self._chunks.append((t_s, encode(self._types[name], lay.format, values, n)))

    def bytes(self) -> bytes:
        """The FMTs, then every message in time order (ties: in the order added)."""
        if not self._chunks:
            return bytes(self.head)
        times = np.concatenate([t for t, _ in self._chunks])
        lengths = np.concatenate([np.full(t.size, r.shape[1], dtype=np.int64) for t, r in self._chunks])
        order = np.argsort(times, kind="stable")
        starts = np.empty(times.size, dtype=np.int64)
        starts[order] = np.concatenate([[0], np.cumsum(lengths[order])[:-1]])
        body = np.zeros(int(lengths.sum()), dtype=np.uint8)
        first = 0
        for t, rows in self._chunks:
            s = starts[first : first + t.size]
            body[s[:, None] + np.arange(rows.shape[1])] = rows
            first += t.size
        return bytes(self.head) + body.tobytes()


# --- a known closed loop ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Loop:
    """A second-order closed loop with a pure delay: y = e^{-s delay} wn^2 / (s^2 + 2 zeta wn s + wn^2) r."""

    zeta: float
    wn: float
    delay_s: float = 0.0

    def step(self, t: np.ndarray) -> np.ndarray:
        from scipy import signal

        t = np.asarray(t, dtype=float)
        y = signal.step(([self.wn**2], [1.0, 2 * self.zeta * self.wn, self.wn**2]), T=np.maximum(t, 0))[1]
        return np.where(t >= self.delay_s, np.interp(t - self.delay_s, t, y), 0.0)

    def respond(self, t: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The loop's output to `r` sampled on the uniform grid `t` (held between samples)."""
        from scipy import signal

        dt = float(t[1] - t[0])
        a = np.array([[0.0, 1.0], [-self.wn**2, -2 * self.zeta * self.wn]])
        b, c, d = np.array([[0.0], [self.wn**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt, "zoh")
        num, den = signal.ss2tf(ad, bd, cd, dd)
        y = signal.lfilter(num[0], den, r)
        shift = int(round(self.delay_s / dt))
        return np.concatenate([np.zeros(shift), y[: y.size - shift]]) if shift else y


def pilot_input(t: np.ndarray, rng: np.random.Generator, amplitude: float, hold_s: tuple[float, float]
                ) -> np.ndarray:
    """Random steps held for a random time in `hold_s` (s): a pilot's stick, broadband enough to
    estimate a response from."""
    span = float(t[-1] - t[0])
    count = int(span / hold_s[0]) + 2
    edges = float(t[0]) + np.cumsum(rng.uniform(*hold_s, count))
    levels = rng.uniform(-amplitude, amplitude, count + 1)
    return levels[np.searchsorted(edges, t, side="right")]


def write_flight(path: str | Path | None, version: str, *, duration_s: float = 30.0, att_hz: float = 50.0,
                 rate_hz: float = 400.0, angle_loop: Loop = Loop(0.6, 12.0),
                 rate_loop: Loop = Loop(0.7, 40.0),
                 seed: int = 1, noise_deg: float = 0.0, batteries: int = 2) -> bytes:
    """A DataFlash log of `version`'s layouts in which the attitude and rate loops are `angle_loop` and
    `rate_loop` (roll, pitch and yaw alike, different random targets), sampled at att_hz / rate_hz."""
    layouts = dict(STOCK_LAYOUTS[version])
    if "PIDR" in layouts:
        layouts["PIDP"] = Layout("PIDP", layouts["PIDR"].format, layouts["PIDR"].columns)
        layouts["PIDY"] = Layout("PIDY", layouts["PIDR"].format, layouts["PIDR"].columns)
    with_units = version not in ("3.1", "3.2", "3.3")
    if with_units:
        layouts["UNIT"] = Layout("UNIT", "QbZ", ("TimeUS", "Id", "Label"))
        layouts["FMTU"] = Layout("FMTU", "QBNN", ("TimeUS", "FmtType", "UnitIds", "MultIds"))
    w = DataFlashWriter(layouts)
    rng = np.random.default_rng(seed)
    fine_dt = 1.0 / 2000.0
    t = np.arange(0.0, duration_s, fine_dt) + 1.0
    t0 = np.array([t[0]])
    stamp = "TimeMS" if "TimeMS" in layouts["ATT"].columns else "TimeUS"
    w.add("MSG", t0, {"Message": np.array([f"ArduCopter V{version}.0 (synthetic)".encode()])})
    if "TimeUS" in layouts["PARM"].columns:
        names = [b"ATC_RAT_RLL_P", b"INS_GYRO_FILTER", b"LOG_BITMASK"]
        w.add("PARM", np.full(3, t[0]), {"Name": np.array(names), "Value": np.array([0.135, 20.0, 176126.0])})
    if with_units:
        labels = list(_UNIT_LABELS.items())
        w.add("UNIT", np.full(len(labels), t[0]), {"Id": np.array([ord(k) for k, _ in labels]),
                                                    "Label": np.array([v.encode() for _, v in labels])})
        for name, units in _UNITS.items():
            for msg in ([name] if name != "PIDR" else ["PIDR", "PIDP", "PIDY"]):
                if msg in layouts:
                    ids = "".join(units.get(c, "-") for c in layouts[msg].columns)
                    w.add("FMTU", t0, {"FmtType": w.type_of(msg), "UnitIds": np.array([ids.encode()]),
                                       "MultIds": np.array([b"-" * len(ids)])})
    att_t = _sample_times(t, att_hz)
    att_cols: dict[str, np.ndarray] = {}
    for col in ("Roll", "Pitch", "Yaw"):
        des = pilot_input(t, rng, 30.0, (0.3, 1.5))
        act = angle_loop.respond(t, des) + rng.normal(0, noise_deg, t.size) * (noise_deg > 0)
        if col == "Yaw":
            des, act = des + 180.0, act + 180.0  # heading, 0..360
        att_cols[f"Des{col}"], att_cols[col] = np.interp(att_t, t, des), np.interp(att_t, t, act)
    w.add("ATT", att_t, att_cols)
    rate_t = _sample_times(t, rate_hz)
    if "RATE" in layouts or "PIDR" in layouts:
        rate_cols: dict[str, np.ndarray] = {}
        for ax in "RPY":
            des = pilot_input(t, rng, 90.0, (0.1, 0.6))
            act = rate_loop.respond(t, des)
            rate_cols[f"{ax}Des"], rate_cols[ax] = np.interp(rate_t, t, des), np.interp(rate_t, t, act)
        if "RATE" in layouts:
            w.add("RATE", rate_t, rate_cols)
        for msg, ax in (("PIDR", "R"), ("PIDP", "P"), ("PIDY", "Y")):
            if msg in layouts:
                # the rate PIDs' own unit, rad/s (the older PIDx's Des too)
                tar, act = np.radians(rate_cols[f"{ax}Des"]), np.radians(rate_cols[ax])
                w.add(msg, rate_t, {"Tar": tar, "Act": act, "Des": tar})
    out_t = _sample_times(t, min(att_hz, 50.0))
    rcou = w.layouts["RCOU"]
    w.add("RCOU", out_t, {c: 1500 + 300 * np.sin(out_t * (k + 1)) for k, c in enumerate(rcou.columns[1:])})
    _add_batteries(w, layouts, out_t, batteries)
    if stamp == "TimeMS":  # 3.1/3.2 PARM carries no time: written once after the first stamped messages
        names = [b"RATE_RLL_P", b"INS_MPU6K_FILTER"]
        w.add("PARM", np.full(2, att_t[0]), {"Name": np.array(names), "Value": np.array([0.15, 20.0])})
    data = w.bytes()
    if path is not None:
        Path(path).write_bytes(data)
    return data


def _sample_times(t: np.ndarray, hz: float) -> np.ndarray:
    return np.arange(float(t[0]), float(t[-1]), 1.0 / hz)


def _add_batteries(w: DataFlashWriter, layouts: dict[str, Layout], t: np.ndarray, count: int) -> None:
    sag = np.linspace(0.0, 0.8, t.size)
    for k in range(count):
        volt, curr = 12.6 - sag - 0.1 * k, 10.0 + 2.0 * k + np.sin(t)
        if "CURR" in layouts and layouts["CURR"].format[3] == "h":  # 3.1/3.2: centivolts, centiamps
            if k == 0:
                w.add("CURR", t, {"Volt": volt * 100, "Curr": curr * 100, "Vcc": 5000})
            continue
        name = next((n for n in (("CURR", "CUR2") if "CURR" in layouts else ("BAT", "BAT2"))[k:k + 1]
                     if n in layouts), None)
        inst = next((c for c in ("Instance", "Inst") if c in layouts["BAT"].columns), None) \
            if "BAT" in layouts else None
        if inst is not None:
            w.add("BAT", t, {inst: k, "Volt": volt, "Curr": curr, "VoltR": volt + 0.2})
        elif name is not None:
            w.add(name, t, {"Volt": volt, "Curr": curr, "VoltR": volt + 0.2})


__all__ = ["STOCK_LAYOUTS", "DataFlashWriter", "Layout", "Loop", "encode", "fmt_message", "pilot_input",
           "write_flight"]
