"""`benchtool fit`: c_T over the linear PWM window, per battery level, from raw.csv files or Tyto CSVs.

Thin: reading is `benchtool.analysis.thrust_input`, the fit `benchtool.analysis.thrust_fit`, the plots
`benchtool.analysis.thrust_plots`. Writes calibration.json (schema-versioned), calibration.parm (ArduPilot),
summary.md and the PNGs into --out; --json prints the summary on stdout.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from benchtool.cli.common import (
    UsageError,
    check_number,
    ensure_out_dir,
    make_parser,
    print_json,
    run_verb,
)
from benchtool.jsonsafe import lenient_json_default
from benchtool.units import STANDARD_GRAVITY_M_S2

if TYPE_CHECKING:  # the analysis is imported when the verb runs, not with the CLI
    from benchtool.analysis.fit_result import FitResult, FitSummary

G0 = STANDARD_GRAVITY_M_S2


def _range(text: str, what: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not LO:HI") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise UsageError(f"{what}: {text!r} needs finite numbers")
    if not lo < hi:
        raise UsageError(f"{what}: {text!r} needs LO < HI")
    return lo, hi


def _tare(text: str) -> str | float:
    if text in ("auto", "none"):
        return text
    try:
        value = float(text.removesuffix("N"))
    except ValueError:
        raise UsageError(f"--tare: {text!r} is neither auto, none nor a thrust in N") from None
    check_number("--tare", value)
    return value


def build_parser():
    p = make_parser("fit", "Fit the thrust constant c_T (N per us of pulse width) over the linear PWM "
                           "window, per battery level.")
    p.add_argument("input", help="a raw.csv (benchtool calibrate), a Tyto CSV or another stand's CSV "
                                 "(--format csv), or a folder of them")
    p.add_argument("--format", choices=("benchtool", "tyto", "csv"),
                   help="input format (default: sniffed, benchtool or tyto); csv: a home-built stand's, "
                        "with --pwm-column, --thrust-column and --thrust-unit")
    p.add_argument("--pwm-column", help="csv: the ESC pulse-width column (us)")
    p.add_argument("--thrust-column", help="csv: the thrust column")
    p.add_argument("--thrust-unit", choices=("gf", "kgf", "N", "g", "kg", "lbf", "mN"),
                   help="csv: the thrust column's unit (when the header does not say)")
    p.add_argument("--voltage-column", help="csv: the battery voltage column (V)")
    p.add_argument("--current-column", help="csv: the current column (A)")
    p.add_argument("--time-column", help="csv: the time column (default: one named time, t, millis...)")
    p.add_argument("--time-unit", choices=("s", "ms", "us"), help="csv: the time column's unit")
    p.add_argument("--esc-unit", choices=("us", "dshot"),
                   help="what an ESC column without a unit holds: us, or DShot commands (read as "
                        "ArduPilot's equivalent 1000-2000 us)")
    p.add_argument("--test", choices=("steps", "averaged-steps", "ramp"),
                   help="the kind of test (default: recognised per file)")
    p.add_argument("--ramp-bin", type=float, metavar="US",
                   help="ramps: PWM bin width in us (default: 25-200 us, three samples per bin)")
    p.add_argument("--motor-tau", type=float, metavar="S",
                   help="ramps: the motor's time constant in s (default: from the steps in the data)")
    p.add_argument("--tare", default="auto",
                   help="auto (default: subtract the thrust read with the motor stopped), none, or a "
                        "value in N to subtract")
    p.add_argument("--min-window", type=float, default=0.0, metavar="US",
                   help="--window auto: the narrowest window to accept, in us (default: 4 PWM levels)")
    p.add_argument("--window", default="auto",
                   help="LO:HI in us above the PWM offset (e.g. 100:600), or 'auto' (default)")
    model = p.add_mutually_exclusive_group()
    model.add_argument("--through-origin", dest="affine", action="store_false",
                       help="T = c_T u (the thesis's model; default)")
    model.add_argument("--affine", dest="affine", action="store_true", help="T = a + c_T u")
    p.set_defaults(affine=False)
    p.add_argument("--battery-bins", type=int, default=1,
                   help="battery levels by resting voltage (default 1)")
    p.add_argument("--battery-by", choices=("resting-voltage", "sweep"), default="resting-voltage")
    p.add_argument("--voltage-range", help="expected battery voltage LO:HI (V) for the recommendation")
    p.add_argument("--offset", type=float, default=1000.0, help="PWM offset in us (default 1000)")
    p.add_argument("--arm-d", type=float, default=0.31, help="motor-to-centre distance d (m) for tau_max")
    p.add_argument("--cells", type=int, help="battery cell count (default: from the resting voltage)")
    p.add_argument("--tolerance", type=float, default=0.02,
                   help="auto window: residual tolerance, relative (default 0.02)")
    p.add_argument("--slope-tolerance", type=float, default=0.04,
                   help="auto window: segment-slope tolerance, relative (default 0.04)")
    p.add_argument("--out", type=Path, help="output folder (default: none written unless given)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_verb("fit", lambda: _body(args))


def _body(args) -> int:
    from benchtool.analysis.fit_result import fit_summary
    from benchtool.analysis.thrust_fit import FitError, FitOptions, fit_thrust
    from benchtool.analysis.thrust_input import TableOptions, ThrustInputError, load

    window = None if args.window == "auto" else _range(args.window, "--window")
    if window is not None and window[0] < 0:
        raise UsageError(f"--window: {args.window!r} is in us above the PWM offset: LO must be >= 0")
    if args.battery_bins < 1:
        raise UsageError("--battery-bins must be at least 1")
    # each of these goes straight into a reported number (tau_max, MOT_BAT_VOLT_*, the fit's window)
    check_number("--offset", args.offset, ge=0, le=2200, unit=" us")
    check_number("--arm-d", args.arm_d, gt=0, unit=" m")
    check_number("--tolerance", args.tolerance, gt=0)
    check_number("--slope-tolerance", args.slope_tolerance, gt=0)
    if args.cells is not None and not 1 <= args.cells <= 24:
        raise UsageError(f"--cells must be a cell count of 1 to 24, got {args.cells}")
    if args.voltage_range and _range(args.voltage_range, "--voltage-range")[0] <= 0:
        raise UsageError(f"--voltage-range: {args.voltage_range!r} needs positive voltages")
    tare = _tare(args.tare)
    for flag, value in (("--ramp-bin", args.ramp_bin), ("--motor-tau", args.motor_tau)):
        if value is not None:
            check_number(flag, value, gt=0)
    check_number("--min-window", args.min_window, ge=0, unit=" us")
    csv_flags = [f"--{k.replace('_', '-')}" for k in ("pwm_column", "thrust_column", "thrust_unit",
                                                       "voltage_column", "current_column", "time_column",
                                                       "time_unit") if getattr(args, k) is not None]
    if csv_flags and args.format != "csv":
        raise UsageError(f"{', '.join(csv_flags)}: only with --format csv")
    if args.format == "csv" and not (args.pwm_column and args.thrust_column):
        raise UsageError("--format csv needs --pwm-column NAME and --thrust-column NAME "
                         "(and --thrust-unit when the header does not give one)")
    table = TableOptions(esc_unit=args.esc_unit, pwm_column=args.pwm_column, thrust_column=args.thrust_column,
                         thrust_unit=args.thrust_unit, voltage_column=args.voltage_column,
                         current_column=args.current_column, time_column=args.time_column,
                         time_unit=args.time_unit)
    opt = FitOptions(window=window, through_origin=not args.affine, battery_by=args.battery_by,
                     battery_bins=args.battery_bins, offset_us=args.offset, arm_d_m=args.arm_d,
                     voltage_range=(_range(args.voltage_range, "--voltage-range")
                                    if args.voltage_range else None),
                     resid_tol=args.tolerance, slope_tol=args.slope_tolerance, cells=args.cells,
                     tare=tare, test=args.test, ramp_bin_us=args.ramp_bin, motor_tau_s=args.motor_tau,
                     min_window_us=args.min_window)
    try:
        datas = load(args.input, args.format, table)
        result = fit_thrust(datas, opt)
    except (ThrustInputError, FitError) as exc:
        raise UsageError(str(exc)) from None
    files = [{"path": d.source, "format": d.fmt, "sha256": d.sha256, "thrust_unit": d.thrust_unit}
             for d in datas]
    summary = fit_summary(result)
    if args.out is not None:
        _write(args.out, result, files, vars(args), no_plots=args.no_plots)
        summary["out"] = str(args.out)
    if args.json:
        print_json(summary)
    else:
        print(_text(summary))
    return 0


def _text(s: FitSummary) -> str:
    lo, hi = s["window_us"]
    lines = [f"c_T = {s['c_T_N_per_us']:.5g} N/us = {s['c_T_kgf_per_us']:.5g} kgf/us "
             f"({s['model']}, window [{lo:g}, {hi:g}] us {s['window_how']}, {s['plateaus']} plateaus)",
             f"  why: {s['recommendation_reason']}"]
    for lv in s["levels"]:
        lines.append(f"  level {lv['voltage_V']:.2f} V: c_T {lv['c_T_N_per_us']:.5g} "
                     f"+/- {lv['ci95_N_per_us']:.2g}"
                     f" N/us (95 %), R2 {lv['r2']:.4f}, rms {lv['residual_rms_N']:.3g} N, max residual "
                     f"{100 * lv['max_residual_rel']:.1f} %, n {lv['n']}"
                     + ("" if lv["linear_within_tolerance"] else " (not linear within the tolerance)"))
    lines.append(f"  tau_max = {s['tau_max_N_m']:.4g} N.m")
    for k in s["test"]:
        lines.append(f"  {k['source']}: read as {k['kind']} ({k['why']}), {k['plateaus']} plateaus")
    for rd in s["read"]:
        if rd.get("skipped_rows") or rd.get("blank_lines") or rd.get("comment_lines") or \
                rd.get("out_of_time_order") or rd.get("short_rows") or rd.get("long_rows"):
            lines.append(f"  {rd['path']}: {read_text(rd)}")
    tare = s["tare"]
    lines.append(f"  thrust at the lowest command ({tare['at_u_us']:.4g} us above the offset): "
                 f"{tare['thrust_at_min_N']:.4g} N; {tare['note']}")
    ramp = s.get("ramp")
    if ramp:
        lines.append("  ramp: " + ramp_text(ramp, s["hysteresis"]))
    return "\n".join(lines)


def read_text(rd: dict[str, Any]) -> str:
    """The reader's counts in words (only what is not zero)."""
    parts = [f"{rd.get('used_rows', 0)} of {rd.get('data_rows', 0)} rows used"]
    for key, what in (("skipped_empty", "empty"), ("skipped_not_a_number", "not a number")):
        for col, n in (rd.get(key) or {}).items():
            parts.append(f"{n} skipped ({col!r} {what})")
    for key, what in (("dshot_special_commands", "skipped (DShot special commands 1-47)"),
                      ("out_of_time_order", "out of time order (kept in file order)"),
                      ("short_rows", "shorter than the header"), ("long_rows", "longer than the header"),
                      ("malformed_rows", "malformed (cut short, or of the wrong length): not read"),
                      ("message_commas_repaired", "with a comma in the message column (joined)"),
                      ("blank_lines", "blank lines"), ("comment_lines", "comment lines"),
                      ("esc_above_2000_us", "above 2000 us (kept)")):
        if rd.get(key):
            parts.append(f"{rd[key]} {what}")
    for col, n in (rd.get("empty_optional") or {}).items():
        parts.append(f"{n} empty {col!r} cells (kept as unknown)")
    return ", ".join(parts)


def ramp_text(ramp: dict[str, Any], hyst: dict[str, Any]) -> str:
    rates = ", ".join(f"{k} {v:.3g} us/s" for k, v in ramp["rate_us_per_s"].items())
    fits = ", ".join(f"c_T {k} {ramp[k]['c_T_N_per_us']:.5g} N/us (R2 {ramp[k]['r2']:.4f})"
                     for k in ("up", "down") if ramp.get(k))
    tau = ramp["motor_tau"]
    tau_text = (f"motor tau {tau['tau_s']:.3g} s" if tau.get("tau_s") else
                f"motor tau < {tau['tau_upper_s']:.3g} s" if tau.get("tau_upper_s") else "motor tau unknown")
    lag = (f", lag {ramp['lag_us']:.3g} us ({ramp['lag_is']}), c_T bias per direction "
           f"{100 * ramp['c_T_bias_rel_per_direction']:.2g} %" if ramp.get("lag_us") is not None else "")
    hy = (f"; hysteresis (down - up) {hyst['mean_down_minus_up_N']:+.3g} N mean, {hyst['max_abs_N']:.3g} N "
          f"max over {hyst['pairs']} PWM bins"
          if hyst.get("pairs") else "")
    band = (f", which can move c_T by up to {ramp['c_T_hysteresis_N_per_us']:.3g} N/us"
            if ramp.get("c_T_hysteresis_N_per_us") is not None else "")
    return f"{rates}, {ramp['bin_us']:g} us bins; {fits}; {tau_text} ({tau['how']}){lag}{hy}{band}"


def _write(out: Path, r: FitResult, files: list[dict], args: dict[str, Any], *, no_plots: bool) -> None:
    from benchtool.provenance import provenance

    ensure_out_dir(out)
    params = {k: (str(v) if isinstance(v, Path) else v) for k, v in args.items()}
    pngs: list[str] = []
    if not no_plots:
        from benchtool.analysis.thrust_plots import plot_all

        pngs = plot_all(r, out)
    cal = provenance("calibration", inputs=files, parameters=params, outputs={"png": pngs,
                     "parm": "calibration.parm", "summary": "summary.md"})
    cal.update({k: v for k, v in r.items()})
    (out / "calibration.json").write_text(json.dumps(cal, indent=2, default=lenient_json_default))
    parm = [f"# benchtool fit: ArduPilot motor parameters from {', '.join(f['path'] for f in files)}",
            f"# c_T = {r['c_T_N_per_us']:.6g} N/us over u = [{r['window_us'][0]:g}, "
            f"{r['window_us'][1]:g}] us"]
    parm += [f"{k},{v:g}" for k, v in r["ardupilot"].items()]
    (out / "calibration.parm").write_text("\n".join(parm) + "\n")
    (out / "summary.md").write_text(_markdown(r, files, pngs))


def _linearity_text(r: FitResult) -> str:
    return "; ".join(f"level {lv['level']}: R² {_fmt(lv['r2'], '.4f')}, max residual "
                     f"{_fmt(lv['max_residual_N'], '.3g')} N ({100 * lv['max_residual_rel']:.1f} % of the "
                     f"thrust there), " + ("within" if lv["linear_within_tolerance"] else "not within")
                     + " the tolerance" for lv in r["levels"])


def _fmt(x: float, spec: str = ".5g") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _markdown(r: FitResult, files: list[dict], pngs: list[str]) -> str:
    lo, hi = r["window_us"]
    md = ["# Thrust calibration", "",
          f"Recommended **c_T = {r['c_T_N_per_us']:.5g} N/us** ({r['c_T_kgf_per_us']:.5g} kgf/us), "
          f"{r['model']} fit over u = [{lo:g}, {hi:g}] us above {r['offset_us']:g} us "
          f"({r['window_how']}).", "",
          f"Why this value: {r['recommendation_reason']}.", "",
          f"tau_max = d c_T (u_max - u_min) = {r['tau_max_N_m']:.4g} N.m with d = {r['arm_d_m']:g} m.", "",
          "| level | resting V | loaded V | c_T (N/us) | 95 % CI | kgf/us | R² | rms (N) | n "
          "| tau_max (N.m) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for lv in r["levels"]:
        md.append(f"| {lv['level']} | {_fmt(lv['voltage_V'], '.2f')} | "
                  f"{_fmt(lv['loaded_voltage_V'], '.2f')} | "
                  f"{_fmt(lv['c_T_N_per_us'])} | ±{_fmt(lv['ci95_N_per_us'], '.2g')} | "
                  f"{_fmt(lv['c_T_kgf_per_us'])} | {_fmt(lv['r2'], '.4f')} | "
                  f"{_fmt(lv['residual_rms_N'], '.3g')} | "
                  f"{lv['n']} | {_fmt(lv['tau_max_N_m'], '.4g')} |")
    vs = r["c_T_vs_voltage"]
    vs_text = (f"slope {vs['slope_N_per_us_per_V']:.3g} N/us per V ({100 * vs['relative_per_V']:.2f} % per V)"
               if vs else "one level only")
    params = ", ".join(f"{k}={v:g}" for k, v in r["ardupilot"].items())
    inputs = ", ".join(f"`{f['path']}` ({f['format']}, sha256 {f['sha256'][:12]})" for f in files)
    md += ["", f"c_T against voltage: {vs_text}.",
           f"Sign {r['sign']:+d} (negative: the scale read thrust as negative); zero offset "
           f"{r['zero_offset_N']:.4g} N; battery R = {r['R_ohm']:.4g} ohm ({r['R_note']}).",
           f"Hysteresis (down minus up): {json.dumps(r['hysteresis'])}.", "",
           f"Linearity over the window: {_linearity_text(r)}.",
           f"Thrust at the lowest command (u = {r['tare']['at_u_us']:.4g} us): "
           f"{r['tare']['thrust_at_min_N']:.4g} N; {r['tare']['note']}.", ""]
    md += [f"- `{k['source']}`: read as {k['kind']} ({k['why']}), {k['plateaus']} plateaus"
           for k in r["test"]]
    md += [f"- `{rd['path']}`: {read_text(rd)}" for rd in r["read"]]
    if r.get("ramp"):
        md += ["", f"Ramp: {ramp_text(r['ramp'], r['hysteresis'])}."]
    md += ["",
           f"ArduPilot parameters (calibration.parm): {params}", "", f"Inputs: {inputs}", ""]
    md += [f"![{p}]({p})" for p in pngs]
    return "\n".join(md) + "\n"
