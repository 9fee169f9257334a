"""Calibration accuracy against the plant's truth on the in-process SimBench: a sweep per battery level,
fitted by `benchtool fit` (in-process), c_T per level and the auto window compared with the truth.

Moved here from tests/calibration/test_plant_acceptance.py (`test_two_battery_levels_mt_sics`, against the
replay plant process at 20x): with two CPU burners the host's command latency there moved the 1100 us
level's readings enough for the auto window to start 50 us late (2 runs of 2: [150, 600] against the truth's
[100, 600]). That is the wire's timing, not the fit's: here board time advances only while the sweep waits,
so the fit sees what the procedure measures, the same every run. The calibrate CLI end to end over the wire
stays in tests/calibration (the hx711 path, the streams, the stop paths).

The truth is the plant's own (benchtool.plant.truth.Truth): c_T(V) = cT_ref (1 + k (V - V_ref)) at the
terminal voltage, times the stand motor's gain. A through-origin least-squares slope of F = c_T(V) u over a
window is exactly c_T at the u²-weighted mean terminal voltage (c_T is linear in V), which the fit reports
as loaded_voltage_V: that is what is compared.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from sweep_harness import run_sim_sweep

from benchtool.plant.truth import Truth
from benchtool.procedures.thrust_sweep import SettleSpec, plan_sweep
from benchtool.simboard import SimBench


def truth_c_T(truth: Truth, voltage_V: float) -> float:
    """The stand motor's true c_T at a terminal voltage: the plant's own c_T(V) times that motor's gain."""
    return truth.motor_gain[truth.airframe["thrust_stand"]["motor"] - 1] * truth.c_T(voltage_V)


def fit_json(capsys: pytest.CaptureFixture[str], target: Path, *args: str) -> dict[str, Any]:
    """`benchtool fit ... --json` in-process."""
    from benchtool.cli import fit as fit_cli

    rc = fit_cli.main([str(target), *args, "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def test_two_battery_levels(tmp_path, capsys):
    """Two packs (full and ~35 %), one sweep each (the same motor: the same seed); fit with 2 battery bins:
    c_T per level within 2 % of the truth, the auto window within 25 us of the plant's linear window, and the
    sweep ends with the motor at minimum."""
    plan = plan_sweep(1050, 1750, 50, dwell_s=0.5)
    truths, outs = [], []
    for k, soc in enumerate((1.0, 0.35)):
        out = tmp_path / f"run{k}"
        out.mkdir()
        # the wire test's plant: a 4 ms physics step, ATTITUDE at 5 Hz, a scale read ten times a second
        bench = SimBench(seed=0, soc=soc, physics_hz=250.0, attitude_rate_hz=5.0, scale_rate_hz=10.0)
        run = run_sim_sweep(bench, plan, out, settle=SettleSpec(window_s=0.4))
        assert run.guard.reason == "completed", run.error
        assert run.raw.stop["reason"] == "completed"
        assert run.at_stops[0][1] == [1000] * 4  # the motor at minimum when the guard stopped it
        truths.append(run.bench.truth)
        outs.append(out)
    assert truths[0].motor_gain == truths[1].motor_gain  # same seed: the same motor on both packs
    for out, truth in zip(outs, truths, strict=True):
        r = fit_json(capsys, out, "--window", "auto", "--out", str(out / "fit"))
        lo, hi = r["window_us"]
        t_lo, t_hi = truth.describe()["linear_window_us"]
        assert abs(lo - t_lo) <= 25 and abs(hi - t_hi) <= 25, r["window_us"]
        (level,) = r["levels"]
        assert level["c_T_N_per_us"] == pytest.approx(truth_c_T(truth, level["loaded_voltage_V"]), rel=0.02)
        assert (out / "fit" / "calibration.json").exists() and (out / "fit" / "calibration.parm").exists()
    r = fit_json(capsys, tmp_path, "--battery-bins", "2", "--window", "auto")
    assert len(r["levels"]) == 2 and r["levels"][0]["voltage_V"] > r["levels"][1]["voltage_V"] + 0.3
    for lv in r["levels"]:
        assert lv["c_T_N_per_us"] == pytest.approx(truth_c_T(truths[0], lv["loaded_voltage_V"]), rel=0.02)
    # the conservative recommendation is the lower level's c_T, and c_T grows with voltage as in the truth
    assert r["c_T_N_per_us"] == min(lv["c_T_N_per_us"] for lv in r["levels"])
    assert r["c_T_vs_voltage"]["slope_N_per_us_per_V"] > 0
    by_sweep = fit_json(capsys, tmp_path, "--battery-by", "sweep", "--window", "100:600")
    assert [lv["c_T_N_per_us"] for lv in by_sweep["levels"]] == pytest.approx(
        [lv["c_T_N_per_us"] for lv in r["levels"]], rel=0.01)
