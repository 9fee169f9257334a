"""PX4 ULog through pyulog: the real sample log's topics, parameters and values as pyulog reads them; the
signals a report needs; export to CSV."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from benchtool.records import export, read_log
from benchtool.records.layouts import flight_signals
from benchtool.records.logdata import LogReadError, sniff_kind

NAME = "px4-sample_logging_tagged_and_default_params.ulg"
TOPICS = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_angular_velocity",
          "vehicle_rates_setpoint", "actuator_outputs", "battery_status")


@pytest.fixture(scope="module")
def real_ulg(realdata):
    path = realdata / NAME
    if not path.is_file():
        pytest.skip(f"{NAME} not present")
    return path


@pytest.fixture(scope="module")
def pyulog_ref(real_ulg):
    from pyulog import ULog

    return ULog(str(real_ulg))


def test_sniffed_by_its_magic_not_its_name(real_ulg):
    head = np.frombuffer(real_ulg.read_bytes()[:4096], dtype=np.uint8)
    assert sniff_kind(head, "x.bin") == "ulog"
    assert read_log(real_ulg.read_bytes()).kind == "ulog"


def test_every_topic_instance_with_pyulogs_values(real_ulg, pyulog_ref):
    log = read_log(real_ulg)
    assert log.kind == "ulog"
    expected = {(d.name if d.multi_id == 0 else f"{d.name}_{d.multi_id}"): d for d in pyulog_ref.data_list}
    assert set(log.messages) == set(expected)
    for name, data in expected.items():
        frame = log.get(name)
        assert np.array_equal(frame["timestamp_us"].to_numpy(), data.data["timestamp"])
        assert frame["timestamp"].to_numpy() == pytest.approx(data.data["timestamp"] / 1e6)
        for field, values in data.data.items():
            if field != "timestamp":
                assert np.array_equal(frame[field].to_numpy(), values, equal_nan=True), (name, field)
    assert log.stats.packets == sum(len(d.data["timestamp"]) for d in pyulog_ref.data_list)
    for topic in TOPICS:
        assert len(log.get(topic)) > 0, topic


def test_parameters_as_pyulog_has_them(real_ulg, pyulog_ref):
    log = read_log(real_ulg)
    assert len(log.params) == len(pyulog_ref.initial_parameters) == 696
    for key, value in pyulog_ref.initial_parameters.items():
        assert log.params[key] == pytest.approx(float(value))
    assert log.meta["info"]["ver_sw"] == pyulog_ref.msg_info_dict["ver_sw"]


def test_signals_of_a_px4_log(real_ulg, pyulog_ref):
    log = read_log(real_ulg)
    sig = flight_signals(log)
    att = pyulog_ref.get_dataset("vehicle_attitude").data
    w, x, y, z = (att[f"q[{i}]"] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert sig.angle["roll"].actual == pytest.approx(roll)
    assert sig.angle["roll"].t_actual == pytest.approx(att["timestamp"] / 1e6)
    assert sig.angle["yaw"].source == "vehicle_attitude_setpoint / vehicle_attitude"
    rates = pyulog_ref.get_dataset("vehicle_rates_setpoint").data
    assert sig.rate["pitch"].target == pytest.approx(rates["pitch"])
    vel = pyulog_ref.get_dataset("vehicle_angular_velocity").data
    assert sig.rate["yaw"].actual == pytest.approx(vel["xyz[2]"])
    out = pyulog_ref.get_dataset("actuator_outputs").data
    n = int(out["noutputs"].max())
    assert [k for k in sig.servo if k != "t_s"] == [f"C{i + 1}" for i in range(n)]
    assert sig.servo["C1"] == pytest.approx(out["output[0]"])
    bat = pyulog_ref.get_dataset("battery_status").data
    assert [b["source"] for b in sig.batteries] == ["battery_status"]
    assert sig.batteries[0]["voltage_V"] == pytest.approx(bat["voltage_v"])


def test_export_csv_of_ulog_topics(real_ulg, pyulog_ref, tmp_path):
    log = read_log(real_ulg, types=["vehicle_attitude", "battery_status"], frames=False)
    files = export(log, ["vehicle_attitude", "battery_status"], "csv", tmp_path)
    assert [p.name for p in files] == ["vehicle_attitude.csv", "battery_status.csv"]
    with open(tmp_path / "vehicle_attitude.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    att = pyulog_ref.get_dataset("vehicle_attitude").data
    assert len(rows) == len(att["timestamp"])
    assert [float(r["q[0]"]) for r in rows] == pytest.approx(att["q[0]"].astype(float).tolist(), rel=1e-7)
    manifest = json.loads((tmp_path / "export.json").read_text())
    assert manifest["log_kind"] == "ulog" and len(manifest["params"]) == 696


def test_a_cut_ulog_is_one_clear_error_or_its_first_part(real_ulg, capsys):
    data = real_ulg.read_bytes()
    with pytest.raises(LogReadError, match="a ULog without any logged data"):
        read_log(data[:1000])
    part = read_log(data[:100_000])
    assert 0 < part.stats.packets < read_log(real_ulg).stats.packets
    assert isinstance(part.meta["reader_messages"], list)
    assert capsys.readouterr().out == ""  # pyulog's complaints are not printed
