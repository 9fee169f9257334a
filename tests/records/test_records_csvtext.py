"""The CSV text of an export is Python's `str()` of each value (what mavlogdump prints), with and without
pyarrow, byte for byte."""

from __future__ import annotations

import csv
import io
import sys

import numpy as np
import pytest
from records_ref import expand, pymavlink_dataflash, pymavlink_tlog

from benchtool.records import csvtext
from benchtool.records.export import export
from benchtool.records.logdata import read_log


def _awkward_doubles() -> np.ndarray:
    rng = np.random.default_rng(3)
    bits = rng.integers(0, 2**63, 20000, dtype=np.uint64) * np.uint64(2) + rng.integers(0, 2, 20000).astype(
        np.uint64)
    edges = [0.0, -0.0, 1.0, -1.0, 1e-4, 9.999999999999999e-05, 1e-5, 1e10, 9999999999.5, 10000000000.5,
             1e15, 1e16, 9999999999999998.0, 2.0**53 + 2, 5e-324, 1.7976931348623157e308, np.nan, -np.nan,
             np.inf, -np.inf, 0.1, 100.0, 12345.678]
    return np.concatenate([
        bits.view(np.float64),  # every exponent, NaN payloads, subnormals
        rng.normal(size=20000) * 10.0 ** rng.integers(-12, 20, 20000),
        rng.normal(size=20000).astype(np.float32).astype(np.float64) * 10.0 ** rng.integers(-6, 12, 20000),
        np.round(rng.normal(size=5000) * 1e6), np.array(edges),
    ])


def _csv_module_text(cols: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(cols))
    for row in zip(*(c.tolist() for c in cols.values())):
        writer.writerow([str(v) for v in row])
    return buf.getvalue()


def test_float_text_is_python_repr():
    pytest.importorskip("pyarrow")
    x = _awkward_doubles()
    got = csvtext.float_text(x).to_pylist()
    want = list(map(repr, x.tolist()))
    assert [(w, g) for w, g in zip(want, got) if w != g][:5] == []


@pytest.mark.parametrize("arrow", [True, False])
def test_file_equals_the_csv_module_writing_str_of_each_value(arrow, tmp_path, monkeypatch):
    if arrow:
        pytest.importorskip("pyarrow")
        monkeypatch.setattr(csvtext, "ARROW_MIN_VALUES", 0)  # a small table, written the big tables' way
    else:
        monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if pyarrow were not installed
    monkeypatch.setattr(csvtext, "_CHUNK_ROWS", 1000)  # several chunks
    x = _awkward_doubles()[:3000]
    clean = np.random.default_rng(4).uniform(-1000, 1000, x.size)  # arrow writes these as numbers
    cols = {
        "timestamp": x,
        "clean": clean,
        "u16": np.arange(x.size, dtype=np.uint16) * np.uint16(23),
        "i8": (np.arange(x.size) % 256 - 128).astype(np.int8),
        "i16": (np.arange(x.size) * 37 % 65536 - 32768).astype(np.int16),
        "i64": (np.arange(x.size, dtype=np.int64) - 1000) * 10**15,
        "text": np.array(["a,b", 'say "hi"', "plain", "two\nlines", "", "cr\r"] * 500, dtype=object),
    }
    path = tmp_path / "t.csv"
    csvtext.write_csv(cols, path)
    assert path.read_bytes().decode() == _csv_module_text(cols)
    empty = {k: v[:0] for k, v in cols.items()}
    csvtext.write_csv(empty, path)
    assert path.read_text() == "timestamp,clean,u16,i8,i16,i64,text\n"
    no_quotes = {k: v for k, v in cols.items() if k != "text"}  # arrow's writer writes every row
    no_quotes["plain"] = np.array(["abc", "", "two words", "µs"] * 750, dtype=object)
    csvtext.write_csv(no_quotes, path)
    assert path.read_bytes().decode() == _csv_module_text(no_quotes)


@pytest.fixture(scope="module")
def tlog_ref(all_types_tlog):
    return pymavlink_tlog(all_types_tlog)


@pytest.mark.parametrize("min_values", [0, 10**9])  # the arrow path, the Python path
def test_tlog_csv_fields_are_mavlogdumps_text(min_values, all_types_tlog, tlog_ref, tmp_path, monkeypatch):
    """mavlogdump prints str(value) of pymavlink's message fields: the CSV has the same text."""
    if min_values == 0:
        pytest.importorskip("pyarrow")
    monkeypatch.setattr(csvtext, "ARROW_MIN_VALUES", min_values)
    types = ["ATTITUDE", "SERVO_OUTPUT_RAW", "DEBUG_FLOAT_ARRAY", "GPS_RAW_INT"]
    export(read_log(all_types_tlog, types=types, frames=False), types, "csv", tmp_path)
    ref = tlog_ref
    for mtype in types:
        with open(tmp_path / f"{mtype}.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == len(ref[mtype]) > 0
        for ours, theirs in zip(rows, ref[mtype]):
            for key, value in expand(theirs).items():
                assert ours[key] == str(value), (mtype, key)


def test_dataflash_csv_fields_are_dfreaders_text(real_bin, tmp_path):
    export(read_log(real_bin, frames=False), ["ATT", "NKF1", "BAT", "GPS", "PARM"], "csv", tmp_path)
    ref = pymavlink_dataflash(real_bin)
    for mtype in ("ATT", "NKF1", "BAT", "GPS", "PARM"):
        with open(tmp_path / f"{mtype}.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == len(ref[mtype]) > 0
        for ours, theirs in zip(rows, ref[mtype]):
            for key, value in expand(theirs).items():
                if key != "timestamp":  # DFReader's is GPS-based
                    assert ours[key] == str(value), (mtype, key)
