"""Identification on replay-plant logs (a real tlog over MAVLink) and on the model's OneAxisStand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchtool.analysis.identify import identify_log, identify_one_axis
from benchtool.cli.inertia import main
from benchtool.model.dynamics import OneAxisStand
from benchtool.plant.launcher import start_plant
from benchtool.records.logdata import read_log

from .plant_log import record_steps


@pytest.fixture(scope="module")
def plant_run(tmp_path_factory):
    tlog = tmp_path_factory.mktemp("plant") / "steps.tlog"
    with start_plant(speed=10.0) as plant:
        truth = plant.describe()
        record_steps(plant.mavlink_url, tlog, steps=8, hold_ms=3000)
    return read_log(tlog), truth, tlog


def _calibration(truth):
    """c_T against voltage as a perfect `benchtool fit` per battery level would give it: a line through the
    plant's declared c_T(V) table (J is identifiable only relative to the torque's scale)."""
    table = truth["c_T_vs_voltage"]
    v = np.array([r["voltage_V"] for r in table])
    c = np.array([r["c_T_N_per_us"] for r in table])
    slope, intercept = np.polyfit(v, c, 1)
    ref_v = 11.4
    c_ref = intercept + slope * ref_v
    return {"c_T_N_per_us": c_ref, "c_T_per_volt": slope / c_ref, "c_T_ref_voltage_V": ref_v}


@pytest.mark.parametrize("torque", ["pwm", "event"])
def test_plant_log_recovers_the_plants_J_within_5_percent(plant_run, torque):
    log, truth, _ = plant_run
    res, series = identify_log(log, torque=torque, **_calibration(truth))
    J_true = truth["J_roll_kgm2"]
    assert series.clock == "board"  # the plant runs 10x faster than the host clock
    assert abs(res.J_kg_m2 - J_true) / J_true < 0.05, (res.J_kg_m2, J_true, res.to_dict())
    # the estimated lag is the motors' lag, and the dry friction is of the declared size
    assert res.lag_s == pytest.approx(truth["motor_lag_s"], abs=0.01)
    assert res.coulomb_Nm == pytest.approx(truth["friction"]["coulomb_Nm"], abs=0.003)


def test_one_axis_stand_of_the_model():
    stand = OneAxisStand(J_roll=0.0145, viscous_Nms=0.003, coulomb_Nm=0.004)
    rng = np.random.default_rng(7)
    dt, roll, p = 0.02, 0.0, 0.0
    t, rolls, rates, taus = [], [], [], []
    for k in range(2000):  # 40 s at 50 Hz, +-45 degree steps every 4 s, saturating PD
        ref = np.radians(45.0) * (1 if (k // 200) % 2 else -1)
        roll_m, p_m = roll + rng.normal(0, 0.005), p + rng.normal(0, 0.02)
        tau = float(np.clip(0.5 * (ref - roll_m) - 0.15 * p_m, -0.15, 0.15))
        t.append(k * dt)
        rolls.append(roll_m)
        rates.append(p_m)
        taus.append(tau)
        r, v = stand.step(roll, p, tau, dt, substeps=5)
        roll, p = float(r), float(v)
    res = identify_one_axis(t, rolls, taus, rate_rad_s=rates)
    assert res.J_kg_m2 == pytest.approx(0.0145, rel=0.02)
    assert res.lag_s < 0.01  # no lag in this plant
    lo, hi = res.ci95["J_kg_m2"]
    assert lo <= 0.0145 <= hi


def test_cli_identify_json_and_bad_logs(plant_run, tmp_path, capsys):
    _, truth, tlog = plant_run
    cal = _calibration(truth)
    assert main(["--identify", str(tlog), "--json", "--ct-N-per-us", str(float(cal["c_T_N_per_us"])),
                 "--ct-per-volt", str(float(cal["c_T_per_volt"])), "--ct-ref-V", "11.4"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["provenance"]["schema"] == "benchtool/inertia-identify"
    assert abs(doc["J_kg_m2"] / truth["J_roll_kgm2"] - 1) < 0.05
    lo, hi = doc["ci95"]["J_kg_m2"]
    assert lo < doc["J_kg_m2"] < hi
    assert doc["clock"] == "board" and "servo3" in doc["torque_source"]
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 64)
    assert main(["--identify", str(junk)]) == 2
    assert main(["--identify", str(tlog), "--ct-per-volt", "0.06"]) == 2  # without its reference voltage
    assert main(["--identify", str(tlog), "--lag", "30"]) == 2  # a lag without its unit
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 3
