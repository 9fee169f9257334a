"""Export message types of a log to one file per type: `<TYPE>.csv`, `.parquet`, `.feather` or `.json`.

Columns are the reader's: `timestamp` (s), then the fields as pymavlink names them (arrays as `name[i]`),
and for tlogs `srcSystem`, `srcComponent`. CSV values are Python's text of pymavlink's values (floats the
shortest text that reads back as the same double: `benchtool.records.csvtext`), so a CSV carries them to
the last bit and equals what mavlogdump prints. Parquet and Feather keep the typed columns (no text at all:
the fast path into pandas or polars). CSV files stay plain; the units, the reader's counters and the
provenance go into `export.json` beside them (and into the Parquet / Feather schema metadata, and the head
of each JSON file).
"""

from __future__ import annotations

import fnmatch
import json
import math
import os
import threading
from pathlib import Path
from typing import Literal

import numpy as np

from benchtool.jsonsafe import json_default
from benchtool.out_folder import make_out_folder
from benchtool.provenance import provenance
from benchtool.records.csvtext import write_csv
from benchtool.records.logtypes import Columns, LogData, n_rows

Format = Literal["csv", "parquet", "feather", "json"]
FORMATS: tuple[str, ...] = ("csv", "parquet", "feather", "json")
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
            close = sorted(t for t in known if t.startswith(item[:3].upper()))[:6]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ExportError(f"unknown message type {item!r}{hint}")
        elif item not in out:
            out.append(item)
    return out


def empty_columns(log: LogData, msg_type: str) -> Columns:
    """The (empty) columns `msg_type` would have, for a type the log defines but never sent."""
    columns = list(log.meta.get("defined_types", {}).get(msg_type, ()))
    if log.kind == "tlog":
        from benchtool.records.tlog import column_name, layout, message_names

        lay = layout(message_names()[msg_type])
        columns = ["timestamp"]
        for fname, ctype, n in lay.fields:
            name = column_name(fname)
            columns += [f"{name}[{i}]" for i in range(n)] if n and ctype != "char" else [name]
        columns += ["srcSystem", "srcComponent"]
    return {c: np.zeros(0) for c in columns or ["timestamp"]}


def export(log: LogData, types: list[str] | None, fmt: Format, out_dir: str | Path) -> list[Path]:
    """Write one file per type into `out_dir` (created), plus the manifest; return the data files."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    chosen = resolve_types(log, types)
    out = Path(out_dir)
    make_out_folder(out, flag=None, error=ExportError)
    block = provenance("export", source=log.source, log_kind=log.kind, format=fmt, types=chosen)
    written: list[Path] = []
    counts: dict[str, int] = {}
    def write_one(msg_type: str) -> tuple[Path, int]:
        cols = log.columns(msg_type)
        if cols is None:
            cols = empty_columns(log, msg_type)
        cols = _bytes_to_hex(cols)
        path = out / f"{_safe(msg_type)}.{fmt}"
        units = log.units.get(msg_type, {"timestamp": "s"})
        if fmt == "csv":
            write_csv(cols, path)
        elif fmt in ("parquet", "feather"):
            _write_arrow(cols, path, {"type": msg_type, "units": units, "provenance": block}, fmt)
        else:
            _write_json(cols, path, {"type": msg_type, "units": units, "provenance": block})
        return path, n_rows(cols)

    # arrow's writers release the GIL: a few files at once use the cores the machine has
    workers = min(len(chosen), os.cpu_count() or 1, 4) if fmt != "json" else 1
    results = _map_threads(write_one, chosen, workers)
    for msg_type, (path, count) in zip(chosen, results):
        written.append(path)
        counts[msg_type] = count
    manifest = {
        **block,
        "files": {t: p.name for t, p in zip(chosen, written)},
        "counts": counts,
        "units": {t: log.units.get(t, {"timestamp": "s"}) for t in chosen},
        "stats": log.stats.as_dict(),
        "params": {k: (v if math.isfinite(v) else None) for k, v in log.params.items()},
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1, default=json_default) + "\n", encoding="utf-8")
    return written


def _map_threads(func, items: list, workers: int) -> list:
    """`[func(x) for x in items]` on `workers` threads, the first exception re-raised (plain threads:
    concurrent.futures would import logging, a noticeable part of a short export's start-up)."""
    if workers <= 1:
        return [func(x) for x in items]
    results: list = [None] * len(items)
    errors: list[BaseException] = []
    todo = iter(range(len(items)))
    lock = threading.Lock()

    def worker() -> None:
        while not errors:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            try:
                results[i] = func(items[i])
            except BaseException as exc:  # re-raised in the caller's thread
                errors.append(exc)

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_-." else "_" for ch in name) or "_"


def _arrow_table(cols: Columns):
    """Columns as an arrow table, built from the numpy buffers (pa.array would import pandas: slow)."""
    import pyarrow as pa

    arrays = []
    for values in cols.values():
        if values.dtype == object:  # str (decoded by the readers)
            arrays.append(_arrow_strings(values))
        elif values.dtype.kind in "iuf":
            flat = np.ascontiguousarray(values)
            kind = pa.from_numpy_dtype(flat.dtype)
            arrays.append(pa.Array.from_buffers(kind, flat.size, [None, pa.py_buffer(flat)]))
        else:
            raise TypeError(f"no arrow column for {values.dtype}")
    return pa.Table.from_arrays(arrays, names=list(cols))


def _arrow_strings(values: np.ndarray):
    import pyarrow as pa

    encoded = [v.encode() if isinstance(v, str) else str(v).encode() for v in values.tolist()]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    data = b"".join(encoded)
    return pa.Array.from_buffers(pa.string(), len(encoded), [None, pa.py_buffer(offsets), pa.py_buffer(data)])


def _write_arrow(cols: Columns, path: Path, meta: dict, fmt: str) -> None:
    """Parquet or Feather (Arrow IPC): typed columns, no text formatting; the metadata in the schema."""
    try:
        if fmt == "parquet":
            import pyarrow.parquet as writer
        else:  # Feather V2 is the Arrow IPC file format (pyarrow.feather itself would import pandas)
            import pyarrow.ipc as writer
    except ImportError:
        raise ExportError(f"{fmt} export needs pyarrow (pip install 'benchtool[parquet]')") from None
    table = _arrow_table(cols)
    extra = {b"benchtool": json.dumps(meta, default=json_default).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **extra})
    if fmt == "parquet":
        writer.write_table(table, path)
        return
    options = writer.IpcWriteOptions(compression="lz4")  # as write_feather's default
    with writer.new_file(str(path), table.schema, options=options) as out:
        out.write_table(table, max_chunksize=1 << 16)


def _write_json(cols: Columns, path: Path, meta: dict) -> None:
    """{"type", "units", "provenance", "columns", "rows": [[...], ...]}: exact floats, NaN as null."""
    columns = list(cols)
    lists = [_column_values(cols[c]) for c in columns]
    with open(path, "w", encoding="utf-8") as fh:
        head = json.dumps({**meta, "count": n_rows(cols), "columns": columns}, default=json_default)
        fh.write(head[:-1] + ', "rows": [')
        for i, row in enumerate(zip(*lists)):
            fh.write(("," if i else "") + "\n" + json.dumps(row, allow_nan=False))
        fh.write("\n]}\n")


def _column_values(col: np.ndarray) -> list:
    values = col.tolist()  # python ints/floats/str, exact
    if col.dtype.kind == "f":
        values = [None if math.isnan(v) or math.isinf(v) else v for v in values]
    return values


def _bytes_to_hex(cols: Columns) -> Columns:
    hexed = {c: v for c, v in cols.items() if v.dtype == object and len(v) and isinstance(v[0], bytes)}
    if not hexed:
        return cols
    out = dict(cols)
    for c, v in hexed.items():
        out[c] = np.array([x.hex() if isinstance(x, bytes) else x for x in v], dtype=object)
    return out
