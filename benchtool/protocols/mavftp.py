"""MAVFTP (the FILE_TRANSFER_PROTOCOL message's payload) as both ends agree on it: opcodes, error codes, the
12-byte header, and the CRC32 ArduPilot answers to CalcFileCRC32 (mavlink.io/en/services/ftp.html;
ArduPilot's libraries/GCS_MAVLink/GCS_FTP.cpp). The plant's server and the host's client both use this."""

from __future__ import annotations

import zlib

# opcodes (the same numbers as pymavlink.mavftp_op)
OP_NONE, OP_TERMINATE, OP_RESET, OP_LIST, OP_OPEN_RO, OP_READ, OP_CREATE, OP_WRITE = range(8)
OP_REMOVE_FILE, OP_CREATE_DIR, OP_REMOVE_DIR, OP_OPEN_WO, OP_TRUNCATE, OP_RENAME, OP_CRC32 = range(8, 15)
OP_BURST_READ = 15
OP_ACK, OP_NAK = 128, 129
# error codes in a NAK's data[0]
ERR_FAIL, ERR_FAIL_ERRNO, ERR_INVALID_DATA_SIZE, ERR_INVALID_SESSION = 1, 2, 3, 4
ERR_EOF, ERR_UNKNOWN_COMMAND, ERR_FILE_EXISTS, ERR_FILE_NOT_FOUND = 6, 7, 8, 10

#: seq (uint16), session, opcode, size, req_opcode, burst_complete, padding (uint8 each), offset (uint32)
HEADER_FORMAT = "<HBBBBBBI"
HEADER_LEN = 12
DATA_LEN = 239  # the message's 251-byte payload less the header


def ardupilot_crc32(data: bytes, crc: int = 0) -> int:
    """ArduPilot's crc_crc32 (AP_Math/crc.cpp), which CalcFileCRC32 runs over a file from 0: the IEEE
    (reflected 0xEDB88320) table without zlib's pre- and post-inversion, so crc_crc32(0, d) equals
    ~zlib.crc32(d, ~0) and differs from zlib.crc32(d)."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
