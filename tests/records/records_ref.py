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
) -> bytes:
    """A tlog of `n` packets written with pymavlink: random messages of many types (all of the
    dialect by default), MAVLink 2 (first packet, always) and 1, some signed, several systems."""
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
    out = bytearray()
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
        out += struct.pack(">Q", t) + buf
    data = bytes(out)
    if path is not None:
        Path(path).write_bytes(data)
    return data


def pymavlink_tlog(path: Path) -> dict[str, list[dict]]:
    """pymavlink's reading of a tlog: type -> list of {timestamp, srcSystem, srcComponent, **fields}.

    mavutil keeps the dialect and protocol version in module globals; select MAVLink 2 (which reads
    MAVLink 1 packets too) so a log's first packet does not decide for everyone.
    """
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out: dict[str, list[dict]] = defaultdict(list)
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
            row["srcSystem"] = m.get_srcSystem()
            row["srcComponent"] = m.get_srcComponent()
            out[mtype].append(row)
    finally:
        conn.close()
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
