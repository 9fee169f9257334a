"""What firmware a board runs: AUTOPILOT_VERSION (flight_sw_version, git hash) and the HEARTBEAT's vehicle.

    info = read_firmware(board)          # None if the board never answers AUTOPILOT_VERSION
    info.vehicle, info.version           # "ArduCopter", (4, 5, 0)
    str(info)                            # "ArduCopter 4.5.0-official (git 8eb5baa4)"

flight_sw_version packs major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE (0 dev, 64 alpha,
128 beta, 192 rc, 255 official); ArduPilot puts the first 8 characters of its git hash in
flight_custom_version. The vehicle comes from the heartbeat's MAV_TYPE (a multirotor or helicopter runs
ArduCopter).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from benchtool.devices.board import MavlinkBoard

__all__ = ["FirmwareInfo", "read_firmware", "vehicle_name"]

_RELEASE = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
_COPTER_TYPES = ("QUADROTOR", "HEXAROTOR", "OCTOROTOR", "TRICOPTER", "COAXIAL", "HELICOPTER",
                 "DODECAROTOR", "DECAROTOR")
_OTHER = {"FIXED_WING": "ArduPlane", "GROUND_ROVER": "Rover", "SURFACE_BOAT": "Rover",
          "SUBMARINE": "ArduSub", "ANTENNA_TRACKER": "AntennaTracker", "AIRSHIP": "Blimp"}


@dataclass(frozen=True)
class FirmwareInfo:
    vehicle: str  # "ArduCopter", "ArduPlane", ... from the heartbeat's MAV_TYPE ("unknown" otherwise)
    version: tuple[int, int, int]
    release: str  # "official", "beta", "dev", ...
    git_hash: str
    flight_sw_version: int  # as the board sent it

    def __str__(self) -> str:
        git = f" (git {self.git_hash})" if self.git_hash else ""
        return f"{self.vehicle} {'.'.join(map(str, self.version))}-{self.release}{git}"

    def to_json(self) -> dict[str, Any]:
        return {"vehicle": self.vehicle, "version": ".".join(map(str, self.version)), "release": self.release,
                "git_hash": self.git_hash, "flight_sw_version": self.flight_sw_version, "text": str(self)}


def vehicle_name(board: MavlinkBoard) -> str:
    """ArduCopter, ArduPlane, ... from the latest vehicle HEARTBEAT's MAV_TYPE."""
    hb = board.latest("HEARTBEAT")
    if hb is None:
        return "unknown"
    mav = board.mavlink
    for name in _COPTER_TYPES:
        if hb.type == getattr(mav, f"MAV_TYPE_{name}", -1):
            return "ArduCopter"
    for name, vehicle in _OTHER.items():
        if hb.type == getattr(mav, f"MAV_TYPE_{name}", -1):
            return vehicle
    return "unknown"


def read_firmware(board: MavlinkBoard, timeout_s: float = 3.0) -> FirmwareInfo | None:
    """Ask for AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE, and the older REQUEST_AUTOPILOT_CAPABILITIES
    half-way through the wait); None if none came within `timeout_s`."""
    mav = board.mavlink
    before = board.message_count("AUTOPILOT_VERSION")
    board.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, wait_ack=False)
    deadline = time.monotonic() + timeout_s
    asked_old = False
    while board.message_count("AUTOPILOT_VERSION") == before:
        now = time.monotonic()
        if now >= deadline:
            return None
        if not asked_old and now >= deadline - timeout_s / 2:
            asked_old = True
            board.command_long(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, wait_ack=False)
        try:
            board.wait_message("AUTOPILOT_VERSION", timeout_s=min(0.2, max(0.01, deadline - now)))
        except Exception:  # BoardError: not yet
            continue
    msg = board.latest("AUTOPILOT_VERSION")
    word = int(msg.flight_sw_version)
    raw = bytes(msg.flight_custom_version)
    git = raw.split(b"\0", 1)[0].decode("ascii", "replace")
    return FirmwareInfo(vehicle=vehicle_name(board),
                        version=((word >> 24) & 0xFF, (word >> 16) & 0xFF, (word >> 8) & 0xFF),
                        release=_RELEASE.get(word & 0xFF, f"type {word & 0xFF}"), git_hash=git,
                        flight_sw_version=word)
