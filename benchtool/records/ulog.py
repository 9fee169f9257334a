"""Reading PX4 ULog files (.ulg) through pyulog, PX4's own parser, into a `LogData`.

Every topic instance becomes one message type: the topic's name for multi-instance 0 (vehicle_attitude,
battery_status, ...) and `<topic>_<instance>` for the others (battery_status_1). Columns are pyulog's field
names (arrays as `name[i]`, nested fields as `a.b`); `timestamp` is the topic's boot time in seconds
(ULog's microseconds / 1e6) and the integer microseconds stay in `timestamp_us`. Parameters are the log's
initial values, updated by any change logged later. pyulog's dropouts (log blocks the writer lost) are
counted in `meta["dropouts"]`, the firmware's info messages (ver_sw, sys_name, ...) kept in `meta["info"]`.
pyulog prints what it finds wrong (a cut file: "File corruption detected"); that goes to
`meta["reader_messages"]` (and `stats.truncated`), never to stdout.
"""

from __future__ import annotations

import contextlib
import io
import os
from typing import Any

import numpy as np

from benchtool.records.logbytes import source_name
from benchtool.records.logtypes import LogData, LogReadError, LogStats, Source, to_frame

#: the first bytes of every ULog file: "ULog", then 0x01 0x12 0x35 (then the version byte)
MAGIC = b"ULog\x01\x12\x35"


def type_name(topic: str, multi_id: int) -> str:
    return topic if multi_id == 0 else f"{topic}_{multi_id}"


def read_ulog(source: Source, types: list[str] | None = None, *, name: str | None = None,
              frames: bool = True) -> LogData:
    """Read a ULog (path, binary file object or bytes). `types`: only these topic instances are kept."""
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover - a core dependency; a broken environment says so plainly
        raise LogReadError("reading .ulg needs pyulog (pip install pyulog)") from None
    name = name if name is not None else source_name(source)
    handle: Any = source
    if isinstance(source, bytes | bytearray | memoryview | np.ndarray):
        handle = io.BytesIO(bytes(source))
    elif isinstance(source, os.PathLike):
        handle = os.fspath(source)
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):  # pyulog prints its complaints; stdout is for --json
            ulog = ULog(handle)
    except (ValueError, IndexError, KeyError, TypeError, OSError, EOFError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise LogReadError(f"{name}: not a readable ULog ({exc})") from None
    complaints = [line.strip() for line in said.getvalue().splitlines() if line.strip()]
    if not ulog.data_list:
        why = f": {complaints[0]}" if complaints else ""
        raise LogReadError(f"{name}: a ULog without any logged data{why}")
    wanted = None if types is None else set(types)
    log = LogData(kind="ulog", source=name, stats=LogStats())
    defined: dict[str, list[str]] = {}
    for data in ulog.data_list:
        msg_type = type_name(data.name, data.multi_id)
        fields = [f for f in data.data if f != "timestamp"]
        defined[msg_type] = ["timestamp", "timestamp_us", *fields]
        rows = len(data.data["timestamp"])
        log.stats.packets += rows
        if wanted is not None and msg_type not in wanted:
            continue
        stamp = np.asarray(data.data["timestamp"])
        cols = {"timestamp": stamp.astype(np.float64) / 1e6, "timestamp_us": stamp}
        cols.update({f: np.asarray(data.data[f]) for f in fields})
        log.messages[msg_type] = to_frame(cols) if frames else cols
        log.units[msg_type] = {"timestamp": "s", "timestamp_us": "us"}
    params = {k: float(v) for k, v in ulog.initial_parameters.items()}
    for _t, key, value in ulog.changed_parameters:
        params[key] = float(value)
    log.params = params
    log.stats.truncated = int(any("corrupt" in c.lower() for c in complaints))
    log.meta.update({
        "reader_messages": complaints,
        "defined_types": defined,
        "info": {k: (v if isinstance(v, int | float | str) else str(v))
                 for k, v in ulog.msg_info_dict.items()},
        "dropouts": len(ulog.dropouts),
        "dropout_ms": int(sum(d.duration for d in ulog.dropouts)),
        "logged_messages": [m.message for m in ulog.logged_messages],
    })
    return log
