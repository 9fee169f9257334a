"""MAVFTP (FILE_TRANSFER_PROTOCOL) on the simulated board: a small file system and ArduPilot's FTP server.

What a ground station (pymavlink's `mavftp`, MAVProxy, Mission Planner) needs to put, get, list, remove,
rename and checksum files, with ArduPilot's semantics (libraries/GCS_MAVLink/GCS_FTP.cpp, the single-session
server of ArduPilot 4.x):

- every request is answered once: seq = request seq + 1, the request's session, req_opcode = the request's
  opcode, opcode ACK (128) or NAK (129), addressed to the sender's system and component; a repeated request
  (same seq) is answered with the same reply again, not executed twice;
- one open file at a time (OpenFileRO / CreateFile / OpenFileWO); a request on another session while a file
  is open and active is refused with InvalidSession; TerminateSession and ResetSessions close it;
- a NAK carries the error code in data[0]; a file-system error (FailErrno) is translated as ArduPilot does:
  ENOENT -> FileNotFound (10), EEXIST -> FileExists (8), anything else FailErrno (2) with errno in data[1]
  (a full card: ENOSPC, 28);
- ListDirectory entries are "F<name>\\t<size>\\0" and "D<name>\\0", from `offset` entries on, as many as fit
  in 239 bytes; past the last one NAK EndOfFile;
- CalcFileCRC32 answers ArduPilot's crc_crc32 (the reflected 0xEDB88320 table, initial value 0, no final
  xor) of the whole file; BurstReadFile streams the file from `offset` in blocks of `size` bytes (0: 239),
  the last block flagged burst_complete, then NAK EndOfFile if the burst ended at the end of the file.

The file system looks like a flight board's: an SD card at the root holding APM/ (LOGS, and scripts/ once
scripting has run), plus ArduPilot's read-only virtual folder @SYS. Paths may start with "/" or not. Nothing
here touches the host's disk: the files live as long as the plant process (so they survive the board's
reboots, as an SD card does).
"""

from __future__ import annotations

import errno
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from benchtool.protocols.mavftp import (
    DATA_LEN,
    ERR_EOF,
    ERR_FAIL,
    ERR_FAIL_ERRNO,
    ERR_FILE_EXISTS,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_DATA_SIZE,
    ERR_INVALID_SESSION,
    HEADER_FORMAT,
    HEADER_LEN,
    OP_ACK,
    OP_BURST_READ,
    OP_CRC32,
    OP_CREATE,
    OP_CREATE_DIR,
    OP_LIST,
    OP_NAK,
    OP_NONE,
    OP_OPEN_RO,
    OP_OPEN_WO,
    OP_READ,
    OP_REMOVE_DIR,
    OP_REMOVE_FILE,
    OP_RENAME,
    OP_RESET,
    OP_TERMINATE,
    OP_WRITE,
    ardupilot_crc32,
)

SESSION_TIMEOUT_S = 3.0  # ArduPilot's FTP_SESSION_TIMEOUT (ms 3000)
BURST_MAX_BLOCKS = 2000  # ArduPilot's transfer_size of one burst
VIRTUAL_DIRS = ("@SYS",)  # listed at the root like ArduPilot's virtual backends; nothing inside is served


class FsError(Exception):
    def __init__(self, err: int) -> None:
        super().__init__(errno.errorcode.get(err, str(err)))
        self.errno = err


def _norm(path: str) -> str:
    parts = [p for p in path.strip().split("/") if p not in ("", ".")]
    return "/".join(parts)


@dataclass
class BoardFs:
    """The board's SD card: files (bytes) and folders by normalised path ("" is the root).
    `capacity_b`: bytes the card can hold in all (None: unlimited); a write past it fails with ENOSPC."""

    capacity_b: int | None = None
    files: dict[str, bytearray] = field(default_factory=dict)
    dirs: set[str] = field(default_factory=lambda: {"", "APM", "APM/LOGS"})

    def used_b(self) -> int:
        return sum(len(b) for b in self.files.values())

    def _parent_ok(self, path: str) -> None:
        parent = path.rsplit("/", 1)[0] if "/" in path else ""
        if parent not in self.dirs:
            raise FsError(errno.ENOENT)

    def listdir(self, path: str) -> list[tuple[str, bool, int]]:
        """(name, is_dir, size) of a folder's entries, folders first, then files, each sorted."""
        p = _norm(path)
        if p not in self.dirs:
            raise FsError(errno.ENOENT)
        prefix = p + "/" if p else ""
        subdirs = sorted(d[len(prefix):] for d in self.dirs if d.startswith(prefix) and d != p
                         and "/" not in d[len(prefix):])
        files = sorted((f[len(prefix):], len(b)) for f, b in self.files.items() if f.startswith(prefix)
                       and "/" not in f[len(prefix):])
        out = [(d, True, 0) for d in subdirs] + [(f, False, n) for f, n in files]
        if p == "":
            out = [(v, True, 0) for v in VIRTUAL_DIRS] + out
        return out

    def read(self, path: str) -> bytes:
        p = _norm(path)
        if p in self.dirs:
            raise FsError(errno.EISDIR)
        if p not in self.files:
            raise FsError(errno.ENOENT)
        return bytes(self.files[p])

    def create(self, path: str, truncate: bool) -> str:
        p = _norm(path)
        if p in self.dirs or p.startswith("@"):
            raise FsError(errno.EISDIR if p in self.dirs else errno.EACCES)
        self._parent_ok(p)
        if truncate or p not in self.files:
            if not truncate:
                raise FsError(errno.ENOENT)  # OpenFileWO opens an existing file only (O_WRONLY)
            self.files[p] = bytearray()
        return p

    def write(self, path: str, offset: int, data: bytes) -> None:
        buf = self.files[path]
        end = offset + len(data)
        grow = max(0, end - len(buf))
        if self.capacity_b is not None and self.used_b() + grow > self.capacity_b:
            raise FsError(errno.ENOSPC)
        if offset > len(buf):
            buf.extend(bytes(offset - len(buf)))
        buf[offset:end] = data

    def mkdir(self, path: str) -> None:
        p = _norm(path)
        if p in self.dirs or p in self.files:
            raise FsError(errno.EEXIST)
        self._parent_ok(p)
        self.dirs.add(p)

    def remove(self, path: str, directory: bool) -> None:
        p = _norm(path)
        if directory:
            if p not in self.dirs or p == "":
                raise FsError(errno.ENOENT)
            if self.listdir(p):
                raise FsError(errno.ENOTEMPTY)
            self.dirs.discard(p)
            return
        if p in self.dirs:  # (FATFS's unlink removes an empty folder too; here files and folders stay apart)
            raise FsError(errno.EISDIR)
        if self.files.pop(p, None) is None:
            raise FsError(errno.ENOENT)

    def rename(self, old: str, new: str) -> None:
        o, n = _norm(old), _norm(new)
        if o not in self.files:
            raise FsError(errno.ENOENT)
        if n in self.files or n in self.dirs:  # FATFS f_rename refuses an existing destination
            raise FsError(errno.EEXIST)
        self._parent_ok(n)
        self.files[n] = self.files.pop(o)


@dataclass
class _Reply:
    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes
    sysid: int
    compid: int

    def payload(self) -> bytes:
        data = self.data[:DATA_LEN]
        return (struct.pack(HEADER_FORMAT, self.seq & 0xFFFF, self.session, self.opcode, self.size,
                            self.req_opcode, self.burst_complete, 0, self.offset)
                + data + bytes(DATA_LEN - len(data)))


#: send(target_system, target_component, 251-byte payload)
SendReply = Callable[[int, int, bytes], None]


class FtpServer:
    """ArduPilot's MAVFTP server over a `BoardFs`. `handle(payload, sysid, compid, now_s)` answers one
    FILE_TRANSFER_PROTOCOL request through `send`; `reset()` forgets every session (a reboot)."""

    def __init__(self, fs: BoardFs, send: SendReply) -> None:
        self.fs = fs
        self._send = send
        self.reset()
        self.counts: dict[int, int] = {}  # opcode -> requests handled (for the plant's record)

    def reset(self) -> None:
        self._fd: str | None = None  # the open file's path
        self._mode = ""  # "r" or "w"
        self._session = -1
        self._last_s = -1e9
        self._last: _Reply | None = None

    def _error(self, reply: _Reply, code: int, err: int | None = None) -> None:
        reply.opcode = OP_NAK
        if code == ERR_FAIL_ERRNO and err == errno.ENOENT:
            code = ERR_FILE_NOT_FOUND
        elif code == ERR_FAIL_ERRNO and err == errno.EEXIST:
            code = ERR_FILE_EXISTS
        if code == ERR_FAIL_ERRNO:
            reply.data, reply.size = bytes([code, (err or 0) & 0xFF]), 2
        else:
            reply.data, reply.size = bytes([code]), 1

    def _push(self, reply: _Reply, now_s: float) -> None:
        self._last_s = -1e9 if reply.req_opcode == OP_TERMINATE else now_s
        self._send(reply.sysid, reply.compid, reply.payload())

    def handle(self, payload: bytes, sysid: int, compid: int, now_s: float) -> None:
        payload = bytes(payload) + bytes(max(0, HEADER_LEN + DATA_LEN - len(payload)))
        seq, session, opcode, size, _req, _burst, _pad, offset = struct.unpack_from(HEADER_FORMAT, payload)
        data = payload[HEADER_LEN:HEADER_LEN + DATA_LEN]
        self.counts[opcode] = self.counts.get(opcode, 0) + 1
        last = self._last
        if (last is not None and (last.sysid, last.compid, last.session) == (sysid, compid, session)
                and (seq + 1) & 0xFFFF == last.seq):
            self._push(last, now_s)  # a re-sent request (our reply was lost): the same answer again
            return
        if opcode in (OP_ACK, OP_NAK):
            return  # ArduPilot eats these
        reply = _Reply((seq + 1) & 0xFFFF, session, OP_ACK, 0, opcode, 0, 0, b"", sysid, compid)
        self._last = reply
        if size > DATA_LEN:
            self._error(reply, ERR_INVALID_DATA_SIZE)
        elif session != self._session and opcode in (OP_TERMINATE, OP_RESET):
            pass  # terminating another session: just ACK (a reset also closes what is open)
        elif self._fd is not None and session != self._session and now_s - self._last_s < SESSION_TIMEOUT_S:
            self._error(reply, ERR_INVALID_SESSION)
        else:
            if self._fd is not None and session != self._session:  # the old session went idle: close it
                self._fd, self._session = None, -1
            if self._dispatch(opcode, size, offset, data, reply, now_s):
                return  # a burst pushed its own replies
        if opcode == OP_RESET:
            self._fd, self._session = None, -1
        self._push(reply, now_s)

    def _name(self, data: bytes, size: int, reply: _Reply) -> str | None:
        name = data.split(b"\0", 1)[0]
        if size == 0 or size not in (len(name), len(name) + 1):  # ArduPilot: strnlen(data) == size (+1: NUL)
            self._error(reply, ERR_INVALID_DATA_SIZE)
            return None
        return name.decode("ascii", "replace")

    def _dispatch(self, opcode: int, size: int, offset: int, data: bytes, reply: _Reply,
                  now_s: float) -> bool:
        """Fill in `reply`; True when the handler already sent its replies (a burst)."""
        fs = self.fs
        try:
            if opcode == OP_NONE:
                pass
            elif opcode in (OP_TERMINATE, OP_RESET):
                self._fd, self._session = None, -1
            elif opcode == OP_LIST:
                self._list(data, size, offset, reply)
            elif opcode in (OP_OPEN_RO, OP_CREATE, OP_OPEN_WO):
                stale = opcode == OP_OPEN_RO and now_s - self._last_s > SESSION_TIMEOUT_S
                if self._fd is not None and not stale:
                    self._error(reply, ERR_FAIL)  # one open file at a time
                    return False
                name = self._name(data, size, reply)
                if name is None:
                    return False
                if opcode == OP_OPEN_RO:
                    n = len(fs.read(name))
                    self._fd, self._mode = _norm(name), "r"
                    reply.data, reply.size = struct.pack("<I", n), 4
                else:
                    self._fd, self._mode = fs.create(name, truncate=opcode == OP_CREATE), "w"
                self._session = reply.session
            elif opcode in (OP_READ, OP_BURST_READ, OP_WRITE):
                if self._fd is None:
                    self._error(reply, ERR_FILE_NOT_FOUND)
                elif self._mode != ("w" if opcode == OP_WRITE else "r"):
                    self._error(reply, ERR_FAIL)
                elif opcode == OP_WRITE:
                    fs.write(self._fd, offset, data[:size])
                    reply.offset = offset
                elif opcode == OP_READ:
                    chunk = fs.read(self._fd)[offset:offset + min(size, DATA_LEN)]
                    if not chunk:
                        self._error(reply, ERR_EOF)
                    else:
                        reply.offset, reply.data, reply.size = offset, chunk, len(chunk)
                else:
                    return self._burst(size, offset, reply, now_s)
            elif opcode in (OP_CREATE_DIR, OP_REMOVE_FILE, OP_REMOVE_DIR, OP_CRC32):
                name = self._name(data, size, reply)
                if name is None:
                    return False
                if opcode == OP_CREATE_DIR:
                    fs.mkdir(name)
                elif opcode == OP_CRC32:
                    reply.data, reply.size = struct.pack("<I", ardupilot_crc32(fs.read(name))), 4
                else:
                    fs.remove(name, directory=opcode == OP_REMOVE_DIR)
            elif opcode == OP_RENAME:
                parts = data[:size].split(b"\0")
                if size == 0 or len(parts) < 2 or not parts[0] or not parts[1]:
                    self._error(reply, ERR_INVALID_DATA_SIZE)
                else:
                    fs.rename(parts[0].decode("ascii", "replace"), parts[1].decode("ascii", "replace"))
            else:  # TruncateFile and anything unknown: ArduPilot NAKs them with Fail
                self._error(reply, ERR_FAIL)
        except FsError as exc:
            self._error(reply, ERR_FAIL_ERRNO, exc.errno)
        return False

    def _list(self, data: bytes, size: int, offset: int, reply: _Reply) -> None:
        reply.offset = offset
        name = self._name(data, size, reply)
        if name is None:
            return
        entries = self.fs.listdir(name)[offset:]
        out = bytearray()
        for entry, is_dir, n in entries:
            item = (f"D{entry}" if is_dir else f"F{entry}\t{n}").encode() + b"\0"
            if len(out) + len(item) >= DATA_LEN:
                break
            out += item
        if not out:
            self._error(reply, ERR_EOF)
            return
        reply.data, reply.size = bytes(out), len(out)

    def _burst(self, size: int, offset: int, reply: _Reply, now_s: float) -> bool:
        block = size or DATA_LEN
        content = self.fs.read(self._fd or "")
        for i in range(BURST_MAX_BLOCKS):
            chunk = content[offset + i * block: offset + (i + 1) * block]
            if not chunk:
                self._error(reply, ERR_EOF)
                return False  # the caller pushes the NAK (at the offset where the file ended)
            reply.opcode, reply.data, reply.size = OP_ACK, chunk, len(chunk)
            reply.offset = offset + i * block
            reply.burst_complete = int(len(chunk) < block or i == BURST_MAX_BLOCKS - 1)
            self._push(reply, now_s)
            if len(chunk) < block:
                reply.offset += len(chunk)
            reply.seq = (reply.seq + 1) & 0xFFFF
        return True
