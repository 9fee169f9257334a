"""Record a tlog of +-45 degree roll steps on the replay plant with plain pymavlink (a test helper)."""

from __future__ import annotations

import math
import time
from pathlib import Path

from pymavlink import mavutil

M = mavutil.mavlink


def _quat(roll: float) -> list[float]:
    return [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]


def record_steps(url: str, tlog: Path, *, steps: int = 6, hold_ms: int = 3000,
                 timeout_s: float = 60.0) -> None:
    """Arm, alternate the roll reference between -45 and +45 degrees every hold_ms of board time, disarm.

    Every received message goes to `tlog` (pymavlink's setup_logfile: 8-byte timestamp + raw packet). The
    parameter list is requested first so the log carries ETC_CT and ETC_ARM_D."""
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    try:
        conn.setup_logfile(str(tlog), mode="wb")
        if conn.wait_heartbeat(timeout=10) is None:
            raise RuntimeError("no heartbeat from the plant")
        conn.mav.param_request_list_send(1, 1)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        start_ms = None
        k = -1
        while time.monotonic() < deadline:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            if msg is None:
                continue
            if start_ms is None:
                start_ms = msg.time_boot_ms
            want = (msg.time_boot_ms - start_ms) // hold_ms
            if want >= steps:
                break
            if want != k:
                k = int(want)
                ref = math.radians(-45.0 if k % 2 == 0 else 45.0)
                conn.mav.set_attitude_target_send(msg.time_boot_ms, 1, 1, 0b111, _quat(ref), 0, 0, 0, 0.5)
        else:
            raise RuntimeError("board time did not advance through the steps")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.2)
        while conn.recv_match(blocking=False) is not None:
            pass
    finally:
        conn.close()
