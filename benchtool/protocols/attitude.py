"""Attitude as MAVLink carries it, one message at a time: ZYX Euler angles (rad) and the scalar-first
quaternion (w, x, y, z) of SET_ATTITUDE_TARGET, ATTITUDE_TARGET and ATTITUDE_QUATERNION, in plain floats.

The host's reference sender and echo watch (`benchtool.devices.board`, `benchtool.procedures.step_board`) and
the replay plant (`benchtool.plant.board`) share these, so both ends of the link convert alike.
`benchtool.model.quaternion` is the vectorised, scalar-last version the analysis uses.
"""

from __future__ import annotations

import math

__all__ = ["euler_to_quat", "quat_to_euler"]


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> unit quaternion, scalar first (MAVLink's w, x, y, z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Unit quaternion, scalar first -> ZYX Euler angles (rad): roll, pitch (clamped at +-90 deg), yaw."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
