"""MAVLink's X.25 checksum (CRC-16/MCRF4XX) over many packets at once, with numpy.

The CRC of one packet is a serial recurrence, so the parallelism is across packets: all packets advance
one step together. Two ideas keep it cheap:

- a 16-bit CRC fed 16 bits at a time needs no shift-out: after two bytes the state is a function of
  (state XOR the two bytes as a little-endian word) alone, so one lookup in a 65536-entry table
  (`_T2`) consumes two bytes;
- packets are sorted by length, longest first, so the packets still running at step j are a prefix of
  the arrays and each step is a few slices, with no masks; a length with many packets is done in blocks
  of _BLOCK packets, whose transposed word matrix stays in the CPU's cache through all the steps.

Words are read through uint16 views of the buffer, one for packets starting at even offsets and one for
odd offsets, so nothing the size of the log is copied.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=1)
def _tables() -> tuple[np.ndarray, np.ndarray]:
    t1 = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        t1 = np.where(t1 & 1, (t1 >> 1) ^ 0x8408, t1 >> 1)
    t1 = t1.astype(np.uint16)
    v = np.arange(65536, dtype=np.uint32)
    v = (v >> 8) ^ t1[v & 0xFF]
    v = (v >> 8) ^ t1[v & 0xFF]
    return t1, v.astype(np.uint16)


def x25_bytes(data: bytes, crc: int = 0xFFFF) -> int:
    """The checksum of one byte string (reference implementation, used by the tests)."""
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def x25_many(buf: np.ndarray, start: np.ndarray, length: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """CRC of `buf[start[i] : start[i] + length[i]]` followed by the one byte `extra[i]`, for every i.

    `buf` is a uint8 array with at least one byte beyond every `start + length` (callers pad it).
    Returns uint16 checksums in the order of `start`.
    """
    start = np.asarray(start, dtype=np.int64)
    length = np.asarray(length, dtype=np.int64)
    extra = np.asarray(extra, dtype=np.uint16)
    out = np.empty(start.size, dtype=np.uint16)
    if start.size == 0:
        return out
    if buf.size % 2 == 0:  # both views below need an even number of bytes
        reach = int((start + length).max()) + 1  # the last word read ends here
        buf = buf[:-1] if reach <= buf.size - 1 else np.concatenate([buf, np.zeros(1, np.uint8)])
    # big groups of one length: contiguous, transposed word matrices (cache-friendly, 2 numpy ops a step)
    # each length's packets, a contiguous run (16-bit keys: numpy's stable sort is a radix sort then)
    by_length = np.argsort(length.astype(np.uint16) if length.max() < 1 << 16 else length, kind="stable")
    ordered = length[by_length]
    first = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    lengths, counts = ordered[first], np.diff(np.r_[first, ordered.size])
    rest = np.ones(start.size, dtype=bool)
    for n_len, i, count in zip(lengths.tolist(), first.tolist(), counts.tolist()):
        if count >= _GROUP_MIN:
            sel = by_length[i : i + count]
            for b in range(0, count, _BLOCK):  # a block's word matrix stays in the CPU's cache
                part = sel[b : b + _BLOCK]
                out[part] = _run_group(buf, start[part], n_len, extra[part])
            rest[sel] = False
    # the rest (a few odd lengths: false starts, corrupt data): all lengths at once, longest first
    views = (buf[: buf.size - 1].view("<u2"), buf[1:].view("<u2"))
    for parity in (0, 1):
        sel = np.flatnonzero(rest & ((start & 1) == parity))
        if sel.size:
            out[sel] = _run(views[parity], start[sel] >> 1, length[sel], extra[sel])
    return out


_GROUP_MIN = 256
_BLOCK = 1 << 15  # packets per word matrix: ~1.5 MB for a 46-byte packet, 20-30 % faster than one matrix


def _run_group(buf: np.ndarray, start: np.ndarray, n_len: int, extra: np.ndarray) -> np.ndarray:
    """Packets of one length: gather them into a (count, length + 1) matrix, the extra byte last."""
    t1, t2 = _tables()
    width = n_len + 1
    items = np.ndarray((buf.size - width + 1,), dtype=np.dtype((np.void, width)), buffer=buf, strides=(1,))
    rows = items[start].view(np.uint8).reshape(-1, width)  # a copy: one gather of width-byte items
    rows[:, n_len] = extra
    pairs = width // 2
    words = np.ascontiguousarray(rows[:, : 2 * pairs].view("<u2").T)  # (pairs, count), row j = word j
    crc = np.full(start.size, 0xFFFF, dtype=np.uint16)
    step = np.empty_like(crc)
    for j in range(pairs):
        np.bitwise_xor(crc, words[j], out=step)
        np.take(t2, step, out=crc)
    if width % 2:
        crc = (crc >> 8) ^ t1[(crc ^ rows[:, n_len]) & 0xFF]
    return crc


def _run(words: np.ndarray, word_start: np.ndarray, length: np.ndarray, extra: np.ndarray) -> np.ndarray:
    t1, t2 = _tables()
    order = np.argsort(-length, kind="stable")
    ws = word_start[order]
    n_len = length[order]
    ext = extra[order]
    crc = np.full(ws.size, 0xFFFF, dtype=np.uint16)
    neg = -n_len  # ascending, for searchsorted

    def count_at_least(k: int) -> int:
        return int(np.searchsorted(neg, -k, side="right"))

    max_len = int(n_len[0])
    for j in range(max_len // 2 + 1):
        c_full = count_at_least(2 * j + 2)  # two data bytes this step
        c_odd = count_at_least(2 * j + 1)  # one data byte then the extra byte
        c_even = count_at_least(2 * j)  # only the extra byte is left
        if c_full:
            crc[:c_full] = t2[crc[:c_full] ^ words[ws[:c_full] + j]]
        if c_odd > c_full:
            sl = slice(c_full, c_odd)
            w = (words[ws[sl] + j] & 0x00FF) | (ext[sl] << 8)
            crc[sl] = t2[crc[sl] ^ w]
        if c_even > c_odd:
            sl = slice(c_odd, c_even)
            c = crc[sl]
            crc[sl] = (c >> 8) ^ t1[(c ^ ext[sl]) & 0xFF]
    out = np.empty_like(crc)
    out[order] = crc
    return out
