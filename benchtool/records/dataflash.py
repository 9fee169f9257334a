"""Vectorised reading of ArduPilot DataFlash logs (.bin), with the layouts from the log's own FMT messages.

Every message is `A3 95 <type>` then a body laid out by the FMT message of that type. The reader:
1. parses every FMT candidate (`A3 95 80`) as a structured numpy array and builds the formats;
2. takes every header of a known type as a candidate [start, start + Length) and keeps the ones a
   sequential reader keeps (pymavlink's DFReader: take a message, jump its length, else slide one byte),
   which is `tlog.greedy`; formats are then re-derived from the FMT messages actually kept, and the walk
   repeated if they changed;
3. decodes each type's bodies with one numpy dtype and applies pymavlink's conversions: c, C, e, E
   divided by 100, L by 1e7 (as DFReader divides, for the same floats), strings decoded as DFReader does.
Units come from FMTU (UnitIds, MultIds) with UNIT and MULT, as DFReader derives them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from benchtool.records.logbytes import find_bytes, load_padded, source_name
from benchtool.records.logtypes import Columns, LogData, LogStats, Source, to_frame
from benchtool.records.tlog import greedy

HEAD = (0xA3, 0x95)
FMT_TYPE = 0x80
FMT_LENGTH = 89

#: DataFlash format letter -> (numpy dtype, divisor or None). The divisors are DFReader's: it divides by
#: 1/multiplier (1/0.01, 1/1e-7) rather than multiplying, and so do we, for bit-identical floats.
FORMAT_TO_NUMPY: dict[str, tuple[str, float | None]] = {
    "a": ("<i2", None),  # int16[32], expanded to name[0..31]
    "b": ("i1", None),
    "B": ("u1", None),
    "g": ("<f2", None),
    "h": ("<i2", None),
    "H": ("<u2", None),
    "i": ("<i4", None),
    "I": ("<u4", None),
    "f": ("<f4", None),
    "n": ("S4", None),
    "N": ("S16", None),
    "Z": ("S64", None),
    "c": ("<i2", 1 / 0.01),
    "C": ("<u2", 1 / 0.01),
    "e": ("<i4", 1 / 0.01),
    "E": ("<u4", 1 / 0.01),
    "L": ("<i4", 1 / 1.0e-7),
    "d": ("<f8", None),
    "M": ("i1", None),
    "q": ("<i8", None),
    "Q": ("<u8", None),
}
MULT_TO_PREFIX = {0: "", 1: "", 1.0e-1: "d", 1.0e-2: "c", 1.0e-3: "m", 1.0e-6: "µ", 1.0e-9: "n"}
_FMT_BODY = np.dtype(
    [("Type", "u1"), ("Length", "u1"), ("Name", "S4"), ("Format", "S16"), ("Columns", "S64")]
)


@dataclass(frozen=True)
class DFFormat:
    type: int
    name: str
    length: int  # whole message, header included
    format: str
    columns: tuple[str, ...]
    dtype: np.dtype | None  # None: unusable (unknown letter or Length disagreeing with the letters)

    @property
    def usable(self) -> bool:
        return self.dtype is not None


def _null_term(raw: bytes) -> str:
    text = raw.decode(errors="backslashreplace")
    cut = text.find("\0")
    return text if cut < 0 else text[:cut]


def make_format(ftype: int, length: int, name: str, fmt: str, columns: str) -> DFFormat:
    cols = tuple(columns.split(",")) if columns else ()
    parts = []
    ok = all(ch in FORMAT_TO_NUMPY for ch in fmt)
    if ok:
        for i, ch in enumerate(fmt):
            np_type = FORMAT_TO_NUMPY[ch][0]
            parts.append((f"f{i}", np_type, (32,)) if ch == "a" else (f"f{i}", np_type))
        dtype = np.dtype(parts)
        ok = dtype.itemsize + 3 == length
    return DFFormat(ftype, name, length, fmt, cols, dtype if ok else None)


def _formats_from(bodies: np.ndarray) -> dict[int, DFFormat]:
    """FMT bodies (in file order) -> formats, the last definition of a type winning."""
    formats = {FMT_TYPE: make_format(FMT_TYPE, FMT_LENGTH, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")}
    # only the last definition of each type matters (a log may repeat its FMTs many times)
    _, last = np.unique(bodies["Type"][::-1], return_index=True)
    for rec in bodies[np.sort(bodies.size - 1 - last)]:
        formats[int(rec["Type"])] = make_format(
            int(rec["Type"]), int(rec["Length"]), _null_term(bytes(rec["Name"])),
            _null_term(bytes(rec["Format"])), _null_term(bytes(rec["Columns"])),
        )
    return formats


def _fmt_bodies(dp: np.ndarray, pos: np.ndarray) -> np.ndarray:
    windows = np.lib.stride_tricks.sliding_window_view(dp, _FMT_BODY.itemsize)
    return windows[pos + 3].view(_FMT_BODY).reshape(-1)


def read_dataflash(
    source: Source, types: list[str] | None = None, *, name: str | None = None, frames: bool = True
) -> LogData:
    """Read a DataFlash .bin (path, binary file object, bytes or uint8 array) into a `LogData`.

    `frames=False` leaves each type as a dict of numpy columns (no pandas: the export path)."""
    dp, n = load_padded(source, 512)
    data = dp[:n]
    name = name if name is not None else source_name(source)
    heads = find_bytes(data, HEAD[0], HEAD[1])
    heads = heads[heads + 3 <= n]
    mtype = dp[heads + 2].astype(np.int64)
    fmt_pos = heads[(mtype == FMT_TYPE) & (heads + FMT_LENGTH <= n)]
    formats = _formats_from(_fmt_bodies(dp, fmt_pos))
    for _ in range(4):  # walk, re-derive formats from the FMTs kept, until they agree
        kept, lengths = _walk(heads, mtype, formats, n)
        fmt_kept = heads[kept][mtype[kept] == FMT_TYPE]
        new = _formats_from(_fmt_bodies(dp, fmt_kept))
        if _same_layouts(new, formats):
            break
        formats = new
    stats = LogStats()
    pos, typ = heads[kept], mtype[kept]
    ends = pos + lengths[kept]
    usable = np.zeros(256, dtype=bool)
    usable[[t for t, f in formats.items() if f.usable]] = True
    emit = usable[typ]
    usable_types = {t for t, f in formats.items() if f.usable}
    stats.bad_format = sum(1 for f in formats.values() if not f.usable)
    stats.packets = int(emit.sum())
    stats.skipped_bytes = int(n - (ends - pos)[emit].sum())
    last_end = int(ends[-1]) if ends.size else 0
    # a header of a known type after the last message, with too few bytes left for its body
    tail = heads[(heads >= last_end) & np.isin(mtype, list(usable_types))]
    stats.truncated = int(tail.size > 0)
    defined = np.zeros(256, dtype=bool)
    defined[list(formats)] = True
    unknown = heads[~defined[mtype]]
    stats.unknown_ids = int(_outside(pos, ends, unknown).sum())
    pos, typ = pos[emit], typ[emit]
    log = LogData(kind="dataflash", source=name, stats=stats)
    log.meta["defined_types"] = {f.name: _columns(f) for f in formats.values() if f.usable}
    log.meta["formats"] = {f.name: (f.format, f.columns) for f in formats.values() if f.usable}
    _decode_all(log, dp, pos, typ, formats, types, frames)
    return log


def _columns(fmt: DFFormat) -> list[str]:
    cols = ["timestamp"]
    for ch, col in zip(fmt.format, fmt.columns):
        cols += [f"{col}[{j}]" for j in range(32)] if ch == "a" else [col]
    return cols


def _same_layouts(a: dict[int, DFFormat], b: dict[int, DFFormat]) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] for k in a)


def _walk(heads: np.ndarray, mtype: np.ndarray, formats: dict[int, DFFormat], n: int):
    """Indices into `heads` of the messages a sequential reader keeps, and every head's length.

    A type whose FMT is unusable still claims its 3 header bytes (DFReader steps over them and resyncs).
    """
    length = np.zeros(256, dtype=np.int64)
    for t, f in formats.items():
        length[t] = f.length if f.usable else 3
    lengths = length[mtype]
    cand = np.flatnonzero((lengths > 0) & (heads + lengths <= n))
    chosen = cand[greedy(heads[cand], heads[cand] + lengths[cand])]
    return np.sort(chosen), lengths


def _outside(start: np.ndarray, end: np.ndarray, pos: np.ndarray) -> np.ndarray:
    if start.size == 0:
        return np.ones(pos.size, dtype=bool)
    k = np.searchsorted(start, pos, side="right") - 1
    return ~((k >= 0) & (pos < end[np.clip(k, 0, None)]))


def _decode_all(log: LogData, dp, pos, typ, formats: dict[int, DFFormat], types: list[str] | None,
                frames: bool) -> None:
    wanted = None if types is None else set(types)
    always = {"PARM", "FMTU", "UNIT", "MULT"}  # parameters and units describe the whole log
    order = np.argsort(typ.astype(np.uint8), kind="stable")  # radix sort on bytes
    typ_sorted = typ[order]
    uniq, first = np.unique(typ_sorted, return_index=True)
    bounds = list(first) + [typ_sorted.size]
    decoded: dict[str, Columns] = {}
    rows_of: dict[str, np.ndarray] = {}
    for k, t in enumerate(uniq):
        fmt = formats[int(t)]
        if wanted is not None and fmt.name not in wanted and fmt.name not in always:
            continue
        rows = order[bounds[k] : bounds[k + 1]]
        decoded[fmt.name] = _decode_type(dp, pos[rows], fmt)
        rows_of[fmt.name] = rows
        log.meta.setdefault("offsets", {})[fmt.name] = pos[rows]
    decoded = _add_timestamps(decoded, rows_of, dp, pos, typ, formats)
    parm = decoded.get("PARM", {})
    if "Name" in parm and "Value" in parm:
        log.params = {k: float(v) for k, v in zip(parm["Name"].tolist(), parm["Value"].tolist())}
    log.units = _units(decoded, formats)
    keep = [k for k in decoded if wanted is None or k in wanted]
    log.messages = {k: to_frame(decoded[k]) if frames else decoded[k] for k in keep}
    log.meta["offsets"] = {k: v for k, v in log.meta.get("offsets", {}).items() if k in log.messages}
    log.units = {k: v for k, v in log.units.items() if k in log.messages}


def _decode_type(dp: np.ndarray, pos: np.ndarray, fmt: DFFormat) -> Columns:
    size = fmt.dtype.itemsize
    rec = np.lib.stride_tricks.sliding_window_view(dp, size)[pos + 3].view(fmt.dtype).reshape(-1)
    cols: Columns = {}
    for i, (ch, col_name) in enumerate(zip(fmt.format, fmt.columns)):
        col = rec[f"f{i}"]
        divisor = FORMAT_TO_NUMPY[ch][1]
        if ch in "nNZ":
            cols[col_name] = _raw_bytes(col) if (ch == "Z" and fmt.name == "FILE") else _strings(col)
        elif ch == "a":
            for j in range(32):
                cols[f"{col_name}[{j}]"] = col[:, j]
        elif divisor is not None:
            cols[col_name] = col.astype(np.float64) / divisor
        elif ch in "fgd":
            cols[col_name] = col.astype(np.float64)
        else:
            cols[col_name] = col
    return cols


def _strings(col: np.ndarray) -> np.ndarray:
    """As DFReader: UTF-8 (else ISO-8859-1) of the whole field, cut at the first NUL."""
    uniq, inverse = np.unique(col, return_inverse=True)

    def one(raw: bytes) -> str:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("ISO-8859-1")
        cut = text.find("\0")
        return text if cut < 0 else text[:cut]

    width = col.dtype.itemsize
    # numpy's S type drops trailing NULs; they do not change the result
    decoded = np.array([one(bytes(u).ljust(width, b"\0")) for u in uniq], dtype=object)
    return decoded[inverse.reshape(-1)]


def _raw_bytes(col: np.ndarray) -> np.ndarray:
    width = col.dtype.itemsize
    return np.array([bytes(v).ljust(width, b"\0") for v in col], dtype=object)


def _add_timestamps(decoded: dict[str, Columns], rows_of: dict[str, np.ndarray], dp: np.ndarray,
                    pos: np.ndarray, typ: np.ndarray, formats: dict[int, DFFormat]) -> dict[str, Columns]:
    """timestamp = TimeUS / 1e6; types without TimeUS take the last TimeUS before them in the file (read
    from every message whose first field is a `Q` TimeUS, decoded or not)."""
    out = {}
    need_clock = [name for name, cols in decoded.items() if "TimeUS" not in cols]
    filled = None
    if need_clock:
        timed = np.zeros(256, dtype=bool)
        for t, f in formats.items():
            timed[t] = f.usable and f.columns[:1] == ("TimeUS",) and f.format[:1] == "Q"
        clock = np.full(pos.size, np.nan)
        has = np.flatnonzero(timed[typ])
        stamps = np.lib.stride_tricks.sliding_window_view(dp, 8)[pos[has] + 3]
        clock[has] = stamps.view("<u8").reshape(-1).astype(np.float64) / 1e6
        last = np.maximum.accumulate(np.where(~np.isnan(clock), np.arange(pos.size), -1))
        filled = np.where(last >= 0, clock[np.clip(last, 0, None)], np.nan)
    for name, cols in decoded.items():
        stamp = cols["TimeUS"].astype(np.float64) / 1e6 if "TimeUS" in cols else filled[rows_of[name]]
        out[name] = {"timestamp": stamp, **cols}
    return out


def _units(frames: dict[str, Columns], formats: dict[int, DFFormat]) -> dict[str, dict[str, str]]:
    """Field units per type from FMTU + UNIT + MULT, as DFReader's set_unit_ids / set_mult_ids."""
    unit_lookup: dict[str, str] = {}
    mult_lookup: dict[str, float] = {}
    if "UNIT" in frames:
        for uid, label in zip(frames["UNIT"]["Id"].tolist(), frames["UNIT"]["Label"].tolist()):
            unit_lookup[chr(int(uid) & 0xFF)] = label
    if "MULT" in frames:
        for mid, mult in zip(frames["MULT"]["Id"].tolist(), frames["MULT"]["Mult"].tolist()):
            mult_lookup[chr(int(mid) & 0xFF)] = float(f"{mult:.7g}")
    by_type = {f.type: f for f in formats.values()}
    out: dict[str, dict[str, str]] = {f.name: {"timestamp": "s"} for f in formats.values() if f.usable}
    fmtu = frames.get("FMTU")
    if fmtu is None or "FmtType" not in fmtu:
        return out
    count = len(fmtu["FmtType"])
    unit_ids = fmtu["UnitIds"].tolist() if "UnitIds" in fmtu else [None] * count
    mult_ids = fmtu["MultIds"].tolist() if "MultIds" in fmtu else [None] * count
    for ftype, uids, mids in zip(fmtu["FmtType"].tolist(), unit_ids, mult_ids):
        fmt = by_type.get(int(ftype))
        if fmt is None or not fmt.usable or uids is None:
            continue
        units = [unit_lookup.get(uids[i], "") if i < len(uids) else "" for i in range(len(fmt.columns))]
        if mids is not None:
            for i, ch in enumerate(fmt.format[: len(units)]):
                if FORMAT_TO_NUMPY[ch][1] is not None or units[i] == "" or i >= len(mids):
                    continue
                if mids[i] in mult_lookup:
                    mult = mult_lookup[mids[i]]
                    prefix = MULT_TO_PREFIX.get(mult)
                    units[i] = prefix + units[i] if prefix is not None else f"{mult:.4g} {units[i]}"
        out[fmt.name] = {"timestamp": "s", **{c: u for c, u in zip(fmt.columns, units) if u}}
    return out
