"""Parameters over MAVLink for `MavlinkBoard`: read, set with read-back, fetch all (a mixin, to keep the
board module small). It uses the board's receive-thread state: `_cond` (notified on every message), `_params`
(name -> (value, type, receipt count)), `_param_index`, `_param_count`, and its `_send`/`_require`."""

from __future__ import annotations

import math
import struct
import time
from typing import Any


class BoardError(Exception):
    """Anything the board driver could not do (no heartbeat, a rejected command, a parameter mismatch)."""


class ParamError(BoardError):
    """A parameter the board did not answer, or answered with another value than was set."""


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

    def _send(self, name: str, *args: Any) -> None:  # provided by the board
        raise NotImplementedError

    def _require(self) -> Any:  # provided by the board
        raise NotImplementedError

    def _wait_param(self, name: str, after_count: int, deadline: float) -> tuple[float, int] | None:
        with self._cond:
            while True:
                p = self._params.get(name)
                if p is not None and p[2] > after_count:
                    return p[0], p[1]
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.1))

    def _param_receipts(self, name: str) -> int:
        with self._cond:
            p = self._params.get(name)
            return p[2] if p else 0

    def get_param(self, name: str, timeout_s: float = 2.0, retries: int = 3) -> float:
        self._require()
        for _ in range(retries):
            n = self._param_receipts(name)
            self._send("param_request_read", self.target_system, self.target_component, name.encode(), -1)
            got = self._wait_param(name, n, time.monotonic() + timeout_s / retries)
            if got is not None:
                return float(got[0])
        raise ParamError(f"parameter {name} not answered by the board (does it exist?)")

    def set_param(self, name: str, value: float, timeout_s: float = 2.0, retries: int = 3,
                  param_type: int | None = None) -> float:
        """PARAM_SET then read-back from the PARAM_VALUE the board answers; ParamError on mismatch."""
        self._require()
        mav = self._mavlink
        if param_type is None:
            with self._cond:
                known = self._params.get(name)
            if known is not None:
                param_type = known[1]
            else:
                from benchtool.protocols.board_contract import PARAMS_BY_NAME

                spec = PARAMS_BY_NAME.get(name)
                guess = float(value).is_integer() and name.startswith(("SR", "MOT_"))
                integer = spec.integer if spec else guess
                param_type = mav.MAV_PARAM_TYPE_INT32 if integer else mav.MAV_PARAM_TYPE_REAL32
        # ArduPilot sends integer parameters as the float of their value (not bytewise), and so do we.
        want = _f32(round(value) if param_type != mav.MAV_PARAM_TYPE_REAL32 else value)
        got: tuple[float, int] | None = None
        for _ in range(retries):
            n = self._param_receipts(name)
            self._send("param_set", self.target_system, self.target_component, name.encode(), want,
                       param_type)
            got = self._wait_param(name, n, time.monotonic() + timeout_s / retries)
            if got is not None and math.isclose(got[0], want, rel_tol=1e-6, abs_tol=1e-9):
                return float(got[0])
        if got is None:
            raise ParamError(f"parameter {name} not acknowledged by the board (does it exist?)")
        raise ParamError(f"parameter {name}: set {want:g}, board reads back {got[0]:g}")

    def fetch_all_params(self, timeout_s: float = 10.0) -> dict[str, float]:
        """PARAM_REQUEST_LIST, then re-request the missing indices one by one."""
        self._require()
        with self._cond:
            self._param_index.clear()
            self._param_count = -1
        self._send("param_request_list", self.target_system, self.target_component)
        deadline = time.monotonic() + timeout_s
        last_progress, last_n = time.monotonic(), -1
        while True:
            with self._cond:
                self._cond.wait(0.1)
                count, have = self._param_count, dict(self._param_index)
            if count >= 0 and len(have) >= count:
                break
            now = time.monotonic()
            if now > deadline:
                raise ParamError(f"parameter list incomplete: {len(have)} of {count} after {timeout_s:g} s")
            if len(have) != last_n:
                last_n, last_progress = len(have), now
            elif now - last_progress > 0.5 and count > 0:
                for i in [i for i in range(count) if i not in have][:20]:
                    self._send("param_request_read", self.target_system, self.target_component, b"", i)
                last_progress = now
        with self._cond:
            return {name: float(self._params[name][0]) for name in self._param_index.values()}
