"""`benchtool step` against the replay plant process (accelerated), one test per path over the wire: the
thesis campaign end to end, a refusal through the CLI, the link lost for good, SIGKILL, SIGTERM/SIGINT, a
signed board.

What is checked comes from the far side of the wire wherever possible: the plant's --record (what it received,
when it armed and disarmed, its motor outputs), and the tlogs decoded by pymavlink (the ATTITUDE_TARGET echo,
the ETC event messages with the rule code the board ran). The other stop paths (a lost heartbeat, a collapsing
battery, the angle limit), the preflight's refusals, resume, RC-override references and the restored streams
run deterministically on the in-process SimBench: tests/simboard/test_sim_step_campaigns.py.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchtool.plant.launcher import start_plant
from benchtool.procedures.campaign import build_plan, load_campaign
from benchtool.procedures.step_campaign import run_campaign
from benchtool.protocols.board_contract import EVENT_NAME, PARAMS_BY_NAME, RULE_NAMES
from benchtool.records.sidecar import read_sidecar

SPEED = 20.0  # board time runs 20x faster than wall time
MOT_PWM_MIN = PARAMS_BY_NAME["MOT_PWM_MIN"].default


def decode_tlog(path: Path) -> dict[str, list]:
    """Every message of a tlog by type, decoded by pymavlink (the reference decoder)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out: dict[str, list] = {}
    try:
        while (m := conn.recv_match()) is not None:
            out.setdefault(m.get_type(), []).append(m)
    finally:
        conn.close()
    return out


def roll_of_q(q) -> float:
    """Roll (deg) of a scalar-first quaternion (w, x, y, z), ZYX convention."""
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))


def final_records(plant) -> list[dict]:
    """The plant's whole record: stop it first, so that everything it received has been written."""
    plant.stop()
    return plant.records()


def events(records, what):
    return [r for r in records if r.get("kind") == "event" and r.get("what") == what]


def short_campaign(tmp_path: Path, body: str, name: str = "short") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[campaign]\nname = "{name}"\n[controller]\nc_T_N_per_us = 6.536e-3\nJ1_kg_m2 = 0.0145\n'
                    + body)
    return path


@pytest.fixture
def files(tmp_path):
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"recommended": {"c_T_N_per_us": 6.4e-3}}))
    inertia = tmp_path / "inertia.json"
    inertia.write_text(json.dumps({"inertia_kg_m2": [[0.0147, 0, 0], [0, 0.0147, 0], [0, 0, 0.0272]]}))
    return cal, inertia


@pytest.mark.slow
def test_table5_2_end_to_end(tmp_path, files):
    """The thesis campaign end to end over TCP, six runs. That every reference counted in the sidecar reaches
    the board once is checked exactly on the SimBench (tests/simboard/test_sim_step_campaigns.py); here one
    short is tolerated (see below)."""
    cal, inertia = files
    out = tmp_path / "logs"
    with start_plant(speed=SPEED) as plant:
        summary = run_campaign(plant.mavlink_url, "table5_2", out, arm=True, calibration=cal, inertia=inertia,
                               notes="test bench")
        records = final_records(plant)
    assert summary["ok"], summary
    assert summary["completed"] == 6
    folder = Path(summary["dir"])
    assert folder.parent.parent == out and folder.name == "table5_2"
    assert sorted(p.name for p in folder.glob("*.tlog")) == sorted(
        f"{n}.tlog" for n in ("periodic", "3.12", "3.17-0.1", "3.17-0.01", "3.18-0.1", "3.18-0.01"))
    plan = build_plan(load_campaign("table5_2", calibration=cal, inertia=inertia), arm=True)
    assert len(events(records, "arm")) == 6  # armed once per run, and only because --arm was given

    sat_stamps = [r["fields"]["time_boot_ms"] * 1e-3 for r in records
                  if r.get("kind") == "rx" and r.get("msg") == "SET_ATTITUDE_TARGET"]
    # the plant's counters (frames it could not parse are counted there, and nowhere in the record)
    plant_counters = {k: v for r in records if r.get("kind") == "end" for k, v in r.items() if k != "kind"}
    for run in plan.runs:
        side = read_sidecar(folder / f"{run.id}.json")
        assert side["outcome"] == "completed" and side["cause"] is None
        assert side["notes"] == "test bench" and side["armed_by_runner"] is True
        assert side["run"]["rule"] == run.rule and side["run"]["of"] == 6
        # the calibration and inertia files, with their hashes, and their values in the parameters
        hashes = {f["role"]: f["sha256"] for f in side["files"]}
        assert hashes == {"calibration": hashlib.sha256(cal.read_bytes()).hexdigest(),
                          "inertia": hashlib.sha256(inertia.read_bytes()).hexdigest()}
        back = side["parameters_read_back"]
        assert set(back) == set(run.parameters)
        for name, value in run.parameters.items():
            assert math.isclose(back[name], value, rel_tol=1e-6, abs_tol=1e-9), name
        assert back["ETC_RULE"] == RULE_NAMES[run.rule]
        assert math.isclose(back["ETC_CT"], 6.4e-3, rel_tol=1e-6)
        assert math.isclose(back["ETC_J1"], 0.0147, rel_tol=1e-6)
        assert side["provenance"]["versions"]["pymavlink"]
        # one event message per control-loop sample while the reference steps ran
        assert side["events"]["event_rate_hz"] == pytest.approx(50, rel=0.1)
        assert "warning" not in side["events"]
        steps = side["reference"]["steps"]
        assert [s["roll_deg"] for s in steps] == [0.0, -45.0, 45.0, 0.0]
        for s in steps:  # the board echoed every step, within 0.5 s of wall time of its first send
            assert s["echo_board_start_s"] is not None
            assert 0 <= s["echo_board_start_s"] - s["board_start_s"] <= 0.5 * SPEED
            # each step held hold_s on the board's clock, to the host loop's latency (50 ms of wall time)
            assert s["board_end_s"] - s["echo_board_start_s"] == pytest.approx(s["hold_s"], abs=0.05 * SPEED)
        t_plus = steps[2]["echo_board_start_s"]  # the +45 deg step reached the board here

        tlog = decode_tlog(folder / f"{run.id}.tlog")
        # the board ran this run's rule: the ETC events after the step carry its code
        codes = {m.array_id for m in tlog["DEBUG_FLOAT_ARRAY"]
                 if m.name == EVENT_NAME and m.time_usec * 1e-6 > t_plus}
        assert codes == {RULE_NAMES[run.rule]}
        # the board's echo of the reference in the tlog: -45 deg before the +45 deg step, +45 deg for 5 s
        echo = [(m.time_boot_ms * 1e-3, roll_of_q(m.q)) for m in tlog["ATTITUDE_TARGET"]]
        before = [r for t, r in echo if steps[1]["echo_board_start_s"] <= t < t_plus]
        assert before and all(abs(r + 45) < 0.1 for r in before)
        during = [r for t, r in echo if t_plus <= t < t_plus + 4.9]
        assert len(during) >= 4.9 * 50 * 0.9 and all(abs(r - 45) < 0.1 for r in during)
        # and the stand followed: near +45 deg at the end of the 5 s hold
        att = [(m.time_boot_ms * 1e-3, math.degrees(m.roll)) for m in tlog["ATTITUDE"]]
        end_of_hold = [r for t, r in att if t_plus + 4.0 < t < t_plus + 5.0]
        assert end_of_hold and abs(sum(end_of_hold) / len(end_of_hold) - 45) < 10
        # the references as the plant received them, by the board-time stamp each carries: every one sent
        # arrived, never two at one board time. (The rate itself is test_pacing's: on a loaded host an
        # accelerated plant's clock moves in jumps, and no client can send between them.) A hold's sends are
        # stamped from its board_start_s up to and including its board_end_s (the last can go out at the very
        # board time the hold ends, when the echo comes in with no board time passing); the level reference
        # after the last hold is stamped at least MIN_GAP_S later, so the window is closed at both ends.
        # (Until the stamps were rounded to the board's millisecond and this window closed, one reference in
        # about 15 runs under load looked lost: it was the one stamped at board_end_s.)
        t_first, t_last = steps[0]["board_start_s"], steps[-1]["board_end_s"]
        sent = sorted(t for t in sat_stamps if t_first - 0.5e-3 <= t <= t_last + 0.5e-3)
        near = sorted(t for t in sat_stamps if t_first - 0.1 <= t < t_last + 0.1)
        detail = (len(sent), len(set(sent)), [s["sent"] for s in steps], t_first, t_last, near[:3], near[-3:],
                  [(s["board_start_s"], s["board_end_s"]) for s in steps], plant_counters)
        assert len(sent) == len(set(sent)) == sum(s["sent"] for s in steps), detail
        assert all(s["sent"] >= 1 for s in steps)


@pytest.mark.slow
def test_refused_parameter_is_caught_by_the_read_back(tmp_path, capsys):
    # ETC_ALPHA is 0..1 in the board contract; the plant refuses 1.5 (it answers with the old value)
    path = short_campaign(tmp_path, '[[reference.step]]\nroll_deg = -45\nhold_s = 2\n'
                                    '[[run]]\nrule = "3.17"\nalpha = 1.5\n')
    from benchtool.cli.step import main

    with start_plant(speed=SPEED) as plant:
        rc = main(["--board", plant.mavlink_url, "--campaign", str(path), "--out", str(tmp_path / "logs"),
                   "--arm", "--yes", "--no-contract-ranges", "--json"])
        records = final_records(plant)
    err = capsys.readouterr()
    assert rc == 1
    summary = json.loads(err.out)
    assert summary["failed"] == 1 and not summary["ok"]
    assert "ETC_ALPHA" in err.err and "1.5" in err.err
    side = read_sidecar(summary["runs"][0]["sidecar"])
    assert side["outcome"] == "failed" and "ETC_ALPHA" in side["cause"]
    assert not events(records, "arm")  # nothing moved
    # the plant did receive the value and kept its own: the refusal came from the board, not from us
    sets = [r for r in records if r.get("kind") == "rx" and r.get("msg") == "PARAM_SET"
            and r["fields"]["param_id"] == "ETC_ALPHA"]
    assert any(math.isclose(r["fields"]["param_value"], 1.5) for r in sets)
    assert all(r["value"] != 1.5 for r in events(records, "param") if r["name"] == "ETC_ALPHA")


#: board time from the host's connection (--wait-client): after the preflight (it listens 1.2 s of wall time
#: for other ground stations first, 24 s at 20x; armed at 20-30 s with two CPU burners, counted from the
#: plant's start), inside the 120 s hold
FAULT_AT_S = 60.0
LONG_HOLD = '[[reference.step]]\nroll_deg = -30\nhold_s = 120\n[[run]]\nrule = "periodic"\n'


@pytest.mark.slow
def test_a_link_lost_ends_the_run_and_the_board_fails_safe(tmp_path):
    """Over TCP, the link silent for 60 s of board time (3 s of wall time at 20x). The other faults (a lost
    heartbeat, a collapsing battery) and this one with the board's failsafe timed to the poll run on the
    SimBench: tests/simboard/test_sim_step_campaigns.py."""
    fault, cause = f"link-drop@{FAULT_AT_S:g}+60", "link silent"
    path = short_campaign(tmp_path, LONG_HOLD)
    with start_plant("--wait-client", "--fault", fault, speed=SPEED) as plant:
        summary = run_campaign(plant.mavlink_url, path, tmp_path / "logs", arm=True)
        records = final_records(plant)
    assert not summary["ok"] and summary["aborted"] == 1
    side = read_sidecar(summary["runs"][0]["sidecar"])
    assert side["outcome"] == "aborted" and side["cause"].startswith(cause), side["cause"]
    assert side["armed_board_time_s"] < FAULT_AT_S, "the preflight took too long for this test's timing"
    tripped = side["stop"]["tripped_board_time_s"]
    assert tripped > FAULT_AT_S - 0.1  # (a silent link freezes board time at the last message before it)
    disarms = [r["t_s"] for r in events(records, "disarm") if r["t_s"] > FAULT_AT_S]
    assert disarms, "the plant never disarmed"
    # nothing of the host's reaches the board while the link is down: the board's ground-station failsafe
    # (enabled by the preflight: 1 s without the host's heartbeat, checked at 3.3 Hz) disarms by itself
    (fs,) = [e for e in events(records, "failsafe") if e["active"]]
    assert fs["armed"] is True and disarms[0] == fs["t_s"]
    assert disarms[0] - FAULT_AT_S <= 1.0 + 0.3 + 0.01, disarms[0] - FAULT_AT_S
    assert side["stop"]["motors_min_confirmed"] is True
    last_out = [r for r in records if r.get("kind") == "outputs"][-1]
    assert last_out["pwm_us"][:4] == [MOT_PWM_MIN] * 4


def _step_process(plant, path: Path, out: Path) -> subprocess.Popen:
    """`benchtool step --arm` on the campaign at `path` against the plant, as a process to signal or kill."""
    return subprocess.Popen([sys.executable, "-m", "benchtool", "step", "--board", plant.mavlink_url,
                             "--campaign", str(path), "--out", str(out), "--arm", "--yes", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_sigkill_of_the_host_the_board_disarms_by_itself(tmp_path):
    """Nobody on the host can stop anything: the board's ground-station failsafe disarms within 1.3 s of board
    time of the last message it had from the host (which is at or before the kill)."""
    path = short_campaign(tmp_path, LONG_HOLD)
    out = tmp_path / "logs"
    with start_plant(speed=SPEED) as plant:
        proc = _step_process(plant, path, out)
        try:
            assert _wait_for(lambda: bool(events(plant.records(), "arm")), 30), "never armed"
            proc.kill()
            proc.wait(10)
            assert _wait_for(lambda: bool(events(plant.records(), "failsafe")), 20), "no failsafe"
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        records = final_records(plant)
    last_rx = max(r["t_s"] for r in records if r["kind"] == "rx")
    (fs,) = [e for e in events(records, "failsafe") if e["active"]]
    disarm = [r["t_s"] for r in events(records, "disarm") if r["t_s"] >= last_rx]
    assert fs["armed"] is True and disarm == [fs["t_s"]]
    assert fs["t_s"] - last_rx <= 1.0 + 0.3 + 0.01, fs["t_s"] - last_rx
    print(f"SIGKILL: disarmed {fs['t_s'] - last_rx:.3f} s of board time after the host's last message")
    assert [r for r in records if r.get("kind") == "outputs"][-1]["pwm_us"][:4] == [MOT_PWM_MIN] * 4


def _wait_for(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.slow
@pytest.mark.parametrize("sig,rc", [(signal.SIGTERM, 1), (signal.SIGINT, 130)])
def test_signals_stop_the_run(tmp_path, sig, rc):
    path = short_campaign(tmp_path, LONG_HOLD)
    out = tmp_path / "logs"
    with start_plant(speed=SPEED) as plant:
        proc = _step_process(plant, path, out)
        try:
            assert _wait_for(lambda: bool(events(plant.records(), "arm")), 20), "never armed"
            proc.send_signal(sig)
            stdout, stderr = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        records = final_records(plant)
    assert proc.returncode == rc, stderr
    side = read_sidecar(next(out.glob("*/short/periodic.json")))
    assert side["outcome"] == "aborted" and side["cause"] == sig.name
    disarm = [r["t_s"] for r in events(records, "disarm")]
    assert disarm and disarm[-1] - side["stop"]["tripped_board_time_s"] <= 0.5 * SPEED
    # the preflight enabled the board's ground-station failsafe and the way out put the defaults back
    for name, values in (("FS_GCS_ENABLE", [1.0, 0.0]), ("FS_GCS_TIMEOUT", [1.0, 5.0])):
        assert [r["value"] for r in events(records, "param") if r["name"] == name] == values, name


@pytest.mark.slow
def test_signed_board(tmp_path):
    from benchtool.protocols.signing import signing_key_bytes

    path = short_campaign(tmp_path, '[[reference.step]]\nroll_deg = -45\nhold_s = 2\n'
                                    '[[run]]\nrule = "periodic"\n')
    with start_plant("--signing-key", "bench secret", speed=SPEED) as plant:
        signed = run_campaign(plant.mavlink_url, path, tmp_path / "a", arm=True,
                              signing_key=signing_key_bytes("bench secret"))
        records = final_records(plant)
    assert signed["ok"], signed
    assert records and all(r["signed"] for r in records if r.get("kind") == "rx" and "ignored" not in r)
