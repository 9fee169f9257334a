"""The JSON physics backend without the firmware: the test plays SITL's side of the exchange."""

from __future__ import annotations

import json
import math

import pytest

from benchtool.plant.errors import PlantConfigError
from benchtool.plant.physics import Physics
from benchtool.plant.sitl import bench_params as bp
from benchtool.plant.sitl.firmware import find_binary, instance_for_port, instance_ports
from benchtool.plant.sitl.json_backend import (
    JsonBackend,
    ServoPacketError,
    decode_servo_packet,
    encode_servo_packet,
    state_json,
)
from benchtool.plant.truth import load_truth

REPO_DOCS = __import__("pathlib").Path(__file__).resolve().parents[2] / "docs"


def backend(**kw) -> JsonBackend:
    return JsonBackend(Physics(load_truth(seed=1), dt_s=0.001), **kw)


def test_servo_packet_round_trip_and_rejects():
    pkt = decode_servo_packet(encode_servo_packet(1000, 7, [1100, 1200, 1300, 1400]))
    assert (pkt.frame_rate, pkt.frame_count, pkt.pwm[:5]) == (1000, 7, (1100, 1200, 1300, 1400, 0))
    with pytest.raises(ServoPacketError):
        decode_servo_packet(b"\x00" * 40)
    with pytest.raises(ServoPacketError):
        decode_servo_packet(encode_servo_packet(1000, 1, [1000])[:20])


def test_state_json_has_no_space_after_colons_and_parses():
    line = state_json(1.25, math.radians(30), 0.5)
    assert line.startswith(b"\n") and line.endswith(b"\n")
    assert b": " not in line and b", " not in line  # SITL's sscanf parser reads "key":[x,y,z]
    state = json.loads(line)
    assert state["timestamp"] == pytest.approx(1.25)
    assert state["attitude"][0] == pytest.approx(math.radians(30), abs=1e-6)
    assert state["imu"]["gyro"] == [pytest.approx(0.5), 0, 0]
    ax, ay, az = state["imu"]["accel_body"]
    assert math.hypot(ay, az) == pytest.approx(9.80665, rel=1e-5) and ay < 0 and az < 0


def test_each_frame_advances_the_physics_one_frame_and_resends_get_the_same_answer():
    be = backend()
    first = be.handle(encode_servo_packet(1000, 1, [1000] * 4))
    assert json.loads(first)["timestamp"] == pytest.approx(0.001)
    again = be.handle(encode_servo_packet(1000, 1, [1000] * 4))  # SITL re-sends after 1 s unanswered
    assert again == first and be.resends == 1 and be.physics.t_s == pytest.approx(0.001)
    for n in range(2, 1002):
        be.handle(encode_servo_packet(1000, n, [1000, 1000, 1400, 1000]))  # motor 3 (left) pushes
    assert be.physics.t_s == pytest.approx(1.001)
    assert be.physics.roll > 0.0  # positive roll: right side down, as the plant's mixer convention
    assert be.handle(b"junk") is None and be.bad_packets == 1


def test_servo_changes_are_recorded_with_board_time():
    be = backend()
    for n, pwm in enumerate([[1000] * 4, [1000] * 4, [1300, 1000, 1000, 1000], [1000] * 4], start=1):
        be.handle(encode_servo_packet(1000, n, pwm))
    assert [c[1][:4] for c in be.servo.changes] == [(1000,) * 4, (1300, 1000, 1000, 1000), (1000,) * 4]
    assert be.servo.changes[1][0] == pytest.approx(0.002)


def test_the_scale_is_polled_on_board_time():
    polls: list[float] = []

    class Scale:
        def poll(self, t):
            polls.append(t)
            return b"S S 1.0 g\r\n"

    sent: list[bytes] = []
    be = backend(scale=Scale(), scale_send=sent.append, scale_poll_s=0.01)
    for n in range(1, 101):
        be.handle(encode_servo_packet(1000, n, [1000] * 4))
    assert len(polls) == 11 and polls[-1] == pytest.approx(0.1) and len(sent) == 11


def test_bench_params_are_documented_line_by_line():
    text = (REPO_DOCS / "sitl.md").read_text(encoding="utf-8")
    assert bp.markdown_table() in text, (
        "docs/sitl.md: regenerate with python -m benchtool.plant.sitl.bench_params --markdown")
    names = [p.name for p in bp.bench_params()]
    assert len(names) == len(set(names))
    assert {"ARMING_CHECK", "SCR_ENABLE", "FS_GCS_ENABLE", "FRAME_CLASS", "LOG_DISARMED"} <= set(names)
    parm = bp.format_param_file(bp.bench_params(frame_hz=800))
    assert "SIM_RATE_HZ 800\n" in parm and "ARMING_CHECK 0\n" in parm


def test_binary_lookup_and_ports(tmp_path, monkeypatch):
    monkeypatch.delenv("BENCHTOOL_SITL", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(PlantConfigError, match="no SITL binary"):
        find_binary(None)
    with pytest.raises(PlantConfigError, match="not found"):
        find_binary(str(tmp_path / "nope"))
    exe = tmp_path / "arducopter"
    exe.write_text("#!/bin/sh\n")
    with pytest.raises(PlantConfigError, match="not executable"):
        find_binary(str(exe))
    exe.chmod(0o755)
    assert find_binary(None) == exe.resolve()
    monkeypatch.setenv("BENCHTOOL_SITL", str(tmp_path / "other"))
    with pytest.raises(PlantConfigError, match="BENCHTOOL_SITL"):
        find_binary(None)
    assert instance_for_port(5830) == 7 and instance_ports(7)["json_udp"] == 9072
    for bad in (5831, 5000, 5760 + 2560):
        with pytest.raises(PlantConfigError):
            instance_for_port(bad)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--firmware", "px4"], "--firmware must be sitl"),
        (["--firmware", "sitl:"], "needs a PATH"),
        (["--firmware", "sitl:/nonexistent/arducopter"], "SITL binary not found"),
        (["--firmware", "sitl", "--replay", "x.tlog"], "--replay"),
        (["--firmware", "sitl", "--fault", "heartbeat-stop@1"], "--fault"),
        (["--firmware", "sitl", "--mavlink", "udpin:127.0.0.1:14550"], "tcpin"),
        (["--firmware", "sitl", "--mavlink", "tcpin:127.0.0.1:5761"], "5760 + 10 N"),
    ],
)
def test_plant_firmware_usage_errors(capsys, argv, needle):
    from benchtool.cli import main

    assert main(["plant", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_frames_faster_than_the_physics_step_still_advance_the_firmware_clock():
    be = backend()  # physics at 1 kHz
    for n in range(1, 1201):
        last = be.handle(encode_servo_packet(1200, n, [1000] * 4))
    assert json.loads(last)["timestamp"] == pytest.approx(1.0)
    assert abs(be.physics.t_s - 1.0) <= 0.001
    be2 = backend()
    for n in range(1, 501):  # SITL at 500 Hz: two physics steps a frame
        be2.handle(encode_servo_packet(500, n, [1000] * 4))
    assert be2.physics.steps == 1000


def test_the_demo_plan_on_sitl_installs_and_enables_the_controller():
    from benchtool.procedures.demo import demo_plan

    plain = [s.name for s in demo_plan(quick=True)]
    plan = demo_plan(quick=True, firmware="sitl")
    names = [s.name for s in plan]
    assert names[: names.index("fit") + 1] == plain[: plain.index("fit") + 1]
    assert names[names.index("fit") + 1: names.index("fit") + 3] == ["firmware install", "enable"]
    assert plan[names.index("enable")].param_set == ("ETC_ENABLE", 1.0)
    assert "--window-from" in plan[names.index("report")].argv
    assert [n for n in names if n not in ("firmware install", "enable")] == plain
