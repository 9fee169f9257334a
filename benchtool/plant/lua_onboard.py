"""The board's onboard controller as the shipped Lua script (`benchtool plant --onboard lua`).

The same file `benchtool firmware script` writes for a real board runs in a real Lua 5.3 VM (lupa) with the
emulated ArduPilot bindings of `lua_bindings`, fed from the plant: at every control sample the attitude
estimate (as ahrs:get_quaternion / get_gyro), the board time (millis/micros), armed state, RC overrides
(rc:get_pwm, a valid input while an override is in force), the host's last message (gcs:last_seen) and the
MAVLink it received (mavlink:receive_chan: SET_ATTITUDE_TARGET, HEARTBEAT, RC_CHANNELS_OVERRIDE). What the
script commands comes back as the servo overrides in force (the held PWM) and the DEBUG_FLOAT_ARRAY it sent
(the event message, sent on the wire as the board's); its DataFlash rows are kept as `log_rows` and can be
written as a .bin (`write_dataflash`).

Where the plant differs from ArduPilot: ETC_ENABLE is held at 1 (the plant's contract is "the controller
runs while armed"); with no override in force the motors get MOT_PWM_MIN (ArduPilot's own controller is not
emulated); parameters are validated with the Python model too, so a PARAM_SET is refused as the Python
onboard refuses it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.firmware.script import render_script
from benchtool.plant.lua_bindings import LuaBoard, mavlink_message_t
from benchtool.plant.onboard import Onboard, Sample
from benchtool.protocols import board_contract as bc
from benchtool.protocols.attitude import euler_to_quat

_MOTORS = 4
_HOST_LIVENESS = ("HEARTBEAT", "RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL")  # what ArduPilot's last_seen counts
_DFA = mavlink.MAVLink_debug_float_array_message


class LuaOnboard:
    """The Onboard interface of `benchtool.plant.onboard`, answered by the shipped script."""

    #: the script reads motors:get_spool_state() and stops on a shut-down motor layer itself (plant/board.py)
    reads_spool_state = True

    def __init__(self, board: Any, *, source: str | None = None, variant: str = "corrected") -> None:
        self.board = board
        self._validator = Onboard(board.params)  # the plant's PARAM_SET rules, the Python model's
        self.params: dict[str, float] = dict(board.params)
        self.params.setdefault("SYSID_MYGCS", 255.0)
        self.params["ETC_ENABLE"] = 1.0
        self._pushed: dict[str, float] = {}
        self.lua = LuaBoard(source if source is not None else render_script(variant), params=self.params)
        self._sync_params(board.params)
        self.lua.set_time_us(self._board_us())
        self.log_rows: list[dict] = []
        self.texts: list[dict] = []
        first = self.lua.run()
        if not first.alive:
            raise ValueError(f"on-board script did not start: {first.error}")
        self.period_ms = first.period_ms
        self.samples = 0
        self.updates = 0

    # --- the Onboard interface ---------------------------------------------------------------------
    def set_params(self, params: Mapping[str, float]) -> str | None:
        err = self._validator.set_params(params)
        if err is None:
            self._sync_params(params)
        return err

    def reset(self) -> None:
        """Arming. The plant runs no control sample while disarmed, so the script is shown one disarmed
        sample now (it releases and forgets a latched stop, as after a disarm on a board); it engages from a
        fresh update at its next, armed, sample."""
        self.lua.set_time_us(self._board_us())
        self.lua.emu.armed = False
        self.lua.run()
        self._forward_texts()
        self.lua.take("tx")

    def idle_pwm(self, params: Mapping[str, float]) -> list[float]:
        return self._validator.idle_pwm(params)

    def on_rx(self, msg: Any) -> None:
        """A message the board accepted: what ArduPilot would hand the script and its last_seen clock."""
        sysid = msg.get_srcSystem()
        if sysid == int(self.params["SYSID_MYGCS"]) and msg.get_type() in _HOST_LIVENESS:
            self.lua.emu.gcs_last_seen_ms = int(self._board_us() // 1000) % (1 << 32)
        try:
            raw = mavlink_message_t(msg)
        except (ValueError, AttributeError):
            return
        self.lua.set_time_us(self._board_us())
        self.lua.push_mavlink(raw, 0)

    def sample(self, est: tuple[float, ...], reference: tuple[float, float, float],
               params: Mapping[str, float]) -> Sample:
        roll, pitch, yaw, p, q, r = est
        lua = self.lua
        self._sync_params(params)
        lua.set_time_us(self._board_us())
        lua.set_attitude(euler_to_quat(roll, pitch, yaw), (p, q, r))
        rc = {ch: int(v) for ch, v in self.board.rc_override.items()}
        valid = bool(rc)
        if valid:
            rc = {ch: rc.get(ch, 1500) for ch in range(1, 9)}
        lua.set_rc(rc, valid)
        lua.emu.armed = bool(self.board.armed)
        # AP_Motors' spool state: GROUND_IDLE (1) while the motor layer is armed (the stand, at zero
        # throttle), SHUT_DOWN (0) once a motor test's end disarmed it under an armed arming state
        motors_on = self.board.armed and not self.board.motors_off_while_armed
        lua.emu.spool_state = 1 if motors_on else 0
        result = lua.run()
        self.log_rows += lua.take("log")
        self._forward_texts()
        event = None
        updated = False
        for tx in lua.take("tx"):
            if int(tx["msgid"]) == _DFA.id:
                fields = _DFA.unpacker.unpack(tx["payload"].encode("latin-1"))
                event = [float(v) for v in fields[3:]]
        if event is not None:
            updated = event[bc.EVENT_INDEX["updated"]] > 0.5
            self.samples = int(event[bc.EVENT_INDEX["sample"]])
            self.updates = int(event[bc.EVENT_INDEX["updates"]])
        overrides = lua.active_overrides() if result.alive or event is not None else {}
        pmin = float(params["MOT_PWM_MIN"])
        pwm = [float(overrides.get(i, pmin)) for i in range(_MOTORS)]
        return Sample(updated, pwm, event)

    # --- helpers -----------------------------------------------------------------------------------
    def _forward_texts(self) -> None:
        """The script's gcs:send_text goes out as the board's STATUSTEXT, as on ArduPilot."""
        for t in self.lua.take("texts"):
            self.texts.append(t)
            statustext = getattr(self.board, "statustext", None)
            if statustext is not None:
                statustext(int(t["severity"]), str(t["text"]))

    def _board_us(self) -> int:
        return int(math.floor(self.board.t * 1e6 + 0.5))

    def _sync_params(self, params: Mapping[str, float]) -> None:
        """Push the board's parameter values the script's store does not have yet (cheap when unchanged)."""
        if params == self._pushed:
            return
        store = self.lua.emu.params
        for name, value in params.items():
            if self._pushed.get(name) != value:
                self.params[name] = float(value)
                store[name] = float(value)
        self._pushed = dict(params)

    def write_dataflash(self, path: str | Path) -> Path:
        """The script's DataFlash rows as an ArduPilot .bin (FMT, UNIT, MULT, FMTU, then the rows)."""
        from benchtool.plant.dataflash_writer import write_rows

        return write_rows(path, self.log_rows)
