"""Helpers for the plant tests: plain pymavlink clients, paced by board time."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

M = mavutil.mavlink


def connect(url: str, *, timeout_s: float = 10.0, **kw):
    """A pymavlink client on `url` that has seen the board's first heartbeat."""
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, **kw)
    if url.startswith("udpout:"):
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # udpin learns us
    hb = conn.wait_heartbeat(timeout=timeout_s)
    if hb is None:
        conn.close()
        pytest.fail(f"no HEARTBEAT from the plant on {url}")
    return conn


def recv(conn, mtype, *, timeout_s: float = 10.0, cond=None):
    """The next message of a type (or list of types) satisfying cond; fails the test on a wall timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=mtype, blocking=True, timeout=0.2)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    pytest.fail(f"no {mtype} within {timeout_s} s of wall time")


def board_ms(msg) -> int:
    return msg.time_boot_ms if hasattr(msg, "time_boot_ms") else int(msg.time_usec // 1000)


def wait_board(conn, until_ms: int, *, timeout_s: float = 30.0, collect=None):
    """Read until a message stamped after board time until_ms; returns the messages of types in collect."""
    out = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        if collect and msg.get_type() in collect:
            out.append(msg)
        if msg.get_type() in ("ATTITUDE", "SYSTEM_TIME") and board_ms(msg) > until_ms:
            return out
    pytest.fail(f"board time did not reach {until_ms} ms")


def command(conn, cmd: int, *params: float, timeout_s: float = 10.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout_s=timeout_s, cond=lambda m: m.command == cmd)


def euler_quat(roll: float, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
