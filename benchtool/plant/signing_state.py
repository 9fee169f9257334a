"""The incoming MAVLink 2 signing state the plant's links share (MAVLink 2's replay rule across connections).

pymavlink keeps one signing state per parser, so a frame recorded on one TCP connection is accepted again on
another (a new parser has never seen its stream). The board gives every link's parser this one state instead:
a signed frame must carry a timestamp newer than the last one seen from its (system, component), whatever the
link or link id, and a new stream more than a minute behind the plant's clock is refused.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.protocols.signing import SystemComponentStreams

__all__ = ["shared_signing_state"]

#: MAVLink 2 signing timestamps count 10 us units since 2015-01-01 00:00 UTC
_EPOCH_2015_S = 1420070400


def shared_signing_state(key: bytes | None) -> mavlink.MAVLinkSigning | None:
    """The incoming signing state every link's parser shares (None without a key). Unsigned frames pass the
    parser and are judged (ignored) by `Board.handle`; so do frames whose signature or timestamp fails."""
    if key is None:
        return None
    st = mavlink.MAVLinkSigning()
    st.secret_key = key
    st.allow_unsigned_callback = lambda mav, msg_id: True  # judged in handle()
    st.stream_timestamps = SystemComponentStreams()
    # a new stream more than a minute older than now is a replay (pymavlink's rule, against the wall clock)
    st.timestamp = int((time.time() - _EPOCH_2015_S) * 100000)
    return st
