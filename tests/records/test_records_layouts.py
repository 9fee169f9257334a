"""Stock ArduPilot DataFlash layouts 3.1 to 4.7 (written by benchtool.records.dataflash_writer from each
version's FMT messages) read into the same signals; and the real ArduPlane 3.8 log."""

from __future__ import annotations

import numpy as np
import pytest

from benchtool.records import read_log
from benchtool.records.dataflash_writer import STOCK_LAYOUTS, DataFlashWriter, Layout, write_flight
from benchtool.records.layouts import flight_signals, rcou_channels

#: version -> (rate-loop source of roll, RCOU's first column, battery sources)
EXPECTED = {
    "3.1": (None, "Chan1", ["CURR"]),
    "3.2": (None, "Chan1", ["CURR"]),
    "3.3": ("RATE RDes/R", "Ch1", ["CURR", "CUR2"]),
    "3.6": ("RATE RDes/R", "C1", ["BAT", "BAT2"]),
    "4.0": ("RATE RDes/R", "C1", ["BAT Instance=0", "BAT Instance=1"]),
    "4.1": ("RATE RDes/R", "C1", ["BAT Inst=0", "BAT Inst=1"]),
    "4.5": ("RATE RDes/R", "C1", ["BAT Inst=0", "BAT Inst=1"]),
    "4.7": ("RATE RDes/R", "C1", ["BAT Inst=0", "BAT Inst=1"]),
}


@pytest.fixture(scope="module", params=sorted(STOCK_LAYOUTS))
def version_log(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("layouts") / f"copter-{request.param}.bin"
    write_flight(path, request.param, duration_s=6.0, att_hz=25.0, rate_hz=100.0, seed=3)
    return request.param, read_log(path)


def test_every_version_table_is_covered():
    assert set(EXPECTED) == set(STOCK_LAYOUTS)


def test_the_log_is_read_whole_with_its_own_fmts(version_log):
    version, log = version_log
    s = log.stats
    assert (s.skipped_bytes, s.bad_format, s.unknown_ids, s.truncated) == (0, 0, 0, 0)
    assert log.meta["formats"]["ATT"][0] == STOCK_LAYOUTS[version]["ATT"].format


def test_timestamps_from_timeus_or_timems(version_log):
    version, log = version_log
    att = log.get("ATT")
    t = att["timestamp"].to_numpy()
    assert np.all(np.isfinite(t))
    assert t[0] == pytest.approx(1.0) and np.diff(t) == pytest.approx(np.full(t.size - 1, 0.04), abs=1e-3)
    stamp = "TimeMS" if version in ("3.1", "3.2") else "TimeUS"
    assert stamp in att.columns
    # a type with no time field (3.1 PARM) takes the last stamped message before it
    assert np.all(np.isfinite(log.get("PARM")["timestamp"].to_numpy()))
    assert log.params["INS_GYRO_FILTER" if stamp == "TimeUS" else "INS_MPU6K_FILTER"] == 20.0


def test_angle_loop_from_att_in_radians(version_log):
    _, log = version_log
    sig = flight_signals(log)
    assert set(sig.angle) == {"roll", "pitch", "yaw"}
    roll = sig.angle["roll"]
    att = log.get("ATT")
    assert roll.source == "ATT DesRoll/Roll" and roll.unit == "rad"
    assert roll.actual == pytest.approx(np.radians(att["Roll"].to_numpy(float)))
    assert roll.target == pytest.approx(np.radians(att["DesRoll"].to_numpy(float)))
    assert np.ptp(roll.target) > np.radians(10)  # the writer's pilot moved the stick
    yaw = sig.angle["yaw"].actual
    assert np.all((yaw > 0) & (yaw < 2 * np.pi))  # heading (C, 0..360 deg)


def test_rate_loop_where_the_version_logs_one(version_log):
    version, log = version_log
    sig = flight_signals(log)
    source = EXPECTED[version][0]
    if source is None:
        assert sig.rate == {}
        return
    assert sig.rate["roll"].source == source and sig.rate["yaw"].source == "RATE YDes/Y"
    assert sig.rate["roll"].unit == "rad/s"
    rate = log.get("RATE")
    assert sig.rate["pitch"].actual == pytest.approx(np.radians(rate["P"].to_numpy(float)))


def test_pid_tar_act_is_the_rate_loop_without_rate(version_log):
    version, log = version_log
    if "Tar" not in STOCK_LAYOUTS[version].get("PIDR", Layout("", "", ())).columns:
        pytest.skip("PIDx before 4.0 log Des only")
    log.messages.pop("RATE")
    sig = flight_signals(log)
    assert [sig.rate[a].source for a in ("roll", "pitch", "yaw")] == ["PIDR Tar/Act", "PIDP Tar/Act",
                                                                        "PIDY Tar/Act"]
    # FMTU declares no unit for PIDx (as ArduCopter writes it): rad/s, the rate PIDs' own
    assert sig.rate["roll"].unit == "rad/s"
    rate = version_log[1].get("PIDP")
    assert sig.rate["pitch"].actual == pytest.approx(rate["Act"].to_numpy(float))


def test_servo_outputs_as_c1_whatever_the_layout(version_log):
    version, log = version_log
    sig = flight_signals(log)
    first = EXPECTED[version][1]
    assert sig.servo_source.startswith(f"RCOU {first}..")
    n = len(STOCK_LAYOUTS[version]["RCOU"].columns) - 1
    assert [k for k in sig.servo if k != "t_s"] == [f"C{i}" for i in range(1, n + 1)]
    assert sig.servo["C1"] == pytest.approx(log.get("RCOU")[first].to_numpy(float))


def test_batteries_per_instance_in_volts_and_amps(version_log):
    version, log = version_log
    sig = flight_signals(log)
    assert [b["source"] for b in sig.batteries] == EXPECTED[version][2]
    for k, bat in enumerate(sig.batteries):
        # the writer's battery k: 12.6 V - 0.1 k, sagging 0.8 V; 10 A + 2 k + sin(t)
        assert bat["voltage_V"][0] == pytest.approx(12.6 - 0.1 * k, abs=0.011)
        assert bat["current_A"] == pytest.approx(10 + 2 * k + np.sin(bat["t_s"]), abs=0.011)


def test_rcou_channel_names():
    assert rcou_channels(["TimeMS", "Chan2", "Chan1"]) == {"C1": "Chan1", "C2": "Chan2"}
    assert rcou_channels(["TimeUS", "Ch1", "Ch10"]) == {"C1": "Ch1", "C10": "Ch10"}
    assert rcou_channels(["TimeUS", "C1", "CX"]) == {"C1": "C1"}
    assert rcou_channels(["TimeUS", "Thr"]) == {}


def test_writer_refuses_columns_a_fmt_cannot_hold():
    with pytest.raises(ValueError, match="too long"):
        DataFlashWriter({"RCOU": Layout("RCOU", "I" + "h" * 12,
                                        ("TimeMS",) + tuple(f"Chan{i}" for i in range(1, 13)))})


def test_real_arduplane_38_log(real_bin):
    log = read_log(real_bin)
    sig = flight_signals(log)
    assert sig.angle["roll"].source == "ATT DesRoll/Roll"
    assert sig.angle["roll"].samples == log.counts()["ATT"]
    assert sig.rate == {}  # RATE is defined but never sent; PIDR carries Des only (3.8)
    assert sig.servo_source == "RCOU C1.. (14 channels)"
    assert [b["source"] for b in sig.batteries] == ["BAT"]  # BAT2 is defined but never sent
    assert np.all(np.isfinite(sig.batteries[0]["voltage_V"]))
