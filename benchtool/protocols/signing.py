"""MAVLink 2 signing keys as an operator types them, the same on both ends of a link (the host's board
driver and the replay plant): 64 hex digits are the key itself; anything else is a passphrase whose SHA-256
is the key (MAVProxy's convention)."""

from __future__ import annotations

import hashlib

__all__ = ["signing_key_bytes"]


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
