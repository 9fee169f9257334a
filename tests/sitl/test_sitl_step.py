"""The Lua controller in ArduPilot's own Lua VM: install over real MAVFTP, a step run, the reports of the
host's tlog and of the board's own DataFlash log agree on the trigger count; the script's stops."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from benchtool.plant.launcher import start_plant
from benchtool.plant.server import PlantConfig
from benchtool.plant.sitl.firmware import instance_ports
from benchtool.plant.sitl.plant import SitlOptions, sitl_plant

from .conftest import hang_host, holds_within, stopped_after, wait_for

pytestmark = pytest.mark.sitl

PWM_MIN = 1000
STOP_WITHIN_BOARD_S = 0.5


def benchtool(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "benchtool", *argv], capture_output=True, text=True,
                          timeout=240)


def set_param(url: str, name: str, value: float) -> None:
    """What a user types in a ground station (`param set ETC_ENABLE 1`): a deliberate switch."""
    conn = mavutil.mavlink_connection(url, source_system=255)
    try:
        assert conn.wait_heartbeat(timeout=30) is not None
        conn.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=30,
                              condition=f'PARAM_VALUE.param_id=="{name}"')
        assert msg is not None and msg.param_value == value
    finally:
        conn.close()


def read_param(url: str, name: str) -> float:
    conn = mavutil.mavlink_connection(url, source_system=255)
    try:
        assert conn.wait_heartbeat(timeout=30) is not None
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=30,
                              condition=f'PARAM_VALUE.param_id=="{name}"')
        assert msg is not None
        return msg.param_value
    finally:
        conn.close()


def install(url: str, *, enable: bool = True) -> None:
    res = benchtool("firmware", "install", "--board", url, "--json")
    assert res.returncode == 0, res.stderr
    if enable:
        set_param(url, "ETC_ENABLE", 1.0)


def what_the_run_saw(work: Path, run_id: str) -> dict:
    """For a failed check: the run's sidecar (outcome, events, references sent) and the firmware's
    STATUSTEXTs in the host's tlog ("ETC: engaged, rule ..." says the script took the motors)."""
    seen: dict = {}
    for sidecar in (work / "logs").rglob(f"{run_id}.json"):
        data = json.loads(sidecar.read_text())
        seen["sidecar"] = {k: data.get(k) for k in ("outcome", "cause", "cause_detail", "events",
                                                     "references_sent", "armed_by_runner", "stop")}
    for tlog in (work / "logs").rglob(f"{run_id}.tlog"):
        log = mavutil.mavlink_connection(str(tlog))
        texts = []
        while (msg := log.recv_match(type="STATUSTEXT")) is not None:
            texts.append(msg.text)
        seen["statustext"] = texts[-40:]
    return seen


def updates(report_dir: Path) -> dict:
    runs = json.loads((report_dir / "metrics.json").read_text())["runs"]
    assert len(runs) == 1
    return runs[0]["triggers"]


def wide_limit_campaign(work: Path) -> Path:
    """table5_2 with the angle limit at 89 deg instead of 75. This test is about the plumbing (install, the
    script driving the firmware's outputs, the two logs counting alike), and on SITL the (3.18) delta_e 0.1
    run overshot the -45 deg step to -78.7 deg once in three (docs/sitl.md, "What it found"): a limit stop
    there is the firmware's controller behaviour, to be studied, not this test's subject."""
    from importlib.resources import files

    text = (files("benchtool.procedures") / "campaigns" / "table5_2.toml").read_text()
    assert "angle_limit_deg = 75.0" in text
    path = work / "table5_2-wide.toml"
    path.write_text(text.replace("angle_limit_deg = 75.0", "angle_limit_deg = 89.0"))
    return path


def _fmtu_units(path) -> dict[str, dict[str, str]]:
    """{message: {column: FMTU unit letter}} of a DataFlash log."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path))
    by_type = {t: f for t, f in log.formats.items()}
    out: dict[str, dict[str, str]] = {}
    while (msg := log.recv_match(type="FMTU")) is not None:
        fmt = by_type.get(msg.FmtType)
        if fmt is not None:
            out[fmt.name] = dict(zip(fmt.columns, msg.UnitIds))
    return out


def assert_layouts_are_the_firmwares(path, tmp: Path) -> None:
    """The DataFlash layouts benchtool writes for its tests as "4.5" (records/dataflash_writer.py) are the
    FMTs this V4.5.0-dev firmware writes, for every message a report reads, and so are the units of the
    columns a report scales (ATT in deg, RATE in deg/s, PIDx with none: their values are rad/s)."""
    from pymavlink import DFReader

    from benchtool.records.dataflash_writer import STOCK_LAYOUTS, write_flight

    formats = {f.name: f for f in DFReader.DFReader_binary(str(path)).formats.values()}
    for name, layout in STOCK_LAYOUTS["4.5"].items():
        for real in ([formats[name]] if name != "PIDR" else [formats[n] for n in ("PIDR", "PIDP", "PIDY")]):
            assert (real.format, tuple(real.columns)) == (layout.format, layout.columns), name
    ours = tmp / "written-4.5.bin"
    write_flight(ours, "4.5", duration_s=2.0)
    real_units, our_units = _fmtu_units(path), _fmtu_units(ours)
    read = {"ATT": ("DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw"),
            "RATE": ("RDes", "R", "PDes", "P", "YDes", "Y"), "PIDR": ("Tar", "Act"), "PIDP": ("Tar", "Act")}
    for name, columns in read.items():
        assert {c: real_units[name][c] for c in columns} == {c: our_units[name][c] for c in columns}, name


# (3.17) held -45 deg on SITL for ever until a moved reference forced an update (docs/sitl.md)
@pytest.mark.parametrize("run_id", ["3.18-0.1", "3.17-0.1"])
def test_step_on_the_lua_controller_and_both_logs_count_the_same_triggers(sitl_binary, work, run_id):
    fw_dir = work / "fw"
    with start_plant("--firmware", f"sitl:{sitl_binary}", "--firmware-dir", str(fw_dir), speed=10.0) as plant:
        install(plant.mavlink_url, enable=False)  # the step's preflight turns the script on, and back off
        # at speed 10 the default 1 s failsafe is 0.1 s of this host's time: a busy CI machine (the firmware,
        # its physics, this host and pytest on two cores) can stall the host's heartbeat that long, and the
        # firmware then disarms as it should (seen once). 4 s (0.4 s of host time) was not enough either:
        # the script's host watch (the failsafe's timeout + 0.5 s) stopped a run under two CPU burners
        # (session 6). The longest the CLI takes, 10 s, is 1 s of host time
        step = benchtool("step", "--board", plant.mavlink_url, "--campaign", str(wide_limit_campaign(work)),
                         "--runs", run_id,
                         "--out", str(work / "logs"), "--arm", "--yes", "--json",
                         "--gcs-failsafe-timeout", "10")
        assert step.returncode == 0, step.stderr
        assert read_param(plant.mavlink_url, "ETC_ENABLE") == 0.0  # put back as found: a board flown later
        changes = [json.loads(line) for line in plant.record_path.read_text().splitlines()]
    # the stand followed the references: the firmware drove the rolling pair apart (outputs 3, 4)
    driven = [c["pwm_us"] for c in changes if c["kind"] == "outputs"]
    spread = max((abs(p[2] - p[3]) for p in driven), default=None)
    assert spread is not None and spread > 40, (spread, len(driven), what_the_run_saw(work, run_id),
                                                step.stderr[-2000:])
    tlog = next((work / "logs").rglob(f"{run_id}.tlog"))
    bins = sorted((fw_dir / "logs").glob("*.BIN"))
    assert bins, "the firmware wrote no DataFlash log"
    assert_layouts_are_the_firmwares(bins[-1], work)
    for name, log in (("tlog", tlog), ("bin", bins[-1])):
        res = benchtool("report", str(log), "--window-from", "log", "--out", str(work / name), "--json")
        assert res.returncode == 0, res.stderr
    from_tlog, from_bin = updates(work / "tlog"), updates(work / "bin")
    assert (from_tlog["source"], from_bin["source"]) == ("event-messages", "dataflash-etc")
    # 250 control samples in the 5 s window at 50 Hz; 199 once with two CPU burners (the firmware ran its
    # script late: both logs agreed on it), so the count is the two logs' agreement, near 250
    samples = from_tlog["baseline_samples"]
    assert samples == from_bin["baseline_samples"] and 150 <= samples <= 250
    assert 0 < from_tlog["updates"] < samples  # the rule triggers at a fraction of the samples
    assert from_tlog["updates"] == from_bin["updates"]
    # ArduCopter's ATTITUDE_TARGET is its own target: the reference comes from the runner's sidecar, and
    # the stand followed it (a 90 deg step that rises)
    run = json.loads((work / "tlog" / "metrics.json").read_text())["runs"][0]
    assert "sidecar" in run["reference_source"]
    big = [s for s in run["steps"] if abs(s["ref_end_deg"] - s["ref_start_deg"]) > 80]
    assert big and big[0]["rise_time_s"] is not None and big[0]["rise_time_s"] < 2.0, (
        big[:1], what_the_run_saw(work, run_id))


@pytest.fixture(scope="module")
def lua_sitl(sitl_binary, sitl_dir):
    """A firmware at speed 1 with the script installed and enabled (the tools react in wall time)."""
    folder = sitl_dir / "sitl-lua"
    folder.mkdir()
    cfg = PlantConfig(speed=1.0, record=str(folder / "rec.jsonl"))
    with sitl_plant(cfg, SitlOptions(binary=str(sitl_binary), workdir=str(folder / "fw"))) as plant:
        install(f"tcp:127.0.0.1:{plant.mavlink_port}")
        yield plant


def _start_step(plant, out: Path, campaign: str | None = None, *extra: str) -> subprocess.Popen:
    """A step run for a stop test: Table 5.2 with the angle limit at 89 deg (wide_limit_campaign) unless
    `campaign` says. The stop tests share one firmware, and a balanced stand stays where the last test's stop
    left it, often coasted onto its 80 deg stops: at 75 deg the next run would abort at once (seen)."""
    return subprocess.Popen(
        [sys.executable, "-m", "benchtool", "step", "--board", f"tcp:127.0.0.1:{plant.mavlink_port}",
         "--campaign", campaign or str(wide_limit_campaign(out)), "--runs", "3.18-0.1", "--out", str(out),
         "--arm", "--yes", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _long_hold_campaign(folder: Path) -> str:
    """Table 5.2 with one -45 deg hold of 120 s of board time: a stop test that must act while the controller
    drives the motors gets a run that outlasts it on a loaded host (Table 5.2's whole run is 15 s of board
    time, 3 s of wall time at speed 5: on a loaded host it could end, and the runner disarm, before a fault
    injected over a second link took effect)."""
    from importlib.resources import files

    text = (files("benchtool.procedures") / "campaigns" / "table5_2.toml").read_text()
    text = text.replace("angle_limit_deg = 75.0", "angle_limit_deg = 89.0")  # as _start_step's
    head, rest = text.split("[[reference.step]]", 1)
    tail = rest[rest.index("[safety]"):]
    path = folder / "long_hold.toml"
    path.write_text(head + "[[reference.step]]\nroll_deg = -45.0\nhold_s = 120.0\n\n" + tail)
    return str(path)


def _driving(plant, proc: subprocess.Popen) -> bool:
    if proc.poll() is not None:
        pytest.fail(f"step ended before the controller drove the motors: {proc.stderr.read()}")
    last = plant.backend.servo.last
    return last is not None and abs(last[2] - last[3]) > 20




def test_ctrl_c_during_a_step_run_stops_the_motors(lua_sitl, work):
    plant = lua_sitl
    proc = _start_step(plant, work)
    try:
        wait_for(lambda: _driving(plant, proc), "the controller to drive the motors")
        t_signal = plant.physics.t_s
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    # seen once at 14.6 s under two CPU burners (1 full run in 7, not reproduced): say what the tool printed
    # and what the firmware drove after the signal, for whoever meets it next
    after = [(round(t - t_signal, 3), pwm[:4])
             for t, pwm in list(plant.backend.servo.changes) if t >= t_signal]
    assert stopped_after(plant, t_signal) <= STOP_WITHIN_BOARD_S, (proc.stderr.read()[-3000:], after[:40])


# (before the hung-host test, which shares its firmware: SITL's TCP serial port takes one client at a time,
# and after that test's SIGSTOPped, then SIGKILLed, client SERIAL0 took no new one for over 60 s once, under
# two CPU burners)
def test_a_motor_test_on_the_armed_board_stops_the_script(lua_sitl, work):
    """A second ground station runs a motor test on the armed board while the script drives it (a motor-test
    page pressed mid-run). ArduCopter accepts it, and its end disarms the motor layer only: the heartbeat
    says disarmed, a disarm would do nothing, and a script that reads only arming:is_armed() drives on
    (seen: 5 s of board time). The script reads the spool state and stops itself, within a sample."""
    plant = lua_sitl
    # SITL's TCP serial port takes one client at a time: after an earlier test's client, the firmware may
    # take a while to take the next one (seen once after the hung-host test's SIGKILLed client: the step's
    # 5 s heartbeat wait ran out under two CPU burners; this test now runs before that one). Wait until
    # SERIAL0 answers again before the run connects
    url = f"tcp:127.0.0.1:{plant.mavlink_port}"
    wait_for(lambda: _has_param(url, "ETC_ENABLE"), "the firmware's SERIAL0 to take a client", 60, 0.5)
    proc = _start_step(plant, work, _long_hold_campaign(work))
    texts: list[str] = []
    try:
        # the script's outputs, not the pair apart: the shared stand may already rest near -45 deg, where
        # the held torque is near zero and the pair equal for the whole hold (seen once in 8 full runs)
        wait_for(lambda: _script_drives(plant, proc), "the script to drive the motors")
        side = f"tcp:127.0.0.1:{instance_ports(plant.instance)['serial2_tcp']}"
        conn = mavutil.mavlink_connection(side, source_system=251)
        try:
            assert conn.wait_heartbeat(timeout=30) is not None
            t0 = plant.physics.t_s
            test = mavutil.mavlink.MAV_CMD_DO_MOTOR_TEST
            pwm_type = mavutil.mavlink.MOTOR_TEST_THROTTLE_PWM
            conn.mav.command_long_send(1, 1, test, 0, 1, pwm_type, PWM_MIN, 0.5, 1, 0, 0)  # motor A, minimum
            conn.mav.command_long_send(1, 1, test, 0, 1, pwm_type, 0, 0, 1, 0, 0)  # the end-of-test pulse
            # the script's STATUSTEXT, broadcast on every link (and read before closing: unread data resets
            # the socket, and the firmware drops what it had not read)
            end = 30.0
            while end > 0 and not ("Disarming motors" in texts and any(t.startswith("ETC: stopped")
                                                                       for t in texts)):
                msg = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1)
                end -= 1
                if msg is not None:
                    texts.append(msg.text)
        finally:
            conn.close()
        stopped = holds_within(lambda: stopped_after(plant, t0) < float("inf"), 30.0)
        with contextlib.suppress(subprocess.TimeoutExpired):  # the run, and the campaign, end on the stop
            proc.wait(60)
    finally:
        proc.kill()
        _, err = proc.communicate(timeout=30)
    after = [(round(t - t0, 3), pwm[:4]) for t, pwm in list(plant.backend.servo.changes) if t >= t0 - 0.3]
    assert "ETC: stopped: motors shut down" in texts, (texts, after[:40], err[-3000:])
    assert stopped and stopped_after(plant, t0) <= 1.0, (after[:40], err[-3000:])
    # the run ended on it, and its stop disarmed the board for real ("Disarming motors" is AP_Arming's, for a
    # disarm that took): the test's end had left the arming state armed, with a heartbeat that says disarmed
    # and a disarm that does nothing. The stop's motor tests arm the motor layer again, and its disarm amid
    # them takes. (Without that one, this passed too: the firmware ends a test at its next loop, after the
    # last disarm; the plant's test_the_hosts_stop_disarms_a_board_another_stations_motor_test_left_half_
    # disarmed is the one that fails on a stop with its disarms first and last only.)
    assert "the on-board controller stopped: ETC: stopped: motors shut down" in err, err[-3000:]
    assert "Disarming motors" in texts, (texts, err[-3000:])


def test_a_hung_host_during_a_step_run_stops_the_motors(lua_sitl, work):
    """No heartbeat from the host: the script stops its overrides and ArduCopter's GCS failsafe disarms."""
    plant = lua_sitl
    proc = _start_step(plant, work)
    delay = hang_host(plant, proc, lambda: _driving(plant, proc))
    from benchtool.firmware.script import HOST_TIMEOUT_MS

    # the host's last heartbeat was at most 1 s of board time before it hung
    assert delay <= HOST_TIMEOUT_MS / 1000 + STOP_WITHIN_BOARD_S


#: a test build of the script: it raises an error outside its own pcall (so the script dies, as on an
#: unforeseen fault) once board time reaches SCR_USER1 ms
_INJECT = '''local function update()
  local t_err = param:get("SCR_USER1")
  if t_err and t_err > 0 and millis():tofloat() >= t_err then error("benchtool test: injected error") end
'''


@pytest.fixture(scope="module")
def failing_lua_sitl(sitl_binary, sitl_dir):
    from benchtool.firmware.script import SCRIPT_NAME, render_script

    folder = sitl_dir / "sitl-lua-error"
    script = render_script()
    assert script.count("local function update()\n") == 1
    (folder / "fw" / "scripts").mkdir(parents=True)
    (folder / "fw" / "scripts" / SCRIPT_NAME).write_text(script.replace("local function update()\n", _INJECT))
    # speed 5: the stop is the firmware's own (the override timeout), no tool has to react in wall time
    cfg = PlantConfig(speed=5.0, record=str(folder / "rec.jsonl"))
    with sitl_plant(cfg, SitlOptions(binary=str(sitl_binary), workdir=str(folder / "fw"))) as plant:
        url = f"tcp:127.0.0.1:{plant.mavlink_port}"
        wait_for(lambda: _has_param(url, "ETC_ENABLE"), "the script's parameters", 60, 0.5)
        set_param(url, "ETC_ENABLE", 1.0)
        yield plant


def _has_param(url: str, name: str) -> bool:
    conn = mavutil.mavlink_connection(url, source_system=255)
    try:
        conn.wait_heartbeat(timeout=10)
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        return conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2,
                               condition=f'PARAM_VALUE.param_id=="{name}"') is not None
    finally:
        conn.close()


def test_a_lua_error_stops_the_motors(failing_lua_sitl, work):
    """The script dies mid-run: its overrides time out (two samples) and ArduPilot's own outputs return."""
    plant = failing_lua_sitl
    # at speed 5 the default 1 s failsafe (and the script's 1.5 s host watch) is 0.2 s (0.3 s) of a loaded
    # host's time: a stall that long would stop the run before the error; 10 s of board time is 2 s
    proc = _start_step(plant, work, _long_hold_campaign(work), "--gcs-failsafe-timeout", "10")
    try:
        wait_for(lambda: _driving(plant, proc), "the controller to drive the motors")
        # a second link (SERIAL2): SITL's TCP serial port takes one client at a time, and step holds SERIAL0
        side = f"tcp:127.0.0.1:{instance_ports(plant.instance)['serial2_tcp']}"
        conn = mavutil.mavlink_connection(side, source_system=250)
        try:
            # physics time - firmware time: the least of a few readings (a reply read late only adds)
            offsets = []
            for _ in range(3):
                conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavutil.mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0, 0)
                msg = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=30)
                assert msg is not None
                offsets.append(plant.backend.t_s - msg.time_boot_ms / 1000.0)
            offset_s = min(offsets)
            err_ms = msg.time_boot_ms + 1000
            conn.mav.param_set_send(1, 1, b"SCR_USER1", err_ms, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            # wait for the echo: closing a TCP socket with unread data resets it, and the firmware drops
            # what it had not read yet
            assert conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=30,
                                   condition='PARAM_VALUE.param_id=="SCR_USER1"') is not None
        finally:
            conn.close()
        t_err = err_ms / 1000.0 + offset_s
        stopped = holds_within(lambda: stopped_after(plant, t_err - 0.05) < float("inf"), 30.0)
    finally:
        proc.kill()
        _, err = proc.communicate(timeout=30)
    # Seen once under two CPU burners (1 full run in 11), before the long hold: the outputs never at minimum
    # after the error, most likely because the 15 s run had ended (and the runner disarmed) before the error
    # fired, and stopped_after then counted only output changes after t0. Say what the firmware drove
    # around the error and what the tool printed
    after = [(round(t - t_err, 3), pwm[:4])
             for t, pwm in list(plant.backend.servo.changes) if t >= t_err - 0.3]
    assert stopped, ("no stop", round(plant.physics.t_s - t_err, 2), after[:40], err[-3000:])
    assert stopped_after(plant, t_err - 0.05) <= STOP_WITHIN_BOARD_S, (after[:40], err[-3000:])
    # and it was the error, not an earlier stop: the motors were still driven just before it
    assert any(t_err - 0.3 <= t < t_err - 0.05 and _driven(p)
               for t, p in plant.backend.servo.changes) or _last_before(plant, t_err - 0.05), (
        "stopped before the error", after[:40], err[-3000:])


def _script_drives(plant, proc: subprocess.Popen) -> bool:
    """The script's overrides are on: the rolling pair above minimum (MOT_SPIN_ARM is 0, so ArduCopter's
    own outputs at zero throttle are at minimum)."""
    if proc.poll() is not None:
        pytest.fail(f"step ended before the script drove the motors: {proc.stderr.read()}")
    last = plant.backend.servo.last
    return last is not None and _driven(last)


def _driven(pwm) -> bool:
    """The controller's outputs: the rolling pair (outputs 3, 4) above minimum. Not "apart": an
    event-triggered controller holding a near-zero torque at rest gives the pair equal outputs (seen once
    under load, when the error came during the first hold)."""
    return pwm[2] > PWM_MIN + 20 or pwm[3] > PWM_MIN + 20


def _last_before(plant, t: float) -> bool:
    """The outputs in force at board time t were the controller's."""
    before = [p for tc, p in plant.backend.servo.changes if tc <= t]
    return bool(before) and _driven(before[-1])
