"""The response estimate through the whole report: synthetic DataFlash logs of stock layouts whose loops are
known second-order closed loops (the plant check: the estimate's numbers within 10 % of the true step's),
a 10 Hz log refused by Nyquist, a bench step log (estimated only with --response), metrics.json's shape."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synth_logs import write_step_tlog

from benchtool.cli.report import main
from benchtool.records.dataflash_writer import Loop, write_flight
from benchtool.report import build_report

ANGLE = Loop(0.55, 10.0, 0.03)
RATE = Loop(0.7, 35.0, 0.008)
METRICS = ("rise_time_s", "overshoot_pct", "settling_time_s", "delay_s")


def true_step(loop: Loop) -> dict[str, float]:
    """The true step's numbers, from the analytic response on a fine grid (5 % settling band)."""
    t = np.arange(0.0, 3.0, 1e-5)
    wd = loop.wn * math.sqrt(1 - loop.zeta**2)
    s = t - loop.delay_s
    u = np.where(s > 0, 1 - np.exp(-loop.zeta * loop.wn * s) / math.sqrt(1 - loop.zeta**2)
                 * np.sin(wd * s + math.acos(loop.zeta)), 0.0)
    first = lambda level: float(t[np.argmax(u >= level)])  # noqa: E731
    return {
        "rise_time_s": first(0.9) - first(0.1),
        "overshoot_pct": 100 * (u.max() - 1),
        "settling_time_s": float(t[np.flatnonzero(np.abs(u - 1) > 0.05)[-1] + 1]),
        "delay_s": first(0.5),
    }


@pytest.fixture(scope="module")
def flight_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight")
    write_flight(d / "copter-4.7.bin", "4.7", duration_s=40.0, att_hz=50.0, rate_hz=400.0,
                 angle_loop=ANGLE, rate_loop=RATE, noise_deg=0.05, seed=8)
    write_flight(d / "copter-3.1.bin", "3.1", duration_s=40.0, att_hz=50.0, angle_loop=ANGLE, seed=9)
    write_flight(d / "copter-10hz.bin", "3.6", duration_s=40.0, att_hz=10.0, rate_hz=10.0,
                 angle_loop=ANGLE, rate_loop=RATE, seed=10)
    report = build_report([d / "copter-4.7.bin", d / "copter-3.1.bin", d / "copter-10hz.bin"], d / "out")
    return {r["name"]: r for r in report["runs"]}, d / "out"


@pytest.mark.parametrize(("run", "loop", "truth"), [
    ("copter-4.7", "angle", ANGLE), ("copter-4.7", "rate", RATE), ("copter-3.1", "angle", ANGLE)])
def test_plant_check_estimate_within_10_percent_of_the_true_step(flight_report, run, loop, truth):
    runs, _ = flight_report
    exact = true_step(truth)
    for axis in ("roll", "pitch", "yaw"):
        est = runs[run]["response_estimate"][loop][axis]
        assert "reason" not in est, est.get("reason")
        for name in METRICS:
            assert est[name] == pytest.approx(exact[name], rel=0.10), (axis, name, est[name], exact[name])
        assert est["windows_total"] > 25 and est["windows_used"] > 0.8 * est["windows_total"]
        assert set(est["spread"]) == set(METRICS)
        assert all(est["spread"][m]["windows"] <= est["windows_used"] for m in METRICS)


def test_sources_and_absent_loops(flight_report):
    runs, _ = flight_report
    assert runs["copter-4.7"]["response_estimate"]["rate"]["roll"]["source"] == "RATE RDes/R"
    assert runs["copter-4.7"]["response_estimate"]["angle"]["yaw"]["source"] == "ATT DesYaw/Yaw"
    rate_31 = runs["copter-3.1"]["response_estimate"]["rate"]["roll"]
    assert set(rate_31) == {"reason"} and "no rate target" in rate_31["reason"]


def test_ten_hz_log_withholds_the_numbers_with_the_nyquist_reason(flight_report):
    runs, _ = flight_report
    for loop in ("angle", "rate"):
        est = runs["copter-10hz"]["response_estimate"][loop]["roll"]
        assert "Nyquist" in est["reason"] and "rise_time_s" not in est
        assert est["windows_total"] > 0


def test_metrics_json_plot_and_tables(flight_report):
    runs, out = flight_report
    data = json.loads((out / "metrics.json").read_text())
    est = data["runs"][0]["response_estimate"]["angle"]["roll"]
    assert {*METRICS, "windows_used", "windows_total"} <= set(est)
    assert data["provenance"]["response_estimate"]["window_s"] == 2.0
    assert (out / runs["copter-4.7"]["response_plot"]).stat().st_size > 10_000
    assert runs["copter-10hz"]["response_plot"] is None  # nothing estimated, nothing drawn
    md = (out / "report.md").read_text()
    assert "Response estimate" in md and "RATE RDes/R" in md and "Nyquist" in md
    assert "Response estimate" in (out / "report.html").read_text()


def test_bench_step_log_is_estimated_only_when_asked(tmp_path):
    truth = write_step_tlog(tmp_path / "run.tlog", zeta=0.5, wn=6.0, duration_s=12.0, seed=4,
                            steps=((1.0, -10.0), (3.0, 10.0), (5.5, -5.0), (8.0, 15.0)))
    plain = build_report([truth.path], tmp_path / "a")["runs"][0]
    assert plain["response_estimate"]["angle"]["roll"]["reason"].startswith("a bench step log")
    assert plain["steps"]
    forced = build_report([truth.path], tmp_path / "b", response=True)["runs"][0]
    roll = forced["response_estimate"]["angle"]["roll"]
    assert roll["source"] == "ATTITUDE_TARGET / ATTITUDE" and roll["windows_total"] > 0


def test_cli_prints_the_estimate_per_loop_and_axis(flight_report, tmp_path, capsys):
    _, out = flight_report
    log = out.parent / "copter-3.1.bin"
    assert main([str(log), "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    assert "no event-triggered controller in this log" in text
    assert "angle roll: rise" in text and "windows)" in text
    assert main([str(log), "--out", str(tmp_path / "j"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["runs"][0]["response_estimate"]["angle"]["pitch"]["windows_used"] > 0


def test_ulog_report_and_a_cut_ulog_as_one_line(realdata, tmp_path, capsys):
    from benchtool.cli import export as export_cli

    ulg = realdata / "px4-sample_logging_tagged_and_default_params.ulg"
    if not ulg.is_file():
        pytest.skip("the PX4 sample log is not present")
    assert main([str(ulg), "--out", str(tmp_path / "r"), "--json"]) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    assert run["kind"] == "ulog" and run["triggers"]["note"].startswith("no event-triggered controller")
    for loop in ("angle", "rate"):
        est = run["response_estimate"][loop]["roll"]
        assert est["windows_total"] > 0 and "too little excitation" in est["reason"]
    assert run["batteries"][0]["source"] == "battery_status"
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(ulg.read_bytes()[:1000])
    for verb in (main, export_cli.main):
        assert verb([str(cut), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "a ULog without any logged data" in err[0]


def test_heading_across_north_is_unwrapped():
    from benchtool.report.response import unwrap_heading

    t = np.arange(0.0, 10.0, 0.02)
    yaw = np.radians(355.0 + 20.0 * np.sin(t))  # crosses 360 -> 0 back and forth
    wrapped = yaw % (2 * np.pi)
    target, actual = unwrap_heading(t, (yaw + 0.05) % (2 * np.pi), t, wrapped)
    assert np.max(np.abs(np.diff(actual))) < 0.1
    assert target - actual == pytest.approx(np.full(t.size, 0.05))
