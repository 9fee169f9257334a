"""The common shape every log reader returns, and `read_log`, which picks the reader by content.

A `LogData` holds one pandas DataFrame per message type. Every frame starts with a `timestamp` column in
seconds (a tlog's unix time from its 8-byte prefix; a DataFlash log's boot time TimeUS / 1e6), then the
fields as pymavlink names them, array fields expanded to `name[0]`, `name[1]`, ...
"""

from __future__ import annotations

import io
import mmap
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Literal

import numpy as np

if TYPE_CHECKING:  # pandas is imported where frames are made, so `import benchtool.records` stays light
    import pandas as pd

LogKind = Literal["tlog", "dataflash", "csv", "ulog"]
#: one message type as numpy columns, in frame order (what the readers build before any pandas)
Columns = dict[str, np.ndarray]
Source = str | os.PathLike | BinaryIO | bytes | bytearray | memoryview


@dataclass
class LogStats:
    """What a reader saw besides the messages it returned.

    packets: messages returned (all types, before any `types` filter)
    bad_crc: framed MAVLink packets of a known id whose checksum failed (outside good packets)
    skipped_bytes: bytes that belong to no returned message (and, for tlogs, to no timestamp)
    truncated: 1 when the log ends part-way through a message
    unknown_ids: framed packets / DataFlash headers of an id the dialect / the log's FMTs do not define
    bad_format: DataFlash FMT definitions that could not be used (bad format letters, wrong length)
    """

    packets: int = 0
    bad_crc: int = 0
    skipped_bytes: int = 0
    truncated: int = 0
    unknown_ids: int = 0
    bad_format: int = 0

    def as_dict(self) -> dict[str, int]:
        return {k: int(v) for k, v in self.__dict__.items()}

    def __getitem__(self, key: str) -> int:  # stats["bad_crc"] as well as stats.bad_crc
        if key not in self.__dict__:
            raise KeyError(key)
        return int(getattr(self, key))

    def get(self, key: str, default: int | None = None) -> int | None:
        return int(getattr(self, key)) if key in self.__dict__ else default


@dataclass
class LogData:
    """Messages of one log: a DataFrame per message type, units per field, parameters, counters."""

    messages: dict[str, pd.DataFrame] = field(default_factory=dict)
    units: dict[str, dict[str, str]] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    stats: LogStats = field(default_factory=LogStats)
    kind: LogKind = "tlog"
    source: str = ""
    #: reader extras: "offsets" (type -> byte offset of each message), "defined_types" (DataFlash FMTs)
    meta: dict[str, Any] = field(default_factory=dict)

    def get(self, msg_type: str) -> pd.DataFrame:
        """The frame of `msg_type`, or an empty frame (with a `timestamp` column) when the log has none."""
        frame = self.messages.get(msg_type)
        if frame is None:
            import pandas as pd

            return pd.DataFrame({"timestamp": pd.Series([], dtype=float)})
        return to_frame(frame) if isinstance(frame, dict) else frame

    @property
    def types(self) -> list[str]:
        return sorted(self.messages)

    def counts(self) -> dict[str, int]:
        return {name: n_rows(frame) for name, frame in sorted(self.messages.items())}

    def __contains__(self, msg_type: object) -> bool:
        return msg_type in self.messages


def to_frame(cols: Columns) -> pd.DataFrame:
    import pandas as pd

    return pd.DataFrame(cols, copy=False)


def n_rows(frame: pd.DataFrame | Columns) -> int:
    if isinstance(frame, dict):
        return len(next(iter(frame.values()))) if frame else 0
    return len(frame)


class LogReadError(ValueError):
    """The source cannot be read as a log at all (not a file, empty, not a known format)."""


def source_name(source: Source) -> str:
    if isinstance(source, str | os.PathLike):
        return os.fspath(source)
    return str(getattr(source, "name", "<bytes>" if isinstance(source, bytes | bytearray) else "<stream>"))


def load_bytes(source: Source) -> np.ndarray:
    """The whole source as a read-only uint8 array (a path, a binary file object or bytes)."""
    if isinstance(source, bytes | bytearray | memoryview):
        return np.frombuffer(source, dtype=np.uint8)
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if path.is_dir():
            raise LogReadError(f"{path} is a directory, not a log")
        with open(path, "rb") as fh:
            return np.frombuffer(fh.read(), dtype=np.uint8)
    if hasattr(source, "read"):
        data = source.read()
        if isinstance(data, str):
            raise LogReadError("file object is in text mode; open the log with 'rb'")
        return np.frombuffer(bytes(data), dtype=np.uint8)
    raise LogReadError(f"cannot read a log from a {type(source).__name__}")


_CHUNK = 1 << 18  # bytes scanned per step: the temporaries stay in cache and are reused


def find_bytes(data: np.ndarray, first: int, second: int | None = None, *, span: int = 1) -> np.ndarray:
    """Offsets i where data[i] is in [first, first + span) (and data[i + 1] == second, if given),
    scanned in cache-sized chunks: 5x less work than one whole-file expression, whose 40 MB temporaries
    are fresh memory every time."""
    n = data.size
    tmp = np.empty(_CHUNK, np.uint8)
    hit = np.empty(_CHUNK, bool)
    nxt = np.empty(_CHUNK, bool)
    out = []
    for s in range(0, n, _CHUNK):
        chunk = data[s : s + _CHUNK]
        k = chunk.size
        np.subtract(chunk, np.uint8(first), out=tmp[:k])
        np.less(tmp[:k], span, out=hit[:k])
        if second is not None:
            follow = data[s + 1 : s + k + 1]
            np.equal(follow, second, out=nxt[: follow.size])
            if follow.size < k:  # the last byte has no successor
                nxt[follow.size : k] = False
            hit[:k] &= nxt[:k]
        found = np.flatnonzero(hit[:k])
        if found.size:
            out.append(found + s)
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def _zeroed(size: int) -> np.ndarray:
    """A zeroed byte buffer; a big one on transparent huge pages where the kernel offers them (a 40 MB
    log is then 20 page faults, not 10,000)."""
    if size >= 1 << 23 and hasattr(mmap, "MADV_HUGEPAGE"):
        try:
            region = mmap.mmap(-1, size)
            region.madvise(mmap.MADV_HUGEPAGE)
            return np.frombuffer(region, dtype=np.uint8)
        except (OSError, ValueError):
            pass
    return np.zeros(size, dtype=np.uint8)


def load_padded(source: Source, pad: int) -> tuple[np.ndarray, int]:
    """The source's bytes followed by `pad` or `pad + 1` zero bytes (an odd total, for x25's word views),
    read straight into one buffer; and the number of real bytes."""
    if isinstance(source, np.ndarray):
        n = source.size
        buf = np.zeros(n + pad + (n + pad + 1) % 2, dtype=np.uint8)
        buf[:n] = source
        return buf, n
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if path.is_dir():
            raise LogReadError(f"{path} is a directory, not a log")
        with open(path, "rb") as fh:
            n = os.fstat(fh.fileno()).st_size
            buf = _zeroed(n + pad + (n + pad + 1) % 2)
            got = fh.readinto(memoryview(buf)[:n])
        if got == n:
            return buf, n
        return load_padded(buf[:got].copy(), pad)  # the file shrank while being read
    return load_padded(load_bytes(source), pad)


_MAP_MIN = 1 << 20  # smaller files are simply read


def load_mapped(source: Source) -> np.ndarray:
    """The source's bytes as a read-only uint8 array, without padding. A big file is memory-mapped
    (MAP_POPULATE: the page cache's pages are mapped in one call, nothing is copied); other sources are
    read as `load_bytes` reads them. Gathers past the end go through `gather_rows`."""
    if isinstance(source, np.ndarray):
        return source
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if path.is_dir():
            raise LogReadError(f"{path} is a directory, not a log")
        with open(path, "rb") as fh:
            n = os.fstat(fh.fileno()).st_size
            populate = getattr(mmap, "MAP_POPULATE", 0)
            if n >= _MAP_MIN and hasattr(mmap, "MAP_SHARED"):
                try:
                    region = mmap.mmap(fh.fileno(), n, flags=mmap.MAP_SHARED | populate, prot=mmap.PROT_READ)
                    return np.frombuffer(region, dtype=np.uint8)
                except (OSError, ValueError):  # a file system without mmap, a file shrunk meanwhile
                    pass
            return np.frombuffer(fh.read(), dtype=np.uint8)
    return load_bytes(source)


def gather_rows(data: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """`data[s : s + width]` for every s in `starts` (0 <= s <= data.size), zero-filled past the end:
    a (len(starts), width) uint8 copy. One gather of `width`-byte items (a void view with a one-byte
    stride), cheaper than indexing a sliding window view row by row."""
    n = data.size
    starts = np.asarray(starts, dtype=np.int64)
    out = np.empty((starts.size, width), dtype=np.uint8)
    if starts.size == 0:
        return out
    limit = n - width  # starts up to here lie wholly inside the data
    inside = starts <= limit
    all_inside = bool(inside.all())
    if limit >= 0:
        items = np.ndarray((limit + 1,), dtype=np.dtype((np.void, width)), buffer=data, strides=(1,))
        if all_inside:
            out.view(items.dtype).reshape(-1)[:] = items[starts]
            return out
        out[inside] = items[starts[inside]].view(np.uint8).reshape(-1, width)
    base = max(0, limit)  # the last bytes, padded with zeros, for the rows that run past the end
    tail = np.zeros(n - base + width, dtype=np.uint8)
    tail[: n - base] = data[base:]
    rest = ~inside
    out[rest] = np.lib.stride_tricks.sliding_window_view(tail, width)[starts[rest] - base]
    return out


def sniff_kind(data: np.ndarray, name: str = "") -> LogKind:
    """Decide between tlog, DataFlash, ULog and CSV from the first bytes (the extension only breaks ties)."""
    ext = os.path.splitext(name)[1].lower()
    head = bytes(data[:4096])
    if head[:7] == b"ULog\x01\x12\x35":  # PX4 ULog's magic (benchtool.records.ulog.MAGIC)
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash"
    if ext in (".csv", ".txt") or _looks_like_text(head):
        return "csv"
    if ext in (".bin", ".log") and b"\xa3\x95" in head:
        return "dataflash"
    if ext in (".tlog", ".mavlink"):
        return "tlog"
    # a tlog: a timestamp prefix then a MAVLink magic byte at offset 8
    if len(head) > 8 and head[8] in (0xFE, 0xFD):
        return "tlog"
    if b"\xa3\x95\x80" in head:
        return "dataflash"
    return "tlog"


def _looks_like_text(head: bytes) -> bool:
    if not head:
        return False
    sample = head.lstrip(b"\xef\xbb\xbf")
    try:
        sample.decode("utf-8")
    except UnicodeDecodeError:
        # a cut multi-byte character at the end of the sample is still text
        try:
            sample[:-3].decode("utf-8")
        except UnicodeDecodeError:
            return False
    return all(b >= 9 for b in sample[:512])


def read_log(source: Source, types: list[str] | None = None, *, frames: bool = True) -> LogData:
    """Read a tlog, a DataFlash .bin, a PX4 ULog or a benchtool CSV, deciding by content (then extension).

    `frames=False`: each type as a dict of numpy columns instead of a DataFrame (skips pandas)."""
    name = source_name(source)
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if not path.exists():
            raise FileNotFoundError(2, "no such file", os.fspath(source))
        if path.is_dir():
            raise LogReadError(f"{path} is a directory, not a log")
        with open(path, "rb") as fh:  # the head decides; the reader then reads the file itself
            data = np.frombuffer(fh.read(4096), dtype=np.uint8)
        if data.size == 0:
            raise LogReadError(f"{name} is empty")
        kind = sniff_kind(data, name)
        if kind != "csv":
            data = source  # type: ignore[assignment]
    else:
        data = load_bytes(source)
        if data.size == 0:
            raise LogReadError(f"{name} is empty")
        kind = sniff_kind(data, name)
    if kind == "dataflash":
        from benchtool.records.dataflash import read_dataflash
        from benchtool.records.layouts import fill_time_ms

        log = read_dataflash(data, types=types, name=name, frames=frames)
        fill_time_ms(log)  # 3.1 and 3.2 stamp with TimeMS
        return log
    if kind == "ulog":
        from benchtool.records.ulog import read_ulog

        return read_ulog(data, types=types, name=name, frames=frames)
    if kind == "csv":
        return _read_csv(source, load_bytes(source) if data is source else data, types, name)
    from benchtool.records.tlog import read_tlog

    return read_tlog(data, types=types, name=name, frames=frames)


_UNIT_SUFFIXES = {"s", "ms", "us", "N", "g", "kg", "gf", "kgf", "V", "A", "mA", "mAh", "W", "J", "Hz", "rad",
                  "deg", "rads", "Nm", "m", "mm", "pct", "C"}


def _read_csv(source: Source, data: np.ndarray, types: list[str] | None, name: str) -> LogData:
    """benchtool's own raw.csv (benchtool.records.rawcsv) as a LogData with one message type, "RAW"."""
    import pandas as pd

    from benchtool.records import rawcsv

    text = bytes(data).decode("utf-8", errors="replace")
    try:
        raw = rawcsv.read_rawcsv(io.StringIO(text))
    except rawcsv.RawCsvError as exc:
        raise LogReadError(f"{name}: {exc}") from None
    frame = raw.frame()
    clock = frame["t_s"] if "t_s" in frame.columns else np.arange(len(frame), dtype=float)
    frame.insert(0, "timestamp", clock)
    units = {"timestamp": "s"}
    for col in frame.columns:  # benchtool's columns carry their unit after the last underscore
        suffix = col.rsplit("_", 1)[1] if "_" in col else ""
        if suffix in _UNIT_SUFFIXES:
            units[col] = suffix
    log = LogData(kind="csv", source=name, meta={"header": raw.meta, "stop": raw.stop})
    log.messages["RAW"] = pd.DataFrame(frame)
    log.units["RAW"] = units
    log.stats.packets = len(frame)
    if types is not None:
        log.messages = {k: v for k, v in log.messages.items() if k in types}
    return log
