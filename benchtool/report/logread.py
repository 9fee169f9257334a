"""Reading a log for the report: `benchtool.records.read_log` (tlog or DataFlash .bin), after a check that the
path is a file (the report says "no such file" for a path that is not there)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

    from benchtool.records.logtypes import LogData


def load_log(path: str | Path) -> LogData[pd.DataFrame]:
    """A LogData for `path` (tlog or DataFlash .bin). Raises FileNotFoundError / ValueError for bad input."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    from benchtool.records import read_log  # imported with the first log read, not with the report

    return read_log(path)
