"""`read_log`, which picks the reader by content: tlog, DataFlash, PX4 ULog or benchtool's raw.csv.

The dispatch only: the shape returned is `benchtool.records.logtypes.LogData`, the byte access the binary
readers share is `benchtool.records.logbytes`, and the readers are imported when a log needs them (so that
`import benchtool.records` stays light, and no reader imports this module back).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np

from benchtool.records.logbytes import load_bytes, source_name
from benchtool.records.logtypes import Columns, LogData, LogKind, LogReadError, Source, as_columns

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["LogData", "LogReadError", "read_log", "sniff_kind"]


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


@overload
def read_log(source: Source, types: list[str] | None = None, *, frames: Literal[True] = True
             ) -> LogData[pd.DataFrame]: ...
@overload
def read_log(source: Source, types: list[str] | None = None, *, frames: Literal[False]
             ) -> LogData[Columns]: ...
@overload
def read_log(source: Source, types: list[str] | None = None, *, frames: bool = True) -> LogData[Any]: ...
def read_log(source: Source, types: list[str] | None = None, *, frames: bool = True) -> LogData[Any]:
    """Read a tlog, a DataFlash .bin, a PX4 ULog or a benchtool CSV, deciding by content (then extension).

    `frames=False`: each type as a dict of numpy columns instead of a DataFrame (skips pandas for the
    binary logs; a CSV is read through pandas, then handed out as its columns)."""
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
        log = _read_csv(source, load_bytes(source) if data is source else data, types, name)
        if not frames:
            log.messages = {k: as_columns(v) for k, v in log.messages.items()}
        return log
    from benchtool.records.tlog import read_tlog

    return read_tlog(data, types=types, name=name, frames=frames)


_UNIT_SUFFIXES = {"s", "ms", "us", "N", "g", "kg", "gf", "kgf", "V", "A", "mA", "mAh", "W", "J", "Hz", "rad",
                  "deg", "rads", "Nm", "m", "mm", "pct", "C"}


def _read_csv(source: Source, data: np.ndarray, types: list[str] | None, name: str
              ) -> LogData[pd.DataFrame]:
    """benchtool's own raw.csv (benchtool.records.rawcsv) as a LogData with one message type, "RAW"."""
    import pandas as pd

    import benchtool.records.rawcsv as rawcsv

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
