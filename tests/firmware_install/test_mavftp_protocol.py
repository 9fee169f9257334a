"""The plant's MAVFTP server byte for byte (ArduPilot's GCS_FTP semantics), and pymavlink's own client
(`pymavlink.mavftp.MAVFTP`) driving it in-process: which opcodes go out for put/get/list/crc/remove."""

from __future__ import annotations

import errno
import queue
import struct
import zlib

import pytest
from pymavlink import mavftp
from pymavlink.mavftp_op import FTP_OP

from benchtool.plant import mavftp as srv
from benchtool.protocols import mavftp as ftp_proto


def _table_crc32(data: bytes, crc: int = 0) -> int:
    """AP_Math's crc_crc32, written out bit by bit (reflected 0xEDB88320, no inversion)."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def test_crc32_is_ardupilots_not_zlibs():
    data = b"local x = 1\n" * 50
    assert ftp_proto.ardupilot_crc32(data) == _table_crc32(data)
    assert ftp_proto.ardupilot_crc32(data) != zlib.crc32(data)
    assert ftp_proto.ardupilot_crc32(b"") == 0
    assert ftp_proto.ardupilot_crc32(data[7:], ftp_proto.ardupilot_crc32(data[:7])) == _table_crc32(data)


class Wire:
    """A server and what it sent: (target_system, target_component, payload)."""

    def __init__(self, capacity_b: int | None = None) -> None:
        self.fs = srv.BoardFs(capacity_b=capacity_b)
        self.sent: list[tuple[int, int, bytes]] = []
        self.server = srv.FtpServer(self.fs, lambda s, c, p: self.sent.append((s, c, p)))
        self.now = 0.0

    def request(self, seq: int, opcode: int, *, session: int = 0, offset: int = 0, data: bytes = b"",
                size: int | None = None) -> list[bytes]:
        op = FTP_OP(seq, session, opcode, len(data) if size is None else size, 0, 0, offset, bytearray(data))
        payload = bytes(op.pack()) + bytes(251 - 12 - len(data))
        n = len(self.sent)
        self.server.handle(payload, 255, 190, self.now)
        out = self.sent[n:]
        assert all(s == 255 and c == 190 for s, c, _ in out)  # answered to the sender
        assert all(len(p) == 251 for _, _, p in out)
        return [p for _, _, p in out]


def _hdr(p: bytes) -> tuple[int, int, int, int, int, int, int]:
    seq, session, opcode, size, req, burst, _pad, offset = struct.unpack_from("<HBBBBBBI", p)
    return seq, session, opcode, size, req, burst, offset


def test_exact_reply_bytes_for_create_write_crc_terminate():
    w = Wire()
    name = b"APM/scripts/a.tmp"
    w.fs.dirs.add("APM/scripts")
    (r,) = w.request(7, ftp_proto.OP_CREATE, session=3, data=name)
    assert r == struct.pack("<HBBBBBBI", 8, 3, 128, 0, ftp_proto.OP_CREATE, 0, 0, 0) + bytes(239)
    (r,) = w.request(8, ftp_proto.OP_WRITE, session=3, offset=0, data=b"hello ")
    assert r[:12] == struct.pack("<HBBBBBBI", 9, 3, 128, 0, ftp_proto.OP_WRITE, 0, 0, 0)
    (r,) = w.request(9, ftp_proto.OP_WRITE, session=3, offset=6, data=b"world")
    assert _hdr(r) == (10, 3, 128, 0, ftp_proto.OP_WRITE, 0, 6)
    (r,) = w.request(10, ftp_proto.OP_TERMINATE, session=3)
    assert _hdr(r) == (11, 3, 128, 0, ftp_proto.OP_TERMINATE, 0, 0)
    assert w.fs.read("APM/scripts/a.tmp") == b"hello world"
    (r,) = w.request(11, ftp_proto.OP_CRC32, session=4, data=b"/" + name)  # a leading "/" is the same path
    assert _hdr(r) == (12, 4, 128, 4, ftp_proto.OP_CRC32, 0, 0)
    assert struct.unpack_from("<I", r, 12)[0] == _table_crc32(b"hello world")
    assert r[16:] == bytes(235)


def test_naks_carry_ardupilots_error_codes():
    w = Wire(capacity_b=10)
    (r,) = w.request(1, ftp_proto.OP_OPEN_RO, data=b"/APM/nothing.lua")
    assert _hdr(r)[2:4] == (129, 1) and r[12] == ftp_proto.ERR_FILE_NOT_FOUND  # ENOENT -> FileNotFound (10)
    (r,) = w.request(2, ftp_proto.OP_CREATE_DIR, data=b"APM")
    assert r[12] == ftp_proto.ERR_FILE_EXISTS  # EEXIST -> FileExists (8)
    (r,) = w.request(3, ftp_proto.OP_CREATE, data=b"APM/x.lua")
    assert r[3] == 128
    (r,) = w.request(4, ftp_proto.OP_WRITE, offset=0, data=b"0123456789abc")  # past the card's 10 bytes
    assert _hdr(r)[2:4] == (129, 2) and r[12:14] == bytes([ftp_proto.ERR_FAIL_ERRNO, errno.ENOSPC])
    (r,) = w.request(5, ftp_proto.OP_WRITE, session=9, offset=0, data=b"x")  # another session, file active
    assert r[3] == 129 and r[12] == ftp_proto.ERR_INVALID_SESSION
    (r,) = w.request(6, ftp_proto.OP_CREATE, data=b"APM/y.lua")
    assert r[3] == 129 and r[12] == ftp_proto.ERR_FAIL  # one open file at a time
    assert w.request(7, ftp_proto.OP_TERMINATE)[0][3] == 128
    (r,) = w.request(6, ftp_proto.OP_CREATE, data=b"APM/y.lua", size=3)  # size disagrees with the name
    assert r[12] == ftp_proto.ERR_INVALID_DATA_SIZE
    (r,) = w.request(7, ftp_proto.OP_TRUNCATE, data=b"APM/x.lua")
    assert r[3] == 129 and r[12] == ftp_proto.ERR_FAIL  # ArduPilot NAKs TruncateFile with Fail
    (r,) = w.request(8, ftp_proto.OP_RESET, session=0)
    assert r[3] == 128 and w.server._fd is None


def test_a_resent_request_gets_the_same_reply_and_runs_once():
    w = Wire()
    w.request(1, ftp_proto.OP_CREATE, data=b"APM/a.lua")
    first = w.request(2, ftp_proto.OP_WRITE, offset=0, data=b"abc")
    again = w.request(2, ftp_proto.OP_WRITE, offset=0, data=b"abc")  # the reply was lost: sent again
    assert first == again
    assert w.server.counts[ftp_proto.OP_WRITE] == 2 and w.fs.read("APM/a.lua") == b"abc"


def test_list_and_burst_read():
    w = Wire()
    w.fs.dirs.add("APM/scripts")
    w.fs.files["APM/scripts/a.lua"] = bytearray(b"x" * 500)
    (r,) = w.request(1, ftp_proto.OP_LIST, data=b"/")
    assert r[12:12 + r[4]] == b"D@SYS\0DAPM\0"
    (r,) = w.request(2, ftp_proto.OP_LIST, data=b"/APM", offset=0)
    assert r[12:12 + r[4]] == b"DLOGS\0Dscripts\0"
    (r,) = w.request(3, ftp_proto.OP_LIST, data=b"/APM/scripts")
    assert r[12:12 + r[4]] == b"Fa.lua\t500\0"
    (r,) = w.request(4, ftp_proto.OP_LIST, data=b"/APM/scripts", offset=1)
    assert r[3] == 129 and r[12] == ftp_proto.ERR_EOF
    (r,) = w.request(5, ftp_proto.OP_OPEN_RO, data=b"APM/scripts/a.lua")
    assert r[4] == 4 and struct.unpack_from("<I", r, 12)[0] == 500
    replies = w.request(6, ftp_proto.OP_BURST_READ, size=239, offset=0)
    heads = [_hdr(p) for p in replies]
    assert [(h[0], h[2], h[3], h[5], h[6]) for h in heads] == [
        (7, 128, 239, 0, 0), (8, 128, 239, 0, 239), (9, 128, 22, 1, 478), (10, 129, 1, 1, 500)]
    assert b"".join(p[12:12 + _hdr(p)[3]] for p in replies[:3]) == b"x" * 500
    assert replies[3][12] == ftp_proto.ERR_EOF


class LoopbackMaster:
    """What pymavlink's MAVFTP needs of a connection, wired straight to the server (no sockets, threads)."""

    source_system, source_component = 255, 190

    def __init__(self, wire: Wire) -> None:
        self.wire = wire
        self.mav = self
        self.inbox: queue.Queue = queue.Queue()
        self.opcodes: list[int] = []

    def file_transfer_protocol_send(self, network, target_system, target_component, payload):
        payload = bytes(payload)
        self.opcodes.append(payload[3])
        n = len(self.wire.sent)
        self.wire.server.handle(payload, self.source_system, self.source_component, self.wire.now)
        for s, c, p in self.wire.sent[n:]:
            self.inbox.put(_Msg(s, c, p))

    def recv_match(self, condition=None, type=None, blocking=False, timeout=None):  # noqa: A002
        try:
            return self.inbox.get_nowait()
        except queue.Empty:
            return None


class _Msg:
    def __init__(self, s: int, c: int, payload: bytes) -> None:
        self.target_system, self.target_component, self.payload = s, c, list(payload)

    def get_type(self) -> str:
        return "FILE_TRANSFER_PROTOCOL"


@pytest.fixture
def client():
    wire = Wire()
    master = LoopbackMaster(wire)
    settings = mavftp.MAVFTPSettings([
        ("debug", int, 0), ("pkt_loss_tx", int, 0), ("pkt_loss_rx", int, 0), ("max_backlog", int, 5),
        ("burst_read_size", int, 239), ("write_size", int, 239), ("write_qsize", int, 5),
        ("idle_detection_time", float, 0.3), ("read_retry_time", float, 0.2), ("retry_time", float, 0.5)])
    ftp = mavftp.MAVFTP(master, 1, 1, settings=settings)
    master.opcodes.clear()  # the ResetSessions of the constructor
    return wire, master, ftp


def test_pymavlink_client_put_get_list_crc_remove(client):
    import io

    wire, master, ftp = client
    data = bytes(range(256)) * 3  # 768 bytes: 4 blocks of 239
    assert ftp.cmd_mkdir(["/APM/scripts"]).error_code == 0
    assert master.opcodes == [ftp_proto.OP_CREATE_DIR]
    master.opcodes.clear()
    assert ftp.cmd_put(["-", "/APM/scripts/s.tmp"], fh=io.BytesIO(data)).error_code == 0
    assert ftp.process_ftp_reply("put", timeout=10).error_code == 0
    assert master.opcodes[0] == ftp_proto.OP_CREATE and master.opcodes[-1] == ftp_proto.OP_TERMINATE
    assert sorted(set(master.opcodes[1:-1])) == [ftp_proto.OP_WRITE] and len(master.opcodes[1:-1]) >= 4
    assert wire.fs.read("APM/scripts/s.tmp") == data
    master.opcodes.clear()
    assert ftp.read("/APM/scripts/s.tmp", len(data)) == data
    assert master.opcodes[:2] == [ftp_proto.OP_OPEN_RO, ftp_proto.OP_BURST_READ]
    assert ftp_proto.OP_TERMINATE in master.opcodes
    assert ftp.cmd_list(["/APM/scripts"]).error_code == 0
    assert [(e.name, e.size_b) for e in ftp.list_result] == [("s.tmp", 768)]
    master.opcodes.clear()
    assert ftp.cmd_crc(["/APM/scripts/s.tmp"]).error_code == 0
    assert ftp.cmd_rename(["/APM/scripts/s.tmp", "/APM/scripts/s.lua"]).error_code == 0
    assert ftp.cmd_rm(["/APM/scripts/s.lua"]).error_code == 0
    assert master.opcodes == [ftp_proto.OP_CRC32, ftp_proto.OP_RENAME, ftp_proto.OP_REMOVE_FILE]
    assert ftp.cmd_rm(["/APM/scripts/s.lua"]).error_code == mavftp.FtpError.FileNotFound
    assert wire.fs.listdir("APM/scripts") == []
