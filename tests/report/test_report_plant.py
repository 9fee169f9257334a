"""End to end: the replay plant runs a -45 -> +45 step under rule (3.18), a pymavlink client records the tlog,
and the report's update count equals the plant's own count (its onboard `updates` counter as pymavlink decodes
the event messages, sample by sample)."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from benchtool.plant.launcher import start_plant
from benchtool.protocols import board_contract as bc
from benchtool.report import build_report

M = mavutil.mavlink
SPEED = 10.0


def _quat(roll: float) -> list[float]:
    return [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]


def _until_board(conn, t_board_s: float, timeout_s: float = 30.0) -> None:
    """Read (and so log) messages until ATTITUDE's board time passes t_board_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
        if m is not None and m.time_boot_ms / 1e3 >= t_board_s:
            return
    raise AssertionError(f"board time {t_board_s} s not reached")


def _set_param(conn, name: str, value: float) -> None:
    ptype = M.MAV_PARAM_TYPE_INT32 if bc.PARAMS_BY_NAME[name].integer else M.MAV_PARAM_TYPE_REAL32
    conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), value, ptype)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is not None and m.param_id == name:
            assert m.param_value == pytest.approx(value, rel=1e-6)
            return
    raise AssertionError(f"no PARAM_VALUE for {name}")


@pytest.mark.slow
def test_report_count_equals_the_plants_own(tmp_path):
    tlog = tmp_path / "run-318.tlog"
    with start_plant(speed=SPEED, seed=4) as plant:
        conn = mavutil.mavlink_connection(plant.mavlink_url, source_system=255, dialect="ardupilotmega")
        try:
            conn.setup_logfile(str(tlog))
            assert conn.wait_heartbeat(timeout=10) is not None
            _set_param(conn, "ETC_RULE", float(bc.RuleCode.HEURISTIC))
            _set_param(conn, "ETC_DELTA_E", 0.1)
            _set_param(conn, "ETC_LOOP_HZ", 50)
            conn.mav.command_long_send(conn.target_system, conn.target_component,
                                       M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            start = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5).time_boot_ms / 1e3
            for roll_deg, hold_s in ((-45.0, 3.0), (45.0, 6.0)):
                conn.mav.set_attitude_target_send(0, conn.target_system, conn.target_component, 0,
                                                  _quat(math.radians(roll_deg)), 0, 0, 0, 0.5)
                start += hold_s
                _until_board(conn, start)
            conn.mav.command_long_send(conn.target_system, conn.target_component,
                                       M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        finally:
            conn.close()

    report = build_report([tlog], tmp_path / "out", window_s=5.0)
    run = report["runs"][0]
    tr = run["triggers"]

    # the plant's own count, decoded by pymavlink: its `updates` counter over the 250 loop samples from the
    # -45 -> +45 step, which is where the board's reference echo (ATTITUDE_TARGET) first shows +45
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    ev, step_ms, prev_roll = [], None, None
    while (m := log.recv_match(type=["DEBUG_FLOAT_ARRAY", "ATTITUDE_TARGET"])) is not None:
        if m.get_type() == "ATTITUDE_TARGET":
            w, x = m.q[0], m.q[1]
            roll = math.degrees(2 * math.atan2(x, w))
            if step_ms is None and prev_roll is not None and prev_roll < -44 and roll > 44:
                step_ms = m.time_boot_ms
            prev_roll = roll
        elif m.name == bc.EVENT_NAME:
            ev.append((m.time_usec, m.data))
    assert step_ms is not None
    ev = [d for t_us, d in ev if t_us / 1e3 >= step_ms - 0.5]
    i_upd, i_smp, i_cnt = (bc.EVENT_INDEX[k] for k in ("updated", "sample", "updates"))
    s0 = ev[0][i_smp]
    window = [d for d in ev if d[i_smp] - s0 < 250]
    assert len(window) == 250  # TCP: nothing lost
    plant_count = int(window[-1][i_cnt] - (ev[0][i_cnt] - ev[0][i_upd]))
    assert plant_count == int(sum(d[i_upd] for d in window))  # the counter and the flags agree
    assert tr["source"] == "event-messages"
    assert tr["updates"] == plant_count
    assert tr["baseline_samples"] == 250
    assert 0 < tr["updates"] < 250  # (3.18) does skip samples
    assert run["rule"] == "(3.18)" and run["rule_parameters"] == "delta_e = 0.1"
    # the step is found on the board clock although the plant ran 10x faster than the host's
    steps = run["steps"]
    assert any(abs(s["ref_start_deg"] + 45) < 0.5 and abs(s["ref_end_deg"] - 45) < 0.5 for s in steps)
    assert "the board clock ran" in run["time_base"]
