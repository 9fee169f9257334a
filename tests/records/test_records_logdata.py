"""LogData's two shapes (benchtool.records.logtypes): DataFrames by default, numpy columns with frames=False,
the same numbers either way, and the accessors that give either shape from both."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from benchtool.records import read_log
from benchtool.records.rawcsv import RawCsvWriter


@pytest.fixture
def raw_csv(tmp_path):
    path = tmp_path / "raw.csv"
    writer = RawCsvWriter(path, {"procedure": "thrust-sweep"})
    for i in range(20):
        writer.row(t_s=0.1 * i, step=i // 4, pwm_us=1100 + 25 * i, thrust_N=0.01 * i, voltage_V=16.0,
                   settled=int(i % 4 > 1))
    writer.close()
    return path


@pytest.mark.parametrize("which", ["tlog", "bin", "csv"])
def test_both_shapes_hold_the_same_tables(which, all_types_tlog, synth_bin, raw_csv):
    path = {"tlog": all_types_tlog, "bin": synth_bin, "csv": raw_csv}[which]
    frames, columns = read_log(path), read_log(path, frames=False)
    assert frames.types == columns.types and frames.counts() == columns.counts()
    for name in frames.types:
        assert isinstance(frames.messages[name], pd.DataFrame)
        assert isinstance(columns.messages[name], dict)
        assert list(columns.messages[name]) == [str(c) for c in frames.messages[name].columns]
        expected = frames.columns(name)
        for col, values in columns.columns(name).items():
            assert np.array_equal(values, expected[col], equal_nan=values.dtype.kind == "f"), (name, col)
        pd.testing.assert_frame_equal(columns.get(name), frames.get(name))


def test_an_absent_type_reads_as_an_empty_frame_or_no_columns(raw_csv):
    log = read_log(raw_csv, frames=False)
    assert list(log.get("ATTITUDE").columns) == ["timestamp"] and len(log.get("ATTITUDE")) == 0
    assert log.columns("ATTITUDE") is None and "ATTITUDE" not in log
