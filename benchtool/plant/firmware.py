"""The simulated board's firmware: which parameters it offers, its SD card and MAVFTP, and its reboots.

Two kinds of board (`FirmwareOptions.stock`):
- the contract board (the default): a firmware that offers the board contract natively, the ETC_ parameters
  and the controller from boot, and has no Lua scripting (no SCR_ parameters);
- a stock ArduCopter (`benchtool plant --stock-firmware`): SCR_ENABLE (0) and SCR_HEAP_SIZE, no ETC_
  parameters and no controller, until benchtool's script sits in APM/scripts on the SD card, SCR_ENABLE is 1
  and the board has rebooted; then the script's parameters (the contract's ETC_ set) appear at the end of the
  parameter table and the controller runs, as they would with the script running on the board. With
  `scripting=False` it is a board built without scripting (an F4 or 1 MB flash board): no SCR_ parameters.

The plant does not run the Lua itself (`--onboard lua` is the option that does): it recognises benchtool's
script by the parameter table it declares (`param:add_table(KEY, "ETC_", N)`); any other .lua file is
"loaded" and does nothing.

Reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = 1): refused while armed (as ArduPilot does, with a
STATUSTEXT); otherwise ACK, and after REBOOT_DELAY_S the board stops its outputs, its TCP clients are dropped
(`on_down`, set by the plant), and it goes silent for BOOT_S
of board time (nothing sent, nothing read, FTP sessions closed), then boots: its clock (time_boot_ms) starts
again from 0, the parameters are kept (they live in the board's storage), the scripts are (re)loaded, the
streams return to their default rates, and it sends its banner.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as M

from benchtool.plant.commands import stop_outputs
from benchtool.plant.mavftp import BoardFs, FtpServer
from benchtool.protocols import board_contract as bc

if TYPE_CHECKING:
    from benchtool.plant.board import Board

#: ArduPilot's scripting parameters (AP_Scripting): defaults of a 1-2 MB F7 board.
SCRIPTING_PARAMS: tuple[bc.Param, ...] = (
    bc.Param("SCR_ENABLE", 0, "enum", "scripting: 0 none, 1 Lua (takes effect at the next boot)", 0, 1,
             integer=True),
    bc.Param("SCR_HEAP_SIZE", 44032, "B", "memory of the Lua VM (takes effect at the next boot)", 1024,
             1048576, integer=True),
    bc.Param("SCR_VM_I_COUNT", 10000, "1", "Lua instructions a script may run per resume", 1000, 1000000,
             integer=True),
)
SCRIPTS_DIR = "APM/scripts"  # ArduPilot's SCRIPTING_DIRECTORY on a board with an SD card
REBOOT_DELAY_S = 0.2  # the ACK goes out first (then TCP clients are dropped, as SITL and USB boards do)
BOOT_S = 3.0  # silent while it reboots (board time)
#: param:add_table(KEY, PREFIX, N) with PREFIX "ETC_", written out or as a local variable holding it
_ADD_TABLE = re.compile(r"""param\s*:\s*add_table\s*\(\s*[^,()]+,\s*(?:["']ETC_["']|(?P<var>\w+))""")


@dataclass(frozen=True)
class FirmwareOptions:
    stock: bool = False  # a stock ArduCopter: ETC_ parameters only from an installed, enabled script
    scripting: bool = True  # (stock only) built with Lua scripting
    version: tuple[int, int, int] = (4, 5, 0)  # ArduCopter version it reports (AUTOPILOT_VERSION, banner)
    sd_capacity_b: int | None = None  # the SD card's size (None: plenty); a write past it fails (ENOSPC)


def parse_version(text: str) -> tuple[int, int, int]:
    """'4.5.1' or '4.4' -> (4, 5, 1) / (4, 4, 0); ValueError otherwise."""
    parts = text.strip().split(".")
    if not 2 <= len(parts) <= 3 or not all(p.isdigit() and int(p) < 256 for p in parts):
        raise ValueError(f"bad firmware version {text!r} (use MAJOR.MINOR[.PATCH], e.g. 4.5.0)")
    nums = [int(p) for p in parts] + [0] * (3 - len(parts))
    return nums[0], nums[1], nums[2]


class Firmware:
    """Attached to a plant `Board`: its parameter table, SD card, MAVFTP server and reboot."""

    def __init__(self, board: Board, options: FirmwareOptions) -> None:
        self.board = board
        self.opt = options
        self.fs = BoardFs(capacity_b=options.sd_capacity_b)
        self.ftp = FtpServer(self.fs, self._send_ftp)
        self.scripting = options.scripting if options.stock else False
        self.script_running: str | None = None  # the script that offers the contract, once booted with it
        self.rebooting = False
        self.boots = 1
        self._controller = board.onboard  # kept aside while a stock board has no script running
        self.on_down: Callable[[], None] | None = None  # the plant's: what its links do when the board goes
        for p in SCRIPTING_PARAMS if self.scripting else ():
            board.params.setdefault(p.name, float(p.default))
        self._load_scripts()

    # --- what the board offers -------------------------------------------------------------------
    def _load_scripts(self) -> None:
        """At boot: which parameters exist, and whether the controller runs."""
        board = self.board
        scr = SCRIPTING_PARAMS if self.scripting else ()
        self.script_running = None
        if not self.opt.stock:
            specs: tuple[bc.Param, ...] = bc.ALL_PARAMS
        else:
            if self.scripting and board.params.get("SCR_ENABLE", 0) >= 1:
                if SCRIPTS_DIR not in self.fs.dirs:  # ArduPilot creates its scripts folder when enabled
                    self.fs.dirs.add(SCRIPTS_DIR)
                self.script_running = self._contract_script()
            # the script's table: ETC_ENABLE, then the contract's ETC_ parameters (benchtool.firmware.script)
            specs = bc.STOCK_PARAMS + scr + ((bc.ENABLE_PARAM, *bc.ETC_PARAMS) if self.script_running else ())
            if self.script_running:
                board.params.setdefault(bc.ENABLE_PARAM.name, float(bc.ENABLE_PARAM.default))
        board.param_specs = specs
        board.param_by_name = {p.name: p for p in specs}
        if board.onboard is not None:
            self._controller = board.onboard
        board.onboard = self._controller if (not self.opt.stock or self.script_running) else None

    def _contract_script(self) -> str | None:
        for name, _is_dir, _n in self.fs.listdir(SCRIPTS_DIR):
            if name.endswith(".lua"):
                text = self.fs.read(f"{SCRIPTS_DIR}/{name}").decode("utf-8", "replace")
                for m in _ADD_TABLE.finditer(text):
                    var = m.group("var")
                    if var is None or re.search(rf"""local\s+{var}\s*=\s*["']ETC_["']""", text):
                        return name
        return None

    def version_word(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL."""
        major, minor, patch = self.opt.version
        return (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL

    # --- MAVFTP ---------------------------------------------------------------------------------
    def _send_ftp(self, sysid: int, compid: int, payload: bytes) -> None:
        self.board.mav.file_transfer_protocol_send(0, sysid, compid, payload)

    def on_ftp(self, msg: M.MAVLink_file_transfer_protocol_message) -> None:
        if msg.target_system not in (0, self.board.mav.srcSystem):
            return
        self.ftp.handle(bytes(msg.payload), msg.get_srcSystem(), msg.get_srcComponent(), self.board.t)

    # --- reboot ---------------------------------------------------------------------------------
    def reboot_command(self, msg) -> int:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: param1 1 reboots the autopilot; anything else unsupported."""
        board = self.board
        if int(msg.param1) != 1:
            return M.MAV_RESULT_UNSUPPORTED
        if board.armed or board.motor_test is not None:
            board.statustext(M.MAV_SEVERITY_WARNING, "Reboot refused: vehicle armed")
            return M.MAV_RESULT_FAILED
        if self.rebooting:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self.rebooting = True
        board.rec.write("event", board.t, what="reboot-requested")
        board.sched.at(board.t + REBOOT_DELAY_S, lambda t: self._go_down(), "reboot")
        return M.MAV_RESULT_ACCEPTED

    def _go_down(self) -> None:
        board = self.board
        stop_outputs(board, "reboot")
        board.rc_override.clear()
        board.rec.write("event", board.t, what="reboot-down")
        board.link_down = True
        if self.on_down is not None:
            self.on_down()
        self.ftp.reset()
        board.sched.at(board.t + BOOT_S, lambda t: self._boot(), "reboot")

    def _boot(self) -> None:
        board = self.board
        board.parsers.clear()  # whatever was in flight is gone
        board.boot_s = board.t
        self.boots += 1
        self._load_scripts()
        board.link_down = False
        self.rebooting = False
        board.event_enabled = True
        board.start_streams()
        major, minor, patch = self.opt.version
        board.statustext(M.MAV_SEVERITY_INFO, f"ArduCopter V{major}.{minor}.{patch} (benchtool plant)")
        if self.script_running:
            board.statustext(M.MAV_SEVERITY_INFO, f"Lua: {self.script_running} offers the ETC_ contract")
        elif self.scripting and board.params.get("SCR_ENABLE", 0) >= 1:
            n = sum(1 for name, _d, _n in self.fs.listdir(SCRIPTS_DIR) if name.endswith(".lua"))
            board.statustext(M.MAV_SEVERITY_INFO, f"Lua: {n} script(s), none declares the ETC_ table")
        board.rec.write("event", board.t, what="boot", boots=self.boots, script=self.script_running,
                        params=len(board.param_specs))
