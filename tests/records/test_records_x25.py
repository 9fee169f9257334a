"""The vectorised X.25 checksum against pymavlink's own, and MAVLink's check string."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20.ardupilotmega import x25crc

from benchtool.records.x25 import x25_bytes, x25_many


def test_check_value_of_the_crc16_mcrf4xx_catalogue():
    # CRC-16/MCRF4XX check value for "123456789" (no extra byte: check the reference implementation)
    assert x25_bytes(b"123456789") == 0x6F91
    assert x25crc(b"123456789").crc == 0x6F91


def test_many_equals_pymavlink_for_all_lengths_and_both_parities():
    rng = np.random.default_rng(7)
    buf = rng.integers(0, 256, 4001, dtype=np.uint8)
    start = rng.integers(0, 3600, 1500)
    length = np.concatenate([np.arange(300), rng.integers(0, 300, 1200)])
    extra = rng.integers(0, 256, 1500)
    got = x25_many(buf, start, length, extra)
    for s, n, e, c in zip(start, length, extra, got):
        assert c == x25crc(bytes(buf[s : s + n]) + bytes([e])).crc


def test_many_on_even_sized_buffer_and_empty_input():
    buf = np.frombuffer(b"\x01\x02\x03\x04", dtype=np.uint8)
    assert x25_many(buf, np.array([1]), np.array([3]), np.array([9]))[0] == x25crc(b"\x02\x03\x04\x09").crc
    assert x25_many(buf, np.array([], int), np.array([], int), np.array([], int)).size == 0


def test_many_with_large_same_length_groups_takes_the_grouped_path():
    from benchtool.records import x25

    rng = np.random.default_rng(9)
    buf = rng.integers(0, 256, 60_001, dtype=np.uint8)
    start = rng.integers(0, 59_000, 3 * x25._GROUP_MIN)
    length = rng.choice([37, 38, 270], start.size)  # odd and even widths, each group big enough
    extra = rng.integers(0, 256, start.size)
    got = x25_many(buf, start, length, extra)
    for s, n, e, c in zip(start, length, extra, got):
        assert c == x25crc(bytes(buf[s : s + n]) + bytes([e])).crc


def test_find_bytes_chunked_scan_equals_whole_file_expression():
    from benchtool.records.logbytes import _CHUNK, find_bytes

    rng = np.random.default_rng(0)
    for n in (0, 1, 2, 1000, _CHUNK + 1, 3 * _CHUNK):
        data = rng.integers(0, 256, n, dtype=np.uint8)
        if n >= 2:
            data[-2:] = [0xA3, 0x95]  # a pair across nothing: at the very end
        if n > _CHUNK:
            data[_CHUNK - 1 : _CHUNK + 1] = [0xA3, 0x95]  # a pair across a chunk boundary
        assert np.array_equal(find_bytes(data, 0xFD, span=2), np.flatnonzero((data == 0xFD) | (data == 0xFE)))
        pairs = np.flatnonzero((data[:-1] == 0xA3) & (data[1:] == 0x95)) if n > 1 else np.zeros(0, int)
        assert np.array_equal(find_bytes(data, 0xA3, 0x95), pairs)


def test_gather_rows_zero_fills_past_the_end():
    from benchtool.records.logbytes import gather_rows

    rng = np.random.default_rng(1)
    for n, width in ((0, 4), (3, 10), (50, 10), (50, 1), (1000, 37)):
        data = rng.integers(0, 256, n, dtype=np.uint8)
        padded = np.concatenate([data, np.zeros(width, np.uint8)])
        starts = np.concatenate([rng.integers(0, n + 1, 40), [n, max(n - width, 0)]]) if n else np.array([0])
        got = gather_rows(data, starts, width)
        assert got.shape == (starts.size, width)
        for s, row in zip(starts.tolist(), got):
            assert bytes(row) == bytes(padded[s : s + width])


def test_x25_many_on_an_unpadded_even_buffer_reads_nothing_past_the_end():
    # the last packet's checksummed bytes end two bytes before the end (its CRC follows)
    rng = np.random.default_rng(2)
    buf = rng.integers(0, 256, 600, dtype=np.uint8)
    start = np.array([1, 300, 597 - 40])
    length = np.array([40, 41, 40])
    extra = np.array([5, 6, 7])
    got = x25_many(buf, start, length, extra)
    for s, n, e, c in zip(start, length, extra, got):
        assert c == x25crc(bytes(buf[s : s + n]) + bytes([e])).crc


def test_a_group_larger_than_a_block_is_done_block_by_block(monkeypatch):
    from benchtool.records import x25

    monkeypatch.setattr(x25, "_BLOCK", 300)  # several blocks and a partial last one
    rng = np.random.default_rng(10)
    buf = rng.integers(0, 256, 20_001, dtype=np.uint8)
    start = rng.integers(0, 19_900, 1000)
    length = np.full(start.size, 41)
    extra = rng.integers(0, 256, start.size)
    got = x25_many(buf, start, length, extra)
    for s, n, e, c in zip(start, length, extra, got):
        assert c == x25crc(bytes(buf[s : s + n]) + bytes([e])).crc
