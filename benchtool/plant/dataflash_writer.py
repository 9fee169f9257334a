"""A DataFlash log (.bin) of the on-board script's logger:write rows, laid out as ArduPilot writes one.

FMT for every type, UNIT and MULT for the letters used, FMTU for the script's message, then the rows with
ArduPilot's TimeUS first (AP_Logger adds it to every logger:write). Enough for pymavlink's DFReader and
benchtool.records.read_dataflash to read a board's log of the event record (docs/onboard-lua.md).
"""

from __future__ import annotations

import struct
from pathlib import Path

_STRUCT = {"B": "B", "b": "b", "H": "H", "h": "h", "I": "I", "i": "i", "f": "f", "d": "d", "Q": "Q",
           "q": "q", "n": "4s", "N": "16s", "Z": "64s"}
_FMT, _UNIT, _MULT, _FMTU = 128, 130, 131, 132
#: AP_Logger's unit and multiplier tables, the entries a script's log can use here
_UNITS = {"-": "", "s": "s", "J": "W.s", "W": "W", "r": "rad", "E": "rad/s", "N": "N", "Y": "us"}
_MULTS = {"-": 0.0, "?": 1.0, "0": 1.0, "F": 1e-6}


def _msg(mtype: int, fmt: str, values: list) -> bytes:
    body = b"".join(struct.pack("<" + _STRUCT[c], v) for c, v in zip(fmt, values))
    return bytes([0xA3, 0x95, mtype]) + body


def _fmt(mtype: int, name: str, fmt: str, columns: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_STRUCT[c] for c in fmt))
    return _msg(_FMT, "BBnNZ", [mtype, length, name.encode(), fmt.encode(), columns.encode()])


def dataflash_bytes(rows: list[dict]) -> bytes:
    """rows as the emulated logger:write keeps them: name, labels, format, units, mults, time_us, 1..n."""
    out = bytearray()
    out += _fmt(_FMT, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += _fmt(_UNIT, "UNIT", "QbZ", "TimeUS,Id,Label")
    out += _fmt(_MULT, "MULT", "Qbd", "TimeUS,Id,Mult")
    out += _fmt(_FMTU, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
    for uid, label in _UNITS.items():
        out += _msg(_UNIT, "QbZ", [0, ord(uid), label.encode()])
    for mid, mult in _MULTS.items():
        out += _msg(_MULT, "Qbd", [0, ord(mid), mult])
    types: dict[str, tuple[int, str]] = {}
    for row in rows:
        name = str(row["name"])
        if name not in types:
            mtype = 64 + len(types)  # ArduPilot gives script messages free ids; any unused id serves
            fmt = "Q" + str(row["format"])
            types[name] = (mtype, fmt)
            out += _fmt(mtype, name, fmt, "TimeUS," + str(row["labels"]))
            if row.get("units") is not None:
                out += _msg(_FMTU, "QBNN", [int(row["time_us"]), mtype, ("s" + row["units"]).encode(),
                                            ("F" + row["mults"]).encode()])
        mtype, fmt = types[name]
        n = len(fmt) - 1
        values = [int(row["time_us"])] + [row[i] for i in range(1, n + 1)]
        values = [int(v) if c not in "fd" else float(v) for c, v in zip(fmt, values)]
        out += _msg(mtype, fmt, values)
    return bytes(out)


def write_rows(path: str | Path, rows: list[dict]) -> Path:
    path = Path(path)
    path.write_bytes(dataflash_bytes(rows))
    return path
