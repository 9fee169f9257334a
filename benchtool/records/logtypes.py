"""The common shape every log reader returns: `LogData`, its counters `LogStats`, and its tables' types.

A `LogData` holds one table per message type, in one of two shapes, chosen by the reader's `frames` flag:

- `frames=True` (the default): a pandas DataFrame per type, `LogData[pd.DataFrame]`;
- `frames=False`: a dict of numpy columns per type (`Columns`: no pandas, the export path),
  `LogData[Columns]`.

Either way `log.get(type)` gives a DataFrame and `log.columns(type)` numpy columns. Every table starts with a
`timestamp` column in seconds (a tlog's unix time from its 8-byte prefix; a DataFlash log's boot time
TimeUS / 1e6), then the fields as pymavlink names them, array fields expanded to `name[0]`, `name[1]`, ...

This module imports only numpy (pandas where a frame is made), and no other module of benchtool.records: the
readers (tlog, dataflash, ulog), the dispatch (logdata.read_log) and the export all import it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, BinaryIO, Generic, Literal, TypeAlias, TypeVar

import numpy as np

if TYPE_CHECKING:  # pandas is imported where frames are made, so `import benchtool.records` stays light
    import pandas as pd

LogKind = Literal["tlog", "dataflash", "csv", "ulog"]
#: one message type as numpy columns, in frame order (what the readers build before any pandas)
Columns = dict[str, np.ndarray]
#: one message type's table, in either shape
Table: TypeAlias = "pd.DataFrame | Columns"
#: the shape of a LogData's tables: pd.DataFrame (frames=True) or Columns (frames=False)
TableT = TypeVar("TableT", "pd.DataFrame", Columns)
Source = str | os.PathLike | BinaryIO | bytes | bytearray | memoryview


class LogReadError(ValueError):
    """The source cannot be read as a log at all (not a file, empty, not a known format)."""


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
class LogData(Generic[TableT]):
    """Messages of one log: a table per message type (a DataFrame, or numpy columns when read with
    `frames=False`: see the module docstring), units per field, parameters, counters."""

    #: message type -> its table, in the shape the reader was asked for (`TableT`)
    messages: dict[str, TableT] = field(default_factory=dict)
    units: dict[str, dict[str, str]] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    stats: LogStats = field(default_factory=LogStats)
    kind: LogKind = "tlog"
    source: str = ""
    #: reader extras: "offsets" (type -> byte offset of each message), "defined_types" (DataFlash FMTs)
    meta: dict[str, Any] = field(default_factory=dict)

    def get(self, msg_type: str) -> pd.DataFrame:
        """The frame of `msg_type` in either shape (columns made a frame), or an empty frame (with a
        `timestamp` column) when the log has none."""
        frame = self.messages.get(msg_type)
        if frame is None:
            import pandas as pd

            return pd.DataFrame({"timestamp": pd.Series([], dtype=float)})
        return to_frame(frame) if isinstance(frame, dict) else frame

    def columns(self, msg_type: str) -> Columns | None:
        """The numpy columns of `msg_type` in either shape (a frame's without copies for numeric columns),
        or None when the log has none."""
        return as_columns(self.messages.get(msg_type))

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


def as_columns(table: Table | None) -> Columns | None:
    """A DataFrame or a dict of columns, as a dict of numpy arrays (no copies for numeric columns)."""
    if table is None or isinstance(table, dict):
        return table
    return {str(c): table[c].to_numpy() for c in table.columns}


def n_rows(table: Table) -> int:
    if isinstance(table, dict):
        return len(next(iter(table.values()))) if table else 0
    return len(table)
