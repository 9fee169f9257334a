"""Install benchtool's Lua script on a stock ArduPilot board, as a plan (dry-runnable) and its runner.

`install_plan(...)` lists the steps; `run_install(...)` does them in that order:

 1. connect      the board's heartbeat; refuse while it is armed
 2. identify     AUTOPILOT_VERSION: ArduCopter 4.4 or later (Lua scripting with the bindings the script uses)
 3. scripting    SCR_ENABLE and SCR_HEAP_SIZE read (a board without SCR_ENABLE has no scripting)
 4. locate       MAVFTP list of "/": an SD card's APM/ -> /APM/scripts; SITL's working folder -> /scripts
                 (ArduPilot's SCRIPTING_DIRECTORY: "APM/scripts" on a board, "scripts" in SITL), created if
                 missing
 5. upload       the script to <folder>/<stem>.tmp (not a .lua: ArduPilot loads only *.lua), its CRC32
                 checked against ArduPilot's (CalcFileCRC32; the file read back where that is refused)
 6. place        an older copy removed, the upload renamed to <SCRIPT_NAME>, its CRC32 checked again
 7. enable       SCR_ENABLE = 1 and SCR_HEAP_SIZE raised to what the script needs (read back)
 8. reboot       MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1); wait for the board to go (the link drops, the
                 heartbeat stops, or its clock starts again) and to come back (reconnecting)
 9. verify       the ETC_ parameters appear (the script has run); the firmware version and what to do next

Refusals (`InstallRefused`, the CLI's exit 2) change nothing, or undo what this run did: a board without
scripting, an old or non-Copter firmware, an armed board, no SD card, a failed upload (the partial file is
removed; SCR_ENABLE is not touched before the script is complete and verified), parameters the board would
not take (SCR_ENABLE and SCR_HEAP_SIZE put back, the script removed). `InstallFailed` (exit 1) is a board that
did not reboot, come back, or show the ETC_ parameters: the script is then complete and enabled, and the
message says what to look at.
"""

from __future__ import annotations

import contextlib
import io
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from benchtool.devices.board import MavlinkBoard
from benchtool.devices.board_firmware import FirmwareInfo, read_firmware
from benchtool.devices.board_ftp import BoardFtp, FtpFailed, ardupilot_crc32
from benchtool.devices.board_params import BoardError, ParamError
from benchtool.protocols import board_contract as bc
from benchtool.protocols.mavftp import ERR_FILE_EXISTS, ERR_FILE_NOT_FOUND

__all__ = ["InstallFailed", "InstallRefused", "InstallResult", "InstallStep", "install_plan", "run_install"]

MIN_COPTER = (4, 4)  # Lua with param:add_table, set_output_pwm_chan_timeout, logger:write of the script
BOARD_SCRIPTS_DIR = "/APM/scripts"  # on the SD card of a ChibiOS board (FATFS), and on littlefs flash
SITL_SCRIPTS_DIR = "/scripts"  # SITL and Linux boards: "scripts" under the working folder, "/" being it
_SITL_MARKERS = ("eeprom.bin", "logs", "scripts", "terrain")  # what SITL keeps in its working folder
_GONE_AFTER_SILENCE_S = 2.0  # no heartbeat for this long after the reboot's ACK: the board has gone


class InstallRefused(Exception):
    """The board cannot take the script (or the upload failed); nothing is left half-done."""


class InstallFailed(Exception):
    """The script is installed and enabled, but the board did not reboot or come back with ETC_ parameters."""


@dataclass(frozen=True)
class InstallStep:
    name: str
    description: str


@dataclass
class InstallResult:
    url: str
    script: str
    bytes: int
    crc32: int
    firmware: dict[str, Any] | None = None
    scripts_dir: str = ""
    path: str = ""
    params_before: dict[str, float] = field(default_factory=dict)
    params_set: dict[str, float] = field(default_factory=dict)
    rebooted: bool = False
    reboot_s: float | None = None
    etc_params: int = 0
    etc_missing: list[str] = field(default_factory=list)
    statustext: list[str] = field(default_factory=list)
    next_steps: list[str] = field(default_factory=list)
    steps_done: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def install_plan(script_name: str, size_b: int, heap_b: int, scripts_dir: str | None = None
                 ) -> list[InstallStep]:
    """The steps of `run_install`, for --dry-run (touches nothing)."""
    where = scripts_dir or f"{BOARD_SCRIPTS_DIR} (SD card) or {SITL_SCRIPTS_DIR} (SITL)"
    tmp = _tmp_name(script_name)
    return [
        InstallStep("connect", "connect and wait for the heartbeat; refuse if the board is armed"),
        InstallStep("identify", f"read AUTOPILOT_VERSION; refuse unless ArduCopter "
                                f"{MIN_COPTER[0]}.{MIN_COPTER[1]} or later"),
        InstallStep("scripting", "read SCR_ENABLE and SCR_HEAP_SIZE; refuse if there is no SCR_ENABLE "
                                 "(firmware without Lua scripting)"),
        InstallStep("locate", f"list the board's files over MAVFTP; scripts folder {where}, created if "
                              "missing; refuse if there is no SD card"),
        InstallStep("upload", f"MAVFTP put {size_b} bytes to <folder>/{tmp}; check ArduPilot's CRC32 "
                              "(read back if CRC is refused); on failure remove it and stop"),
        InstallStep("place", f"remove an older <folder>/{script_name}, rename {tmp} to {script_name}, "
                             "check its CRC32 again"),
        InstallStep("enable", f"set SCR_ENABLE = 1 and SCR_HEAP_SIZE >= {heap_b} (read back); on failure put "
                              "both back and remove the script"),
        InstallStep("reboot", "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1=1; wait for the board to go and come "
                              "back, then reconnect"),
        InstallStep("verify", "wait for the ETC_ parameters (the script is running); print the firmware "
                              "version and what to check next"),
    ]


def _tmp_name(script_name: str) -> str:
    stem = script_name[:-4] if script_name.endswith(".lua") else script_name
    return f"{stem}.tmp"


class _Watch:
    """STATUSTEXTs, and the smallest time since boot seen, from a board's receive thread."""

    def __init__(self) -> None:
        self.texts: list[str] = []
        self.min_boot_s: float | None = None

    def __call__(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "STATUSTEXT" and len(self.texts) < 50:
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
            self.texts.append(text.rstrip("\0"))
        ms = getattr(msg, "time_boot_ms", None)
        if ms is not None and (self.min_boot_s is None or ms * 1e-3 < self.min_boot_s):
            self.min_boot_s = ms * 1e-3


def run_install(
    url: str,
    script_text: str,
    *,
    script_name: str,
    heap_b: int,
    open_board: Callable[[], MavlinkBoard] | None = None,
    scripts_dir: str | None = None,
    heartbeat_timeout_s: float = 5.0,
    back_timeout_s: float = 90.0,
    params_timeout_s: float = 30.0,
    echo: Callable[[str], None] = lambda line: None,
) -> InstallResult:
    """Do the plan's steps on the board at `url` (see the module docstring)."""
    make = open_board or (lambda: MavlinkBoard(url))
    data = script_text.encode("utf-8")
    res = InstallResult(url=url, script=script_name, bytes=len(data), crc32=ardupilot_crc32(data))
    board = make()
    try:
        board.connect(heartbeat_timeout_s=heartbeat_timeout_s)
    except BoardError as exc:
        raise InstallFailed(str(exc)) from None
    watch = _Watch()
    board.add_listener(watch)
    try:
        _preflight(board, res, echo)
        with BoardFtp(board) as ftp:
            _upload(ftp, data, res, scripts_dir, echo)
            _enable(board, ftp, res, heap_b, echo)
        _reboot(board, res, watch, echo)
    finally:
        board.close()
    board = _reconnect(make, res, heartbeat_timeout_s, back_timeout_s, echo)
    try:
        watch = _Watch()
        board.add_listener(watch)
        try:
            _verify(board, res, params_timeout_s, echo)
        except InstallFailed as exc:  # what the board said about its scripts is the best clue
            said = [t for t in watch.texts if t.startswith(("Lua", "ETC", "Scripting"))][-2:]
            raise InstallFailed(f"{exc}; the board said: {' / '.join(said)}" if said else str(exc)) from None
        finally:
            res.statustext = watch.texts
    finally:
        board.close()
    return res


def _preflight(board: MavlinkBoard, res: InstallResult, echo: Callable[[str], None]) -> None:
    if board.armed:
        raise InstallRefused("the board is armed: disarm it (and take the propellers off) before installing")
    res.steps_done.append("connect")
    info = read_firmware(board)
    if info is None:
        frame = bytes(getattr(board.latest("HEARTBEAT"), "_msgbuf", b""))
        signed = len(frame) > 2 and frame[0] == 0xFD and frame[2] & 0x01  # MAVLink 2's "signed" flag
        if signed and board.signing_key is None:
            raise InstallRefused("the board signs its MAVLink messages and ignores unsigned ones: give its "
                                 "--signing-key")
        raise InstallRefused("the board did not report its firmware version (no AUTOPILOT_VERSION): not "
                             "ArduPilot, too old, or it ignores this link's commands")
    res.firmware = info.to_json()
    echo(f"firmware: {info}")
    _check_firmware(info)
    res.steps_done.append("identify")
    try:
        res.params_before = board.get_params(["SCR_ENABLE"], timeout_s=3.0)
    except ParamError:
        raise InstallRefused(f"board without scripting: {info} has no SCR_ENABLE parameter (Lua scripting "
                             "needs a 2 MB flash board, most F7/H7; see docs/firmware.md)") from None
    with contextlib.suppress(ParamError):  # very old scripting: a fixed heap
        res.params_before.update(board.get_params(["SCR_HEAP_SIZE"], timeout_s=3.0))
    echo(f"scripting: SCR_ENABLE={res.params_before['SCR_ENABLE']:g}"
         + (f", SCR_HEAP_SIZE={res.params_before['SCR_HEAP_SIZE']:g}" if "SCR_HEAP_SIZE" in res.params_before
            else ""))
    res.steps_done.append("scripting")


def _check_firmware(info: FirmwareInfo) -> None:
    if info.vehicle != "ArduCopter":
        raise InstallRefused(f"the board runs {info}, not ArduCopter: the script drives a quadcopter's "
                             "motors")
    if info.version[:2] < MIN_COPTER:
        raise InstallRefused(f"old firmware: {info}; the script needs ArduCopter "
                             f"{MIN_COPTER[0]}.{MIN_COPTER[1]} or later (update the firmware first)")


def _scripts_dir(ftp: BoardFtp, given: str | None) -> str:
    if given:
        return "/" + given.strip("/")
    root = {e.name: e for e in ftp.listdir("/")}
    if "APM" in root and root["APM"].is_dir:
        return BOARD_SCRIPTS_DIR
    if any(m in root for m in _SITL_MARKERS):
        return SITL_SCRIPTS_DIR
    raise InstallRefused("no SD card on the board (no APM folder at the root of its file system): insert "
                         "one (FAT32), or name the folder with --scripts-dir")


def _upload(ftp: BoardFtp, data: bytes, res: InstallResult, scripts_dir: str | None,
            echo: Callable[[str], None]) -> None:
    try:
        folder = _scripts_dir(ftp, scripts_dir)
        if ftp.mkdir(folder):
            echo(f"created {folder}")
    except FtpFailed as exc:
        raise InstallRefused(f"cannot reach the board's files over MAVFTP ({exc}): no SD card, or MAVFTP "
                             "turned off (BRD_OPTIONS)") from None
    res.scripts_dir = folder
    res.steps_done.append("locate")
    tmp, final = f"{folder}/{_tmp_name(res.script)}", f"{folder}/{res.script}"
    try:
        ftp.put(data, tmp)
        _check_copy(ftp, tmp, data, res.crc32)
    except FtpFailed as exc:
        gone = "the partial file was removed" if _remove_quietly(ftp, tmp) else \
            f"{tmp} could not be removed (not a .lua: ArduPilot does not load it)"
        raise InstallRefused(f"upload failed: {exc}; {gone}, SCR_ENABLE unchanged") from None
    echo(f"uploaded {len(data)} bytes to {tmp} (CRC32 {res.crc32:08x} checked)")
    res.steps_done.append("upload")
    try:
        ftp.remove(final)
        try:
            ftp.rename(tmp, final)
        except FtpFailed:  # a board without rename: write it in place
            ftp.put(data, final)
            _remove_quietly(ftp, tmp)
        _check_copy(ftp, final, data, res.crc32)
    except FtpFailed as exc:
        _remove_quietly(ftp, tmp)
        gone = "removed it" if _remove_quietly(ftp, final) or not _exists(ftp, final) else \
            f"COULD NOT REMOVE {final}: delete it from the SD card before enabling scripting"
        raise InstallRefused(f"upload failed placing {final}: {exc}; {gone}, SCR_ENABLE unchanged") from None
    res.path = final
    echo(f"installed {final}")
    res.steps_done.append("place")


def _check_copy(ftp: BoardFtp, path: str, data: bytes, crc: int) -> None:
    try:
        got = ftp.crc32(path)
    except FtpFailed as exc:
        if exc.code in (ERR_FILE_EXISTS, ERR_FILE_NOT_FOUND):  # not a refusal of CRC itself
            raise
        if ftp.read(path, len(data) + 1) != data:  # no CRC on this board: read it back instead
            raise FtpFailed(f"{path}: what the board holds differs from what was sent") from None
        return
    if got != crc:
        raise FtpFailed(f"{path}: CRC32 {got:08x} on the board, {crc:08x} sent")


def _remove_quietly(ftp: BoardFtp, path: str) -> bool:
    """Remove a remote file if it is there; False only if it may still be there (the board refused, or
    did not answer)."""
    try:
        ftp.remove(path)  # False: there was none, which is as good
        return True
    except FtpFailed:
        return False


def _exists(ftp: BoardFtp, path: str) -> bool:
    folder, _, name = path.rpartition("/")
    try:
        return any(e.name == name for e in ftp.listdir(folder or "/"))
    except FtpFailed:
        return True  # cannot tell: assume the worst


def _enable(board: MavlinkBoard, ftp: BoardFtp, res: InstallResult, heap_b: int,
            echo: Callable[[str], None]) -> None:
    want: dict[str, float] = {}
    if res.params_before["SCR_ENABLE"] != 1:
        want["SCR_ENABLE"] = 1
    heap = res.params_before.get("SCR_HEAP_SIZE")
    if heap is not None and heap < heap_b:
        want["SCR_HEAP_SIZE"] = heap_b
    if heap is None and heap_b > 0:
        echo("warning: no SCR_HEAP_SIZE on this board: the script's heap cannot be checked")
    try:
        res.params_set = board.set_params(want, timeout_s=3.0) if want else {}
    except ParamError as exc:
        restore = {k: res.params_before[k] for k in want if k in res.params_before}
        try:
            board.set_params(restore, timeout_s=3.0)
            put_back = f"put {', '.join(restore)} back" if restore else "changed nothing"
        except BoardError:
            put_back = f"COULD NOT put {', '.join(restore)} back ({res.params_before}): set them by hand"
        removed = f"removed {res.path}" if _remove_quietly(ftp, res.path) else \
            f"COULD NOT REMOVE {res.path}: delete it before enabling scripting"
        raise InstallRefused(f"the board would not take {exc.name or 'a parameter'} ({exc}); {put_back}, "
                             f"{removed}") from None
    echo("parameters: " + (", ".join(f"{k}={v:g}" for k, v in res.params_set.items()) or "already set"))
    res.steps_done.append("enable")


def _reboot(board: MavlinkBoard, res: InstallResult, watch: _Watch, echo: Callable[[str], None]) -> None:
    """Command the reboot and wait until the board has gone."""
    mav = board.mavlink
    t_ack = board.board_time_s
    err_before = board.link_error
    result = board.command_long(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, timeout_s=3.0)
    if result is not None and result not in (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS):
        raise InstallFailed(f"the board refused to reboot (MAV_RESULT {result}); the script is installed and "
                            "SCR_ENABLE is 1: power-cycle the board, then check for the ETC_ parameters")
    echo("rebooting the board")
    watch.min_boot_s = None
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        restarted = watch.min_boot_s is not None and watch.min_boot_s < t_ack - 0.5
        if board.link_error is not err_before or board.heartbeat_age_wall_s > _GONE_AFTER_SILENCE_S \
                or restarted:
            res.steps_done.append("reboot")
            return
        time.sleep(0.05)
    raise InstallFailed("the board acknowledged the reboot but kept running for 20 s: power-cycle it; the "
                        "script is installed and SCR_ENABLE is 1")


def _reconnect(make: Callable[[], MavlinkBoard], res: InstallResult, heartbeat_timeout_s: float,
               back_timeout_s: float, echo: Callable[[str], None]) -> MavlinkBoard:
    t0 = time.monotonic()
    last = ""
    while time.monotonic() - t0 < back_timeout_s:
        board = make()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its TCP retries
                board.connect(heartbeat_timeout_s=heartbeat_timeout_s)
            res.rebooted = True
            res.reboot_s = round(time.monotonic() - t0, 2)
            echo(f"the board is back after {res.reboot_s:g} s")
            return board
        except BoardError as exc:
            last = str(exc)
            time.sleep(0.5)
    raise InstallFailed(f"the board did not come back within {back_timeout_s:g} s of the reboot ({last}); "
                        "the script is installed and SCR_ENABLE is 1: reconnect, check the ETC_ parameters")


def _verify(board: MavlinkBoard, res: InstallResult, params_timeout_s: float,
            echo: Callable[[str], None]) -> None:
    info = read_firmware(board)
    if info is not None:
        res.firmware = info.to_json()
    enable = getattr(bc, "ENABLE_PARAM", None)  # the script's own switch, first in its table
    names = ([enable.name] if enable is not None else []) + [p.name for p in bc.ETC_PARAMS]
    deadline = time.monotonic() + params_timeout_s
    while True:
        try:
            board.get_params(names[:1], timeout_s=1.0, rounds=1)
            break
        except ParamError:
            if time.monotonic() > deadline:
                raise InstallFailed(
                    f"no ETC_ parameters {params_timeout_s:g} s after the reboot: the script did not start "
                    "(look at the board's messages for 'Lua:' errors; out of memory: raise SCR_HEAP_SIZE)"
                ) from None
    got: dict[str, float] = {}
    for i in range(0, len(names), 10):  # a few at a time: a radio link drops long bursts
        chunk = names[i:i + 10]
        with contextlib.suppress(ParamError):
            got.update(board.get_params(chunk, timeout_s=3.0))
        for n in chunk:
            if n not in got:
                with contextlib.suppress(ParamError):
                    got[n] = board.get_param(n, timeout_s=1.0, retries=2)
    res.etc_params = len(got)
    res.etc_missing = [n for n in names if n not in got]
    echo(f"ETC_ parameters: {len(got)} of {len(names)}")
    res.steps_done.append("verify")
    res.next_steps = [
        "propellers OFF for every first run; the stand clamped",
        f"ETC_ENABLE is {got.get('ETC_ENABLE', 0):g}: nothing is overridden until it is 1 and the board is "
        "armed"
        if enable is not None else "the controller overrides the motors only while armed",
        f"dry run: benchtool step --board {res.url} --campaign table5_2 --dry-run",
        "the stop: disarm (or ETC_ENABLE 0): ArduPilot's own outputs return within two samples",
        "after a run: benchtool report counts triggers from the tlog and from the board's .bin (message ETC)",
    ]
