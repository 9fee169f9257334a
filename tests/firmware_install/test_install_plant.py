"""`benchtool firmware install` end to end against the plant process (a stock board over TCP): the install,
and each refusal (no scripting, old firmware, an upload that fails mid-way) leaving the board as it was.

Wall-clock waits here are generous bounds, not measurements: a busy machine only makes them slower."""

from __future__ import annotations

import pytest

from benchtool.cli.firmware import main
from benchtool.devices.board import MavlinkBoard, ParamError
from benchtool.devices.board_ftp import BoardFtp, FtpFailed, ardupilot_crc32
from benchtool.firmware.script import SCR_HEAP_SIZE, SCRIPT_NAME, render_script
from benchtool.plant.launcher import start_plant


def _board(plant) -> MavlinkBoard:
    board = MavlinkBoard(plant.mavlink_url)
    board.connect(heartbeat_timeout_s=20)
    return board


def _scripts(board: MavlinkBoard) -> list[tuple[str, int]] | None:
    with BoardFtp(board) as ftp:
        try:
            return [(e.name, e.size_b) for e in ftp.listdir("/APM/scripts")]
        except FtpFailed:
            return None  # no scripts folder


def _one_error_line(capsys) -> str:
    """The one error line (after the progress lines), and no traceback."""
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("benchtool firmware: ")]
    assert len(errors) == 1 and err[-1] == errors[0] and "Traceback" not in "".join(err), err
    return errors[0]


def test_install_on_a_stock_board_end_to_end(capsys):
    with start_plant("--stock-firmware", speed=5) as plant:  # TCP: the reboot drops the link
        board = _board(plant)
        try:
            with pytest.raises(ParamError):  # stock: no contract until the script runs
                board.get_param("ETC_RULE", timeout_s=1.0, retries=1)
            assert board.get_param("SCR_ENABLE") == 0
        finally:
            board.close()
        rc = main(["install", "--board", plant.mavlink_url, "--json"])
        out = capsys.readouterr().out
        assert rc == 0, out
        import json

        doc = json.loads(out.strip().splitlines()[-1])
        assert doc["ok"] and doc["rebooted"] and doc["path"] == f"/APM/scripts/{SCRIPT_NAME}"
        assert doc["steps_done"] == ["connect", "identify", "scripting", "locate", "upload", "place",
                                     "enable", "reboot", "verify"]
        assert doc["params_before"] == {"SCR_ENABLE": 0.0, "SCR_HEAP_SIZE": 44032.0}
        assert doc["params_set"] == {"SCR_ENABLE": 1.0, "SCR_HEAP_SIZE": float(SCR_HEAP_SIZE)}
        assert doc["firmware"]["text"] == "ArduCopter 4.5.0-official" and doc["etc_missing"] == []
        board = _board(plant)
        try:
            assert board.get_param("ETC_RULE") == 0  # the contract's parameters, after the reboot
            assert board.get_param("ETC_ENABLE") == 0  # the script's switch: nothing overridden yet
            scr = board.get_params(["SCR_ENABLE", "SCR_HEAP_SIZE"])
            assert scr == {"SCR_ENABLE": 1, "SCR_HEAP_SIZE": SCR_HEAP_SIZE}
            lua = render_script().encode()
            assert _scripts(board) == [(SCRIPT_NAME, len(lua))]  # the .tmp renamed away
            with BoardFtp(board) as ftp:
                assert ftp.crc32(f"/APM/scripts/{SCRIPT_NAME}") == ardupilot_crc32(lua)
        finally:
            board.close()
        boots = [r for r in plant.records() if r.get("what") == "boot"]
        assert len(boots) == 1 and boots[0]["script"] == SCRIPT_NAME
        # again: the older copy is replaced, scripting is already on, the board reboots once more
        assert main(["install", "--board", plant.mavlink_url, "--json"]) == 0
        again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert again["params_set"] == {} and again["etc_missing"] == [] and again["rebooted"]
        board = _board(plant)
        try:
            assert _scripts(board) == [(SCRIPT_NAME, len(lua))]
        finally:
            board.close()
        ftp_ops = [r["fields"]["payload"][3] for r in plant.records()
                   if r.get("msg") == "FILE_TRANSFER_PROTOCOL"]
        assert 14 in ftp_ops and 13 in ftp_ops and 6 in ftp_ops and 7 in ftp_ops  # crc, rename, create, write


def test_refuses_a_board_without_scripting(capsys):
    with start_plant("--stock-firmware", "--no-scripting", speed=5) as plant:  # no reboot: any speed
        rc = main(["install", "--board", plant.mavlink_url])
        line = _one_error_line(capsys)
        assert rc == 2 and "board without scripting" in line and "SCR_ENABLE" in line
        board = _board(plant)
        try:
            assert _scripts(board) is None  # nothing was uploaded
        finally:
            board.close()


def test_refuses_an_old_firmware(capsys):
    with start_plant("--stock-firmware", "--firmware-version", "4.3.7", speed=5) as plant:
        rc = main(["install", "--board", plant.mavlink_url])
        line = _one_error_line(capsys)
        assert rc == 2 and "old firmware" in line and "4.3.7" in line and "4.4" in line
        board = _board(plant)
        try:
            assert board.get_param("SCR_ENABLE") == 0
            assert _scripts(board) is None
        finally:
            board.close()


def test_a_failed_upload_leaves_no_file_and_scripting_as_it_was(capsys):
    # a card with room for part of the script: the writes fail mid-way with ENOSPC, as on a full card
    with start_plant("--stock-firmware", "--sd-capacity", str(len(render_script()) // 2), speed=5) as plant:
        rc = main(["install", "--board", plant.mavlink_url])
        line = _one_error_line(capsys)
        assert rc == 2 and "upload failed" in line and "SCR_ENABLE unchanged" in line
        board = _board(plant)
        try:
            assert _scripts(board) == []  # the folder was made; the partial file is gone
            assert board.get_param("SCR_ENABLE") == 0
        finally:
            board.close()
        writes = [r for r in plant.records() if r.get("msg") == "FILE_TRANSFER_PROTOCOL"
                  and r["fields"]["payload"][3] == 7]
        assert len(writes) >= 2  # it did get part of the way



def test_parameters_the_board_refuses_are_put_back_and_the_script_removed(capsys):
    from benchtool.procedures.firmware_install import InstallRefused, run_install

    with start_plant("--stock-firmware", speed=5) as plant:
        with pytest.raises(InstallRefused, match="SCR_HEAP_SIZE") as exc:  # past the board's range
            run_install(plant.mavlink_url, render_script(), script_name=SCRIPT_NAME, heap_b=4 << 20)
        assert "removed" in str(exc.value)
        board = _board(plant)
        try:
            scr = board.get_params(["SCR_ENABLE", "SCR_HEAP_SIZE"])
            assert scr == {"SCR_ENABLE": 0, "SCR_HEAP_SIZE": 44032}
            assert _scripts(board) == []  # uploaded, verified, then taken away again
        finally:
            board.close()


def test_a_script_that_offers_no_etc_parameters_fails_after_the_reboot():
    from benchtool.procedures.firmware_install import InstallFailed, run_install

    with start_plant("--stock-firmware", speed=5) as plant:
        other = 'gcs:send_text(6, "not benchtool")\n'
        with pytest.raises(InstallFailed, match="no ETC_ parameters 2 s after the reboot") as exc:
            run_install(plant.mavlink_url, other, script_name="other.lua", heap_b=SCR_HEAP_SIZE,
                        params_timeout_s=2.0)
        assert "Lua:" in str(exc.value)  # the board's own account of its scripts, in the one line
        board = _board(plant)
        try:
            assert board.get_param("SCR_ENABLE") == 1  # complete and enabled: nothing half-done
            assert _scripts(board) == [("other.lua", len(other))]
        finally:
            board.close()
