"""The thrust fit on synthetic data with known answers, the Tyto reader, and the real xNova log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchtool.analysis.thrust_fit import FitError, FitOptions, fit_line, fit_thrust
from benchtool.analysis.thrust_input import ThrustData, ThrustInputError, load, read_tyto
from benchtool.cli import fit as fit_cli

C_TRUE = 7.0e-3  # N/us


def curve(u: np.ndarray) -> np.ndarray:
    """An independent thrust curve: quadratic start-up to u=100, linear to 600, exponential saturation."""
    u = np.asarray(u, float)
    lin = C_TRUE * u
    low = C_TRUE * 100 * np.clip((u - 30) / 70, 0, None) ** 2
    high = C_TRUE * (600 + 250 * (1 - np.exp(-(u - 600) / 250)))
    return np.where(u < 100, low, np.where(u <= 600, lin, high))


def synth(pwms, *, sign=1.0, noise=0.002, seed=1, v0=12.4, r=0.05, dwell_s=2.0, rate_hz=20.0) -> ThrustData:
    """A Tyto-like step log: each PWM held for dwell_s with noise, transitions as ramps."""
    rng = np.random.default_rng(seed)
    t, p, f, v, i = [], [], [], [], []
    now = 0.0
    for pwm in pwms:
        for _ in range(int(dwell_s * rate_hz)):
            thrust = float(curve(pwm - 1000.0))
            amps = 0.3 + 1.2 * thrust ** 1.5
            t.append(now)
            p.append(pwm)
            f.append(sign * (thrust + rng.normal(0, noise)))
            v.append(v0 - 0.002 * now - r * amps)
            i.append(amps)
            now += 1 / rate_hz
    return ThrustData("synthetic", "tyto", np.array(t), np.array(p, float), np.array(f), np.array(v),
                      np.array(i))


GRID = [1000] + list(range(1050, 1801, 25))


def test_through_origin_and_window_auto():
    r = fit_thrust([synth(GRID)], FitOptions())
    lo, hi = r["window_us"]
    assert abs(lo - 100) <= 25 and abs(hi - 600) <= 25
    (lv,) = r["levels"]
    assert lv["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.005)
    assert lv["ci95_N_per_us"] < 0.005 * C_TRUE and lv["r2"] > 0.999
    assert r["tau_max_N_m"] == pytest.approx(0.31 * lv["c_T_N_per_us"] * (hi - lo))
    assert r["c_T_kgf_per_us"] == pytest.approx(r["c_T_N_per_us"] / 9.80665)


def test_sign_detected_and_resistance_fitted():
    r = fit_thrust([synth(GRID, sign=-1.0, r=0.08)], FitOptions(window=(100, 600)))
    assert r["sign"] == -1
    assert r["levels"][0]["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.005)
    assert r["R_ohm"] == pytest.approx(0.08, rel=0.05)


def test_affine_model_recovers_an_offset():
    u = np.array([100.0, 200, 300, 400, 500])
    fit = fit_line(u, 0.3 + 0.005 * u, through_origin=False)
    assert fit.c_T == pytest.approx(0.005) and fit.intercept_N == pytest.approx(0.3)
    origin = fit_line(u, 0.005 * u + np.array([0.001, -0.001, 0.002, 0.0, -0.002]))
    assert origin.c_T == pytest.approx(0.005, rel=1e-3)


def test_ci_covers_the_truth_at_about_95_percent():
    u = np.linspace(100, 600, 11)
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(400):
        fit = fit_line(u, C_TRUE * u + rng.normal(0, 0.05, u.size))
        hits += abs(fit.c_T - C_TRUE) <= fit.ci95
    assert 0.92 <= hits / 400 <= 0.98


def test_no_plateau_is_an_error():
    d = synth(GRID, dwell_s=0.3)  # shorter than a plateau
    with pytest.raises(FitError, match="no settled plateau"):
        fit_thrust([d], FitOptions())


def tyto_text(unit="kgf", factor=1 / 9.80665) -> str:
    d = synth(GRID[:12])
    head = f"Time (s),ESC signal (µs),Thrust ({unit}),Voltage (V),Current (A),"
    rows = [f"{t},{p},{f * factor},{v},{i}," for t, p, f, v, i in
            zip(d.t_s, d.pwm_us, d.thrust_N, d.voltage_V, d.current_A, strict=True)]
    return "\ufeff" + head + "\n" + "\n".join(rows) + "\n"


def test_tyto_units_bom_trailing_commas(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text(tyto_text("kgf", 1 / 9.80665), encoding="utf-8")
    d = read_tyto(p)
    assert d.thrust_unit == "kgf"
    assert d.thrust_N[-1] == pytest.approx(float(curve(GRID[11] - 1000)), abs=0.01)
    p.write_text(tyto_text("gf", 1000 / 9.80665), encoding="utf-8")
    assert read_tyto(p).thrust_N[-1] == pytest.approx(float(curve(GRID[11] - 1000)), abs=0.01)
    p.write_text(tyto_text("stone", 1.0), encoding="utf-8")
    with pytest.raises(ThrustInputError, match="unknown thrust unit 'stone'"):
        read_tyto(p)


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("Time (s),Voltage (V),\n0,12,\n")
    assert fit_cli.main([str(bad), "--format", "tyto"]) == 2
    err = capsys.readouterr().err
    assert "missing column(s) ESC signal" in err and err.count("\n") == 1
    assert fit_cli.main([str(tmp_path / "nope.csv")]) == 2
    assert fit_cli.main([str(bad), "--window", "600:100"]) == 2


def test_cli_writes_outputs(tmp_path, capsys):
    p = tmp_path / "t.csv"
    d = synth(GRID)
    p.write_text("Time (s),ESC signal (µs),Thrust (N),Voltage (V),Current (A),\n" + "\n".join(
        f"{t},{pw},{f},{v},{i}," for t, pw, f, v, i in
        zip(d.t_s, d.pwm_us, d.thrust_N, d.voltage_V, d.current_A, strict=True)) + "\n")
    assert fit_cli.main([str(p), "--out", str(tmp_path / "o"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s) >= {"c_T_N_per_us", "window_us", "levels"}
    assert set(s["levels"][0]) >= {"voltage_V", "c_T_N_per_us", "ci95_N_per_us", "r2", "n"}
    cal = json.loads((tmp_path / "o" / "calibration.json").read_text())
    assert cal["schema"] == "benchtool/calibration" and cal["schema_version"] >= 1
    parm = (tmp_path / "o" / "calibration.parm").read_text()
    assert "MOT_THST_EXPO," in parm and "MOT_BAT_VOLT_MAX,12.6" in parm
    pngs = ["thrust_vs_pwm.png", "residuals.png", "cT_vs_voltage.png"]
    assert cal["outputs"]["png"] == pngs
    assert all((tmp_path / "o" / name).stat().st_size > 1000 for name in pngs)


def test_real_xnova_steps(realdata, capsys):
    """The Tyto log as it comes: plateaus found, c_T over [100, 600] us through the origin, checked against an
    independent computation (pandas: constant-ESC runs of 1 s or more, first 0.5 s dropped)."""
    import pandas as pd

    path = realdata / "xNova-SR-steps.csv"
    assert fit_cli.main([str(path), "--format", "tyto", "--window", "100:600", "--through-origin",
                         "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    df = pd.read_csv(path, encoding="utf-8-sig")
    pwm, f, t = df["ESC signal (µs)"].to_numpy(), df["Thrust (N)"].to_numpy(), df["Time (s)"].to_numpy()
    run_id = np.cumsum(np.r_[0, np.abs(np.diff(pwm)) > 0.5])
    us, fs = [], []
    for k in np.unique(run_id):
        m = run_id == k
        if t[m][-1] - t[m][0] < 1.0:
            continue
        keep = m & (t >= t[m][0] + 0.5)
        us.append(pwm[keep].mean() - 1000)
        fs.append(-f[keep].mean())  # the log reads thrust negative
    us, fs = np.array(us), np.array(fs)
    zero = fs[us <= 0.5].mean()
    inside = (us >= 99) & (us <= 601)
    c_ref = (us[inside] @ (fs[inside] - zero)) / (us[inside] @ us[inside])
    assert s["c_T_N_per_us"] == pytest.approx(c_ref, rel=0.01)
    assert s["plateaus"] >= 15 and s["sign"] == -1
    assert 5e-3 < s["c_T_N_per_us"] < 9e-3
    assert not math.isnan(s["levels"][0]["ci95_N_per_us"])
    assert load(path, "tyto")[0].thrust_unit == "N"
