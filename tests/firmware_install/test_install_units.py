"""The install's decisions on their own, with a stand-in for the board's file system (no link): where the
scripts go, the read-back when a board refuses CRC, and what a failed clean-up is called."""

from __future__ import annotations

import pytest

from benchtool.devices.board_ftp import FtpFailed, RemoteEntry
from benchtool.procedures import firmware_install as fi
from benchtool.protocols.mavftp import ERR_FAIL, ERR_FILE_NOT_FOUND, ardupilot_crc32


class FakeFtp:
    def __init__(self, root: list[str], *, crc: bool = True, removable: bool = True,
                 fail_put_at: int | None = None) -> None:
        self.root = [RemoteEntry(n.rstrip("/"), n.endswith("/"), 0) for n in root]
        self.files: dict[str, bytes] = {}
        self.crc, self.removable, self.fail_put_at = crc, removable, fail_put_at
        self.calls: list[str] = []

    def listdir(self, path):
        self.calls.append(f"list {path}")
        if path == "/":
            return self.root
        return [RemoteEntry(p.rsplit("/", 1)[1], False, len(b)) for p, b in self.files.items()
                if p.startswith(path + "/")]

    def mkdir(self, path):
        self.calls.append(f"mkdir {path}")
        return True

    def put(self, data, path):
        self.calls.append(f"put {path}")
        if self.fail_put_at is not None:
            self.files[path] = data[:self.fail_put_at]
            raise FtpFailed(f"upload {path}: file-system error (errno 28)", 2)
        self.files[path] = data

    def crc32(self, path):
        self.calls.append(f"crc {path}")
        if not self.crc:
            raise FtpFailed(f"crc {path}: refused by the board", ERR_FAIL)
        if path not in self.files:
            raise FtpFailed(f"crc {path}: no such file", ERR_FILE_NOT_FOUND)
        return ardupilot_crc32(self.files[path])

    def read(self, path, size):
        self.calls.append(f"read {path}")
        return self.files[path][:size]

    def remove(self, path):
        self.calls.append(f"remove {path}")
        if not self.removable:
            raise FtpFailed(f"remove {path}: no reply from the board")
        return self.files.pop(path, None) is not None

    def rename(self, old, new):
        self.calls.append(f"rename {old} {new}")
        self.files[new] = self.files.pop(old)


def _result(data: bytes) -> fi.InstallResult:
    return fi.InstallResult(url="x", script="benchtool_etc.lua", bytes=len(data), crc32=ardupilot_crc32(data))


@pytest.mark.parametrize("root,given,want", [
    (["@SYS/", "APM/"], None, "/APM/scripts"),                    # a board's SD card
    (["eeprom.bin", "logs/", "terrain/"], None, "/scripts"),      # SITL's working folder
    (["@SYS/", "APM/"], "lua/", "/lua"),                          # named by the user
])
def test_the_scripts_folder(root, given, want):
    assert fi._scripts_dir(FakeFtp(root), given) == want


def test_no_sd_card_is_a_refusal():
    with pytest.raises(fi.InstallRefused, match="no SD card"):
        fi._scripts_dir(FakeFtp(["@SYS/", "@PARAM/"]), None)


def test_a_board_without_crc_is_read_back():
    data = b"-- lua\n" * 100
    ftp = FakeFtp(["APM/"], crc=False)
    res = _result(data)
    fi._upload(ftp, data, res, None, lambda line: None)
    assert res.path == "/APM/scripts/benchtool_etc.lua" and ftp.files == {res.path: data}
    assert "read /APM/scripts/benchtool_etc.tmp" in ftp.calls and f"read {res.path}" in ftp.calls
    ftp.files[res.path] = data[:-1] + b"X"  # what it holds differs: caught by the read-back too
    with pytest.raises(FtpFailed, match="differs"):
        fi._check_copy(ftp, res.path, data, res.crc32)


def test_a_partial_file_that_cannot_be_removed_is_said_so():
    data = b"-- lua\n" * 100
    ftp = FakeFtp(["APM/"], removable=False, fail_put_at=100)
    with pytest.raises(fi.InstallRefused) as exc:
        fi._upload(ftp, data, _result(data), None, lambda line: None)
    assert "could not be removed (not a .lua" in str(exc.value) and "SCR_ENABLE unchanged" in str(exc.value)
    ftp = FakeFtp(["APM/"], fail_put_at=100)
    with pytest.raises(fi.InstallRefused, match="the partial file was removed"):
        fi._upload(ftp, data, _result(data), None, lambda line: None)
    assert ftp.files == {}
