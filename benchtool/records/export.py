"""Export message types of a log to one file per type: `<TYPE>.csv`, `<TYPE>.parquet` or `<TYPE>.json`.

Columns are the reader's: `timestamp` (s), then the fields as pymavlink names them (arrays as `name[i]`),
and for tlogs `srcSystem`, `srcComponent`. Floats are written exactly (the shortest text that reads back
as the same double), so a CSV carries pymavlink's values to the last bit. CSV files stay plain; the units,
the reader's counters and the provenance go into `export.json` beside them (and into the Parquet schema
metadata, and the head of each JSON file).
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from benchtool.provenance import provenance
from benchtool.records.logdata import LogData

if TYPE_CHECKING:  # pandas is imported by the functions that use it: `import benchtool.records` stays light
    import pandas as pd

Format = Literal["csv", "parquet", "json"]
FORMATS: tuple[str, ...] = ("csv", "parquet", "json")
MANIFEST = "export.json"


class ExportError(ValueError):
    """Bad export request: unknown message type or format, unwritable output."""


def known_types(log: LogData) -> set[str]:
    """Types the log could hold: the dialect's messages for a tlog, the log's FMTs for DataFlash."""
    names = set(log.messages) | set(log.meta.get("defined_types", ()))
    if log.kind == "tlog":
        from benchtool.records.tlog import message_names

        names |= set(message_names())
    return names


def resolve_types(log: LogData, requested: list[str] | None) -> list[str]:
    """The types to export: all present when `requested` is None; shell patterns (ATT*) allowed."""
    if not requested:
        return sorted(log.messages)
    known = known_types(log)
    out: list[str] = []
    for item in requested:
        if any(ch in item for ch in "*?["):
            hits = sorted(t for t in log.messages if fnmatch.fnmatchcase(t, item))
            if not hits:
                raise ExportError(f"no message type in the log matches {item!r}")
            out += [h for h in hits if h not in out]
        elif item not in known:
            close = sorted(t for t in log.messages if t.startswith(item[:3]))[:6]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ExportError(f"unknown message type {item!r}{hint}")
        elif item not in out:
            out.append(item)
    return out


def empty_frame(log: LogData, msg_type: str) -> pd.DataFrame:
    """A frame with the columns `msg_type` would have, for a type the log defines but never sent."""
    import pandas as pd

    columns = list(log.meta.get("defined_types", {}).get(msg_type, ()))
    if log.kind == "tlog":
        from benchtool.records.tlog import column_name, layout, message_names

        lay = layout(message_names()[msg_type])
        columns = ["timestamp"]
        for fname, ctype, n in lay.fields:
            name = column_name(fname)
            columns += [f"{name}[{i}]" for i in range(n)] if n and ctype != "char" else [name]
        columns += ["srcSystem", "srcComponent"]
    return pd.DataFrame({c: pd.Series([], dtype=float) for c in columns or ["timestamp"]})


def export(log: LogData, types: list[str] | None, fmt: Format, out_dir: str | Path) -> list[Path]:
    """Write one file per type into `out_dir` (created), plus the manifest; return the data files."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    chosen = resolve_types(log, types)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create {out}: {exc.strerror or exc}") from None
    block = provenance("export", source=log.source, log_kind=log.kind, format=fmt, types=chosen)
    written: list[Path] = []
    counts: dict[str, int] = {}
    for msg_type in chosen:
        frame = log.messages.get(msg_type)
        if frame is None:
            frame = empty_frame(log, msg_type)
        path = out / f"{_safe(msg_type)}.{fmt}"
        units = log.units.get(msg_type, {"timestamp": "s"})
        if fmt == "csv":
            _write_csv(frame, path)
        elif fmt == "parquet":
            _write_parquet(frame, path, {"type": msg_type, "units": units, "provenance": block})
        else:
            _write_json(frame, path, {"type": msg_type, "units": units, "provenance": block})
        written.append(path)
        counts[msg_type] = len(frame)
    manifest = {
        **block,
        "files": {t: p.name for t, p in zip(chosen, written)},
        "counts": counts,
        "units": {t: log.units.get(t, {"timestamp": "s"}) for t in chosen},
        "stats": log.stats.as_dict(),
        "params": log.params,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1, default=_plain) + "\n", encoding="utf-8")
    return written


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_-." else "_" for ch in name) or "_"


def _write_csv(frame: pd.DataFrame, path: Path) -> None:
    """Plain CSV, floats as the shortest text that reads back as the same double, bytes as hex.

    pyarrow's writer (when installed) is ~5x faster than pandas' and equally exact (shortest round-trip
    digits); pandas is the fallback.
    """
    frame = _bytes_to_hex(frame)
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:
        frame.to_csv(path, index=False, lineterminator="\n")
        return
    try:
        table = pa.Table.from_pandas(frame, preserve_index=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # a column arrow cannot type: let pandas write it
        frame.to_csv(path, index=False, lineterminator="\n")
        return
    header = io.StringIO()
    csv.writer(header, lineterminator="\n").writerow(frame.columns)  # arrow would quote every name
    with open(path, "wb") as fh:
        fh.write(header.getvalue().encode())
        options = pacsv.WriteOptions(include_header=False, quoting_style="needed")
        pacsv.write_csv(table, fh, write_options=options)


def _write_parquet(frame: pd.DataFrame, path: Path, meta: dict) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportError("parquet export needs pyarrow (pip install 'benchtool[parquet]')") from None
    table = pa.Table.from_pandas(frame, preserve_index=False)
    extra = {b"benchtool": json.dumps(meta, default=_plain).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **extra})
    pq.write_table(table, path)


def _write_json(frame: pd.DataFrame, path: Path, meta: dict) -> None:
    """{"type", "units", "provenance", "columns", "rows": [[...], ...]}: exact floats, NaN as null."""
    frame = _bytes_to_hex(frame)
    columns = list(frame.columns)
    lists = [_column_values(frame[c]) for c in columns]
    with open(path, "w", encoding="utf-8") as fh:
        head = json.dumps({**meta, "count": len(frame), "columns": columns}, default=_plain)
        fh.write(head[:-1] + ', "rows": [')
        for i, row in enumerate(zip(*lists)):
            fh.write(("," if i else "") + "\n" + json.dumps(row, allow_nan=False))
        fh.write("\n]}\n")


def _column_values(col: pd.Series) -> list:
    values = col.tolist()  # python ints/floats/str, exact
    if col.dtype.kind == "f":
        values = [None if math.isnan(v) or math.isinf(v) else v for v in values]
    return values


def _bytes_to_hex(frame: pd.DataFrame) -> pd.DataFrame:
    obj = [c for c in frame.columns if len(frame) and isinstance(frame[c].iat[0], bytes)]
    if not obj:
        return frame
    frame = frame.copy()
    for c in obj:
        frame[c] = [v.hex() if isinstance(v, bytes) else v for v in frame[c]]
    return frame


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
