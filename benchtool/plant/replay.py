"""--replay LOG.tlog: the recorded messages, byte for byte, at their original timing.

A tlog is a sequence of (8-byte big-endian microseconds since the Unix epoch, one MAVLink frame).
The first message goes out at board time 0; message k at (t_k - t_0) / speed of wall time.
"""

from __future__ import annotations

import struct
from pathlib import Path

from benchtool.plant.errors import PlantConfigError

_V1, _V2 = 0xFE, 0xFD


def read_tlog(path: str | Path) -> list[tuple[float, bytes]]:
    """(board time in s from the first message, the raw frame) for every frame of a tlog."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PlantConfigError(f"replay log not found: {path}") from None
    except OSError as exc:
        raise PlantConfigError(f"cannot read replay log {path}: {exc.strerror}") from None
    out: list[tuple[float, bytes]] = []
    i, n = 0, len(data)
    t0: int | None = None
    while i + 9 <= n:
        (usec,) = struct.unpack_from(">Q", data, i)
        j = i + 8
        magic = data[j]
        if magic == _V1 and j + 2 <= n:
            length = 6 + data[j + 1] + 2
        elif magic == _V2 and j + 3 <= n:
            length = 10 + data[j + 1] + 2 + (13 if data[j + 2] & 0x01 else 0)
        else:
            break
        if j + length > n:
            break  # a log cut short mid-frame: keep what is whole
        if t0 is None:
            t0 = usec
        dt = (usec - t0) * 1e-6
        if dt < 0 or dt > 30 * 86400:  # not a tlog timestamp: the file is not what it claims
            break
        out.append((dt, data[j : j + length]))
        i = j + length
    if not out:
        raise PlantConfigError(f"replay log {path} holds no tlog frames (not a .tlog?)")
    if i < n and len(out) < 2:
        raise PlantConfigError(f"replay log {path} is not a tlog")
    return out
