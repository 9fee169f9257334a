"""An idle second TCP client that never reads does not stall the plant's board time for a healthy client
(backpressure only waits for clients that are reading), and the plant records it as stalled."""

from __future__ import annotations

import socket
import time

from pymavlink import mavutil

from benchtool.plant.launcher import start_plant
from benchtool.plant.link import STALL_WALL_S

SPEED = 20.0
WATCH_WALL_S = 3.0


def test_an_idle_client_never_freezes_board_time_for_a_healthy_one():
    with start_plant("--physics-hz", "250", speed=SPEED) as plant:
        host, port = plant.mavlink_url.split(":")[1:]
        healthy = mavutil.mavlink_connection(plant.mavlink_url, source_system=255, source_component=190)
        healthy.wait_heartbeat(timeout=10)
        idle = socket.create_connection((host, int(port)), timeout=5)  # connects, never reads
        try:
            t0_wall, last_wall, worst_gap = time.monotonic(), time.monotonic(), 0.0
            first_ms = last_ms = None
            while time.monotonic() - t0_wall < WATCH_WALL_S:
                msg = healthy.recv_match(type="SYSTEM_TIME", blocking=True, timeout=0.2)
                now = time.monotonic()
                if msg is None:
                    continue
                worst_gap, last_wall = max(worst_gap, now - last_wall), now
                first_ms = first_ms if first_ms is not None else msg.time_boot_ms
                last_ms = msg.time_boot_ms
        finally:
            healthy.close()
            idle.close()
        plant.stop()
        stalled = [r for r in plant.records() if r["kind"] == "event" and r.get("what") == "client-stalled"]
    # board time never stood still for as long as the tools' 1 s wall-clock watchdogs (it held at most
    # STALL_WALL_S for the idle client before the plant stopped waiting for it)
    assert worst_gap < 1.0, f"board time stood still {worst_gap:.2f} s of wall time"
    assert (last_ms - first_ms) / 1000.0 > 0.3 * SPEED * WATCH_WALL_S  # it ran, at a fair fraction of 20x
    assert stalled and stalled[0]["unconsumed_bytes"] > 0, "the idle client was not recorded as stalled"
    assert STALL_WALL_S < 1.0
