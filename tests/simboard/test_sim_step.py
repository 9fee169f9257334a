"""`run_campaign` (all of `benchtool step` but the argument parsing) on the in-process SimBench: a run end to
end, and its stop paths. Deterministic: board time advances only when the procedure waits."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from step_harness import SHORT_REFERENCE, run_sim_campaign, short_campaign

from benchtool.procedures import campaign_steps
from benchtool.simboard import SimBench


def _attitude(tlog):
    """(board time, roll deg) of every ATTITUDE in a tlog, read with pymavlink."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        out.append((m.time_boot_ms * 1e-3, math.degrees(m.roll)))
    return out


def _sidecar(summary):
    return json.loads(Path(summary["runs"][0]["sidecar"]).read_text(encoding="utf-8"))


def test_a_step_run_end_to_end(monkeypatch, tmp_path):
    summary = run_sim_campaign(monkeypatch, SimBench(seed=1), short_campaign(), tmp_path / "a")
    assert summary["ok"] and summary["completed"] == 1
    side = _sidecar(summary)
    assert side["outcome"] == "completed" and side["cause"] is None
    assert side["parameters_read_back"]["ETC_LOOP_HZ"] == 50.0
    steps = side["reference"]["steps"]
    assert [(s["roll_deg"], s["hold_s"]) for s in steps] == [(r.roll_deg, r.hold_s) for r in SHORT_REFERENCE]
    for s in steps:
        # the board echoes each reference within one 50 Hz ATTITUDE_TARGET period, and the hold is timed from
        # that echo to within a stamp
        assert 0.0 < s["echo_board_start_s"] - s["board_start_s"] <= 0.02 + 1e-9
        assert s["board_end_s"] - s["echo_board_start_s"] == pytest.approx(s["hold_s"], abs=0.021)
    assert side["references_sent"] == sum(s["sent"] for s in steps)
    # the campaign's 20 Hz of board time over each hold (one more where the echo's delay fits another)
    assert all(20 * s["hold_s"] <= s["sent"] <= 20 * s["hold_s"] + 1 for s in steps), steps
    # one event message per control-loop sample (50 Hz), so no warning
    assert set(side["events"]) == {"event_rate_hz"} and 49.5 <= side["events"]["event_rate_hz"] <= 50.0
    # the stand followed: at the end of each +-45 deg hold the roll is near the reference
    att = _attitude(summary["runs"][0]["tlog"])
    for s in steps[1:3]:
        roll_end = [r for t, r in att if s["board_end_s"] - 0.2 <= t <= s["board_end_s"]]
        assert roll_end and all(abs(r - s["roll_deg"]) < 5.0 for r in roll_end), (s, roll_end[-3:])
    # the same seed gives the same tlog, byte for byte
    again = run_sim_campaign(monkeypatch, SimBench(seed=1), short_campaign(), tmp_path / "b")
    tlog_a, tlog_b = summary["runs"][0]["tlog"], again["runs"][0]["tlog"]
    assert Path(tlog_a).read_bytes() == Path(tlog_b).read_bytes()


def _aborted(summary, cause_prefix):
    side = _sidecar(summary)
    assert not summary["ok"] and summary["aborted"] == 1
    assert side["outcome"] == "aborted" and side["cause"].startswith(cause_prefix), side["cause"]
    stop = side["stop"]
    assert stop["stop_board_times_s"][0] == stop["tripped_board_time_s"]
    return side, stop


def test_a_lost_heartbeat_aborts_the_run_and_stops_the_motors(monkeypatch, tmp_path):
    bench = SimBench(seed=1, faults=["heartbeat-stop@4"])
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    side, stop = _aborted(summary, "heartbeat lost: ")
    assert side["cause"].endswith(" s > 2 s")
    # 2 s after the last heartbeat (1 Hz: the last one before the fault at 4 s came at 3 s) on the host's
    # board time, which moves with the 50 Hz ATTITUDE stream; the watchdog polls every 10 ms of bench time
    last_heartbeat = bench.board._hb_board_s
    assert 2.9 < last_heartbeat <= 3.0
    assert 2.0 < stop["tripped_board_time_s"] - last_heartbeat <= 2.0 + 0.02 + 0.01 + 1e-9
    assert stop["motors_min_confirmed"] is True  # SERVO_OUTPUT_RAW said so, on the board's own account
    assert bench.plant.outputs[:4] == [1000] * 4 and not bench.plant.armed


def test_a_dropped_link_aborts_the_run(monkeypatch, tmp_path):
    bench = SimBench(seed=1, faults=["link-drop@4+3"])
    side, stop = _aborted(run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path), "link silent: ")
    assert side["cause"].endswith(" s > 1 s")
    # the host's board time froze at the last message before the drop (50 Hz ATTITUDE)
    assert 4.0 - 0.02 - 1e-9 <= stop["tripped_board_time_s"] < 4.0
    # the stop went into a dead link; re-sent until the link came back and the board confirmed it
    assert stop["motors_min_confirmed"] is True and stop["stop_resent"] >= 1
    assert bench.plant.outputs[:4] == [1000] * 4 and not bench.plant.armed


def test_an_angle_beyond_the_limit_aborts_the_run(monkeypatch, tmp_path):
    bench = SimBench(seed=1)
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(angle_limit_deg=30.0), tmp_path)
    side, stop = _aborted(summary, "limit |roll_deg|<=30 crossed: ")
    assert float(side["cause"].rsplit(": ", 1)[1]) < -30.0  # on the way to -45 deg
    assert side["reference"]["steps"][-1]["roll_deg"] == -45.0  # the hold it was in
    assert stop["motors_min_confirmed"] is True
    assert bench.plant.outputs[:4] == [1000] * 4 and not bench.plant.armed


def test_an_exception_aborts_the_run_stops_the_motors_and_is_raised(monkeypatch, tmp_path):
    bench = SimBench(seed=1)

    def broken(*_a, **_k):
        raise RuntimeError("bug in the event check")

    monkeypatch.setattr(campaign_steps, "event_check", broken)
    with pytest.raises(RuntimeError, match="bug in the event check"):
        run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    side = json.loads(next(tmp_path.glob("*/table5_2/periodic.json")).read_text(encoding="utf-8"))
    assert side["outcome"] == "aborted"
    assert side["cause"] == "exception: RuntimeError: bug in the event check"
    assert side["stop"]["motors_min_confirmed"] is True
    assert bench.plant.outputs[:4] == [1000] * 4 and not bench.plant.armed
