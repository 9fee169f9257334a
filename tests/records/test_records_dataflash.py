"""The DataFlash reader against pymavlink's DFReader: the real log and a synthetic one with every format
letter, FMTU units and multipliers."""

from __future__ import annotations

import numpy as np
import pytest
from records_ref import compare_rows, make_bin, pymavlink_dataflash, pymavlink_dataflash_units

from benchtool.records import read_dataflash, read_log


@pytest.fixture(scope="module")
def real(real_bin):
    return read_dataflash(real_bin), pymavlink_dataflash(real_bin)


def test_real_log_every_type_equals_dfreader(real):
    log, ref = real
    assert set(log.messages) == set(ref)
    assert len(ref) > 40
    for mtype, rows in ref.items():
        assert compare_rows(log.get(mtype), rows) == [], mtype
    assert log.stats.packets == sum(map(len, ref.values())) == 1731
    # the file is cut part-way through a message
    assert log.stats.truncated == 1 and 0 < log.stats.skipped_bytes < 200


def test_real_log_time_params_and_scaled_types(real):
    log, ref = real
    att = log.get("ATT")
    assert (att["timestamp"] == att["TimeUS"] / 1e6).all()
    assert att["Roll"].dtype == np.float64  # 'c': int16 / 100
    assert att["Roll"].tolist() == [r["Roll"] for r in ref["ATT"]]
    assert log.params["FORMAT_VERSION"] == 13.0
    expected = {}
    for row in ref["PARM"]:
        expected[row["Name"]] = row["Value"]
    assert log.params == expected
    fmt = log.get("FMT")  # no TimeUS: the last TimeUS before it in the file, NaN before any
    assert fmt["timestamp"].isna().iloc[0]


def test_synthetic_log_every_letter_and_units_equal_dfreader(synth_bin):
    log = read_dataflash(synth_bin)
    ref = pymavlink_dataflash(synth_bin)
    for mtype, rows in ref.items():
        assert compare_rows(log.get(mtype), rows) == [], mtype
    units = pymavlink_dataflash_units(synth_bin)
    assert units["ATT"]["Roll"] == "deg" and units["ETC"]["Vdot"] == "W"
    for mtype, expected in units.items():
        got = {k: v for k, v in log.units[mtype].items() if k != "timestamp"}
        assert got == expected, mtype
    assert [f"Arr[{i}]" for i in range(32)] == [c for c in log.get("ALL1").columns if c.startswith("Arr")]
    assert log.params and all(k.startswith("ETC_P") for k in log.params)


def test_bad_format_letter_is_counted_and_skipped():
    body = make_bin(None, n=50, seed=2)
    # a FMT with an unknown letter for a new type, then a message of that type, then the log goes on
    bad_fmt = bytes([0xA3, 0x95, 0x80, 150, 8]) + b"XBAD" + b"Qy".ljust(16, b"\0") + b"A,B".ljust(64, b"\0")
    data = bad_fmt + bytes([0xA3, 0x95, 150]) + b"\0" * 5 + body
    log = read_dataflash(data)
    assert "XBAD" not in log.messages and log.stats.bad_format == 1
    # the FMT message itself is a good message; the one message of the unusable type is not returned
    assert log.stats.packets == read_dataflash(body).stats.packets + 1
    assert "XBAD" in log.get("FMT")["Name"].tolist()


def test_dispatch_by_content_and_types_filter(real_bin):
    log = read_log(real_bin, types=["ATT", "RCOU"])
    assert log.kind == "dataflash" and set(log.messages) == {"ATT", "RCOU"}
    assert log.params  # PARM is read whatever the filter
    assert set(log.units) == {"ATT", "RCOU"}
    # a type without TimeUS gets the same clock whatever else is read
    full, part = read_log(real_bin), read_log(real_bin, types=["FMT", "MSG"])
    assert part.get("FMT")["timestamp"].equals(full.get("FMT")["timestamp"])


def test_empty_or_garbage_input():
    assert read_dataflash(b"").stats.packets == 0
    rng = np.random.default_rng(0)
    junk = bytes(rng.integers(0, 256, 5000, dtype=np.uint8))
    log = read_dataflash(junk)
    assert log.stats.packets == 0 and log.stats.skipped_bytes == 5000


def test_file_object_and_bytes_sources(real_bin):
    by_path = read_dataflash(real_bin, types=["ATT"])
    with open(real_bin, "rb") as fh:
        by_file = read_log(fh, types=["ATT"])
    assert by_file.kind == "dataflash" and by_file.get("ATT").equals(by_path.get("ATT"))
    assert read_dataflash(real_bin.read_bytes(), types=["ATT"]).get("ATT").equals(by_path.get("ATT"))
