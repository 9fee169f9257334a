"""Stream rates as a set: ask for many message rates at once, and put back what a tool changed.

Both bench tools change the board's streams: the thrust sweep turns the fast attitude/controller streams off
to lighten the link, the step runner wants every board-contract stream at its contract rate. The rates stay so
until the board reboots, so what one tool changes it must restore for the next:

    before = read_rates(board, SWEEP_RATES)           # what the board sends now (contract rate if unknown)
    apply_rates(board, SWEEP_RATES)                   # {message: "interval" | "SR0_..." | "not set: ..."}
    try:
        ...
    finally:
        restore_rates(board, before)                  # on every exit path; bounded in time on a dead link

A rate is Hz; 0 stops a stream; None asks for the board's default rate (MAVLink's interval 0), which is how
the event message, sent with every control-loop sample and having no rate of its own, is turned on.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from typing import Any

from benchtool.devices.board_params import BoardError
from benchtool.protocols.board_contract import EVENT_MESSAGE, STREAMS

__all__ = ["CONTRACT_RATES", "apply_rates", "read_rates", "restore_rates"]

Rates = Mapping[str, "float | None"]

#: Every stream of the board contract at its contract rate, the event message on (at its default rate).
CONTRACT_RATES: dict[str, float | None] = {
    m: (None if m == EVENT_MESSAGE else hz) for m, (hz, _) in STREAMS.items()
}


def apply_rates(board: Any, rates: Rates, *, budget_s: float | None = None) -> dict[str, str]:
    """Set each message's rate (`MavlinkBoard.set_message_interval`); how each was set, or "not set: why".
    With `budget_s`, stop trying after that much wall time (the rest: "not set: out of time")."""
    out: dict[str, str] = {}
    deadline = None if budget_s is None else time.monotonic() + budget_s
    for message, hz in rates.items():
        if deadline is not None and time.monotonic() > deadline:
            out[message] = f"not set: out of time ({budget_s:g} s)"
            continue
        try:
            out[message] = board.set_message_interval(message, hz)
        except BoardError as exc:  # the rates measured afterwards decide whether that matters
            out[message] = f"not set: {exc}"
    return out


def read_rates(board: Any, messages: Iterable[str], timeout_s: float = 1.0) -> dict[str, float | None]:
    """The rate each message is sent at now, to restore later: as the board reports it
    (MAV_CMD_GET_MESSAGE_INTERVAL), else the board contract's; the event message as on (None) or off (0)."""
    messages = list(messages)
    try:
        now = board.get_message_intervals(messages, timeout_s=timeout_s)
    except BoardError:
        now = {}
    out: dict[str, float | None] = {}
    for m in messages:
        hz = now.get(m)
        if m == EVENT_MESSAGE:  # on at the control loop's rate, or off: it takes no other interval
            out[m] = 0.0 if hz == 0.0 else None
        elif hz is None:
            out[m] = CONTRACT_RATES.get(m, 0.0)
        else:
            out[m] = round(hz, 3)
    return out


def restore_rates(board: Any, rates: Rates, *, budget_s: float = 3.0, link_timeout_s: float = 2.0
                  ) -> dict[str, str]:
    """Put `rates` back (see `read_rates`); never raises (it runs on the failure paths). Skipped when the
    link has been silent for `link_timeout_s` (every request would time out), bounded by `budget_s`."""
    try:
        silent = board.heartbeat_age_wall_s
    except Exception:  # a board that never connected
        silent = float("inf")
    if silent > link_timeout_s:
        return dict.fromkeys(rates, f"not restored: the link is silent ({silent:.1f} s)")
    try:
        return apply_rates(board, rates, budget_s=budget_s)
    except Exception as exc:  # a dead connection: say so rather than mask the run's own outcome
        return dict.fromkeys(rates, f"not restored: {type(exc).__name__}: {exc}")
