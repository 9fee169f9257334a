"""pymavlink's own decoding of a log into the frames of records.LogData (slow, but the reference): the tests
compare benchtool.records.read_log, which the report reads logs with, against it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd


@dataclass
class SimpleLogData:
    """The subset of records.LogData the report uses."""

    path: str
    messages: dict[str, pd.DataFrame] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    units: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    def get(self, msg_type: str) -> pd.DataFrame | None:
        return self.messages.get(msg_type)


def read_with_pymavlink(path: str | Path) -> SimpleLogData:
    """Decode every message with pymavlink (slow but the reference decoding)."""
    from pymavlink import mavutil

    path = Path(path)
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    rows: dict[str, list[dict[str, Any]]] = {}
    params: dict[str, float] = {}
    bad = 0
    try:
        while True:
            msg = conn.recv_match()
            if msg is None:
                break
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                bad += 1
                continue
            d = msg.to_dict()
            d.pop("mavpackettype", None)
            row: dict[str, Any] = {"timestamp": float(getattr(msg, "_timestamp", 0.0) or 0.0)}
            for k, v in d.items():
                if isinstance(v, list | tuple):
                    for i, x in enumerate(v):
                        row[f"{k}[{i}]"] = x
                else:
                    row[k] = v
            rows.setdefault(mtype, []).append(row)
            if mtype == "PARAM_VALUE":
                params[str(d.get("param_id", "")).rstrip("\x00")] = float(d.get("param_value", 0.0))
            elif mtype == "PARM":
                params[str(d.get("Name", ""))] = float(d.get("Value", 0.0))
    finally:
        close = getattr(conn, "close", None)
        if close is not None:
            close()
    messages = {k: pd.DataFrame(v) for k, v in rows.items()}
    return SimpleLogData(str(path), messages, params, {}, {"bad_data": bad, "reader": "pymavlink"})
