"""`benchtool firmware script` and `benchtool firmware install --dry-run`: what they write and list, and the
usage errors (one line, exit 2). Nothing here touches a board."""

from __future__ import annotations

import json

import pytest

from benchtool import __version__
from benchtool.cli.firmware import contract_fingerprint, main
from benchtool.devices.board_ftp import ardupilot_crc32
from benchtool.firmware.script import SCR_HEAP_SIZE, SCRIPT_NAME, render_script

STEPS = ["connect", "identify", "scripting", "locate", "upload", "place", "enable", "reboot", "verify"]


def test_dry_run_lists_the_plan_as_json(capsys):
    assert main(["install", "--dry-run", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dry_run"] is True and doc["board"] is None and doc["script"] == SCRIPT_NAME
    assert [s["name"] for s in doc["steps"]] == STEPS
    assert [s["index"] for s in doc["steps"]] == list(range(1, 10))
    text = " ".join(s["description"] for s in doc["steps"])
    for needle in ("AUTOPILOT_VERSION", "SCR_ENABLE", "/APM/scripts", "CRC32", "PREFLIGHT_REBOOT_SHUTDOWN",
                   "ETC_", f"SCR_HEAP_SIZE >= {SCR_HEAP_SIZE}", f"{len(render_script().encode())} bytes"):
        assert needle in text, needle


def test_dry_run_text_names_the_board_and_scripts_dir(capsys):
    assert main(["install", "--dry-run", "--board", "/dev/ttyACM0", "--scripts-dir", "/sd/lua"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"install {SCRIPT_NAME}") and "/dev/ttyACM0" in out[0]
    assert [line.split()[1] for line in out[1:]] == STEPS
    assert "/sd/lua" in out[4]


@pytest.mark.parametrize("argv,needle", [
    (["install"], "--board URL is needed"),
    (["install", "--board", "tcp:127.0.0.1:1", "--heartbeat-timeout", "0"], "--heartbeat-timeout"),
    (["install", "--dry-run", "--variant", "nope"], "invalid choice"),
    (["script"], "--out"),
    ([], "script,install"),
])
def test_usage_errors_are_one_line(capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        rc = main(argv)
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_script_writes_the_lua_the_parm_and_their_provenance(tmp_path, capsys):
    out = tmp_path / "fw"
    assert main(["script", "--out", str(out), "--variant", "thesis", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    lua = (out / SCRIPT_NAME).read_text(encoding="utf-8")
    assert lua == render_script("thesis")
    parm = (out / "benchtool_etc-defaults.parm").read_text(encoding="utf-8").splitlines()
    assert parm[0].startswith("# ETC_ defaults") and f"benchtool {__version__}" in parm[1]
    assert f"board contract sha256 {contract_fingerprint()}" in parm[1]
    values = dict(line.split(",") for line in parm if line and not line.startswith("#"))
    assert values["ETC_ENABLE"] == "0" and values["ETC_VARIANT"] == "1"  # thesis
    side = json.loads((out / "firmware.json").read_text())
    assert side == doc and doc["variant"] == "thesis" and doc["heap_bytes"] == SCR_HEAP_SIZE
    assert doc["crc32_ardupilot"] == f"{ardupilot_crc32(lua.encode()):08x}"
    assert doc["schema"] == "benchtool/firmware-script" and doc["versions"]["benchtool"] == __version__


def test_script_out_that_is_a_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["script", "--out", str(f)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
