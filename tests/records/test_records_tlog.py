"""The tlog reader against pymavlink's mavutil reading of tlogs written by pymavlink's encoder."""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import pytest
from records_ref import compare_rows, make_tlog, pymavlink_tlog

from benchtool.records import read_log, read_tlog
from benchtool.records.x25 import x25_bytes


@pytest.fixture(scope="module")
def ref(all_types_tlog):
    return pymavlink_tlog(all_types_tlog)


@pytest.fixture(scope="module")
def log(all_types_tlog):
    return read_tlog(all_types_tlog)


def test_every_message_type_equals_pymavlink(ref, log):
    assert len(ref) > 250  # the generator covers (nearly) the whole dialect
    assert set(log.messages) == set(ref)
    for mtype, rows in ref.items():
        assert compare_rows(log.get(mtype), rows) == [], mtype
    assert log.stats.packets == sum(map(len, ref.values())) == 2500
    assert log.stats.bad_crc == log.stats.skipped_bytes == log.stats.truncated == 0


def test_columns_time_fields_arrays_and_sources(log):
    frame = log.get("DEBUG_FLOAT_ARRAY")
    assert list(frame.columns[:4]) == ["timestamp", "time_usec", "name", "array_id"]
    assert [f"data[{i}]" for i in range(58)] == list(frame.columns[4:62])
    assert list(frame.columns[-2:]) == ["srcSystem", "srcComponent"]
    assert frame["data[57]"].dtype == np.float64
    assert set(frame["srcSystem"]) <= {1, 2}
    assert log.units["ATTITUDE"]["roll"] == "rad" and log.units["ATTITUDE"]["timestamp"] == "s"
    # a message field named like our time column keeps its value under msg_timestamp
    assert "msg_timestamp" in log.get("FOLLOW_TARGET").columns
    assert log.get("NO_SUCH_TYPE").empty


def test_params_last_value_wins(ref, log):
    expected = {}
    for row in ref["PARAM_VALUE"]:
        expected[row["param_id"]] = row["param_value"]
    assert log.params == expected


def _packet(mav, msg, t_us, **kw) -> bytes:
    return struct.pack(">Q", t_us) + msg.pack(mav, **kw)


def test_truncated_payload_zero_extended_and_signed_packets():
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, srcSystem=7, srcComponent=3)
    mav.signing.secret_key = b"k" * 32
    mav.signing.sign_outgoing = True
    msg = m.MAVLink_servo_output_raw_message(123, 0, 1500, 0, 0, 0, 0, 0, 0, 0)
    data = _packet(mav, msg, 1_000_000)
    assert data[8 + 1] < msg.unpacker.size  # MAVLink 2 dropped the trailing zeros
    assert data[8 + 2] & 1  # signed
    out = read_tlog(io.BytesIO(data))
    frame = out.get("SERVO_OUTPUT_RAW")
    assert frame["servo1_raw"].tolist() == [1500] and frame["servo16_raw"].tolist() == [0]
    assert frame["timestamp"].tolist() == [1.0] and frame["srcSystem"].tolist() == [7]


def test_bad_checksum_unknown_id_and_truncation_are_counted_not_raised():
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    good = [_packet(mav, m.MAVLink_attitude_message(i, 0.1 * i, 0, 0, 0, 0, 0), 10_000 + i) for i in range(5)]
    bad = bytearray(good[2])
    bad[-3] ^= 0xFF  # payload byte: checksum no longer matches
    # an id the dialect does not define (msgid 0xABCDEF), properly framed with some checksum
    hdr = bytes([0xFD, 2, 0, 0, 9, 1, 1, 0xEF, 0xCD, 0xAB]) + b"\x01\x02"
    unknown = struct.pack(">Q", 5) + hdr + struct.pack("<H", x25_bytes(hdr[1:]))
    data = good[0] + good[1] + bytes(bad) + unknown + good[3] + good[4][:-5]
    log = read_tlog(data)
    assert log.get("ATTITUDE")["time_boot_ms"].tolist() == [0, 1, 3]
    assert log.stats.bad_crc == 1 and log.stats.unknown_ids == 1 and log.stats.truncated == 1
    assert log.stats["bad_crc"] == 1 and log.stats.get("nope", -1) == -1
    assert log.stats.skipped_bytes == len(bad) + len(unknown) + len(good[4]) - 5


def test_sources_path_file_object_bytes_and_types_filter(all_types_tlog):
    by_path = read_tlog(all_types_tlog, types=["ATTITUDE", "SERVO_OUTPUT_RAW"])
    assert set(by_path.messages) == {"ATTITUDE", "SERVO_OUTPUT_RAW"}
    assert by_path.params  # parameters describe the whole log whatever the filter
    with open(all_types_tlog, "rb") as fh:
        by_file = read_tlog(fh, types=["ATTITUDE"])
    assert by_file.get("ATTITUDE").equals(by_path.get("ATTITUDE"))
    dispatched = read_log(all_types_tlog, types=["ATTITUDE"])
    assert dispatched.kind == "tlog" and dispatched.get("ATTITUDE").equals(by_path.get("ATTITUDE"))


def test_several_systems_split_by_srcsystem():
    data = make_tlog(None, n=400, seed=3, msg_names=["ATTITUDE", "HEARTBEAT"], systems=(1, 2, 3))
    frame = read_tlog(data).get("ATTITUDE")
    parts = {s: len(g) for s, g in frame.groupby("srcSystem")}
    assert set(parts) == {1, 2, 3} and sum(parts.values()) == len(frame)


def test_dialect_cache_holds_what_the_dialect_has(tmp_path, monkeypatch):
    from benchtool.records import mavdialect

    monkeypatch.setenv("BENCHTOOL_CACHE_DIR", str(tmp_path))
    path = tmp_path / "ardupilotmega-v20.json"
    expected = mavdialect.from_dialect()
    assert len(expected) > 250 and expected[30]["name"] == "ATTITUDE"
    try:
        mavdialect.messages.cache_clear()
        assert mavdialect.messages() == expected  # no cache yet: the dialect's, and the cache written
        assert path.is_file()
        mavdialect.messages.cache_clear()
        assert mavdialect.messages() == expected  # read back from the cache
        stored = json.loads(path.read_text())
        stored["key"]["size"] += 1  # the dialect changed since: the cache is not used
        stored["messages"]["30"]["crc_extra"] = 1
        path.write_text(json.dumps(stored))
        mavdialect.messages.cache_clear()
        assert mavdialect.messages() == expected
        path.write_text("{not json")
        mavdialect.messages.cache_clear()
        assert mavdialect.messages() == expected
        assert json.loads(path.read_text())["messages"]["30"] == expected[30]  # rewritten
    finally:
        mavdialect.messages.cache_clear()


def test_a_big_file_is_mapped_and_reads_as_its_bytes_do(all_types_tlog, tmp_path):
    import mmap

    from benchtool.records.logbytes import _MAP_MIN, load_mapped

    one = all_types_tlog.read_bytes()
    big = (one * (_MAP_MIN // len(one) + 2))[:-7]  # over the mapping threshold, cut in the last packet
    path = tmp_path / "big.tlog"
    path.write_bytes(big)
    assert isinstance(load_mapped(path).base.obj, mmap.mmap)  # a memoryview of the mapping
    for types in (None, ["ATTITUDE", "SERVO_OUTPUT_RAW"]):
        mapped, read = read_tlog(path, types=types), read_tlog(big, types=types)
        assert mapped.stats.as_dict() == read.stats.as_dict()
        assert mapped.stats.truncated == 1
        assert set(mapped.messages) == set(read.messages)
        for t in read.messages:
            assert mapped.get(t).equals(read.get(t)), t
    copies, per_copy = len(big) // len(one) + 1, read_tlog(one).counts()["ATTITUDE"]
    assert read_tlog(path).counts()["ATTITUDE"] in (copies * per_copy, copies * per_copy - 1)  # last one cut
