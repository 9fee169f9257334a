"""`run_campaign` on the in-process SimBench, checked from the far side as the wire tests check it: the plant
board's own record (what it received, when it armed, disarmed and failed safe, its outputs), kept in memory.

These moved here from tests/step/test_step_plant.py (against the replay plant process), where the same
procedure ran over TCP at 20x and a busy host made the timing loose (bounds of 0.5 s of wall time, 10 s of
board time). On the bench board time advances only when the procedure waits, so each bound here is the
procedure's own (a stream period, the watchdog's poll), and every run gives the same numbers. The wire keeps
one test per path: table 5.2 end to end, a refused parameter through the CLI, the link lost for good, SIGKILL,
SIGTERM/SIGINT and a signed board.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import pytest
from step_harness import SHORT_REFERENCE, run_sim_campaign, short_campaign

from benchtool.procedures.campaign import ReferenceStep
from benchtool.procedures.step_campaign import CampaignExists
from benchtool.protocols.board_contract import PARAMS_BY_NAME
from benchtool.simboard import SimBench

MOT_PWM_MIN = PARAMS_BY_NAME["MOT_PWM_MIN"].default
#: the stop after a trip: the watchdog's poll (10 ms of bench time) and one 50 Hz stamp of the host's board
#: time, with a margin for float sums. The wire tests allowed 0.5 s of wall time (10 s of board time at 20x).
STOP_S = 0.01 + 0.02 + 1e-6


class MemoryRecord:
    """The plant's --record (benchtool.plant.record.Recorder) kept in memory: the same lines."""

    enabled = True

    def __init__(self) -> None:
        self.lines: list[dict[str, Any]] = []

    def write(self, kind: str, t_s: float, **fields: Any) -> None:
        self.lines.append({"kind": kind, "t_s": round(t_s, 6), **fields})

    def close(self) -> None:
        pass


def recorded_bench(**kw: Any) -> tuple[SimBench, list[dict[str, Any]]]:
    """A SimBench whose plant board records what it receives and does, as `benchtool plant --record`."""
    bench = SimBench(**kw)
    record = MemoryRecord()
    bench.plant.rec = record
    return bench, record.lines


def events(records: list[dict[str, Any]], what: str) -> list[dict[str, Any]]:
    return [r for r in records if r.get("kind") == "event" and r.get("what") == what]


def sidecar(summary: dict[str, Any], index: int = 0) -> dict[str, Any]:
    return json.loads(Path(summary["runs"][index]["sidecar"]).read_text(encoding="utf-8"))


def test_every_reference_sent_reaches_the_board_once(monkeypatch, tmp_path):
    """The count the sidecar gives is what the board received, by the board-time stamp each carries, and never
    two at one board time. (On the wire, test_table5_2_end_to_end tolerates one short: seen in about 1 of 15
    runs under two CPU burners, never here.)"""
    bench, records = recorded_bench(seed=3)
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(runs=2), tmp_path)
    assert summary["ok"] and summary["completed"] == 2
    stamps = [r["fields"]["time_boot_ms"] * 1e-3 for r in records
              if r["kind"] == "rx" and r["msg"] == "SET_ATTITUDE_TARGET"]
    for index in range(2):
        side = sidecar(summary, index)
        steps = side["reference"]["steps"]
        t_first, t_last = steps[0]["board_start_s"], steps[-1]["board_end_s"]
        sent = [t for t in stamps if t_first - 2e-3 <= t < t_last]  # (stamps are truncated to ms)
        assert len(sent) == len(set(sent)) == sum(s["sent"] for s in steps) == side["references_sent"]
        assert all(s["sent"] >= 1 for s in steps)
    assert len(events(records, "arm")) == 2  # armed once per run


def test_a_collapsing_battery_ends_the_run_at_the_voltage_limit(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1, faults=["battery-collapse@4"])
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    side = sidecar(summary)
    assert not summary["ok"] and summary["aborted"] == 1
    assert side["outcome"] == "aborted" and side["cause"].startswith("limit voltage_V>=10.5 crossed"), side
    assert float(side["cause"].rsplit(": ", 1)[1]) < 10.5
    assert side["armed_board_time_s"] < 4.0
    tripped = side["stop"]["tripped_board_time_s"]
    # the battery's voltage streams at 2 Hz: the first reading after the collapse trips
    assert 4.0 <= tripped <= 4.0 + 0.5 + STOP_S, tripped
    _disarmed_at_once(records, side, after_s=4.0)


def test_a_lost_heartbeat_disarms_the_board_at_once(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1, faults=["heartbeat-stop@4"])
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    side = sidecar(summary)
    assert side["outcome"] == "aborted" and side["cause"].startswith("heartbeat lost"), side["cause"]
    assert side["armed_board_time_s"] < 4.0 < side["stop"]["tripped_board_time_s"]
    _disarmed_at_once(records, side, after_s=4.0)


def test_an_angle_beyond_the_limit_disarms_the_board_at_once(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1)
    camp = short_campaign(angle_limit_deg=30.0)
    summary = run_sim_campaign(monkeypatch, bench, camp, tmp_path)
    side = sidecar(summary)
    assert side["cause"].startswith("limit |roll_deg|<=30 crossed")
    assert 30 < abs(float(side["cause"].rsplit(":", 1)[1])) < 45
    _disarmed_at_once(records, side, after_s=side["armed_board_time_s"])


def _disarmed_at_once(records: list[dict[str, Any]], side: dict[str, Any], after_s: float) -> None:
    """The board disarmed and its motors went to minimum within STOP_S of the trip; the host confirmed it."""
    tripped = side["stop"]["tripped_board_time_s"]
    disarms = [r["t_s"] for r in events(records, "disarm") if r["t_s"] > after_s]
    assert disarms, "the board never disarmed"
    assert tripped - 1e-6 <= disarms[0] <= tripped + STOP_S, (tripped, disarms[0])
    assert side["stop"]["motors_min_confirmed"] is True
    last_out = [r for r in records if r["kind"] == "outputs"][-1]
    assert last_out["pwm_us"][:4] == [MOT_PWM_MIN] * 4


def test_a_dropped_link_is_met_by_the_boards_own_failsafe(monkeypatch, tmp_path):
    """Nothing of the host's reaches the board while the link is down: the board's ground-station failsafe
    (enabled by the preflight: 1 s without the host's heartbeat, checked at 3.3 Hz) disarms by itself."""
    bench, records = recorded_bench(seed=1, faults=["link-drop@4+3"])
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    side = sidecar(summary)
    assert side["cause"].startswith("link silent"), side["cause"]
    (fs,) = [e for e in events(records, "failsafe") if e["active"]]
    disarms = [r["t_s"] for r in events(records, "disarm") if r["t_s"] > 4.0]
    assert fs["armed"] is True and disarms[0] == fs["t_s"]
    # from the host's last heartbeat the board had (the SimBoard beats every second of bench time)
    last_hb = max(r["t_s"] for r in records
                  if r["kind"] == "rx" and r["msg"] == "HEARTBEAT" and r["t_s"] < 4.0)
    assert 1.0 < fs["t_s"] - last_hb <= 1.0 + 0.3 + 0.01, (last_hb, fs["t_s"])
    # the host's stop went into the dead link, re-sent until the link came back (at 7 s) and confirmed
    assert side["stop"]["stop_resent"] >= 1 and side["stop"]["motors_min_confirmed"] is True


@pytest.mark.parametrize("bench_kw,safety,needle", [
    ({"soc": 0.02}, {}, "battery at"),  # a nearly empty pack: below 10.5 V before anything moves
    ({}, {"min_attitude_rate_hz": 80.0}, "ATTITUDE arrives at"),  # the board streams 50 Hz
])
def test_the_preflight_aborts_naming_what_is_off(monkeypatch, tmp_path, bench_kw, safety, needle):
    bench, records = recorded_bench(seed=1, **bench_kw)
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(**safety), tmp_path)
    assert not summary["ok"] and summary["failed"] == 1
    assert needle in summary["cause"]
    side = sidecar(summary)
    assert side["outcome"] == "failed" and needle in side["cause"]
    assert not events(records, "arm")
    if "ATTITUDE" in needle:  # the number it names is the rate measured: the board's 50 Hz on bench time
        rate = float(side["cause"].split("arrives at ")[1].split(" Hz")[0])
        assert rate == pytest.approx(50.0, abs=0.5)


def test_a_reference_by_rc_override(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1)
    camp = short_campaign()
    steps = (ReferenceStep(-45.0, 0.0, 0.0, 1.0), ReferenceStep(22.5, 0.0, 0.0, 1.0))
    camp = dataclasses.replace(camp, reference=dataclasses.replace(camp.reference, via="rc", steps=steps))
    summary = run_sim_campaign(monkeypatch, bench, camp, tmp_path)
    assert summary["ok"], summary
    chan1 = {r["fields"]["chan1_raw"] for r in records
             if r["kind"] == "rx" and r["msg"] == "RC_CHANNELS_OVERRIDE"}
    # ANGLE_MAX 45 deg: -45 deg is full stick (1000 us), 22.5 deg half (1750 us)
    assert {1000, 1750} <= chan1
    refs = [math.degrees(r["roll_rad"]) for r in events(records, "reference") if r["source"] == "rc-override"]
    assert any(abs(r + 45) < 1e-6 for r in refs) and any(abs(r - 22.5) < 1e-6 for r in refs)


def _campaign_file(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    holds = "".join(f"[[reference.step]]\nroll_deg = {s.roll_deg}\nhold_s = {s.hold_s}\n"
                    for s in SHORT_REFERENCE)
    path.write_text('[campaign]\nname = "short"\n[controller]\nc_T_N_per_us = 6.536e-3\nJ1_kg_m2 = 0.0145\n'
                    + holds + '[[run]]\nrule = "periodic"\n[[run]]\nrule = "3.18"\ndelta_e = 0.1\n')
    return path


def test_resume_skips_finished_runs(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1)
    path, out = _campaign_file(tmp_path), tmp_path / "logs"
    first = run_sim_campaign(monkeypatch, bench, path, out, only=["periodic"])
    assert first["completed"] == 1
    tlog = Path(first["runs"][0]["tlog"])
    before = hashlib.sha256(tlog.read_bytes()).hexdigest()
    with pytest.raises(CampaignExists):  # the same session again without --resume: refused
        run_sim_campaign(monkeypatch, bench, path, out)
    n_arms = len(events(records, "arm"))
    second = run_sim_campaign(monkeypatch, bench, path, out, resume=True)
    assert second["ok"] and second["skipped"] == 1 and second["completed"] == 1
    assert [r["outcome"] for r in second["runs"]] == ["skipped", "completed"]
    assert second["dir"] == first["dir"]
    assert hashlib.sha256(tlog.read_bytes()).hexdigest() == before  # the finished run was not touched
    assert len(events(records, "arm")) == n_arms + 1  # only the unfinished run ran
    # once everything is finished, --resume has nothing to do and does not even open the board
    opened: list[str] = []
    from benchtool.procedures import step_campaign

    monkeypatch.setattr(step_campaign, "MavlinkBoard", lambda url, **kw: opened.append(url))
    third = step_campaign.run_campaign("tcp:127.0.0.1:9", path, out, arm=True, resume=True)
    assert third["ok"] and third["skipped"] == 2 and opened == []
    # a campaign edited since (another c_T) is not the one those runs ran: refused, not mixed in
    path.write_text(path.read_text().replace("c_T_N_per_us = 6.536e-3", "c_T_N_per_us = 6.9e-3"))
    with pytest.raises(CampaignExists, match="ETC_CT"):
        step_campaign.run_campaign("tcp:127.0.0.1:9", path, out, arm=True, resume=True)
    assert opened == []


def test_the_preflight_restores_the_contract_streams(monkeypatch, tmp_path):
    """A tool run before (a thrust sweep, say) slowed SERVO_OUTPUT_RAW and turned the event message off."""
    bench, _ = recorded_bench(seed=1)
    other = bench.board
    other.connect()
    other.set_message_interval("SERVO_OUTPUT_RAW", 5)
    other.set_message_interval("DEBUG_FLOAT_ARRAY", 0)  # rate <= 0: -1, off
    other.close()
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    assert summary["ok"], summary
    side = sidecar(summary)
    assert side["preflight"]["streams"]["DEBUG_FLOAT_ARRAY"] == "interval"
    assert 49.5 <= side["events"]["event_rate_hz"] <= 50.0 and "warning" not in side["events"]
    step = side["reference"]["steps"][1]
    t0, t1 = step["echo_board_start_s"], step["board_end_s"]
    tlog = Path(summary["runs"][0]["tlog"])
    counts = _stamped_counts(tlog, ("DEBUG_FLOAT_ARRAY", "SERVO_OUTPUT_RAW"), t0, t1)
    for mtype, n in counts.items():
        assert n / (t1 - t0) == pytest.approx(50, rel=0.02), mtype


def _stamped_counts(tlog: Path, types: tuple[str, ...], t0: float, t1: float) -> dict[str, int]:
    """How many of each type in a tlog are stamped (time_usec: board time) in [t0, t1), read by pymavlink."""
    import os

    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    counts = dict.fromkeys(types, 0)
    try:
        while (m := log.recv_match(type=list(types))) is not None:
            if t0 <= m.time_usec * 1e-6 < t1:
                counts[m.get_type()] += 1
    finally:
        log.close()
    return counts


def test_a_stand_resting_beyond_the_limit_is_refused_before_arming(monkeypatch, tmp_path):
    """A balanced stand stays where the last stop left it, often on its 80 deg stops: with --arm, the run
    fails in one line before anything is armed, and the campaign stops there, as at any run that does not
    complete. (It used to arm. Here the controller then drove the frame off its stops before the limit watch's
    first look, at the first hold; on ArduCopter SITL the limit tripped at that look.)"""
    bench, records = recorded_bench(seed=1)
    bench.physics.roll = math.radians(-80.0)  # on the stand's stops
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(runs=2), tmp_path)
    assert not summary["ok"] and summary["failed"] == 1 and len(summary["runs"]) == 1
    side = sidecar(summary)
    assert side["outcome"] == "failed"
    head, rest = side["cause"].split("preflight: the stand rests at roll ", 1)
    assert head == "" and rest.endswith(" deg, beyond the campaign's 75 deg angle limit: level the frame "
                                        "before the run"), side["cause"]
    assert -80.5 < float(rest.split(" deg")[0]) < -79.0  # what the board's estimate says (bias and noise)
    assert not events(records, "arm")


def test_a_stand_tilted_within_the_limit_still_runs(monkeypatch, tmp_path):
    bench, records = recorded_bench(seed=1)
    bench.physics.roll = math.radians(-70.0)
    side = sidecar(run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path))
    assert side["outcome"] == "completed", side["cause"]
    assert events(records, "arm")


def _a_second_into_the_run(bench: SimBench, action) -> None:
    """Call action(t) once, a second of board time after the plant board armed (the run's -45 deg hold)."""
    state: dict[str, float] = {}

    def tick(t: float) -> None:
        if bench.plant.armed and "armed" not in state:
            state["armed"] = t
        if "armed" in state and t >= state["armed"] + 1.0:
            bench.plant.sched.cancel("test-action")
            action(t)

    bench.plant.sched.every(0.01, tick, "test-action", 0.0)


def test_a_disarm_the_run_did_not_make_ends_it(monkeypatch, tmp_path):
    """A pilot's disarm switch mid-run (or another station's command): the run stops there, named, and is not
    recorded completed (it went on sending references to a disarmed board, and its count came out short)."""
    from benchtool.plant.commands import stop_outputs

    bench, records = recorded_bench(seed=1)
    _a_second_into_the_run(bench, lambda t: stop_outputs(bench.plant, "a pilot's switch"))
    side = sidecar(run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path))
    assert side["outcome"] == "aborted", side["cause"]
    assert side["cause"].startswith("the board disarmed during the run"), side["cause"]
    disarmed_at = events(records, "disarm")[0]["t_s"]
    # seen by the next heartbeat (1 Hz) and the watchdog's poll
    assert disarmed_at < side["stop"]["tripped_board_time_s"] <= disarmed_at + 1.0 + STOP_S


def test_the_on_board_scripts_own_stop_ends_the_run(monkeypatch, tmp_path):
    """The shipped Lua script stops itself on a mode change ("ETC: stopped: mode change"), while the board
    stays armed: the run ends at once, naming it (it used to run on and be recorded completed)."""
    pytest.importorskip("lupa.lua53", reason="lupa (the 'lua' extra) is not installed")
    from benchtool.plant.lua_onboard import LuaOnboard

    bench, records = recorded_bench(seed=1)
    bench.plant.onboard = LuaOnboard(bench.plant)
    changed: list[float] = []

    def change_mode(t: float) -> None:
        bench.plant.onboard.lua.emu.mode = 5  # LOITER: a pilot's mode switch
        changed.append(t)

    _a_second_into_the_run(bench, change_mode)
    side = sidecar(run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path))
    assert side["outcome"] == "aborted", side["cause"]
    assert side["cause"] == "the on-board controller stopped: ETC: stopped: mode change"
    # within a control sample (20 ms at 50 Hz), the STATUSTEXT's way and the watchdog's poll
    assert changed[0] < side["stop"]["tripped_board_time_s"] <= changed[0] + 0.02 + STOP_S + 0.02
    assert side["stop"]["motors_min_confirmed"] is True


def test_without_arm_a_disarmed_board_is_refused(monkeypatch, tmp_path):
    """Without --arm benchtool never arms: a board nobody armed would take the run's references into no
    controller, and the run came out completed with no control at all."""
    bench, records = recorded_bench(seed=1)
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path, arm=False)
    side = sidecar(summary)
    assert side["outcome"] == "failed"
    assert side["cause"] == ("preflight: the board is disarmed and --arm was not given: arm it by hand "
                             "first, or pass --arm")
    assert not events(records, "arm")


def test_without_arm_a_board_armed_by_hand_runs_and_is_not_disarmed_by_the_run(monkeypatch, tmp_path):
    import types

    from benchtool.plant.commands import arm_disarm

    bench, records = recorded_bench(seed=1)
    bench.advance_to(0.5)
    arm_disarm(bench.plant, types.SimpleNamespace(param1=1, param2=0))  # the pilot's arming switch
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path, arm=False)
    side = sidecar(summary)
    assert side["outcome"] == "completed", side["cause"]
    assert side["armed_by_runner"] is False
    disarms = events(records, "disarm")  # none by the run: only the campaign's way out, if any
    assert all(d["t_s"] >= side["stop"]["board_time_s"] for d in disarms)


class _NeverEngages:
    """The board's controller, but it never engages: minimum outputs and no event message (as a script that
    died before the campaign, its parameters still offered, or one that waits for a host it never sees)."""

    reads_spool_state = False

    def __init__(self, onboard: Any) -> None:
        self._onboard = onboard

    def __getattr__(self, name: str) -> Any:
        return getattr(self._onboard, name)

    def sample(self, est: Any, reference: Any, params: Any) -> Any:
        from benchtool.plant.onboard import Sample

        return Sample(False, [float(params["MOT_PWM_MIN"])] * 4, None)


def test_an_armed_board_with_no_controller_running_ends_the_run(monkeypatch, tmp_path):
    """No event message for 4 s of board time while armed: the run stops, naming it (it used to complete with
    a warning that the trigger counts would be inferred, from a run with no control at all)."""
    bench, records = recorded_bench(seed=1)
    bench.plant.onboard = _NeverEngages(bench.plant.onboard)
    side = sidecar(run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path))
    assert side["outcome"] == "aborted", side["cause"]
    assert side["cause"].startswith("no event message from the armed board for 4.0 s of board time: its "
                                    "controller is not running"), side["cause"]
    armed = side["armed_board_time_s"]
    # counted from the run's first look at the armed heartbeat (the arm's confirmation) to its poll
    assert armed + 4.0 < side["stop"]["tripped_board_time_s"] <= armed + 4.0 + 0.05, (armed, side["stop"])
    _disarmed_at_once(records, side, after_s=armed)


# the short campaign's steps last 5.5 s (Table 5.2's 15 s, which ArduCopter's default 10 s would cut)
@pytest.mark.parametrize("delay_s,refused", [(5.0, True), (0.0, False), (10.0, False)])
def test_an_auto_disarm_shorter_than_a_run_is_refused(monkeypatch, tmp_path, delay_s, refused):
    """A stock ArduCopter offers DISARM_DELAY (default 10 s) and disarms a landed board at zero throttle after
    it, mid-run on a stand: the preflight says so in one line before anything is armed."""
    from benchtool.protocols.board_contract import Param

    bench, records = recorded_bench(seed=1)
    plant = bench.plant
    spec = Param("DISARM_DELAY", 10, "s", "auto-disarm delay", 0, 127, integer=True)
    plant.param_specs = (*plant.param_specs, spec)
    plant.param_by_name = {**plant.param_by_name, spec.name: spec}
    plant.params[spec.name] = delay_s
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    if refused:
        assert not summary["ok"]
        assert summary["cause"] == (
            "run periodic: preflight: DISARM_DELAY is 5 s: ArduCopter disarms a landed board at zero "
            "throttle after that, and a stand always is; each run is armed for about 8.5 s: set "
            "DISARM_DELAY 0 (no auto-disarm) for the stand"), summary["cause"]
        assert not events(records, "arm")
    else:
        assert summary["ok"], summary["cause"]


@pytest.mark.parametrize("mode,name,refused", [(0, "STABILIZE", False), (1, "ACRO", False),
                                               (4, "GUIDED", True), (2, "ALT_HOLD", True)])
def test_a_flight_mode_other_than_stabilize_or_acro_is_refused(monkeypatch, tmp_path, mode, name, refused):
    """In GUIDED ArduCopter acts on SET_ATTITUDE_TARGET itself (thrust 0.5), in ALT_HOLD it raises the
    throttle to hold an altitude: beneath the script's overrides and after any stop. The preflight names
    the mode."""
    bench, records = recorded_bench(seed=1)
    bench.plant.custom_mode = mode
    summary = run_sim_campaign(monkeypatch, bench, short_campaign(), tmp_path)
    if refused:
        assert summary["cause"] == (
            f"run periodic: preflight: the board is in {name} (custom_mode {mode}): a stand run starts in "
            "STABILIZE or ACRO, where ArduCopter neither acts on the references nor raises the throttle; "
            "switch the mode")
        assert not events(records, "arm")
    else:
        assert summary["ok"], summary["cause"]
