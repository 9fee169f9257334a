"""build_report on synthetic tlogs (pymavlink-encoded, truth known) and on the real DataFlash log."""

from __future__ import annotations

import base64
import csv
import json
import math
import re

import pytest
from scipy.optimize import brentq
from synth_logs import second_order, write_step_tlog

from benchtool.protocols.board_contract import RuleCode
from benchtool.report import build_report


def exact_metrics(zeta: float, wn: float) -> dict[str, float]:
    """Closed forms / root-finding on the analytic response (independent of the code under test)."""
    wd = wn * math.sqrt(1 - zeta**2)
    f = lambda x: float(second_order(x, zeta, wn))  # noqa: E731
    tp = math.pi / wd
    k = 1
    while math.exp(-zeta * wn * (k + 1) * math.pi / wd) > 0.02:
        k += 1
    ts = brentq(lambda x: abs(f(x) - 1) - 0.02, k * math.pi / wd, (k + 1) * math.pi / wd * (1 - 1e-9))
    return {
        "overshoot_pct": 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
        "peak_time_s": tp,
        "rise_time_s": brentq(lambda x: f(x) - 0.9, 0, tp) - brentq(lambda x: f(x) - 0.1, 0, tp),
        "settling_time_s": ts,
    }


def _strict_json(text: str):
    def no_constants(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=no_constants)


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    d = tmp_path_factory.mktemp("single")
    truth = write_step_tlog(d / "run-01.tlog", zeta=0.4, wn=5.0, seed=11)
    report = build_report([truth.path], d / "out", window_s=5.0)
    return truth, report, d / "out"


def test_step_metrics_from_a_tlog_match_the_analytic_response(single):
    truth, report, _ = single
    run = report["runs"][0]
    assert run["axis"] == "roll"
    steps = run["steps"]
    assert [(round(s["ref_start_deg"], 3), round(s["ref_end_deg"], 3)) for s in steps] == [
        (0.0, -45.0),
        (-45.0, 45.0),
    ]
    exact = exact_metrics(truth.zeta, truth.wn)
    for s in steps:
        for key, value in exact.items():
            assert s[key] == pytest.approx(value, rel=0.01), key
        assert s["settled"]
    # the two step instants are 4 s apart on the board clock, whatever the host jitter
    assert steps[1]["t0_s"] - steps[0]["t0_s"] == pytest.approx(4.0, abs=1e-3)


def _window(truth, t_start: float, window_s: float = 5.0) -> slice:
    """Loop samples k with t_start <= k / loop_hz < t_start + window_s (the synthetic log's sample k is at
    board time k / loop_hz after its first)."""
    k0 = int(round(t_start * truth.loop_hz))
    return slice(k0, k0 + int(round(window_s * truth.loop_hz)))


def test_trigger_count_equals_the_flags_written(single):
    truth, report, _ = single
    tr = report["runs"][0]["triggers"]
    w = _window(truth, 5.0)  # from the largest step, -45 -> +45 at 5 s
    assert tr["source"] == "event-messages"
    assert tr["updates"] == int(truth.updated[w].sum())
    assert tr["baseline_samples"] == 250
    assert tr["percent"] == pytest.approx(100 * truth.updated[w].sum() / 250)
    assert tr["vdot_positive_window"] == int(((truth.vdot > 0) & truth.updated)[w].sum())
    assert tr["total_updates"] == int(truth.updated.sum())
    assert "largest step" in tr["window_from"]
    assert report["runs"][0]["rule"] == "(3.18)" and report["runs"][0]["rule_parameters"] == "delta_e = 0.1"


@pytest.mark.parametrize("window_from,t_start", [("log", 0.0), ("first-step", 1.0)])
def test_window_from_the_log_or_the_first_step(single, tmp_path, window_from, t_start):
    truth, _, _ = single
    report = build_report([truth.path], tmp_path / "out", window_s=2.0, window_from=window_from)
    tr = report["runs"][0]["triggers"]
    assert tr["updates"] == int(truth.updated[_window(truth, t_start, 2.0)].sum())
    assert tr["baseline_samples"] == 100


def test_outputs_are_written_and_self_describing(single):
    truth, report, out = single
    html = (out / "report.html").read_text()
    imgs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert imgs and base64.b64decode(imgs[0])[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<img" in html and 'src="plots/' not in html  # self-contained
    md = (out / "report.md").read_text()
    assert "(plots/run-01.png)" in md and (out / "plots" / "run-01.png").is_file()
    data = _strict_json((out / "metrics.json").read_text())
    assert data["provenance"]["schema"] == "benchtool/report"
    assert data["provenance"]["inputs"][0]["sha256"] == report["runs"][0]["sha256"]
    assert data["window_s"] == 5.0
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and float(rows[1]["ref_end_deg"]) == pytest.approx(45.0)
    assert float(rows[1]["settling_time_s"]) == pytest.approx(
        report["runs"][0]["steps"][1]["settling_time_s"]
    )


def test_never_settled_step_is_nan_in_csv_and_null_in_json(tmp_path):
    # the last hold is too short for the response to settle: zeta 0.1 rings for ~8 s
    truth = write_step_tlog(
        tmp_path / "ring.tlog", zeta=0.1, wn=4.0, steps=((1.0, -45.0), (3.0, 45.0)), duration_s=5.0
    )
    report = build_report([truth.path], tmp_path / "out")
    s = report["runs"][0]["steps"][-1]
    assert s["settling_time_s"] is None and not s["settled"]
    assert "settl" in s["reasons"]["settling_time_s"]
    with open(tmp_path / "out" / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[-1]["settling_time_s"] == "" and "never settled" in rows[-1]["reasons"]
    assert "n/a" in (tmp_path / "out" / "report.md").read_text()


def test_stock_firmware_log_infers_updates_from_servo_outputs(tmp_path):
    truth = write_step_tlog(tmp_path / "stock.tlog", events=False, seed=5)
    plain = build_report([truth.path], tmp_path / "plain")["runs"][0]["triggers"]
    assert plain["source"] == "none" and plain["updates"] is None
    assert plain["note"].startswith("no event-triggered controller in this log")
    report = build_report([truth.path], tmp_path / "out", infer_updates=True)
    tr = report["runs"][0]["triggers"]
    assert tr["source"] == "servo-output-changes"
    # servo1 moves at every update, so each change is one update
    assert tr["updates"] == int(truth.updated[_window(truth, 5.0)].sum())
    assert tr["baseline_samples"] == 250
    assert "inferred" in tr["note"]
    tr_log = build_report([truth.path], tmp_path / "out2", window_from="log", infer_updates=True)["runs"][0][
        "triggers"]
    # from the log's start: its first message has no predecessor to differ from
    assert tr_log["updates"] == int(truth.updated[1:250].sum()) and tr_log["baseline_samples"] == 249


def test_campaign_table_with_sidecars(tmp_path):
    runs = [
        ("periodic", RuleCode.PERIODIC, 1.0, {}),
        ("r317", RuleCode.LINEARISED, 0.6, {"ETC_ALPHA": 0.1}),
        ("r318", RuleCode.HEURISTIC, 0.3, {"ETC_DELTA_E": 0.1}),
    ]
    paths, truths = [], []
    for i, (name, rule, prob, params) in enumerate(runs):
        side = {
            "campaign": {"name": "table5_2"},
            "run": {"id": name, "rule": name, "index": i},
            "parameters_read_back": {"ETC_RULE": int(rule), **params},
            "outcome": "completed",
        }
        tr = write_step_tlog(
            tmp_path / f"{name}.tlog", rule=rule, update_prob=prob, seed=20 + i, sidecar=side
        )
        paths.append(tr.path)
        truths.append(tr)
    (tmp_path / "broken.tlog").write_bytes((tmp_path / "r318.tlog").read_bytes())
    (tmp_path / "broken.json").write_text("{not json")
    paths.append(tmp_path / "broken.tlog")
    report = build_report(paths, tmp_path / "out")
    rows = report["campaign"]
    assert [r["rule"] for r in rows] == ["Baseline (periodic)", "(3.17)", "(3.18)", "(3.18)"]
    assert rows[0]["updates"] == 250 and rows[0]["updates_pct"] == pytest.approx(100.0)
    for row, tr in zip(rows, truths):
        assert row["updates"] == int(tr.updated[_window(tr, 5.0)].sum())
        assert row["sidecar_parameters"]["ETC_RULE"] == tr.params["ETC_RULE"]
    assert rows[1]["parameters"] == "alpha = 0.1"
    assert any("unreadable" in w for w in report["runs"][3]["warnings"])
    assert (tmp_path / "out" / "plots" / "campaign.png").is_file()
    with open(tmp_path / "out" / "campaign.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 4
    assert "Campaign" in (tmp_path / "out" / "report.html").read_text()


def test_real_dataflash_log_gets_a_summary_and_a_reason(realdata, tmp_path):
    from pymavlink import mavutil

    path = realdata / "ardupilot-test.BIN"
    report = build_report([path], tmp_path / "out")
    run = report["runs"][0]
    assert run["steps"] == []
    assert run["step_status"].startswith("no step metrics:")
    # message counts as pymavlink's DFReader sees them
    conn = mavutil.mavlink_connection(str(path))
    counts: dict[str, int] = {}
    while (m := conn.recv_match()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    for t in ("ATT", "RCOU", "PARM", "IMU"):
        assert run["messages"][t] == counts[t]
    assert run["n_params"] == len(conn.params)
    assert run["params"]["FORMAT_VERSION"] == pytest.approx(conn.params["FORMAT_VERSION"])
    assert 0.5 < run["duration_s"] < 5.0
    assert run["triggers"]["source"] == "none"
    assert run["triggers"]["note"].startswith("no event-triggered controller in this log")
    # 1 s of ATT at 25 Hz: shorter than one window (+ its history), so no estimate, and why
    for axis in ("roll", "pitch", "yaw"):
        angle = run["response_estimate"]["angle"][axis]
        assert angle["windows_total"] == 0 and "stretch without a gap" in angle["reason"]
        assert "no rate target" in run["response_estimate"]["rate"][axis]["reason"]
    assert (tmp_path / "out" / "report.html").is_file()


def test_a_folder_of_runs_as_the_step_runner_writes_it(tmp_path):
    folder = tmp_path / "logs" / "2026-12-14" / "table5_2"
    folder.mkdir(parents=True)
    a = write_step_tlog(folder / "a-periodic.tlog", rule=RuleCode.PERIODIC, update_prob=1.0, seed=1)
    b = write_step_tlog(folder / "b-318.tlog", rule=RuleCode.HEURISTIC, seed=2)
    (folder / "c-failed.tlog").write_bytes(b"")  # a run that failed before any message
    (folder / "c-failed.json").write_text(json.dumps({"outcome": "failed", "cause": "preflight"}))
    (folder / "campaign.json").write_text("{}")  # not a log: ignored
    report = build_report([tmp_path / "logs"], tmp_path / "out")
    assert [r["name"] for r in report["runs"]] == ["a-periodic", "b-318"]
    assert [r["updates"] for r in report["campaign"]] == [250, int(b.updated[_window(b, 5.0)].sum())]
    assert a.updated.all()
    assert len(report["skipped"]) == 1 and report["skipped"][0]["path"].endswith("c-failed.tlog")
    assert "Skipped" in (tmp_path / "out" / "report.md").read_text()


def test_board_clock_of_a_fast_bursty_plant(tmp_path):
    # board time runs 10x the host's, and the host reads in 50 ms bursts (0.5 s of board time each)
    truth = write_step_tlog(tmp_path / "fast.tlog", speed=10.0, burst_s=0.05, jitter_s=0.0005, seed=8)
    run = build_report([truth.path], tmp_path / "out")["runs"][0]
    assert "board clock ran" in run["time_base"]
    exact = exact_metrics(truth.zeta, truth.wn)
    assert len(run["steps"]) == 2
    for s in run["steps"]:
        for key, value in exact.items():
            assert s[key] == pytest.approx(value, rel=0.01), key
    assert run["message_rates_hz"]["ATTITUDE"] == pytest.approx(50.0, rel=0.02)  # per board second
    # the steps are 4 s apart on the board clock (0.4 s of host time)
    assert run["steps"][1]["t0_s"] - run["steps"][0]["t0_s"] == pytest.approx(4.0, abs=1e-3)
