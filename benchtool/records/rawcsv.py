"""benchtool's raw.csv: a metadata header, one row per raw sample flushed as it goes, a closing record.

Layout (schema `benchtool/raw-thrust`, version from `benchtool.provenance`)::

    # benchtool-meta: {"schema": "benchtool/raw-thrust", "schema_version": 1, "board": ..., ...}
    t_s,sweep,direction,step,pwm_us,raw,raw_unit,thrust_N,voltage_V,current_A,settled,phase
    12.345,0,up,3,1150,105.21,g,1.0318,22.41,1.52,1,step
    ...
    # benchtool-stop: {"reason": "completed", "t_s": 40.1, ...}

Every row is flushed (and fsync'ed every `fsync_every` rows) so a killed run leaves a readable file; the
reader drops a last row cut short and reports a missing stop record as `stop = None`. The writer and the
reader take a path or an open text file object.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from benchtool.jsonsafe import lenient_json_default

META_PREFIX = "# benchtool-meta: "
STOP_PREFIX = "# benchtool-stop: "
SCHEMA = "benchtool/raw-thrust"
COLUMNS = ("t_s", "sweep", "direction", "step", "pwm_us", "raw", "raw_unit", "thrust_N", "voltage_V",
           "current_A", "settled", "phase")
TEXT_COLUMNS = ("direction", "raw_unit", "phase")


class RawCsvError(ValueError):
    pass


class RawCsvWriter:
    def __init__(self, dest: str | os.PathLike | IO[str], meta: dict[str, Any], *, fsync_every: int = 20
                 ) -> None:
        if hasattr(dest, "write"):
            self._f: IO[str] = dest  # type: ignore[assignment]
            self._own = False
        else:
            Path(dest).parent.mkdir(parents=True, exist_ok=True)
            self._f = open(dest, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed in close())
            self._own = True
        self.fsync_every = fsync_every
        self._n = 0
        self._closed = False
        self._f.write(META_PREFIX + json.dumps(meta, default=lenient_json_default, sort_keys=True) + "\n")
        self._w = csv.writer(self._f, lineterminator="\n")
        self._w.writerow(COLUMNS)
        self._flush(sync=True)

    def _flush(self, sync: bool = False) -> None:
        self._f.flush()
        if sync:
            with contextlib.suppress(OSError, io.UnsupportedOperation, AttributeError):
                os.fsync(self._f.fileno())

    def row(self, **values: Any) -> None:
        out = []
        for c in COLUMNS:
            v = values.get(c, "")
            if isinstance(v, float):
                v = "" if math.isnan(v) else f"{v:.6g}" if c not in ("t_s",) else f"{v:.4f}"
            elif isinstance(v, bool):
                v = int(v)
            out.append(v)
        self._w.writerow(out)
        self._n += 1
        self._flush(sync=self._n % self.fsync_every == 0)

    def stop(self, info: dict[str, Any]) -> None:
        """The closing record (the stop reason and when); written once."""
        if self._closed:
            return
        self._f.write(STOP_PREFIX + json.dumps(info, default=lenient_json_default, sort_keys=True) + "\n")
        self._flush(sync=True)

    def close(self) -> None:
        if self._closed:
            return
        self._flush(sync=True)
        self._closed = True
        if self._own:
            self._f.close()


@dataclass
class RawCsv:
    meta: dict[str, Any]
    stop: dict[str, Any] | None
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns.get("t_s", ()))

    def frame(self):  # a pandas DataFrame, for those who want one
        import pandas as pd

        return pd.DataFrame(self.columns)


def is_rawcsv(first_line: str) -> bool:
    return first_line.lstrip("\ufeff").startswith(META_PREFIX)


def read_rawcsv(src: str | os.PathLike | IO[str]) -> RawCsv:
    is_file = hasattr(src, "read")
    text = src.read() if is_file else Path(src).read_text(encoding="utf-8", errors="replace")  # type: ignore
    lines = text.split("\n")
    complete_last = text.endswith("\n")
    if not lines or not is_rawcsv(lines[0]):
        raise RawCsvError("not a benchtool raw.csv (no '# benchtool-meta:' first line)")
    try:
        meta = json.loads(lines[0].lstrip("\ufeff")[len(META_PREFIX):])
    except json.JSONDecodeError as exc:
        raise RawCsvError(f"raw.csv metadata header unreadable: {exc}") from exc
    stop = None
    body: list[str] = []
    for i, line in enumerate(lines[1:], start=1):
        if line.startswith(STOP_PREFIX):
            try:
                stop = json.loads(line[len(STOP_PREFIX):])
            except json.JSONDecodeError:
                stop = {"reason": "unreadable stop record"}
        elif line.startswith("#") or not line:
            continue
        elif i == len(lines) - 1 and not complete_last:
            continue  # a row cut short by a kill
        else:
            body.append(line)
    if not body:
        raise RawCsvError("raw.csv has no column header")
    rows = list(csv.reader(body))
    header = rows[0]
    missing = [c for c in ("t_s", "pwm_us", "thrust_N") if c not in header]
    if missing:
        raise RawCsvError(f"raw.csv lacks column(s) {', '.join(missing)}")
    data = [r for r in rows[1:] if len(r) == len(header)]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        vals = [r[j] for r in data]
        if name in TEXT_COLUMNS:
            cols[name] = np.array(vals, dtype=object)
        else:
            cols[name] = np.array([float(v) if v != "" else np.nan for v in vals], dtype=float)
    return RawCsv(meta, stop, cols)


