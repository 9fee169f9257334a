"""The firmware's battery monitor made to read the physics' pack (SITL's JSON interface carries no battery).

Checked on ArduCopter SITL V4.5.0-dev (docs/sitl.md, "The battery the firmware sees"): SITL feeds its
analog voltage pin from SIM_BATT_VOLTAGE at every frame, so a PARAM_SET of it shows at the next SYS_STATUS;
the current pin reads 0 A with a JSON physics, but the analog monitor computes
(pin volts - BATT_AMP_OFFSET) x BATT_AMP_PERVLT with no clamp, so an offset of -I / BATT_AMP_PERVLT makes it
report I, integrate the consumed mAh and lower the remaining % against BATT_CAPACITY, all in the firmware.

This link sets those two parameters from `benchtool.plant.physics` (terminal voltage under load, current)
over the firmware's last TCP serial port (5763 + 10 N; SITL serves one client per port), when either has
moved by more than a step, at most every PERIOD_S of board time. It sends no HEARTBEAT (so no
ground-station failsafe or "other ground station" check counts it) and throws away what the firmware sends
it. The firmware echoes each change as a PARAM_VALUE on every link: the tools match PARAM_VALUE by name, so
that is harmless to them.
"""

from __future__ import annotations

import contextlib
import socket
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: the link's MAVLink system id: neither the board (1), the GCS (255) nor the boot watcher (253)
BATTERY_SYSID = 252
#: BATT_AMP_PERVLT of the bench file (SITL's "3DR power brick": 17 A per volt on the current pin)
AMP_PER_VOLT = 17.0
#: at most one update per this much board time, and only for a change above a step: a few PARAM_SETs a
#: second while the load changes, none at rest (each is written to the eeprom and echoed on every link)
PERIOD_S = 0.1
VOLT_STEP_V = 0.01
AMP_STEP_A = 0.05


class BatteryLink:
    def __init__(self, port: int, physics: Any, rec: Any, amp_per_volt: float = AMP_PER_VOLT) -> None:
        self.port = port
        self.physics = physics
        self.rec = rec
        self.amp_per_volt = amp_per_volt
        self.sock: socket.socket | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=BATTERY_SYSID, srcComponent=mavlink.MAV_COMP_ID_USER1)
        self.sent: tuple[float, float] | None = None  # (V, A) last written to the firmware
        self._next_s = 0.0
        self.updates = 0

    def connect(self, timeout_s: float = 5.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", self.port), timeout=timeout_s)
        self.sock.setblocking(False)

    def update(self) -> None:
        """Called from the physics loop: write the pack's state to the firmware when it has moved."""
        if self.sock is None:
            return
        t = self.physics.t_s
        try:
            self._drain()
        except OSError as exc:  # the firmware gone (reset while it stops): its battery stays where it was
            self.rec.write("event", t, what="battery-link-lost", error=str(exc))
            self.close()
            return
        if t < self._next_s:
            return
        volts = round(float(self.physics.voltage_V), 3)
        amps = round(max(0.0, float(self.physics.current_A)), 3)
        if self.sent is not None and (abs(volts - self.sent[0]) < VOLT_STEP_V
                                      and abs(amps - self.sent[1]) < AMP_STEP_A):
            return
        self._next_s = t + PERIOD_S
        try:
            self._param_set("SIM_BATT_VOLTAGE", volts)
            self._param_set("BATT_AMP_OFFSET", -amps / self.amp_per_volt)
        except BlockingIOError:  # the firmware's side of the link is full: try again at the next period
            return
        except OSError as exc:  # the firmware gone: its battery stays where it was
            self.rec.write("event", t, what="battery-link-lost", error=str(exc))
            self.close()
            return
        self.sent = (volts, amps)
        self.updates += 1

    def _param_set(self, name: str, value: float) -> None:
        assert self.sock is not None
        msg = self.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        self.sock.sendall(msg.pack(self.mav))

    def _drain(self) -> None:
        assert self.sock is not None
        with contextlib.suppress(BlockingIOError, InterruptedError):
            while self.sock.recv(1 << 16):
                pass

    def close(self) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self.sock.close()
            self.sock = None
