"""Overrides end within one sample on disarm, failsafe, ETC_ENABLE = 0, a lost host and a raised error."""

from __future__ import annotations

import pytest

TILT = (0.9659258, 0.2588190, 0.0, 0.0)  # 30 deg of roll, scalar-first


def engaged(bench, **params):
    b = bench(**params)
    b.arm()
    for _ in range(3):
        assert b.step(quat=TILT, gyro=(0.3, 0.0, 0.0)).alive
    assert sorted(b.board.active_overrides()) == [0, 1, 2, 3]
    return b


def test_nothing_is_overridden_unless_enabled_and_armed(bench):
    b = bench()
    b.emu.armed = True  # ETC_ENABLE is 0 by default
    for _ in range(3):
        b.step(quat=TILT)
    assert b.board.active_overrides() == {}
    b.emu.armed, b.emu.params["ETC_ENABLE"] = False, 1
    b.step(quat=TILT)
    assert b.board.active_overrides() == {}
    assert b.board.take("log") == []


def test_overrides_carry_a_two_sample_timeout(bench):
    b = engaged(bench)
    o = b.emu.overrides[0]
    assert int(o.timeout_ms) == 2 * b.period_ms == 40
    b.board.set_time_us(b.t_us + 39_000)  # the script stopped: ArduPilot's outputs are back by themselves
    assert sorted(b.board.active_overrides()) == [0, 1, 2, 3]
    b.board.set_time_us(b.t_us + 40_000)
    assert b.board.active_overrides() == {}


@pytest.mark.parametrize("how", ["disarm", "enable0", "ekf", "battery", "host", "mode", "spool"])
def test_stop_within_one_sample(bench, how):
    b = engaged(bench)
    host = True
    if how == "disarm":
        b.emu.armed = False
    elif how == "enable0":
        b.emu.params["ETC_ENABLE"] = 0
    elif how == "ekf":
        b.emu.ekf_failsafe = True
    elif how == "battery":
        b.emu.battery_failsafe = True
    elif how == "mode":
        b.emu.mode = 5
    elif how == "spool":  # armed, the motors shut down: a motor test ended on the armed board
        b.emu.spool_state = 0
    else:
        host = False
        b.step(quat=TILT, host_alive=False)  # within the 1.5 s timeout: still on
        assert b.board.active_overrides()
        b.emu.gcs_last_seen_ms = b.emu.now_ms - 1600
    assert b.step(quat=TILT, host_alive=host).alive
    assert b.board.active_overrides() == {}  # released with a zero timeout at that very sample
    texts = [t["text"] for t in b.board.take("texts")]
    assert any(t.startswith("ETC: stopped") for t in texts), texts
    if how in ("ekf", "battery", "host", "mode", "spool"):  # latched: it waits for a disarm to engage again
        b.emu.ekf_failsafe = b.emu.battery_failsafe = False
        b.emu.mode = 0
        b.emu.spool_state = None  # the motor layer armed again (a new motor test): still latched
        b.step(quat=TILT)
        assert b.board.active_overrides() == {}
        b.emu.armed = False
        b.step(quat=TILT)
        b.emu.armed = True
        b.step(quat=TILT)
        assert sorted(b.board.active_overrides()) == [0, 1, 2, 3]


def test_a_raised_error_stops_overrides_and_the_script(bench):
    b = engaged(bench)
    b.t_us += b.period_ms * 1000
    b.board.set_time_us(b.t_us)
    b.emu.gcs_last_seen_ms = b.emu.now_ms
    b.emu.gyro = None  # ahrs:get_gyro() now raises inside the sample
    res = b.board.run()
    assert not res.alive  # the script ended itself (it returned no function)
    assert b.board.active_overrides() == {}
    texts = [t["text"] for t in b.board.take("texts")]
    assert any("error, script stopped" in t for t in texts), texts


def test_invalid_parameter_stops_and_resumes(bench):
    b = engaged(bench)
    b.emu.params["ETC_ALPHA"] = 1.5
    b.step(quat=TILT)
    assert b.board.active_overrides() == {}
    b.emu.params["ETC_ALPHA"] = 0.1
    b.step(quat=TILT)
    assert b.board.active_overrides()


def test_millisecond_clock_wrap(bench):
    """Across the 32-bit wrap of millis() (49.7 days) the host stays alive and the samples go on."""
    b = bench()
    b.arm()
    b.t_us = (1 << 32) * 1000 - 60_000  # 60 ms before the wrap
    for _ in range(6):
        assert b.step(quat=TILT).alive
        assert sorted(b.board.active_overrides()) == [0, 1, 2, 3]
    log = b.board.take("log")
    assert [row[2] for row in log] == [1, 2, 3, 4, 5, 6]


def test_loop_rate_is_whole_milliseconds_and_says_so(bench):
    b = bench(ETC_LOOP_HZ=300)
    assert b.period_ms == 3
    b.arm()
    b.step(quat=TILT)
    texts = [t["text"] for t in b.board.take("texts")]
    assert any("ETC_LOOP_HZ 300 runs at 333.3 Hz" in t for t in texts), texts
    assert int(b.emu.overrides[0].timeout_ms) == 6


@pytest.mark.parametrize("enable,timeout_s,quiet_ms,stops", [
    (1, 1.0, 1600, True),  # the session's 1 s failsafe: the script's own 1.5 s
    (1, 4.0, 1600, False),  # `step --gcs-failsafe-timeout 4` (SITL at --speed 10): after its 4 s ...
    (1, 4.0, 4600, True),  # ... plus 0.5 s
    (0, 4.0, 1600, True),  # the failsafe off: its timeout means nothing, the script's 1.5 s holds
])
def test_the_host_watch_never_fires_before_the_boards_gcs_failsafe(bench, enable, timeout_s, quiet_ms, stops):
    b = bench(FS_GCS_ENABLE=enable, FS_GCS_TIMEOUT=timeout_s)
    b.arm()
    for _ in range(3):
        assert b.step(quat=TILT, gyro=(0.3, 0.0, 0.0)).alive
    b.emu.gcs_last_seen_ms = b.emu.now_ms - quiet_ms
    b.step(quat=TILT, host_alive=False)
    assert (b.board.active_overrides() == {}) is stops
