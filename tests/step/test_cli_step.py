"""`benchtool step` on the command line without hardware: dry runs, bad input is one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from benchtool.cli.step import main


def test_dry_run_json_lists_the_plan(capsys, tmp_path):
    assert main(["--campaign", "table5_2", "--dry-run", "--json", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dry_run"] is True and doc["campaign"]["name"] == "table5_2"
    assert [r["rule"] for r in doc["runs"]] == ["periodic", "3.12", "3.17", "3.17", "3.18", "3.18"]
    assert [r.get("alpha") for r in doc["runs"][2:4]] == [0.1, 0.01]
    assert [r.get("delta_e") for r in doc["runs"][4:]] == [0.1, 0.01]
    for r in doc["runs"]:
        assert [s["roll_deg"] for s in r["reference"]] == [0.0, -45.0, 45.0, 0.0]
        assert r["parameters"]["ETC_RULE"] == r["rule_code"]
        assert not any(s["action"] == "arm" for s in r["steps"])  # no --arm, no arming
    assert doc["out"].startswith(str(tmp_path)) and doc["out"].endswith("table5_2")
    assert not any(tmp_path.iterdir())  # a dry run writes nothing


def test_dry_run_text_and_subset(capsys):
    assert main(["--campaign", "table5_2", "--dry-run", "--arm", "--runs", "3.12,3.18-0.01"]) == 0
    out = capsys.readouterr().out
    assert "run 2: 3.12" in out and "run 6: 3.18-0.01" in out and "periodic" not in out.split("\n", 1)[1]
    assert "arm" in out and "disarm (motors to minimum)" in out


def test_dry_run_with_files(capsys, tmp_path):
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"c_T_N_per_us": 0.0069}))
    assert main(["--campaign", "table5_2", "--dry-run", "--json", "--calibration", str(cal)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["files"][0]["role"] == "calibration" and doc["files"][0]["values"] == {"c_T_N_per_us": 0.0069}
    assert all(r["parameters"]["ETC_CT"] == 0.0069 for r in doc["runs"])


@pytest.mark.parametrize("argv,needle", [
    (["--campaign", "nosuch"], "no built-in named 'nosuch'"),
    (["--campaign", "table5_2", "--dry-run", "--runs", "3.99"], "--runs: no run '3.99'"),
    (["--campaign", "table5_2"], "--board"),
    (["--campaign", "table5_2", "--board", "tcp:127.0.0.1:9", "--arm"], "--yes"),
])
def test_usage_errors_exit_2(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_bad_campaign_file_exits_2_naming_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[campaign]\nname = "x"\n[controller]\nc_T_N_per_us = 0.0065\nJ1_kg_m2 = 0.015\n'
                   '[[reference.step]]\nroll_deg = -45\nhold_s = 1\n[[run]]\nrule = "3.18"\ndelta_e = -0.1\n')
    proc = subprocess.run([sys.executable, "-m", "benchtool", "step", "--campaign", str(bad), "--dry-run"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "run[0].delta_e" in proc.stderr and str(bad) in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_no_board_is_exit_1(capsys, tmp_path):
    # nothing listens on port 9: the connection fails, one line, exit 1
    rc = main(["--campaign", "table5_2", "--board", "tcp:127.0.0.1:9", "--out", str(tmp_path),
               "--heartbeat-timeout", "0.5"])
    assert rc == 1
    assert "127.0.0.1:9" in capsys.readouterr().err
