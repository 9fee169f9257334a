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
   them) are viewed through a numpy structured dtype built from pymavlink's message class (its
   attributes cached by `benchtool.records.mavdialect`, which spares the dialect's import).
A big file is memory-mapped rather than read; reads past its end are zero-filled (`gather_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

import benchtool.records.mavdialect as mavdialect
from benchtool.records.logbytes import find_bytes, gather_rows, load_mapped, source_name
from benchtool.records.logtypes import Columns, LogData, LogStats, Source, to_frame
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


def dialect():
    """pymavlink's ardupilotmega (MAVLink 2 module: it parses MAVLink 1 packets too)."""
    return mavdialect.dialect()


def _layout_of(msgid: int, msg: dict) -> MessageLayout:
    """`msg`: the message's attributes as pymavlink's class has them (`mavdialect.describe`)."""
    types_by_name = dict(zip(msg["fieldnames"], msg["fieldtypes"]))
    lengths = dict(zip(msg["ordered_fieldnames"], msg["array_lengths"]))
    parts = []
    for fname in msg["ordered_fieldnames"]:
        ctype, n = types_by_name[fname], lengths[fname]
        if ctype == "char":
            parts.append((fname, f"S{max(n, 1)}"))
        elif n:
            parts.append((fname, _CTYPES[ctype], (n,)))
        else:
            parts.append((fname, _CTYPES[ctype]))
    dtype = np.dtype(parts)
    if dtype.itemsize != msg["size"]:  # the dialect and our reading of it disagree: refuse
        raise RuntimeError(f"{msg['name']}: layout {dtype.itemsize} B != pymavlink's {msg['size']} B")
    fields = tuple((f, types_by_name[f], lengths[f]) for f in msg["fieldnames"])
    return MessageLayout(msgid, msg["name"], dtype, fields, dict(msg["units"]), int(msg["crc_extra"]),
                         int(msg["size"]))


@lru_cache(maxsize=1)
def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, dict]]:
    msgs = mavdialect.messages()
    ids = np.array(sorted(msgs), dtype=np.int64)
    extra = np.array([msgs[i]["crc_extra"] for i in ids.tolist()], dtype=np.uint16)
    size = np.array([msgs[i]["size"] for i in ids.tolist()], dtype=np.int64)
    return ids, extra, size, msgs


@cache
def layout(msgid: int) -> MessageLayout:
    return _layout_of(msgid, _tables()[3][msgid])


def message_names() -> dict[str, int]:
    """Every message type the dialect defines -> its id."""
    return {msg["name"]: i for i, msg in _tables()[3].items()}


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
    data = load_mapped(source)  # a big file is mapped, not copied
    name = name if name is not None else source_name(source)
    verify = None
    if types is not None:
        by_name = message_names()
        verify = np.array(sorted({by_name[t] for t in types if t in by_name} | {by_name["PARAM_VALUE"]}))
    packets, stats = locate_packets(data, verify=verify)
    log = LogData(kind="tlog", source=name, stats=stats)
    wanted = None if types is None else set(types)
    names = {i: msg["name"] for i, msg in _tables()[3].items()}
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
        cols = decode_group(data, {key: arr[rows] for key, arr in packets.items()}, layout(int(msgid)))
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
    order, and the counters. `dp` is accepted for compatibility and ignored (reads past the end of
    `data` are zero-filled by `gather_rows`). `verify`: the message ids to checksum and return (None:
    all); others are framed and counted only."""
    n = data.size
    stats = LogStats()
    cand = find_bytes(data, 0xFD, span=2)  # 0xFD or 0xFE
    cand = cand[cand >= 8]  # a packet needs its 8-byte timestamp before it
    head = gather_rows(data, cand, 10)  # one gather for all header bytes
    is2 = head[:, 0] == 0xFD
    plen = head[:, 1].astype(np.int64)
    flags = np.where(is2, head[:, 2], 0)
    hdr = np.where(is2, 10, 6)
    id2 = head[:, 7:10].copy()  # MAVLink 2: a 24-bit little-endian id
    msgid = np.where(is2, id2[:, 0] | (id2[:, 1].astype(np.int64) << 8) | (id2[:, 2].astype(np.int64) << 16),
                     head[:, 5])
    total = hdr + plen + 2 + np.where(flags & 1, 13, 0)
    slot = _slots(msgid)
    known = slot >= 0
    _, extras, sizes, _ = _tables()
    framed = (flags & 0xFE) == 0  # pymavlink rejects any incompat flag but signing
    fits = cand + total <= n
    plausible = framed & known & (plen <= sizes[slot])
    check = np.flatnonzero(plausible & fits)
    # from here on, arrays of the checkable candidates (in file order: their starts are sorted)
    c_pos, c_hdr, c_plen, c_slot = cand[check], hdr[check], plen[check], slot[check]
    s_all, e_all = c_pos - 8, c_pos + total[check]
    chained = _chained(s_all, e_all, n)
    if verify is None:
        verified = np.ones(check.size, dtype=bool)
    else:
        by_slot = np.zeros(sizes.size, dtype=bool)
        vslots = _slots(np.asarray(verify, dtype=np.int64))
        by_slot[vslots[vslots >= 0]] = True
        verified = by_slot[c_slot]
    vi = np.flatnonzero(verified)
    v_pos, v_hdr, v_plen = c_pos[vi], c_hdr[vi], c_plen[vi]
    crc = x25_many(data, v_pos + 1, v_hdr - 1 + v_plen, extras[c_slot[vi]])
    at = v_pos + v_hdr + v_plen
    got = data[at].astype(np.uint16) | (data[at + 1].astype(np.uint16) << 8)
    ok = crc == got
    gi = vi[ok]  # good packets, as indices into check
    keep = _select(s_all[gi], e_all[gi], chained[gi], n)
    gi = gi[keep]
    good = check[gi]
    g_start, g_end = s_all[gi], e_all[gi]
    covered = int((g_end - g_start).sum())
    u_start = u_end = np.zeros(0, dtype=np.int64)
    if verify is not None:  # the types not read: counted when they chain and lie between good packets
        ui = np.flatnonzero(~verified & chained)
        # outside every good packet: the last good one before (in file order) ends at or before it
        last_good = np.full(check.size, -1, dtype=np.int64)
        last_good[gi] = gi
        np.maximum.accumulate(last_good, out=last_good)
        before = last_good[ui]
        ui = ui[(before < 0) | (s_all[ui] >= e_all[np.maximum(before, 0)])]
        u_start, u_end = s_all[ui], e_all[ui]
        covered = min(n, covered + int((u_end - u_start).sum()))
    spans = (g_start, g_end, u_start, u_end)  # two sorted sets of intervals, read as their union
    stats.bad_crc = int(_outside2(*spans, c_pos[vi[~ok]]).sum())
    unk = np.flatnonzero(framed & ~known & fits)
    unk = unk[_outside2(*spans, cand[unk])]
    # an unknown id counts when it frames correctly: the next good packet's timestamp starts at its end
    if unk.size:
        stop = cand[unk] + total[unk]
        stats.unknown_ids = int((_member(stop, g_start) | _member(stop, u_start) | (stop == n)).sum())
    tail = max(int(g_end.max()) if g_end.size else 0, int(u_end.max()) if u_end.size else 0)
    stats.truncated = int(bool((plausible & ~fits & (cand >= tail + 8)).any()))
    stats.packets = int(good.size) + int(u_start.size)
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


_NEAR = 4  # neighbours compared directly before falling back to a binary search


def _chained(s: np.ndarray, e: np.ndarray, n: int) -> np.ndarray:
    """For intervals [s, e) with strictly increasing s: ends where another starts, or at the end of the
    file, or starts where another ends.

    A match s[j] == e[i] has j > i, and is nearly always one of the next few; those are compared
    directly and only the rest searched. Every such match also marks j as starting where one ends.
    """
    m = s.size
    nxt = np.full(m, -1, dtype=np.int64)  # j with s[j] == e[i]
    k_max = min(_NEAR, m - 1)
    for k in range(1, k_max + 1):
        hit = np.flatnonzero(s[k:] == e[: m - k])
        nxt[hit] = hit + k
    if m > k_max + 1:  # still open: every neighbour compared starts before this one ends
        far = np.flatnonzero(s[k_max + 1 :] <= e[: m - k_max - 1])
        far = far[nxt[far] < 0]
        if far.size:
            j = np.minimum(np.searchsorted(s, e[far]), m - 1)
            found = s[j] == e[far]
            nxt[far[found]] = j[found]
    chained = (nxt >= 0) | (e == n)
    chained[nxt[nxt >= 0]] = True
    return chained


def _outside2(
    start_a: np.ndarray, end_a: np.ndarray, start_b: np.ndarray, end_b: np.ndarray, pos: np.ndarray
) -> np.ndarray:
    """`_outside` of the union of two interval sets, each sorted by start, no start in both: for each
    position, the interval starting last at or before it (of either set) does not contain it."""
    if start_b.size == 0:
        return _outside(start_a, end_a, pos)
    if start_a.size == 0:
        return _outside(start_b, end_b, pos)
    ka = np.searchsorted(start_a, pos, side="right") - 1
    kb = np.searchsorted(start_b, pos, side="right") - 1
    sa = np.where(ka >= 0, start_a[np.maximum(ka, 0)], -1)
    sb = np.where(kb >= 0, start_b[np.maximum(kb, 0)], -1)
    end = np.where(sa > sb, end_a[np.maximum(ka, 0)], end_b[np.maximum(kb, 0)])
    return ~(((ka >= 0) | (kb >= 0)) & (pos < end))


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


def decode_group(data: np.ndarray, pk: dict[str, np.ndarray], lay: MessageLayout) -> Columns:
    """Columns of one message id's packets: timestamp, the fields, srcSystem, srcComponent."""
    pos, hdr, plen = pk["pos"], pk["hdr"], pk["plen"]
    size = lay.size
    buf = gather_rows(data, pos + hdr, size)  # a copy, (count, size)
    short = np.flatnonzero(plen < size)
    if short.size:  # MAVLink 2 dropped trailing zeros: put them back (in those rows only)
        buf[short] *= np.arange(size, dtype=np.int64)[None, :] < plen[short, None]
    rec = buf.view(lay.dtype).reshape(-1)
    stamps = np.ndarray((data.size - 7,), dtype=">u8", buffer=data, strides=(1,))  # every 8-byte window
    tusec = stamps[pos - 8]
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
