"""Vectorised reading of MAVLink telemetry logs (.tlog): every packet preceded by 8 bytes of big-endian
unix microseconds, MAVLink 1 (0xFE) and 2 (0xFD) framing, ardupilotmega dialect as pymavlink has it.

How it works, all with numpy over the whole file:
1. every 0xFE/0xFD byte is a candidate packet start; its header gives length, flags and message id;
   candidates of an id the dialect does not define, or longer than the message, are dropped;
2. the X.25 checksums (with the message's CRC_EXTRA) of the remaining candidates are computed at once
   (`benchtool.records.x25`); a candidate with a good checksum is a packet. With a `types` filter only
   those types are checked; the others are framed (counted where they chain), not returned;
3. packets that overlap (a false start inside another packet passes the 16-bit check about once in
   65536) are resolved by preferring packets that chain (end exactly where another candidate's
   timestamp starts, or start where one ends), then by position, as a sequential reader would;
4. packets are grouped by message id and each group's payloads (zero-extended when MAVLink 2 truncated
   them) are viewed through a numpy structured dtype built from pymavlink's message class.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from benchtool.records.logdata import (
    Columns,
    LogData,
    LogStats,
    Source,
    find_bytes,
    load_padded,
    source_name,
    to_frame,
)
from benchtool.records.x25 import x25_many

_CTYPES = {
    "float": "<f4",
    "double": "<f8",
    "int8_t": "i1",
    "uint8_t": "u1",
    "uint8_t_mavlink_version": "u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
}
_PAD = 300  # > the longest MAVLink 2 packet (10 + 255 + 2 + 13): every gather stays in bounds


@dataclass(frozen=True)
class MessageLayout:
    """One message of the dialect, as a numpy dtype plus the order pymavlink presents the fields in."""

    msgid: int
    name: str
    dtype: np.dtype  # wire order (pymavlink's ordered_fieldnames), packed, little-endian
    fields: tuple[tuple[str, str, int], ...]  # (name, C type, array length) in pymavlink's fieldnames order
    units: dict[str, str]
    crc_extra: int
    size: int


@lru_cache(maxsize=1)
def dialect():
    """pymavlink's ardupilotmega (MAVLink 2 module: it parses MAVLink 1 packets too)."""
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


def _layout_of(cls) -> MessageLayout:
    types_by_name = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    parts = []
    for fname in cls.ordered_fieldnames:
        ctype, n = types_by_name[fname], lengths[fname]
        if ctype == "char":
            parts.append((fname, f"S{max(n, 1)}"))
        elif n:
            parts.append((fname, _CTYPES[ctype], (n,)))
        else:
            parts.append((fname, _CTYPES[ctype]))
    dtype = np.dtype(parts)
    if dtype.itemsize != cls.unpacker.size:  # the dialect and our reading of it disagree: refuse
        raise RuntimeError(f"{cls.msgname}: layout {dtype.itemsize} B != pymavlink's {cls.unpacker.size} B")
    fields = tuple((f, types_by_name[f], lengths[f]) for f in cls.fieldnames)
    return MessageLayout(
        cls.id, cls.msgname, dtype, fields, dict(getattr(cls, "fieldunits_by_name", {}) or {}),
        int(cls.crc_extra), int(cls.unpacker.size),
    )


@lru_cache(maxsize=1)
def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, object]]:
    classes = dialect().mavlink_map
    ids = np.array(sorted(classes), dtype=np.int64)
    extra = np.array([classes[i].crc_extra for i in ids], dtype=np.uint16)
    size = np.array([classes[i].unpacker.size for i in ids], dtype=np.int64)
    return ids, extra, size, dict(classes)


@cache
def layout(msgid: int) -> MessageLayout:
    return _layout_of(_tables()[3][msgid])


def message_names() -> dict[str, int]:
    """Every message type the dialect defines -> its id."""
    return {cls.msgname: i for i, cls in _tables()[3].items()}


def read_tlog(
    source: Source, types: list[str] | None = None, *, name: str | None = None, frames: bool = True
) -> LogData:
    """Read a tlog (path, binary file object, bytes or uint8 array) into a `LogData`.

    `types` limits the frames built. Their packets (and PARAM_VALUE's, for `params`) have their checksums
    verified; packets of the other types are only framed (located by structure: a header of a known id
    whose end is where the next packet's timestamp starts) and counted in `stats.packets`, which saves
    most of the checksum work when a few types are wanted. `frames=False` leaves each type as a dict of
    numpy columns (no pandas: the export path).
    """
    dp, n = load_padded(source, _PAD)
    data = dp[:n]
    name = name if name is not None else source_name(source)
    verify = None
    if types is not None:
        by_name = message_names()
        verify = np.array(sorted({by_name[t] for t in types if t in by_name} | {by_name["PARAM_VALUE"]}))
    packets, stats = locate_packets(data, dp, verify)
    log = LogData(kind="tlog", source=name, stats=stats)
    wanted = None if types is None else set(types)
    names = {i: cls.msgname for i, cls in _tables()[3].items()}
    ids = packets["msgid"]
    order = np.argsort(ids.astype(np.uint16) if ids.size and ids.max() < 1 << 16 else ids, kind="stable")
    ids_sorted = packets["msgid"][order]
    uniq, first = np.unique(ids_sorted, return_index=True)
    bounds = list(first) + [ids_sorted.size]
    for k, msgid in enumerate(uniq):
        mname = names[int(msgid)]
        need_params = mname == "PARAM_VALUE"
        if wanted is not None and mname not in wanted and not need_params:
            continue
        rows = order[bounds[k] : bounds[k + 1]]
        cols = decode_group(dp, {key: arr[rows] for key, arr in packets.items()}, layout(int(msgid)))
        if need_params:
            log.params = _params(cols)
            if wanted is not None and mname not in wanted:
                continue
        log.messages[mname] = to_frame(cols) if frames else cols
        log.meta.setdefault("offsets", {})[mname] = packets["pos"][rows]
        units = layout(int(msgid)).units
        log.units[mname] = {"timestamp": "s", **{column_name(k): u for k, u in units.items()}}
    return log


def locate_packets(
    data: np.ndarray, dp: np.ndarray | None = None, verify: np.ndarray | None = None
) -> tuple[dict[str, np.ndarray], LogStats]:
    """Find the good packets: a dict of equal-length arrays (pos, hdr, plen, msgid, sys, comp), in file
    order, and the counters. `dp` is `data` followed by at least `_PAD` zero bytes (made when absent).
    `verify`: the message ids to checksum and return (None: all); others are framed and counted only."""
    n = data.size
    stats = LogStats()
    if dp is None:
        dp = np.concatenate([data, np.zeros(_PAD, np.uint8)])
    cand = find_bytes(data, 0xFD, span=2)  # 0xFD or 0xFE
    cand = cand[cand >= 8]  # a packet needs its 8-byte timestamp before it
    head = np.lib.stride_tricks.sliding_window_view(dp, 10)[cand]  # one gather for all header bytes
    is2 = head[:, 0] == 0xFD
    plen = head[:, 1].astype(np.int64)
    flags = np.where(is2, head[:, 2], 0)
    hdr = np.where(is2, 10, 6)
    msgid = np.where(is2, head[:, 7].astype(np.int64) | (head[:, 8].astype(np.int64) << 8)
                     | (head[:, 9].astype(np.int64) << 16), head[:, 5])
    total = hdr + plen + 2 + np.where(flags & 1, 13, 0)
    slot = _slots(msgid)
    known = slot >= 0
    _, extras, sizes, _ = _tables()
    framed = (flags & 0xFE) == 0  # pymavlink rejects any incompat flag but signing
    fits = cand + total <= n
    plausible = framed & known & (plen <= sizes[slot])
    check = np.flatnonzero(plausible & fits)
    # chain flags of every candidate: ends where another starts (or at the end of the file), or starts
    # where another ends. Starts are sorted already (candidates are in file order)
    s_all, e_all = cand[check] - 8, cand[check] + total[check]
    chained = _member(e_all, s_all) | (e_all == n) | _member(s_all, np.sort(e_all, kind="stable"))
    verified = _member(msgid[check], verify) if verify is not None else np.ones(check.size, dtype=bool)
    vi = np.flatnonzero(verified)
    crc = x25_many(dp, cand[check[vi]] + 1, hdr[check[vi]] - 1 + plen[check[vi]], extras[slot[check[vi]]])
    at = cand[check[vi]] + hdr[check[vi]] + plen[check[vi]]
    got = dp[at].astype(np.uint16) | (dp[at + 1].astype(np.uint16) << 8)
    ok = crc == got
    gi = vi[ok]  # good packets, as indices into check
    keep = _select(s_all[gi], e_all[gi], chained[gi], n)
    gi = gi[keep]
    good = check[gi]
    start, end = s_all[gi], e_all[gi]
    covered = int((end - start).sum())
    framed_only = 0
    if verify is not None:  # the types not read: counted when they chain and lie between good packets
        ui = np.flatnonzero(~verified & chained)
        ui = ui[_outside(start, end, s_all[ui])]
        framed_only = int(ui.size)
        covered = min(n, covered + int((e_all[ui] - s_all[ui]).sum()))
        start, end = np.concatenate([start, s_all[ui]]), np.concatenate([end, e_all[ui]])
        order = np.argsort(start, kind="stable")  # two sorted runs: timsort merges them
        start, end = start[order], end[order]
    bad = check[vi[~ok]]
    stats.bad_crc = int(_outside(start, end, cand[bad]).sum())
    unk = np.flatnonzero(framed & ~known & fits)
    unk = unk[_outside(start, end, cand[unk])]
    # an unknown id counts when it frames correctly: the next good packet's timestamp starts at its end
    if unk.size:
        stop = cand[unk] + total[unk]
        stats.unknown_ids = int((_member(stop, start) | (stop == n)).sum()) if start.size else int(
            (stop == n).sum())
    tail = int(end.max()) if end.size else 0
    stats.truncated = int(bool((plausible & ~fits & (cand >= tail + 8)).any()))
    stats.packets = int(good.size) + framed_only
    stats.skipped_bytes = n - covered
    sel = head[good]
    packets = {
        "pos": cand[good],
        "hdr": hdr[good],
        "plen": plen[good],
        "msgid": msgid[good],
        "sys": np.where(is2[good], sel[:, 5], sel[:, 3]),
        "comp": np.where(is2[good], sel[:, 6], sel[:, 4]),
    }
    return packets, stats


def _slots(msgid: np.ndarray) -> np.ndarray:
    """Index of each id in the dialect's tables, -1 for ids it does not define."""
    ids = _tables()[0]
    dense = _dense_slots()
    if dense is not None:
        small = msgid < dense.size
        return np.where(small, dense[np.where(small, msgid, 0)], -1)
    slot = np.clip(np.searchsorted(ids, msgid), 0, ids.size - 1)
    return np.where(ids[slot] == msgid, slot, -1)


@lru_cache(maxsize=1)
def _dense_slots() -> np.ndarray | None:
    ids = _tables()[0]
    if ids.size == 0 or ids[-1] >= 1 << 20:  # a dialect with huge ids: use searchsorted instead
        return None
    table = np.full(int(ids[-1]) + 1, -1, dtype=np.int64)
    table[ids] = np.arange(ids.size)
    return table


def _outside(start: np.ndarray, end: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """For each position in `pos`: True when no accepted interval [start, end) contains it."""
    if start.size == 0:
        return np.ones(pos.size, dtype=bool)
    k = np.searchsorted(start, pos, side="right") - 1
    return ~((k >= 0) & (pos < end[np.clip(k, 0, None)]))


def _select(start: np.ndarray, end: np.ndarray, chained: np.ndarray, n: int) -> np.ndarray:
    """Indices (sorted) of a non-overlapping subset of checksum-good packets [start, end), sorted by start.

    Packets that chain (their end is another packet's start, or the end of the file, or their start is
    another's end) are taken first, greedily by position; the isolated ones fill the gaps.
    """
    if start.size == 0:
        return np.zeros(0, dtype=np.int64)
    strong = np.flatnonzero(chained)
    weak = np.flatnonzero(~chained)
    chosen = strong[greedy(start[strong], end[strong])]
    if weak.size:
        weak = weak[_fill(start[chosen], end[chosen], start[weak], end[weak], n)]
        chosen = np.sort(np.concatenate([chosen, weak]), kind="stable")
    return chosen


def _fill(taken_start: np.ndarray, taken_end: np.ndarray, start: np.ndarray, end: np.ndarray, n: int):
    """Indices of the intervals [start, end) that fit, greedily, in the gaps between the sorted, disjoint
    intervals already taken."""
    if start.size == 0:
        return np.zeros(0, dtype=np.int64)
    free = _outside(taken_start, taken_end, start)
    if taken_start.size:  # and must not run into the next one taken
        nxt = np.searchsorted(taken_start, start, side="right")
        room = np.where(nxt < taken_start.size, taken_start[np.clip(nxt, 0, taken_start.size - 1)], n)
    else:
        room = np.full(start.size, n)
    fit = np.flatnonzero(free & (end <= room))
    return fit[greedy(start[fit], end[fit])]


def _member(values: np.ndarray, sorted_pool: np.ndarray) -> np.ndarray:
    """values in sorted_pool (np.isin without its hashing: the pools here are sorted already)."""
    if sorted_pool.size == 0:
        return np.zeros(values.shape, dtype=bool)
    k = np.clip(np.searchsorted(sorted_pool, values), 0, sorted_pool.size - 1)
    return sorted_pool[k] == values


def greedy(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Indices of the intervals a sequential reader keeps: sorted by start, take each one that begins at
    or after the end of the last one taken. Vectorised except over the (rare) overlapping ones."""
    m = start.size
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    ordered = bool((start[1:] >= start[:-1]).all())  # callers usually pass them sorted already
    order = np.arange(m) if ordered else np.argsort(start, kind="stable")
    s, e = start[order], end[order]
    reach = np.maximum.accumulate(e)
    sure = np.ones(m, dtype=bool)
    sure[1:] = s[1:] >= reach[:-1]  # starts after everything before it ends: kept whatever happens
    if sure.all():
        return order
    sure_idx = np.flatnonzero(sure)
    unsure = np.flatnonzero(~sure)
    prev_sure = sure_idx[np.searchsorted(sure_idx, unsure) - 1]  # index 0 is always sure
    keep = sure.copy()
    last_unsure = -1
    for i, j in zip(unsure.tolist(), prev_sure.tolist()):
        last = last_unsure if last_unsure > j else j
        if s[i] >= e[last]:
            keep[i] = True
            last_unsure = i
    return order[keep]


def decode_group(dp: np.ndarray, pk: dict[str, np.ndarray], lay: MessageLayout) -> Columns:
    """Columns of one message id's packets: timestamp, the fields, srcSystem, srcComponent."""
    pos, hdr, plen = pk["pos"], pk["hdr"], pk["plen"]
    size = lay.size
    windows = np.lib.stride_tricks.sliding_window_view(dp, size)
    buf = windows[pos + hdr]  # a copy, (count, size)
    short = plen < size
    if short.any():  # MAVLink 2 dropped trailing zeros: put them back
        buf[short] = np.where(np.arange(size)[None, :] < plen[short][:, None], buf[short], 0)
    rec = np.ascontiguousarray(buf).view(lay.dtype).reshape(-1)
    stamps = np.lib.stride_tricks.sliding_window_view(dp, 8)[pos - 8]
    tusec = stamps.view(">u8").reshape(-1)
    cols: Columns = {"timestamp": tusec * 1.0e-6}
    for wire_name, ctype, n in lay.fields:
        col = rec[wire_name]
        fname = column_name(wire_name)
        if ctype == "char":
            cols[fname] = _strings(col)
        elif n:
            values = col.astype(np.float64) if col.dtype.kind == "f" else col
            for i in range(n):
                cols[f"{fname}[{i}]"] = values[:, i]
        else:
            cols[fname] = col.astype(np.float64) if col.dtype.kind == "f" else col
    cols["srcSystem"] = pk["sys"].astype(np.uint8)
    cols["srcComponent"] = pk["comp"].astype(np.uint8)
    return cols


#: our own columns; a message field of the same name (ISBD_LINK_STATUS.timestamp...) gets a `msg_` prefix
RESERVED = ("timestamp", "srcSystem", "srcComponent")


def column_name(field_name: str) -> str:
    return f"msg_{field_name}" if field_name in RESERVED else field_name


def _strings(col: np.ndarray) -> np.ndarray:
    """char[n] -> str as pymavlink does: cut at the first NUL, ASCII with replacement characters."""
    uniq, inverse = np.unique(col, return_inverse=True)
    decoded = np.array(
        [bytes(u).split(b"\x00", 1)[0].decode("ascii", errors="replace") for u in uniq], dtype=object
    )
    return decoded[inverse.reshape(-1)]


def _params(cols: Columns) -> dict[str, float]:
    out: dict[str, float] = {}
    for pid, value in zip(cols["param_id"].tolist(), cols["param_value"].tolist()):
        out[pid] = float(value)
    return out
