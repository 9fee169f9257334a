"""A log's bytes: read, padded or memory-mapped as uint8 arrays, searched and gathered in bulk.

What the binary readers (tlog, DataFlash) share below the decoding; it knows nothing of messages.
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path

import numpy as np

from benchtool.records.logtypes import LogReadError, Source


def source_name(source: Source) -> str:
    if isinstance(source, str | os.PathLike):
        return os.fspath(source)
    return str(getattr(source, "name", "<bytes>" if isinstance(source, bytes | bytearray) else "<stream>"))


def _log_path(source: str | os.PathLike) -> Path:
    """The path of a log file; LogReadError for a folder (open() would say only "Is a directory")."""
    path = Path(source)
    if path.is_dir():
        raise LogReadError(f"{path} is a directory, not a log")
    return path


def load_bytes(source: Source) -> np.ndarray:
    """The whole source as a read-only uint8 array (a path, a binary file object or bytes)."""
    if isinstance(source, bytes | bytearray | memoryview):
        return np.frombuffer(source, dtype=np.uint8)
    if isinstance(source, str | os.PathLike):
        path = _log_path(source)
        with open(path, "rb") as fh:
            return np.frombuffer(fh.read(), dtype=np.uint8)
    if hasattr(source, "read"):
        data = source.read()
        if isinstance(data, str):
            raise LogReadError("file object is in text mode; open the log with 'rb'")
        return np.frombuffer(bytes(data), dtype=np.uint8)
    raise LogReadError(f"cannot read a log from a {type(source).__name__}")


_CHUNK = 1 << 18  # bytes scanned per step: the temporaries stay in cache and are reused


def find_bytes(data: np.ndarray, first: int, second: int | None = None, *, span: int = 1) -> np.ndarray:
    """Offsets i where data[i] is in [first, first + span) (and data[i + 1] == second, if given),
    scanned in cache-sized chunks: 5x less work than one whole-file expression, whose 40 MB temporaries
    are fresh memory every time."""
    n = data.size
    tmp = np.empty(_CHUNK, np.uint8)
    hit = np.empty(_CHUNK, bool)
    nxt = np.empty(_CHUNK, bool)
    out = []
    for s in range(0, n, _CHUNK):
        chunk = data[s : s + _CHUNK]
        k = chunk.size
        np.subtract(chunk, np.uint8(first), out=tmp[:k])
        np.less(tmp[:k], span, out=hit[:k])
        if second is not None:
            follow = data[s + 1 : s + k + 1]
            np.equal(follow, second, out=nxt[: follow.size])
            if follow.size < k:  # the last byte has no successor
                nxt[follow.size : k] = False
            hit[:k] &= nxt[:k]
        found = np.flatnonzero(hit[:k])
        if found.size:
            out.append(found + s)
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def _zeroed(size: int) -> np.ndarray:
    """A zeroed byte buffer; a big one on transparent huge pages where the kernel offers them (a 40 MB
    log is then 20 page faults, not 10,000)."""
    if size >= 1 << 23 and hasattr(mmap, "MADV_HUGEPAGE"):
        try:
            region = mmap.mmap(-1, size)
            region.madvise(mmap.MADV_HUGEPAGE)
            return np.frombuffer(region, dtype=np.uint8)
        except (OSError, ValueError):
            pass
    return np.zeros(size, dtype=np.uint8)


def load_padded(source: Source, pad: int) -> tuple[np.ndarray, int]:
    """The source's bytes followed by `pad` or `pad + 1` zero bytes (an odd total, for x25's word views),
    read straight into one buffer; and the number of real bytes."""
    if isinstance(source, np.ndarray):
        n = source.size
        buf = np.zeros(n + pad + (n + pad + 1) % 2, dtype=np.uint8)
        buf[:n] = source
        return buf, n
    if isinstance(source, str | os.PathLike):
        path = _log_path(source)
        with open(path, "rb") as fh:
            n = os.fstat(fh.fileno()).st_size
            buf = _zeroed(n + pad + (n + pad + 1) % 2)
            got = fh.readinto(memoryview(buf)[:n])
        if got == n:
            return buf, n
        return load_padded(buf[:got].copy(), pad)  # the file shrank while being read
    return load_padded(load_bytes(source), pad)


_MAP_MIN = 1 << 20  # smaller files are simply read


def load_mapped(source: Source) -> np.ndarray:
    """The source's bytes as a read-only uint8 array, without padding. A big file is memory-mapped
    (MAP_POPULATE: the page cache's pages are mapped in one call, nothing is copied); other sources are
    read as `load_bytes` reads them. Gathers past the end go through `gather_rows`."""
    if isinstance(source, np.ndarray):
        return source
    if isinstance(source, str | os.PathLike):
        path = _log_path(source)
        with open(path, "rb") as fh:
            n = os.fstat(fh.fileno()).st_size
            populate = getattr(mmap, "MAP_POPULATE", 0)
            if n >= _MAP_MIN and hasattr(mmap, "MAP_SHARED"):
                try:
                    region = mmap.mmap(fh.fileno(), n, flags=mmap.MAP_SHARED | populate, prot=mmap.PROT_READ)
                    return np.frombuffer(region, dtype=np.uint8)
                except (OSError, ValueError):  # a file system without mmap, a file shrunk meanwhile
                    pass
            return np.frombuffer(fh.read(), dtype=np.uint8)
    return load_bytes(source)


def gather_rows(data: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """`data[s : s + width]` for every s in `starts` (0 <= s <= data.size), zero-filled past the end:
    a (len(starts), width) uint8 copy. One gather of `width`-byte items (a void view with a one-byte
    stride), cheaper than indexing a sliding window view row by row."""
    n = data.size
    starts = np.asarray(starts, dtype=np.int64)
    out = np.empty((starts.size, width), dtype=np.uint8)
    if starts.size == 0:
        return out
    limit = n - width  # starts up to here lie wholly inside the data
    inside = starts <= limit
    all_inside = bool(inside.all())
    if limit >= 0:
        items = np.ndarray((limit + 1,), dtype=np.dtype((np.void, width)), buffer=data, strides=(1,))
        if all_inside:
            out.view(items.dtype).reshape(-1)[:] = items[starts]
            return out
        out[inside] = items[starts[inside]].view(np.uint8).reshape(-1, width)
    base = max(0, limit)  # the last bytes, padded with zeros, for the rows that run past the end
    tail = np.zeros(n - base + width, dtype=np.uint8)
    tail[: n - base] = data[base:]
    rest = ~inside
    out[rest] = np.lib.stride_tricks.sliding_window_view(tail, width)[starts[rest] - base]
    return out
