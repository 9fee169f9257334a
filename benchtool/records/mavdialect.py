"""What the tlog reader needs of pymavlink's ardupilotmega dialect, read from the dialect and kept in a cache.

Importing the dialect module (about 300 message classes and their enums) costs ~25 ms, a noticeable part
of a short `benchtool export`. The reader needs only a few attributes of each message class, so those are
written, as pymavlink has them, to a JSON file in the user's cache folder (`$BENCHTOOL_CACHE_DIR`, else
`$XDG_CACHE_HOME/benchtool`, else `~/.cache/benchtool`) and read from there while the dialect's source
file is unchanged (its path, size and modification time are the key). Nothing is copied by hand: the
cache is always made from the imported dialect, and any problem with it falls back to the dialect.
"""

from __future__ import annotations

import contextlib
import json
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

DIALECT = "pymavlink.dialects.v20.ardupilotmega"  # MAVLink 2 module: it parses MAVLink 1 packets too
CACHE_VERSION = 1
#: the attributes of a pymavlink message class the reader uses
FIELDS = ("name", "crc_extra", "size", "fieldnames", "fieldtypes", "ordered_fieldnames", "array_lengths",
          "units")


def dialect():
    """pymavlink's ardupilotmega module (imported)."""
    import importlib

    return importlib.import_module(DIALECT)


def describe(cls) -> dict[str, Any]:
    """The attributes of one pymavlink message class the reader needs, as plain JSON values."""
    return {
        "name": cls.msgname,
        "crc_extra": int(cls.crc_extra),
        "size": int(cls.unpacker.size),
        "fieldnames": list(cls.fieldnames),
        "fieldtypes": list(cls.fieldtypes),
        "ordered_fieldnames": list(cls.ordered_fieldnames),
        "array_lengths": [int(n) for n in cls.array_lengths],
        "units": dict(getattr(cls, "fieldunits_by_name", {}) or {}),
    }


def from_dialect() -> dict[int, dict[str, Any]]:
    """Every message of the dialect, id -> `describe(cls)`, straight from the imported module."""
    return {int(i): describe(cls) for i, cls in dialect().mavlink_map.items()}


def cache_dir() -> Path:
    env = os.environ.get("BENCHTOOL_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "benchtool"


def _source_key() -> dict[str, Any] | None:
    """The dialect's source file as the cache key, found without importing it."""
    import importlib.util

    try:
        spec = importlib.util.find_spec(DIALECT)
        origin = spec.origin if spec is not None else None
        if not origin:
            return None
        st = os.stat(origin)
    except (ImportError, OSError, ValueError):
        return None
    return {"version": CACHE_VERSION, "source": origin, "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _valid(messages: Any) -> bool:
    return isinstance(messages, dict) and all(
        isinstance(m, dict) and all(k in m for k in FIELDS) for m in messages.values())


@lru_cache(maxsize=1)
def messages() -> dict[int, dict[str, Any]]:
    """Every message of the dialect, id -> its attributes: from the cache when it matches the installed
    dialect, else from the dialect (and the cache rewritten)."""
    key = _source_key()
    path = cache_dir() / "ardupilotmega-v20.json"
    if key is not None:
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
            if stored.get("key") == key and _valid(stored.get("messages")):
                return {int(i): m for i, m in stored["messages"].items()}
        except (OSError, ValueError, AttributeError):
            pass
    found = from_dialect()
    if key is not None:
        _write(path, {"key": key, "messages": {str(i): m for i, m in found.items()}})
    return found


def _write(path: Path, content: dict) -> None:
    """Write the cache atomically (another process may be reading it); failures are not errors."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(content, separators=(",", ":")), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
