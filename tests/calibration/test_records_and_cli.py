"""raw.csv round trips, the sweep plan and calibrate's dry run and usage errors, scale-cal over a pty."""

from __future__ import annotations

import io
import json

import pytest
from ptyscale import PtyScale

from benchtool.cli import calibrate, scale_cal
from benchtool.devices.scales import CalibrationStore
from benchtool.plant.scale_emulator import ScaleEmulator
from benchtool.procedures.thrust_sweep import SettleSpec, expected_duration_s, plan_sweep
from benchtool.records.rawcsv import RawCsvError, RawCsvWriter, read_rawcsv


def test_rawcsv_roundtrip_path_and_file_object(tmp_path):
    p = tmp_path / "raw.csv"
    w = RawCsvWriter(p, {"schema": "benchtool/raw-thrust", "board": "tcp:x"})
    w.row(t_s=1.5, step=0, pwm_us=1100, raw=12.5, raw_unit="g", thrust_N=0.1226, voltage_V=12.3,
          current_A=float("nan"), settled=True, phase="dwell", direction="up", sweep=0)
    w.stop({"reason": "completed", "t_s": 2.0})
    w.close()
    r = read_rawcsv(p)
    assert r.meta["board"] == "tcp:x" and r.stop["reason"] == "completed"
    assert r.columns["pwm_us"][0] == 1100 and r.columns["settled"][0] == 1
    assert r.columns["direction"][0] == "up" and str(r.columns["current_A"][0]) == "nan"
    buf = io.StringIO()
    w2 = RawCsvWriter(buf, {"x": 1})
    w2.row(t_s=0.0, pwm_us=1000, thrust_N=0.0)
    assert read_rawcsv(io.StringIO(buf.getvalue())).meta == {"x": 1}


def test_rawcsv_killed_mid_row(tmp_path):
    p = tmp_path / "raw.csv"
    w = RawCsvWriter(p, {})
    for k in range(3):
        w.row(t_s=float(k), pwm_us=1100.0, thrust_N=0.5)
    w.close()
    p.write_text(p.read_text() + "3.0000,,,,11")  # a row cut short, no stop record
    r = read_rawcsv(p)
    assert len(r) == 3 and r.stop is None
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(RawCsvError):
        read_rawcsv(tmp_path / "x.csv")


def test_plan_modes():
    up = plan_sweep(1100, 1300, 100)
    assert [s.pwm_us for s in up] == [1100, 1200, 1300] and [s.index for s in up] == [0, 1, 2]
    ud = plan_sweep(1100, 1300, 100, mode="updown", repeat=2, cooldown_s=5)
    assert [s.pwm_us for s in ud] == [1100, 1200, 1300, 1200, 1100, 1000, 1100, 1200, 1300, 1200, 1100]
    assert ud[5].direction == "cooldown" and [s.index for s in ud] == list(range(11))
    r1 = plan_sweep(1100, 1900, 100, mode="random", seed=3)
    assert sorted(s.pwm_us for s in r1) == [s.pwm_us for s in up + plan_sweep(1400, 1900, 100)]
    assert [s.pwm_us for s in r1] == [s.pwm_us for s in plan_sweep(1100, 1900, 100, mode="random", seed=3)]
    typical, worst = expected_duration_s(up, SettleSpec(window_s=0.6, min_s=0.3, timeout_s=6))
    assert typical == pytest.approx(1.5 + 3 * (0.6 + 2.0)) and worst == pytest.approx(1.5 + 3 * (6 + 2.0))


def test_calibrate_dry_run_and_usage(capsys):
    assert calibrate.main(["--dry-run", "--pwm", "1100:1500:100", "--dwell", "1s", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["pwm_us"] for s in out["steps"]] == [1100, 1200, 1300, 1400, 1500]
    assert out["expected_s"] == pytest.approx(1.5 + 5 * 1.6)
    for argv, needle in ((["--pwm", "1900:1100:25", "--dry-run"], "--pwm"),
                         (["--limit", "thrust<<3", "--dry-run"], "bad limit"),
                         (["--dwell", "soon", "--dry-run"], "--dwell"),
                         (["--yes"], "missing --board")):
        assert calibrate.main(argv) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1


def test_calibrate_needs_confirmation_without_a_terminal(capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert calibrate.main(["--board", "tcp:127.0.0.1:1", "--scale", "loop://", "--scale-protocol", "mt-sics",
                           "--out", "/tmp/never"]) == 2
    assert "--yes" in capsys.readouterr().err


def test_scale_cal_stores_the_factor(tmp_path, capsys):
    load = {"g": 0.0}
    emu = ScaleEmulator("a-and-d", lambda t: load["g"], noise_g=0.01, latency_s=0.001, rate_hz=50,
                        serial="AD77")
    pty = PtyScale(emu)
    try:
        import threading

        threading.Timer(0.8, lambda: load.update(g=400.0)).start()  # the mass lands; it reads 400 for 500
        rc = scale_cal.main(["--scale", pty.path, "--scale-protocol", "a-and-d", "--mass", "0.5kg", "--yes",
                             "--samples", "5", "--wait", "10", "--store", str(tmp_path / "cal.json"),
                             "--json"])
        assert rc == 0
        s = json.loads(capsys.readouterr().out)
        assert s["identity"] == "a-and-d:AD77" and s["factor"] == pytest.approx(1.25, rel=2e-3)
        assert CalibrationStore(tmp_path / "cal.json").get("a-and-d:AD77").mass_g == 500.0
        assert scale_cal.main(["--scale", pty.path, "--scale-protocol", "a-and-d", "--mass=0g"]) == 2
    finally:
        pty.close()
