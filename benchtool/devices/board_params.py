"""Parameters over MAVLink for `MavlinkBoard`: read, set with read-back, many at once, fetch all (a mixin,
to keep the board module small). It uses the link's receive-thread state (`benchtool.devices.board_link`):
`_cond` (notified on every message), `_params` (name -> (value, type, receipt count)), `_param_index`,
`_param_count`, and its `_send` / `_require` / `_wait_until`.

`set_params` and `get_params` are pipelined: every request goes out back to back, then the answers are
collected, and only the names still unanswered (or, for a set, answered with another value) are asked again:
one round trip for the lot instead of one per parameter (an accelerated plant answers between bursts of
simulation, a real board over a radio link has tens of ms of latency)."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any


class BoardError(Exception):
    """Anything the board driver could not do (no heartbeat, a rejected command, a parameter mismatch)."""


class ParamError(BoardError):
    """A parameter the board did not answer, or answered with another value than was set (`name`)."""

    def __init__(self, message: str, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


class BoardParams:
    _cond: Any
    _params: dict[str, tuple[float, int, int]]
    _param_index: dict[int, str]
    _param_count: int
    _mavlink: Any
    target_system: int
    target_component: int

    def _send(self, name: str, *args: Any) -> None:  # provided by the link
        raise NotImplementedError

    def _require(self) -> Any:  # provided by the link
        raise NotImplementedError

    def _wait_until(self, ready: Callable[[], bool], deadline: float) -> bool:  # provided by the link
        raise NotImplementedError

    def _wait_param(self, name: str, after_count: int, deadline: float) -> tuple[float, int] | None:
        with self._cond:
            if not self._wait_until(lambda: self._params.get(name, (0, 0, 0))[2] > after_count, deadline):
                return None
            p = self._params[name]
            return p[0], p[1]

    def _param_receipts(self, name: str) -> int:
        with self._cond:
            p = self._params.get(name)
            return p[2] if p else 0

    def param_type(self, name: str, value: float) -> int:
        """MAV_PARAM_TYPE of `name`: as the board last reported it, else the board contract's, else a guess
        (an integral value of an SRn_/MOT_ parameter is an integer)."""
        mav = self._mavlink
        with self._cond:
            known = self._params.get(name)
        if known is not None:
            return known[1]
        from benchtool.protocols.board_contract import PARAMS_BY_NAME

        spec = PARAMS_BY_NAME.get(name)
        integer = spec.integer if spec else float(value).is_integer() and name.startswith(("SR", "MOT_"))
        return mav.MAV_PARAM_TYPE_INT32 if integer else mav.MAV_PARAM_TYPE_REAL32

    def wire_value(self, name: str, value: float, param_type: int | None = None) -> float:
        """The REAL32 a PARAM_SET carries for `name` = `value`, which is what the board reads back.
        ArduPilot sends integer parameters as the float of their value (not bytewise), and so do we."""
        if param_type is None:
            param_type = self.param_type(name, value)
        return _f32(round(value) if param_type != self._mavlink.MAV_PARAM_TYPE_REAL32 else value)

    def _pipelined(self, names: list[str], send: Callable[[str], None], done: Callable[[str, float], bool],
                   timeout_s: float, rounds: int) -> dict[str, float | None]:
        """Send one request per name back to back, collect each name's next PARAM_VALUE, and ask again for
        the names not `done` (unanswered, or answered wrong) for up to `rounds` rounds of timeout_s/rounds."""
        self._require()
        out: dict[str, float | None] = dict.fromkeys(names)
        todo = list(names)
        for _ in range(max(1, rounds)):
            before = {n: self._param_receipts(n) for n in todo}
            for n in todo:
                send(n)
            deadline = time.monotonic() + timeout_s / max(1, rounds)
            for n in todo:
                got = self._wait_param(n, before[n], deadline)
                if got is not None:
                    out[n] = float(got[0])
            todo = [n for n in todo if out[n] is None or not done(n, out[n])]
            if not todo:
                break
        return out

    def get_params(self, names: Iterable[str], timeout_s: float = 3.0, rounds: int = 3) -> dict[str, float]:
        """Read many parameters at once (PARAM_REQUEST_READ each, pipelined); ParamError (`name` set) for the
        first one the board never answered."""
        names = list(names)

        def send(n: str) -> None:
            self._send("param_request_read", self.target_system, self.target_component, n.encode(), -1)

        got = self._pipelined(names, send, lambda n, v: True, timeout_s, rounds)
        for n in names:
            if got[n] is None:
                raise ParamError(f"parameter {n} not answered by the board (does it exist?)", n)
        return {n: float(v) for n, v in got.items() if v is not None}

    def set_params(self, values: Mapping[str, float], timeout_s: float = 3.0, rounds: int = 3, *,
                   types: Mapping[str, int] | None = None) -> dict[str, float]:
        """Set many parameters at once: every PARAM_SET back to back, then the PARAM_VALUE each answers; a
        name unanswered or answered with another value is sent again (up to `rounds` rounds in all). Returns
        the values the board answered; ParamError (`name` set) for the first one it never acknowledged or
        still answers differently, with the same message as `set_param`. `types`: MAV_PARAM_TYPE by name,
        where `param_type`'s choice is not wanted."""
        names = list(values)
        types = {n: (types or {}).get(n) or self.param_type(n, values[n]) for n in names}
        want = {n: self.wire_value(n, values[n], types[n]) for n in names}

        def send(n: str) -> None:
            self._send("param_set", self.target_system, self.target_component, n.encode(), want[n], types[n])

        def same(n: str, got: float) -> bool:
            return math.isclose(got, want[n], rel_tol=1e-6, abs_tol=1e-9)

        got = self._pipelined(names, send, same, timeout_s, rounds)
        for n in names:
            g = got[n]
            if g is None:
                raise ParamError(f"parameter {n} not acknowledged by the board (does it exist?)", n)
            if not same(n, g):
                raise ParamError(f"parameter {n}: set {want[n]:g}, board reads back {g:g}", n)
        return {n: float(v) for n, v in got.items() if v is not None}

    def get_param(self, name: str, timeout_s: float = 2.0, retries: int = 3) -> float:
        return self.get_params([name], timeout_s, retries)[name]

    def set_param(self, name: str, value: float, timeout_s: float = 2.0, retries: int = 3,
                  param_type: int | None = None) -> float:
        """PARAM_SET then read-back from the PARAM_VALUE the board answers; ParamError on mismatch."""
        types = {name: param_type} if param_type is not None else None
        return self.set_params({name: value}, timeout_s, retries, types=types)[name]

    def fetch_all_params(self, timeout_s: float = 10.0) -> dict[str, float]:
        """PARAM_REQUEST_LIST, then re-request the missing indices one by one. `timeout_s` is how long the
        list may make no progress: ArduPilot paces the list by the link's bandwidth (its 1400 parameters
        take about 10 s at real time over USB, minutes over a telemetry radio), so a fixed deadline would
        refuse a healthy board."""
        self._require()
        with self._cond:
            self._param_index.clear()
            self._param_count = -1
        self._send("param_request_list", self.target_system, self.target_component)
        start = time.monotonic()
        last_progress, last_n, last_new = start, -1, start
        while True:
            with self._cond:
                self._cond.wait(0.1)
                count, have = self._param_count, dict(self._param_index)
            if count >= 0 and len(have) >= count:
                break
            now = time.monotonic()
            if len(have) != last_n:
                last_new = now
            if now - last_new > timeout_s:
                raise ParamError(f"parameter list incomplete: {len(have)} of {count} after "
                                 f"{now - start:.3g} s ({timeout_s:g} s without a new one)")
            if len(have) != last_n:
                last_n, last_progress = len(have), now
            elif now - last_progress > 0.5 and count > 0:
                for i in [i for i in range(count) if i not in have][:20]:
                    self._send("param_request_read", self.target_system, self.target_component, b"", i)
                last_progress = now
        with self._cond:
            return {name: float(self._params[name][0]) for name in self._param_index.values()}
