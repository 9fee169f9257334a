"""Test helpers for the log readers: tlogs written by pymavlink's own encoder, and pymavlink's own
decoding of tlogs and DataFlash logs as the reference values.

Also imported by benchmarks/bench_export.py (which puts this folder on sys.path).
"""

from __future__ import annotations

import math
import os
import struct
from collections import defaultdict
from pathlib import Path

import numpy as np


def _dialect():
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


def random_args(cls, rng: np.random.Generator) -> list:
    """Random constructor arguments (pymavlink fieldnames order) covering each field's whole range."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if ctype == "char":
            k = int(rng.integers(0, max(n, 1) + 1))
            args.append(bytes(rng.integers(32, 127, k, dtype=np.uint8)))
            continue
        vals = [_random_value(ctype, rng) for _ in range(max(n, 1))]
        # many zeros at the end of the payload exercise MAVLink 2's truncation
        if rng.random() < 0.3:
            vals = [0 if isinstance(v, int) else 0.0 for v in vals]
        args.append(vals if n else vals[0])
    return args


def _random_value(ctype: str, rng: np.random.Generator):
    if ctype in ("float", "double"):
        if ctype == "float":
            return float(np.float32(rng.normal(0, 10) * 10.0 ** int(rng.integers(-3, 4))))
        return float(rng.normal(0, 1e3))
    bits = int("".join(c for c in ctype if c.isdigit()))
    if ctype.startswith("u"):
        return int(rng.integers(0, 2**bits, dtype=np.uint64)) if bits == 64 else int(rng.integers(0, 2**bits))
    lo, hi = -(2 ** (bits - 1)), 2 ** (bits - 1)
    return int(rng.integers(lo, hi, dtype=np.int64))


def make_tlog(
    path: Path | None,
    n: int = 3000,
    seed: int = 1,
    msg_names: list[str] | None = None,
    weights: dict[str, float] | None = None,
    signed_fraction: float = 0.1,
    v1_fraction: float = 0.2,
    systems: tuple[int, ...] = (1, 2),
    t0_us: int = 1_700_000_000_000_000,
    repeat: int = 1,
) -> bytes:
    """A tlog of `n` packets written with pymavlink: random messages of many types (all of the
    dialect by default), MAVLink 2 (first packet, always) and 1, some signed, several systems.
    `repeat` > 1 writes the same packets again that many times, with later timestamps (big logs, fast)."""
    mav = _dialect()
    rng = np.random.default_rng(seed)
    classes = {cls.msgname: cls for cls in mav.mavlink_map.values()}
    names = msg_names or sorted(classes)
    p = np.array([(weights or {}).get(nm, 1.0) for nm in names], dtype=float)
    p /= p.sum()
    links = {}
    for sysid in systems:
        for signed in (False, True):
            link = mav.MAVLink(None, srcSystem=sysid, srcComponent=1 + (sysid % 3))
            if signed:
                link.signing.secret_key = bytes(range(32))
                link.signing.sign_outgoing = True
                link.signing.link_id = 7
                link.signing.timestamp = 1000
            links[(sysid, signed)] = link
    packets = []
    t = t0_us
    for i in range(n):
        cls = classes[names[int(rng.choice(len(names), p=p))]]
        msg = cls(*random_args(cls, rng))
        # pymavlink's tlog reader loses the packet after a MAVLink 1 packet shorter than 12 bytes (it
        # reads one byte too many), so the reference can only be trusted with longer MAVLink 1 packets
        v1 = i > 0 and rng.random() < v1_fraction and cls.id < 256 and cls.unpacker.size >= 4
        signed = not v1 and rng.random() < signed_fraction
        link = links[(systems[int(rng.integers(0, len(systems)))], signed)]
        buf = msg.pack(link, force_mavlink1=v1)
        t += int(rng.integers(50, 5000))
        packets.append((t, buf))
    out = bytearray()
    span = t - t0_us + 1000
    for k in range(repeat):
        for t, buf in packets:
            out += struct.pack(">Q", t + k * span) + buf
    data = bytes(out)
    if path is not None:
        Path(path).write_bytes(data)
    return data


def _pymavlink_tlog_rows(path: Path):
    """pymavlink's good messages of a tlog, in order: (message, row, byte offset of its magic byte).

    mavutil keeps the dialect and protocol version in module globals; select MAVLink 2 (which reads
    MAVLink 1 packets too) so a log's first packet does not decide for everyone.
    """
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                if conn.f.tell() >= conn.filesize:
                    break
                continue
            mtype = m.get_type()
            if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN"):
                continue
            row = m.to_dict()
            row.pop("mavpackettype", None)
            for name in ("timestamp", "srcSystem", "srcComponent"):  # benchtool's own columns
                if name in row:
                    row[f"msg_{name}"] = row.pop(name)
            row["timestamp"] = m._timestamp
            yield m, row, conn.f.tell() - len(m.get_msgbuf())
    finally:
        conn.close()


def pymavlink_tlog(path: Path) -> dict[str, list[dict]]:
    """pymavlink's reading of a tlog: type -> list of {timestamp, srcSystem, srcComponent, **fields}."""
    out: dict[str, list[dict]] = defaultdict(list)
    for m, row, _ in _pymavlink_tlog_rows(path):
        row["srcSystem"] = m.get_srcSystem()
        row["srcComponent"] = m.get_srcComponent()
        out[m.get_type()].append(row)
    return dict(out)


def pymavlink_dataflash(path: Path) -> dict[str, list[dict]]:
    """pymavlink DFReader's reading of a .bin: type -> list of to_dict() rows, in file order."""
    from pymavlink import DFReader

    reader = DFReader.DFReader_binary(str(path))
    out: dict[str, list[dict]] = defaultdict(list)
    while True:
        m = reader.recv_msg()
        if m is None:
            break
        row = m.to_dict()
        row.pop("mavpackettype", None)
        out[m.get_type()].append(row)
    reader.filehandle.close()
    return dict(out)


def expand(row: dict) -> dict:
    """Array fields of a pymavlink row as `name[i]` keys, as benchtool's frames have them."""
    flat = {}
    for key, value in row.items():
        if isinstance(value, list | tuple) or type(value).__name__ == "array":
            for i, v in enumerate(value):
                flat[f"{key}[{i}]"] = v
        else:
            flat[key] = value
    return flat


def same(a, b) -> bool:
    """Exact equality, NaN equal to NaN, numpy scalars compared by value and type family."""
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        return (math.isnan(fa) and math.isnan(fb)) or fa == fb
    if isinstance(a, bytes | str) or isinstance(b, bytes | str):
        return a == b
    return int(a) == int(b)


def compare_rows(frame, rows: list[dict], skip: tuple[str, ...] = ()) -> list[str]:
    """Differences between a benchtool DataFrame and pymavlink rows of one type (empty when equal)."""
    problems = []
    if len(frame) != len(rows):
        return [f"{len(frame)} rows, pymavlink {len(rows)}"]
    records = frame.to_dict("list")
    for i, row in enumerate(rows):
        for key, value in expand(row).items():
            if key in skip:
                continue
            if key not in records:
                problems.append(f"missing column {key}")
                break
            if not same(records[key][i], value):
                problems.append(f"row {i} {key}: {records[key][i]!r} != pymavlink {value!r}")
        if len(problems) > 5:
            break
    return problems


# --- DataFlash ------------------------------------------------------------------------------------------
_DF_STRUCT = {
    "a": "32h", "b": "b", "B": "B", "g": "e", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "n": "4s",
    "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "d": "d", "M": "b", "q": "q",
    "Q": "Q",
}
#: (type, name, format, columns, unit ids, mult ids) of the synthetic log: every format letter, the
#: metadata messages, stock ATT/RCOU-like messages and an event message like the board contract's
DF_TYPES = (
    (129, "PARM", "QNf", "TimeUS,Name,Value", None, None),
    (130, "UNIT", "QbZ", "TimeUS,Id,Label", None, None),
    (131, "MULT", "Qbd", "TimeUS,Id,Mult", None, None),
    (132, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds", None, None),
    (133, "ALL1", "QabBhHiIfnNZcCeE", "TimeUS,Arr,I8,U8,I16,U16,I32,U32,Flt,N4,N16,Text,C,CU,E,EU",
     "s--------------d", "F---d----------0"),
    (138, "ALL2", "QLdMqg", "TimeUS,Lat,Dbl,Mode,I64,Half", "sdd--r", "F-d--d"),
    (134, "ATT", "QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw", "sddddhh--",
     "F--------"),
    (135, "RCOU", "QHHHHHHHH", "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8", "sYYYYYYYY", "F00000000"),
    (136, "ETC", "QBfffff", "TimeUS,Upd,V,Vdot,TauX,Phi,Wx", "s-JWNrE", "F000000"),
    (137, "MSG", "QZ", "TimeUS,Message", "s-", "F-"),
)
_UNITS = (("s", "s"), ("d", "deg"), ("h", "degheading"), ("Y", "PWM"), ("J", "J"), ("W", "W"), ("N", "Nm"),
          ("r", "rad"), ("E", "rad/s"), ("-", ""))
_MULTS = (("F", 1e-6), ("0", 1.0), ("-", 0.0), ("d", 0.1))


def _df_value(ch: str, rng: np.random.Generator):
    if ch == "a":
        return [int(v) for v in rng.integers(-(2**15), 2**15, 32)]
    if ch in "nNZ":
        width = {"n": 4, "N": 16, "Z": 64}[ch]
        return bytes(rng.integers(32, 127, int(rng.integers(0, width + 1)), dtype=np.uint8))
    if ch == "f":
        return float(np.float32(rng.normal(0, 100)))
    if ch == "g":
        return float(np.float16(rng.normal(0, 10)))
    if ch == "d":
        return float(rng.normal(0, 1e5))
    code = _DF_STRUCT[ch]
    size = struct.calcsize(code)
    if code.isupper():
        return int(rng.integers(0, 2 ** (8 * size), dtype=np.uint64)) if size == 8 else int(
            rng.integers(0, 2 ** (8 * size)))
    return int(rng.integers(-(2 ** (8 * size - 1)), 2 ** (8 * size - 1), dtype=np.int64))


def _df_msg(mtype: int, fmt: str, values: list) -> bytes:
    body = b""
    for ch, v in zip(fmt, values):
        code = _DF_STRUCT[ch]
        body += struct.pack("<" + code, *v) if ch == "a" else struct.pack("<" + code, v)
    return bytes([0xA3, 0x95, mtype]) + body


def make_bin(path: Path | None, n: int = 2000, seed: int = 1) -> bytes:
    """A DataFlash log written from scratch: FMT, UNIT, MULT, FMTU, PARM, then random data messages."""
    rng = np.random.default_rng(seed)
    out = bytearray()
    fmts = ((128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"),) + tuple(t[:4] for t in DF_TYPES)
    for mtype, name, fmt, cols in fmts:
        length = 3 + struct.calcsize("<" + "".join(_DF_STRUCT[c] for c in fmt))
        out += _df_msg(128, "BBnNZ", [mtype, length, name.encode(), fmt.encode(), cols.encode()])
    t = 1_000_000
    for uid, label in _UNITS:
        out += _df_msg(130, "QbZ", [t, ord(uid), label.encode()])
    for mid, mult in _MULTS:
        out += _df_msg(131, "Qbd", [t, ord(mid), mult])
    for mtype, _name, _fmt, _cols, units, mults in DF_TYPES:
        if units:
            out += _df_msg(132, "QBNN", [t, mtype, units.encode(), mults.encode()])
    for i in range(40):
        out += _df_msg(129, "QNf", [t + i, f"ETC_P{i % 30}".encode(), float(np.float32(rng.normal()))])
    data_types = [d for d in DF_TYPES if d[1] in ("ALL1", "ALL2", "ATT", "RCOU", "ETC", "MSG")]
    for _ in range(n):
        mtype, _name, fmt, _cols, _u, _m = data_types[int(rng.integers(0, len(data_types)))]
        t += int(rng.integers(100, 20000))
        values = [t] + [_df_value(ch, rng) for ch in fmt[1:]]
        out += _df_msg(mtype, fmt, values)
    data = bytes(out)
    if path is not None:
        Path(path).write_bytes(data)
    return data


def pymavlink_dataflash_units(path: Path) -> dict[str, dict[str, str]]:
    from pymavlink import DFReader

    reader = DFReader.DFReader_binary(str(path))
    out = {}
    for fmt in reader.formats.values():
        if fmt.units is not None:
            out[fmt.name] = {c: fmt.get_unit(c) for c in fmt.columns if fmt.get_unit(c)}
    reader.filehandle.close()
    return out


def pymavlink_dataflash_at(path: Path) -> dict[tuple[str, int], dict]:
    """DFReader's messages keyed by (type, byte offset of the header)."""
    from pymavlink import DFReader

    reader = DFReader.DFReader_binary(str(path))
    out = {}
    while True:
        m = reader.recv_msg()
        if m is None:
            break
        row = m.to_dict()
        row.pop("mavpackettype", None)
        out[(m.get_type(), reader.offset - m.fmt.len)] = row
    reader.filehandle.close()
    return out


def pymavlink_tlog_at(path: Path) -> dict[tuple[str, int], dict]:
    """pymavlink's good tlog messages keyed by (type, byte offset of the magic byte)."""
    return {(m.get_type(), offset): row for m, row, offset in _pymavlink_tlog_rows(path)}


def corrupt(data: bytes, rng: np.random.Generator) -> bytes:
    """One random corruption (or two) of a log: flipped bytes, inserted or deleted runs, zeroed blocks,
    a duplicated chunk, a truncation."""
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 3))):
        kind = int(rng.integers(0, 6))
        n = len(buf)
        if n < 16:
            break
        at = int(rng.integers(0, n))
        if kind == 0:
            for _ in range(int(rng.integers(1, 30))):
                buf[int(rng.integers(0, n))] = int(rng.integers(0, 256))
        elif kind == 1:
            buf[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
        elif kind == 2:
            del buf[at : at + int(rng.integers(1, 300))]
        elif kind == 3:
            k = int(rng.integers(1, 600))
            buf[at : at + k] = bytes(len(buf[at : at + k]))
        elif kind == 4:
            k = int(rng.integers(10, 500))
            buf[at:at] = buf[max(0, at - k) : at]
        else:
            del buf[int(rng.integers(n // 2, n)) :]
    return bytes(buf)
