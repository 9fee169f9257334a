"""`benchtool calibrate` end to end on a SimBench: the CLI over `procedures.calibration`, whose board, scale
and guard are the bench's (no wire, no wall clock). What the plant wire tests in tests/calibration check
over sockets and ptys, here in-process: the files and their columns, the summary, a stop's record."""

from __future__ import annotations

import functools
import json
import types

import pytest

from benchtool.cli import calibrate
from benchtool.procedures import bench_session, calibration
from benchtool.records.rawcsv import read_rawcsv
from benchtool.simboard import SimBench, SimGuard

ARGS = ["--board", "sim:", "--scale", "sim:", "--scale-protocol", "hx711-lines", "--yes", "--json",
        "--pwm", "1100:1300:100", "--dwell", "0.5s"]


def _on_bench(monkeypatch: pytest.MonkeyPatch, bench: SimBench) -> None:
    def open_board(url: str, *, baud: int = 115200, tlog_path=None):
        bench.board.tlog_path = tlog_path
        return bench.board

    monkeypatch.setattr(calibration, "MavlinkBoard", open_board)
    monkeypatch.setattr(calibration, "SerialScale", lambda *a, **k: bench.scale)
    monkeypatch.setattr(calibration, "SafetyGuard", functools.partial(SimGuard, bench))
    monkeypatch.setattr(bench_session, "time", types.SimpleNamespace(monotonic=bench.monotonic,
                                                                     sleep=bench.sleep))


def test_a_calibration_run_writes_its_records(monkeypatch, tmp_path, capsys):
    _on_bench(monkeypatch, SimBench(seed=2))
    out = tmp_path / "run"
    assert calibrate.main([*ARGS, "--out", str(out), "--scale-store", str(tmp_path / "store")]) == 0
    io = capsys.readouterr()
    summary = json.loads(io.out)
    assert summary["reason"] == "completed" and summary["steps"] == 3
    assert summary["raw_csv"] == str(out / "raw.csv") and summary["tare_g"] is not None
    # no stored calibration for an HX711: one warning line, the numbers read as grams
    assert "benchtool calibrate: warning: no stored calibration for scale 'sim:" in io.err
    raw = read_rawcsv(out / "raw.csv")
    assert raw.stop["reason"] == "completed" and len(raw) > 100
    assert raw.meta["plan"]["steps"] == 3 and raw.meta["parameters"]["pwm"] == "1100:1300:100"
    assert set(raw.meta["units"]) == {"t_s", "pwm_us", "raw", "thrust_N", "voltage_V", "current_A"}
    lines = (out / "steps.csv").read_text().splitlines()
    assert lines[0].split(",") == calibration.STEPS_COLUMNS
    assert [float(r.split(",")[3]) for r in lines[1:]] == [1100.0, 1200.0, 1300.0]
    run = json.loads((out / "run.json").read_text())
    assert run["stop"]["reason"] == "completed" and run["tare_g"] == summary["tare_g"]
    assert run["error"] is None


def test_a_crossed_limit_stops_the_run_and_keeps_its_records(monkeypatch, tmp_path, capsys):
    bench = SimBench(seed=2)
    _on_bench(monkeypatch, bench)
    out = tmp_path / "run"
    rc = calibrate.main([*ARGS, "--pwm", "1100:1900:100", "--limit", "thrust_N<=2", "--out", str(out),
                         "--scale-store", str(tmp_path / "store")])
    io = capsys.readouterr()
    assert rc == 1
    assert "benchtool calibrate: failed: stopped: limit thrust_N<=2 crossed: " in io.err
    assert json.loads(io.out)["steps"] == 0  # an aborted sweep reports no averaged steps
    assert read_rawcsv(out / "raw.csv").stop["reason"].startswith("limit thrust_N<=2 crossed")
    assert (out / "steps.csv").read_text().splitlines() == [",".join(calibration.STEPS_COLUMNS)]
    assert json.loads((out / "run.json").read_text())["stop"]["t_s"] is not None
    assert bench.plant.outputs[:4] == [1000] * 4
