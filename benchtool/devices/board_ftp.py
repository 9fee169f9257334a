"""MAVFTP over a `MavlinkBoard`'s link, with pymavlink's own client (`pymavlink.mavftp.MAVFTP`).

    with BoardFtp(board) as ftp:                       # sends ResetSessions
        ftp.listdir("/")                               # [RemoteEntry("APM", True, 0), ...]
        ftp.mkdir("/APM/scripts")                      # False if it was there already
        ftp.put(b"...", "/APM/scripts/x.lua.tmp")      # FtpFailed on any NAK or a timeout
        ftp.crc32("/APM/scripts/x.lua.tmp") == ardupilot_crc32(b"...")
        ftp.rename("/APM/scripts/x.lua.tmp", "/APM/scripts/x.lua")
        ftp.remove("/APM/scripts/x.lua")               # False if there was no such file

pymavlink's client reads its replies with `master.recv_match(...)` and sends with
`master.mav.file_transfer_protocol_send(...)`; the board's receive thread already owns the connection, so the
client is given a small stand-in `master`: the FILE_TRANSFER_PROTOCOL messages the receive thread sees are
queued for it (a listener), and its sends go through the board's send lock. The CRC the board answers is read
from that same reply (pymavlink logs it but does not return it).

pymavlink logs through the root logger; while an operation runs its records are collected here (`log`)
rather than printed, so a failure is still one line (the collected lines go into the error's detail).
"""

from __future__ import annotations

import contextlib
import io
import logging
import queue
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from benchtool.devices.board import MavlinkBoard
from benchtool.devices.board_params import BoardError
from benchtool.protocols.mavftp import (
    ERR_FILE_EXISTS,
    ERR_FILE_NOT_FOUND,
    OP_ACK,
    OP_CRC32,
    OP_CREATE_DIR,
    OP_REMOVE_FILE,
    OP_RENAME,
    ardupilot_crc32,
)

__all__ = ["BoardFtp", "FtpFailed", "RemoteEntry", "ardupilot_crc32"]


class FtpFailed(BoardError):
    """A MAVFTP operation the board refused or did not answer. `code`: pymavlink's FtpError value."""

    def __init__(self, message: str, code: int | None = None, detail: list[str] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.detail = detail or []


@dataclass(frozen=True)
class RemoteEntry:
    name: str
    is_dir: bool
    size_b: int


class _Master:
    """What pymavlink's MAVFTP uses of a mavutil connection, over a board whose receive thread reads."""

    def __init__(self, board: MavlinkBoard) -> None:
        self._board = board
        self.source_system = board.source_system
        self.source_component = board.source_component
        self.inbox: queue.Queue[Any] = queue.Queue()
        self.mav = self  # MAVFTP calls master.mav.file_transfer_protocol_send(...)
        self.last_crc: int | None = None
        self.client: Any = None  # the MAVFTP using this
        self.single_reply_op: int | None = None  # the opcode of a one-reply request in flight
        self.putting = False  # an upload's reply loop is running

    def file_transfer_protocol_send(self, network: int, target_system: int, target_component: int,
                                    payload: Any) -> None:
        self._board._send("file_transfer_protocol", network, target_system, target_component, payload)

    def on_message(self, msg: Any) -> None:  # the board's receive thread
        if msg.get_type() == "FILE_TRANSFER_PROTOCOL":
            self.inbox.put(msg)

    def recv_match(self, condition: Any = None, type: Any = None, blocking: bool = False,  # noqa: A002
                   timeout: float | None = None) -> Any:
        # Waits up to `timeout` even when not blocking: MAVFTP's reply loop polls with timeout=0.1 and
        # blocking=False, which on a mavutil connection spins the CPU between replies.
        wait = timeout if timeout is not None else (1.0 if blocking else 0.0)
        if self.putting and getattr(self.client, "write_list", ()) is None:
            # the upload is over (a refused block ended it, and its session is closed): as above, end
            # pymavlink's wait for silence rather than sit out idle_detection_time
            self.client.last_send_time = 0.0
        try:
            msg = self.inbox.get(timeout=wait) if wait > 0 else self.inbox.get_nowait()
        except queue.Empty:
            return None
        payload = bytes(msg.payload)
        if len(payload) >= 16 and payload[3] == OP_ACK and payload[5] == OP_CRC32 and payload[4] == 4:
            self.last_crc = struct.unpack_from("<I", payload, 12)[0]
        last = getattr(self.client, "last_op", None)
        if (self.single_reply_op is not None and last is not None and len(payload) >= 6
                and payload[5] == self.single_reply_op == last.opcode
                and struct.unpack_from("<H", payload)[0] == (last.seq + 1) & 0xFFFF):
            # The answer to a one-reply request (mkdir, remove, rename, crc): pymavlink's reply loop has no
            # completion signal for these and waits out idle_detection_time (3.7 s) after it; marking its
            # last send as long ago ends the wait once it has handled this reply.
            self.client.last_send_time = 0.0
        return msg


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if len(self.lines) < 200:
            self.lines.append(f"{record.levelname.lower()}: {record.getMessage()}")


class BoardFtp:
    """pymavlink's MAVFTP client over a connected `MavlinkBoard`. Every failure is an `FtpFailed`."""

    def __init__(self, board: MavlinkBoard, *, retry_time_s: float = 0.5, idle_time_s: float = 3.7) -> None:
        self.board = board
        self._master = _Master(board)
        self._ftp: Any = None
        self._retry_time_s = retry_time_s
        self._idle_time_s = idle_time_s
        self.log: list[str] = []  # what pymavlink logged, all operations

    # -- lifetime --------------------------------------------------------------------------------
    def open(self) -> BoardFtp:
        from pymavlink import mavftp

        self.board.add_listener(self._master.on_message)
        settings = mavftp.MAVFTPSettings([
            ("debug", int, 0), ("pkt_loss_tx", int, 0), ("pkt_loss_rx", int, 0), ("max_backlog", int, 5),
            ("burst_read_size", int, 239), ("write_size", int, 239), ("write_qsize", int, 5),
            ("idle_detection_time", float, self._idle_time_s), ("read_retry_time", float, 1.0),
            ("retry_time", float, self._retry_time_s),
        ])
        with self._quiet():
            self._ftp = mavftp.MAVFTP(self._master, self.board.target_system, self.board.target_component,
                                      settings=settings)
        return self

    def close(self) -> None:
        self.board.remove_listener(self._master.on_message)
        self._ftp = None

    def __enter__(self) -> BoardFtp:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def _quiet(self) -> Iterator[_Collect]:
        """pymavlink's log records collected, not printed (it logs to the root logger)."""
        root = logging.getLogger()
        handler, level, saved = _Collect(), root.level, root.handlers[:]
        root.handlers = [handler]  # only ours while it runs (with none, Python prints warnings to stderr)
        root.setLevel(logging.INFO)
        try:
            yield handler
        finally:
            root.handlers = saved
            root.setLevel(level)
            self.log.extend(handler.lines)

    def _run(self, what: str, call: Any, ok_codes: tuple[int, ...] = (0,), single_reply_op: int | None = None
             ) -> int:
        if self._ftp is None:
            raise FtpFailed(f"{what}: MAVFTP not open")
        self._master.client, self._master.single_reply_op = self._ftp, single_reply_op
        try:
            with self._quiet() as log:
                ret = call()
        finally:
            self._master.single_reply_op = None
        code = int(ret.error_code)
        if code not in ok_codes:
            raise FtpFailed(f"{what}: {_describe(ret)}", code, log.lines)
        return code

    # -- operations ------------------------------------------------------------------------------
    def listdir(self, path: str) -> list[RemoteEntry]:
        """The entries of a remote folder; FtpFailed (code FileNotFound) when there is no such folder."""
        self._run(f"list {path}", lambda: self._ftp.cmd_list([path]))
        return [RemoteEntry(e.name, e.is_dir, int(e.size_b)) for e in self._ftp.list_result
                if e.name not in (".", "..")]

    def mkdir(self, path: str) -> bool:
        """Create a remote folder; False if it exists already."""
        ok = (0, ERR_FILE_EXISTS)
        return self._run(f"mkdir {path}", lambda: self._ftp.cmd_mkdir([path]), ok, OP_CREATE_DIR) == 0

    def remove(self, path: str) -> bool:
        """Remove a remote file; False if there was none."""
        ok = (0, ERR_FILE_NOT_FOUND)
        return self._run(f"remove {path}", lambda: self._ftp.cmd_rm([path]), ok, OP_REMOVE_FILE) == 0

    def rename(self, old: str, new: str) -> None:
        self._run(f"rename {old} -> {new}", lambda: self._ftp.cmd_rename([old, new]),
                  single_reply_op=OP_RENAME)

    def crc32(self, path: str) -> int:
        """ArduPilot's CRC32 of a remote file (compare with `ardupilot_crc32` of what was sent)."""
        self._master.last_crc = None
        self._run(f"crc {path}", lambda: self._ftp.cmd_crc([path]), single_reply_op=OP_CRC32)
        if self._master.last_crc is None:
            raise FtpFailed(f"crc {path}: the board answered without a CRC")
        return self._master.last_crc

    def put(self, data: bytes, path: str, timeout_s: float = 120.0) -> None:
        """Write `data` to the remote `path` (created or truncated). FtpFailed if any block was refused or
        the transfer did not complete; a partial file may then be left behind (the caller removes it)."""
        written: list[int | None] = []
        ftp = self._ftp

        def call() -> Any:
            ret = ftp.cmd_put(["-", path], fh=io.BytesIO(data), callback=written.append)
            if ret.error_code != 0:
                return ret
            self._master.putting = True
            try:
                return ftp.process_ftp_reply("put", timeout=max(timeout_s, self._idle_time_s + 1.0))
            finally:
                self._master.putting = False

        self._run(f"upload {path}", call)
        if not written or written[-1] != len(data):
            raise FtpFailed(f"upload {path}: the transfer did not complete "
                            f"({'no' if not written or written[-1] is None else written[-1]} of {len(data)} "
                            "bytes acknowledged)")

    def read(self, path: str, size: int) -> bytes:
        """Read `size` bytes of a remote file back (burst read)."""
        if self._ftp is None:
            raise FtpFailed(f"read {path}: MAVFTP not open")
        with self._quiet() as log:
            got = self._ftp.read(path, size)
        if got is None:
            raise FtpFailed(f"read {path}: no data", None, log.lines)
        return bytes(got)


def _describe(ret: Any) -> str:
    from pymavlink.mavftp import FtpError

    try:
        name = FtpError(ret.error_code).name
    except ValueError:
        name = f"error {ret.error_code}"
    words = {"FailErrno": f"file-system error (errno {ret.system_error})", "FileNotFound": "no such file",
             "FileExists": "already exists", "RemoteReplyTimeout": "no reply from the board",
             "NoSessionsAvailable": "the board's FTP sessions are busy", "Fail": "refused by the board",
             "InvalidSession": "the board's FTP session was closed"}
    return words.get(name, name)

