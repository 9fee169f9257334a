"""MAVLink 2 signing keys as an operator types them, the same on both ends of a link (the host's board
driver and the replay plant): 64 hex digits are the key itself; anything else is a passphrase whose SHA-256
is the key (MAVProxy's convention); and the replay rule both ends apply to incoming signed frames."""

from __future__ import annotations

import hashlib

__all__ = ["SystemComponentStreams", "signing_key_bytes"]


def signing_key_bytes(text: str) -> bytes:
    """The 32-byte signing key for `text`; ValueError if it is empty."""
    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    if not t:
        raise ValueError("--signing-key is empty")
    return hashlib.sha256(t.encode()).digest()


class SystemComponentStreams(dict):
    """A replacement for pymavlink's signing stream table (`MAVLinkSigning.stream_timestamps`, keyed (link id,
    system, component)) that keeps one timestamp per (system, component): a signed frame must be newer than
    the last one of its sender whatever its link id (MAVLink 2 signing's replay rule, applied across links:
    the plant shares one table between all its connections, the host's driver uses one for its link)."""

    def __contains__(self, key: object) -> bool:
        return super().__contains__(key[1:] if isinstance(key, tuple) else key)

    def __getitem__(self, key):
        return super().__getitem__(key[1:])

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key[1:], value)
