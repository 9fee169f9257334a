"""Reading and writing what the bench produces: tlog, DataFlash, benchtool CSV, sidecars, export.

Public API (imported lazily, so `import benchtool.records.sidecar` does not pull in pandas):

- `LogData`, `LogStats`, `read_log(source, types=None)`  (benchtool.records.logdata)
- `read_tlog(source, types=None)`                        (benchtool.records.tlog)
- `read_dataflash(source, types=None)`                   (benchtool.records.dataflash)
- `export(log, types, fmt, out_dir)`                     (benchtool.records.export)
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "LogData": "logdata",
    "LogStats": "logdata",
    "LogReadError": "logdata",
    "read_log": "logdata",
    "read_tlog": "tlog",
    "read_dataflash": "dataflash",
    "export": "export",
    "ExportError": "export",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'benchtool.records' has no attribute {name!r}")
    return getattr(importlib.import_module(f"benchtool.records.{module}"), name)
