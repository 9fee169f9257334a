"""`benchtool report`: --json, the plain summary, and bad arguments as one line with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from synth_logs import write_step_tlog

from benchtool.cli.report import main, parse_duration_s


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    return write_step_tlog(tmp_path_factory.mktemp("cli") / "run.tlog", duration_s=7.0, seed=3)


def test_json_is_one_object(tlog, tmp_path, capsys):
    assert main([str(tlog.path), "--out", str(tmp_path / "o"), "--window", "2s", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    data = json.loads(out[0])
    assert data["window_s"] == 2.0
    # from the largest step (-45 -> +45 at 5 s = loop sample 250), 2 s = 100 samples
    assert data["runs"][0]["triggers"]["updates"] == int(tlog.updated[250:350].sum())
    assert data["outputs"]["html"].endswith("report.html")


def test_plain_output_names_the_report(tlog, tmp_path, capsys):
    assert main([str(tlog.path), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "report.html" in out and "updates" in out


@pytest.mark.parametrize("text,expected", [("5", 5.0), ("5s", 5.0), ("500ms", 0.5), ("0.5 min", 30.0)])
def test_durations(text, expected):
    assert parse_duration_s(text) == pytest.approx(expected)


def _run(args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "benchtool", "report", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=60,
    )


@pytest.mark.parametrize("case", ["missing", "window", "negative", "out-is-file", "not-a-log", "no-logs"])
def test_bad_arguments_one_line_exit_2(case, tlog, tmp_path):
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "junk.tlog").write_bytes(bytes(range(256)) * 8)
    args = {
        "missing": [str(tmp_path / "nope.tlog"), "--out", str(tmp_path / "o")],
        "window": [str(tlog.path), "--out", str(tmp_path / "o"), "--window", "five"],
        "negative": [str(tlog.path), "--out", str(tmp_path / "o"), "--window", "0s"],
        "out-is-file": [str(tlog.path), "--out", str(tmp_path / "file.txt")],
        "not-a-log": [str(tmp_path / "junk.tlog"), "--out", str(tmp_path / "o")],
        "no-logs": ["--out", str(tmp_path / "o")],
    }[case]
    proc = _run(args, tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert proc.stdout == ""
