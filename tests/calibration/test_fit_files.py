"""Files from other stands, one quirk per test (docs/fit.md, "Files from other stands"): each test writes a
small synthetic file with the quirk of a real user's export and checks it is read (with the count in the
summary) or refused in one line naming the column, the row or the numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchtool.cli import fit as fit_cli

C_TRUE = 7.0e-3  # N/us inside [100, 600]
G0 = 9.80665
TYTO_COLUMNS = ["Time (s)", "ESC signal (µs)", "Servo 1 (µs)", "AccX (g)", "Torque (N·m)", "Thrust (N)",
                "Voltage (V)", "Current (A)", "Motor Electrical Speed (RPM)", "Motor Optical Speed (RPM)",
                "Electrical Power (W)", "Mechanical Power (W)", "Motor Efficiency (%)", "Temp (ºC)",
                "Vibration (g)", "App message"]  # 16 columns, as the smallest real export


def curve(u):
    """Quadratic start-up to u = 100, linear (C_TRUE) to 600, exponential saturation above."""
    u = np.asarray(u, float)
    low = C_TRUE * 100 * np.clip((u - 30) / 70, 0, None) ** 2
    high = C_TRUE * (600 + 250 * (1 - np.exp(-(u - 600) / 250)))
    return np.where(u < 100, low, np.where(u <= 600, C_TRUE * u, high))


def steps(levels=None, dwell_s=2.0, rate_hz=10.0, noise=0.002, seed=1):
    """(t, pwm, thrust N) of a step test: each level held dwell_s."""
    levels = [1000] + list(range(1050, 1801, 50)) if levels is None else levels
    rng = np.random.default_rng(seed)
    n = int(dwell_s * rate_hz)
    pwm = np.repeat(np.array(levels, float), n)
    t = np.arange(len(pwm)) / rate_hz
    return t, pwm, curve(pwm - 1000) + rng.normal(0, noise, len(pwm))


def ramp(rate_us_s=20.0, lo=1000.0, hi=1800.0, rate_hz=10.0, tau_s=0.03, noise=0.002, seed=2, rest_s=3.0):
    """(t, pwm, thrust N) of a ramp up and down from rest, through a first-order motor (time constant tau)."""
    rng = np.random.default_rng(seed)
    t_ramp = (hi - lo) / rate_us_s
    t = np.arange(0, rest_s + 2 * t_ramp, 1 / rate_hz)
    x = np.clip(t - rest_s, 0, None)
    pwm = np.where(x <= t_ramp, lo + rate_us_s * x, hi - rate_us_s * (x - t_ramp))
    pwm = np.clip(pwm, lo, hi)
    fine = np.arange(0, t[-1] + 1e-9, 1e-3)
    xf = np.clip(fine - rest_s, 0, None)
    pf = np.clip(np.where(xf <= t_ramp, lo + rate_us_s * xf, hi - rate_us_s * (xf - t_ramp)), lo, hi)
    eff, out, a = pf[0], [], np.exp(-1e-3 / tau_s)
    for p in pf:
        eff = p + (eff - p) * a
        out.append(eff)
    u_eff = np.interp(t, fine, np.array(out)) - 1000
    return t, pwm, curve(u_eff) + rng.normal(0, noise, len(t))


def write_tyto(path, t, pwm, thrust_N, *, columns=None, thrust_col="Thrust (N)", factor=1.0, bom=True,
               trailing_comma=True, extra=None, encoding="utf-8", esc_col="ESC signal (µs)", tail=""):
    cols = list(columns or TYTO_COLUMNS)
    cols = [thrust_col if c == "Thrust (N)" else esc_col if c == "ESC signal (µs)" else c for c in cols]
    lines = [",".join(cols) + ("," if trailing_comma else "")]
    for i, (ti, pi, fi) in enumerate(zip(t, pwm, thrust_N, strict=True)):
        amps = 0.3 + 1.2 * max(fi, 0) ** 1.5
        vals = {"Time (s)": f"{ti:.4f}", esc_col: f"{pi:.10g}", thrust_col: f"{fi * factor:.6g}",
                "Voltage (V)": f"{12.4 - 0.05 * amps:.4f}", "Current (A)": f"{amps:.4f}",
                "Motor Electrical Speed (RPM)": f"{1000 * max(fi, 0) ** 0.5:.0f}",
                "Motor Optical Speed (RPM)": "0"}
        if extra:
            vals.update(extra(i, vals) or {})
        lines.append(",".join(vals.get(c, "") for c in cols) + ("," if trailing_comma else ""))
    text = ("\ufeff" if bom else "") + "\n".join(lines) + "\n" + tail
    path.write_bytes(text.encode(encoding))
    return path


def fit_json(capsys, path, *args):
    rc = fit_cli.main([str(path), *args, "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def fit_error(capsys, path, *args) -> str:
    rc = fit_cli.main([str(path), *args])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    return err


# --- averaged step exports --------------------------------------------------------------------------------
def test_averaged_steps_21_rows_each_a_plateau(tmp_path, capsys):
    pwm = np.arange(1000, 2001, 50.0)  # 21 steps, one averaged row each
    s = fit_json(capsys, write_tyto(tmp_path / "avg.csv", np.arange(21) * 3.0, pwm, curve(pwm - 1000)))
    assert s["test"][0]["kind"] == "averaged-steps" and s["plateaus"] == 20  # the row at 1000 us is the zero
    assert s["window_us"] == [100.0, 600.0]
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=1e-6)


def test_averaged_steps_101_rows_weighted_by_their_sample_count(tmp_path, capsys):
    pwm = np.arange(1000, 2001, 10.0)
    f = curve(pwm - 1000)
    f[40] *= 1.5  # a step cut short (one sample averaged), far off: weighted 1/40 of the others
    path = write_tyto(tmp_path / "avg101.csv", np.arange(101) * 1.0, pwm, f,
                      columns=[*TYTO_COLUMNS, "Samples"],
                      extra=lambda i, v: {"Samples": "1" if i == 40 else "40"})
    s = fit_json(capsys, path, "--window", "100:600")
    assert s["test"][0]["kind"] == "averaged-steps" and s["levels"][0]["n"] == 51
    assert s["levels"][0]["n_samples"] == 50 * 40 + 1
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=3e-4)  # unweighted it would be 0.7 % high


# --- ramps ------------------------------------------------------------------------------------------------
def test_ramp_up_and_down_fits_with_hysteresis(tmp_path, capsys):
    t, pwm, f = ramp()
    s = fit_json(capsys, write_tyto(tmp_path / "ramp.csv", t, pwm, f), "--window", "100:600")
    assert s["test"][0]["kind"] == "ramp"
    r = s["ramp"]
    assert r["rate_us_per_s"]["up"] == pytest.approx(20, rel=0.01)
    assert r["up"]["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.01)
    assert r["down"]["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.01)
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.005)
    # a lag of 20 us/s x 0.03 s = 0.6 us: down above up by about c_T x 1.2 us
    assert s["hysteresis"]["pairs"] >= 10
    assert s["hysteresis"]["mean_down_minus_up_N"] == pytest.approx(C_TRUE * 2 * 0.6, abs=3e-3)
    assert r["motor_tau"]["tau_upper_s"] is not None  # bounded by the hysteresis, which has a lag's sign


def test_ramp_too_fast_for_its_motor_is_refused_with_the_numbers(tmp_path, capsys):
    t, pwm, f = ramp(rate_us_s=400.0, rate_hz=100.0, tau_s=0.1)
    path = write_tyto(tmp_path / "fast.csv", t, pwm, f)
    err = fit_error(capsys, path, "--window", "100:600", "--motor-tau", "0.1")
    assert "too fast for a quasi-static reading" in err and "400 us/s" in err and "40 us of lag" in err
    # without --motor-tau: the up and down ramps disagree, with the down ramp above, as a lag makes them
    err = fit_error(capsys, path, "--window", "100:600")
    assert "looks too fast" in err and "motor tau <= 0.1" in err


def test_ramp_motor_tau_estimated_from_a_step_in_the_file(tmp_path, capsys):
    t0, p0, f0 = steps([1000, 1100], dwell_s=3.0, rate_hz=50.0, noise=0.0005)
    t1, p1, f1 = ramp(rate_us_s=300.0, lo=1100.0, hi=1700.0, rate_hz=50.0, tau_s=0.08, rest_s=0.0)
    # the step 1000 -> 1100 us through the same first-order motor
    lag = np.exp(-(t0[t0 >= 3.0] - 3.0 + 0.02) / 0.08)
    f0[t0 >= 3.0] = curve(100 - 70 * lag)
    t = np.r_[t0, t1 + t0[-1] + 0.02]
    path = write_tyto(tmp_path / "stepramp.csv", t, np.r_[p0, p1], np.r_[f0, f1])
    err = fit_error(capsys, path, "--window", "100:600", "--test", "ramp")
    assert "motor tau 0.08" in err and "estimated from 1 step transition" in err


# --- headers ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("thrust_col,factor", [("Thrust (gf)", 1000 / G0), ("Thrust (kgf)", 1 / G0),
                                                ("Thrust (N)", 1.0)])
def test_thrust_units_and_esc_header_variants(tmp_path, capsys, thrust_col, factor):
    t, pwm, f = steps()
    path = write_tyto(tmp_path / "u.csv", t, pwm, f, thrust_col=thrust_col, factor=factor, esc_col="ESC (µs)")
    s = fit_json(capsys, path, "--window", "100:600")
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.002)


def test_36_columns_rad_s_windows_1252_no_bom_no_trailing_comma(tmp_path, capsys):
    cols = TYTO_COLUMNS + [f"Load Cell {k} (kgf)" for k in range(16)] + ["Speed (rad/s)", "Pressure (Pa)",
                                                                         "Air speed (m/s)", "Temp 2 (ºC)"]
    assert len(cols) == 36
    t, pwm, f = steps()
    path = write_tyto(tmp_path / "wide.csv", t, pwm, f, columns=cols, bom=False, trailing_comma=False,
                      encoding="cp1252")
    s = fit_json(capsys, path, "--window", "100:600")
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.002)


def test_dshot_commands_refused_with_how_to_proceed_then_read(tmp_path, capsys):
    t, pwm, f = steps()
    dshot = np.where(pwm <= 1000, 0, np.minimum(2 * (pwm - 1000), 1999) + 48)  # as ArduPilot sends them
    path = write_tyto(tmp_path / "dshot.csv", t, dshot, f, esc_col="ESC signal")
    err = fit_error(capsys, path)
    assert "'ESC signal' (no unit)" in err and "DShot commands" in err and "--esc-unit dshot" in err
    s = fit_json(capsys, path, "--window", "100:600", "--esc-unit", "dshot")
    assert "DShot" in s["read"][0]["esc"]
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.002)


def test_unknown_units_refused_naming_the_column(tmp_path, capsys):
    t, pwm, f = steps()
    err = fit_error(capsys, write_tyto(tmp_path / "stone.csv", t, pwm, f, thrust_col="Thrust (stone)"))
    assert "unknown thrust unit 'stone' in column 'Thrust (stone)'" in err
    err = fit_error(capsys, write_tyto(tmp_path / "pct.csv", t, pwm, f, esc_col="ESC signal (%)"))
    assert "'ESC signal (%)'" in err and "not microseconds" in err


# --- rows -------------------------------------------------------------------------------------------------
def test_untidy_rows_are_read_and_counted(tmp_path, capsys):
    t, pwm, f = steps(rate_hz=100.0)

    def quirks(i, vals):
        if i % 3 == 1:
            return {"Thrust (N)": ""}  # empty thrust cells: over a thousand in the file
        if i == 50:
            return {"App message": "Cutoff: limitSwitch (val=1, limit=0)"}  # an unquoted comma
        if i % 97 == 5:
            return {"ESC signal (µs)": ""}
        if i == 72:
            return {"Time (s)": "0.01"}  # time going backwards
        return None

    path = write_tyto(tmp_path / "untidy.csv", t, pwm + 1e-13, f, extra=quirks,
                      tail="\n\n# end of test\n#\n")
    text = path.read_text(encoding="utf-8-sig").splitlines()
    text[10] = text[10][:40]  # a row cut short
    text[11] = text[11] + ",,"  # a row longer than the header
    path.write_text("\n".join(text) + "\n", encoding="utf-8")
    s = fit_json(capsys, path, "--window", "100:600")
    rd = s["read"][0]
    assert rd["skipped_empty"]["Thrust (N)"] > 1000
    assert rd["skipped_empty"]["ESC signal (µs)"] >= 10
    assert rd["message_commas_repaired"] == 1 and rd["out_of_time_order"] >= 1
    assert rd["short_rows"] == 1 and rd["long_rows"] == 1
    assert rd["blank_lines"] >= 1 and rd["comment_lines"] == 2
    assert rd["used_rows"] + rd["skipped_rows"] == rd["data_rows"]
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.003)


def test_esc_above_2000_us_kept_and_counted(tmp_path, capsys):
    t, pwm, f = steps([1000, *range(1100, 2101, 100)])
    s = fit_json(capsys, write_tyto(tmp_path / "hi.csv", t, pwm, f), "--window", "100:600")
    assert s["read"][0]["esc_above_2000_us"] == 20


@pytest.mark.parametrize("n", [1, 2])
def test_one_or_two_rows_too_few_levels(tmp_path, capsys, n):
    pwm = np.array([1500.0, 1500.0])[:n]
    err = fit_error(capsys, write_tyto(tmp_path / "tiny.csv", np.arange(n) * 1.0, pwm, curve(pwm - 1000)))
    assert "1 PWM level(s) only" in err and "thrust 3.5" in err


# --- physics ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset", [0.03, -4.0])
def test_tare_offset_reported_and_subtracted(tmp_path, capsys, offset):
    t, pwm, f = steps()
    s = fit_json(capsys, write_tyto(tmp_path / "tare.csv", t, pwm, f + offset), "--window", "100:600")
    assert s["tare"]["thrust_at_min_N"] == pytest.approx(offset, abs=2e-3)
    assert s["tare"]["subtracted_N"] == pytest.approx(offset, abs=2e-3)
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.003)
    assert s["tare"]["windmilling"] is (offset < 0)
    affine = fit_json(capsys, tmp_path / "tare.csv", "--window", "100:600", "--affine", "--tare", "none")
    assert affine["levels"][0]["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.003)
    assert "not tared" in affine["tare"]["note"]
    err = fit_error(capsys, tmp_path / "tare.csv", "--tare", "none")
    assert "through-origin fit needs tared data" in err


def test_windmilling_offset_named(tmp_path, capsys):
    t, pwm, f = steps()
    # the propeller turns at minimum (air through it): the optical sensor reads it, the electrical one not
    idle = {"Motor Optical Speed (RPM)": "850", "Motor Electrical Speed (RPM)": "0"}
    path = write_tyto(tmp_path / "wind.csv", t, pwm, f - 11.0,
                      extra=lambda i, v: idle if v["ESC signal (µs)"] == "1000" else None)
    s = fit_json(capsys, path, "--window", "100:600")
    assert s["tare"]["windmilling"] and "windmilling" in s["tare"]["note"]
    assert s["tare"]["speed_at_min_rpm"] == pytest.approx(850) and "turns at 850 rpm" in s["tare"]["note"]
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.003)


def test_dead_load_cell_refused_with_the_numbers(tmp_path, capsys):
    t, pwm, _ = steps()
    flat = np.random.default_rng(3).normal(0.0, 0.003, len(t))
    err = fit_error(capsys, write_tyto(tmp_path / "dead.csv", t, pwm, flat))
    assert "does not rise with PWM" in err and "16 PWM levels" in err and "dead or disconnected" in err


def test_far_from_linear_rotor_names_the_closest_window(tmp_path, capsys):
    t, pwm, _ = steps()
    u = pwm - 1000
    f = np.where(u > 40, 0.05 + 1.7e-3 * (u - 40) + 1.6e-5 * (u - 40) ** 2, 0.0)  # the xNova's shape
    path = write_tyto(tmp_path / "curved.csv", t, pwm, f)
    err = fit_error(capsys, path)
    assert "no interval of 4 or more PWM levels" in err and "closest: [" in err and "--window" in err
    s = fit_json(capsys, path, "--affine", "--tolerance", "0.05", "--slope-tolerance", "0.3")
    lv = s["levels"][0]
    assert lv["linear_within_tolerance"] and 0 < lv["max_residual_rel"] <= 0.05 and lv["r2"] > 0.99
    too_wide = fit_error(capsys, path, "--affine", "--min-window", "500")
    assert "at least 500 us wide" in too_wide and "closest: [" in too_wide


# --- a home-built stand -----------------------------------------------------------------------------------
def test_generic_csv_hx711_arduino(tmp_path, capsys):
    t, pwm, f = steps()
    lines = ["millis;pwm;grams;vbat"] + [f"{int(ti * 1000)};{int(p)};{fi / G0 * 1000:.2f};12.1"
                                          for ti, p, fi in zip(t, pwm, f, strict=True)]
    path = tmp_path / "hx711.csv"
    path.write_text("\n".join(lines) + "\n")
    s = fit_json(capsys, path, "--format", "csv", "--pwm-column", "pwm", "--thrust-column", "grams",
                 "--thrust-unit", "g", "--voltage-column", "vbat", "--window", "100:600")
    assert s["c_T_N_per_us"] == pytest.approx(C_TRUE, rel=0.003)
    assert s["levels"][0]["voltage_V"] == pytest.approx(12.1)
    err = fit_error(capsys, path, "--format", "csv", "--pwm-column", "pwm", "--thrust-column", "force")
    assert "--thrust-column 'force' is not a column" in err and "grams" in err
    err = fit_error(capsys, path, "--format", "csv", "--pwm-column", "pwm", "--thrust-column", "grams")
    assert "has no unit" in err and "--thrust-unit" in err
    err = fit_error(capsys, path, "--pwm-column", "pwm")
    assert "only with --format csv" in err
    no_time = tmp_path / "notime.csv"
    no_time.write_text("\n".join(ln.split(";", 1)[1] for ln in lines) + "\n")
    err = fit_error(capsys, no_time, "--format", "csv", "--pwm-column", "pwm", "--thrust-column", "grams",
                    "--thrust-unit", "g")
    assert "without a time column" in err and "--time-column" in err
