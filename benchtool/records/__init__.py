"""Reading and writing what the bench produces: tlog, DataFlash, benchtool CSV, sidecars, export.

Public API (imported lazily, so `import benchtool.records.sidecar` does not pull in pandas):

- `read_log(source, types=None)`                         (benchtool.records.logdata: picks the reader)
- `LogData`, `LogStats`, `LogReadError`                  (benchtool.records.logtypes: what readers return)
- `read_tlog(source, types=None)`                        (benchtool.records.tlog)
- `read_dataflash(source, types=None)`                   (benchtool.records.dataflash)
- `read_ulog(source, types=None)`                        (benchtool.records.ulog, through pyulog)
- `export(log, types, fmt, out_dir)`                     (benchtool.records.export)

`export` is imported eagerly: it shares its name with its module, and a lazily imported submodule would
otherwise shadow the function. That module and logdata import only numpy at import time. No module of the
package imports the package itself (each names the module it needs), so the package's re-exports close no
circle.
"""

from __future__ import annotations

import importlib
from typing import Any

from benchtool.records.export import ExportError, export
from benchtool.records.logdata import read_log
from benchtool.records.logtypes import LogData, LogReadError, LogStats

_EXPORTS = {"read_tlog": "tlog", "read_dataflash": "dataflash", "read_ulog": "ulog"}

__all__ = ["ExportError", "LogData", "LogReadError", "LogStats", "export", "read_dataflash", "read_log",
           "read_tlog", "read_ulog"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'benchtool.records' has no attribute {name!r}")
    return getattr(importlib.import_module(f"benchtool.records.{module}"), name)
