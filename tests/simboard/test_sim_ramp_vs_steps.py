"""The rotor model's step sweep against its ramp sweep on the in-process SimBench: the accuracy claims of
tests/calibration/test_plant_acceptance.py::test_rotor_ramp_and_step_sweeps_agree_within_the_hysteresis,
with no host latency and no wall clock, so they hold tight on any machine (the wire test keeps what only
the wire shows, with a tolerance for a busy host)."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from sweep_harness import run_sim_sweep

from benchtool.cli import fit as fit_cli
from benchtool.procedures.thrust_sweep import SettleSpec, plan_sweep
from benchtool.simboard import SimBench


def fit(raw: Path, *args: str) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert fit_cli.main([str(raw), *args, "--json"]) == 0
    return json.loads(out.getvalue())


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory, rotor_airframe):
    tmp = tmp_path_factory.mktemp("rotor")
    airframe = rotor_airframe
    runs = {}
    for name, plan, settle in (
            ("steps", plan_sweep(1050, 1750, 50, dwell_s=1.0), SettleSpec(window_s=0.4)),
            ("ramp", plan_sweep(1100, 1750, 50, mode="ramp", ramp_us_per_s=25, dwell_s=0.5), SettleSpec())):
        bench = SimBench(seed=0, airframe=str(airframe), scale_rate_hz=10.0)
        (tmp / name).mkdir()
        run = run_sim_sweep(bench, plan, tmp / name, settle=settle)
        assert run.guard.reason == "completed", run.error
        runs[name] = (tmp / name / "raw.csv", bench.truth.describe())
    return runs


@pytest.mark.parametrize("window", ["through-origin", "affine-auto"])
def test_ramp_and_steps_agree_within_the_hysteresis(sweeps, window):
    (steps_raw, truth), (ramp_raw, _) = sweeps["steps"], sweeps["ramp"]
    args = ("--window", "100:600")
    if window == "affine-auto":
        lo, hi = fit(steps_raw, "--window", "auto", "--affine")["window_us"]
        args = ("--window", f"{lo:g}:{hi:g}", "--affine")
    step = fit(steps_raw, *args)
    ramp = fit(ramp_raw, *args, "--ramp-bin", "50")
    r = ramp["ramp"]
    band = r["c_T_hysteresis_N_per_us"]
    # within the hysteresis plus 0.3 %: with no host latency the ramp still reads 0.26 % below the steps
    # through the origin (seen: its down ramp 0.12 % below its up ramp, the scale's drift and the pack
    # between them, which the band counts only as far as its largest bin)
    assert abs(ramp["c_T_N_per_us"] - step["c_T_N_per_us"]) <= band + 0.003 * step["c_T_N_per_us"], r
    assert band < 0.02 * step["c_T_N_per_us"]  # a band that says something
    if window == "through-origin":
        # the truth: the curve's through-origin slope at the 50 us levels, at the fit's loaded voltage
        table = truth["c_T_vs_voltage"]
        v = step["levels"][0]["loaded_voltage_V"]
        gain = truth["motor_gain"][truth["airframe"]["thrust_stand"]["motor"] - 1]
        want = gain * np.interp(v, [t["voltage_V"] for t in table[::-1]],
                                [t["c_T_N_per_us"] for t in table[::-1]])
        assert step["c_T_N_per_us"] == pytest.approx(want, rel=0.01)  # seen -0.48 %
        assert step["levels"][0]["n"] == 11
    # the motor's time constant: bounded (the first step's first reading already settled), near the truth
    tau = r["motor_tau"]
    assert tau["tau_s"] is None and truth["motor_lag_s"] <= tau["tau_upper_s"] <= 1.5 * truth["motor_lag_s"]
