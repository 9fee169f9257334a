"""`benchtool inertia`: moments of inertia three ways, so they can be compared.

    benchtool inertia calibrations/thesis-quad.toml [--uncertainty linear|montecarlo] [--json]
    benchtool inertia --pendulum bifilar --mass 1.2kg --length 1.0m --spacing 0.4m --periods 2.01,2.03,2.02
    benchtool inertia --pendulum pendulum.toml
    benchtool inertia --identify step.tlog [--torque pwm|event] [--ct-N-per-us 6.5e-3 --ct-per-volt 0.06]
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from benchtool.cli.common import UsageError, check_number, make_parser, print_json, run_verb
from benchtool.jsonsafe import json_default
from benchtool.provenance import provenance
from benchtool.units import STANDARD_GRAVITY_M_S2

VERB = "inertia"


def _parser() -> argparse.ArgumentParser:
    p = make_parser(VERB, "Moments of inertia from a parts file, a pendulum or a one-axis step log.")
    p.add_argument("parts", nargs="?", help="a parts file (TOML, see docs/inertia.md)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="FILE", help="also write the JSON result (with provenance) to FILE")
    g = p.add_argument_group("parts file")
    g.add_argument("--uncertainty", choices=("none", "linear", "montecarlo"), default="linear",
                   help="propagate the parts' tolerances (default linear; none to skip)")
    g.add_argument("--samples", type=int, default=2000, help="Monte Carlo samples (default 2000)")
    g.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    g.add_argument("--about", metavar="X,Y,Z", help="also give the tensor about this point, e.g. 0,0,0.02m")
    g = p.add_argument_group("pendulum")
    g.add_argument("--pendulum", metavar="KIND|FILE", help="bifilar, trifilar, or a pendulum TOML file")
    g.add_argument("--mass", help="everything that hangs, with unit (1.2kg, 850g)")
    g.add_argument("--length", help="wire length, with unit (1.0m)")
    g.add_argument("--spacing", help="bifilar: wire spacing; trifilar: attachment radius (0.4m)")
    g.add_argument("--periods", help="timed periods in s, comma-separated (2.01,2.03,...)")
    g.add_argument("--swings", type=int, default=1,
                   help="swings per timing (time 10 swings, give 20.1,20.3 with --swings 10)")
    g.add_argument("--tare-kg-m2", type=float, default=0.0, help="the empty platform's J, subtracted")
    g.add_argument("--g-m-s2", type=float, default=None,
                   help=f"local gravity (default {STANDARD_GRAVITY_M_S2:g})")
    g = p.add_argument_group("identification from a one-axis step log")
    g.add_argument("--identify", metavar="LOG", help="a tlog or DataFlash log of roll steps on the stand")
    g.add_argument("--axis", choices=("roll", "pitch"), default="roll")
    g.add_argument("--torque", choices=("auto", "pwm", "event"), default="auto",
                   help="torque from the motors' PWM (d c_T (u3 - u4)) or the ETC event's tau (default auto)")
    g.add_argument("--ct-N-per-us", type=float, default=None,
                   help="calibrated c_T (N/us); default the log's ETC_CT")
    g.add_argument("--ct-per-volt", type=float, default=None,
                   help="relative change of c_T per volt of battery (from a per-voltage thrust fit)")
    g.add_argument("--ct-ref-V", type=float, default=None, help="the voltage at which c_T is --ct-N-per-us")
    g.add_argument("--arm", help="motor-to-axis distance d with unit; default the log's ETC_ARM_D")
    g.add_argument("--motors", default="3,4", help="+/- motors of the axis (default 3,4, the mixer's roll)")
    g.add_argument("--lag", default="auto", help="motor lag: auto (estimated) or a time (0.03s)")
    g.add_argument("--window", default="0.2s", help="integration window (default 0.2s)")
    g.add_argument("--no-coulomb", action="store_true", help="fit viscous friction only")
    g.add_argument("--no-bias", action="store_true", help="no constant torque offset")
    g.add_argument("--gravity", action="store_true", help="fit a centre-of-mass term k sin(roll)")
    g.add_argument("--from-s", type=float, default=None, help="use attitude from this time (log clock)")
    g.add_argument("--to-s", type=float, default=None, help="use attitude up to this time (log clock)")
    g.add_argument("--clock", choices=("auto", "board", "host"), default="auto")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return run_verb(VERB, lambda: _body(args))


def _body(args: argparse.Namespace) -> int:
    modes = [m for m in ("parts", "pendulum", "identify") if getattr(args, m)]
    if len(modes) != 1:
        raise UsageError("give exactly one of: a parts file, --pendulum, --identify")
    mode = modes[0]
    if mode == "parts":
        result = _parts(args)
    elif mode == "pendulum":
        result = _pendulum(args)
    else:
        result = _identify(args)
    doc = {"provenance": provenance(f"inertia-{mode}", parameters=_params(args, mode)), **result["json"]}
    if args.out:
        import json

        try:
            text = json.dumps(doc, indent=2, default=partial(json_default, paths=False))
            Path(args.out).write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write --out {args.out}: {exc.strerror or exc}") from None
    if args.json:
        print_json(doc)
    else:
        print(result["text"])
    return 0


_MODE_PARAMS = {
    "parts": ("parts", "uncertainty", "samples", "seed", "about"),
    "pendulum": ("pendulum", "mass", "length", "spacing", "periods", "swings", "tare_kg_m2", "g_m_s2"),
    "identify": ("identify", "axis", "torque", "ct_N_per_us", "ct_per_volt", "ct_ref_V", "arm", "motors",
                 "lag", "window", "no_coulomb", "no_bias", "gravity", "from_s", "to_s", "clock"),
}


def _params(args: argparse.Namespace, mode: str) -> dict[str, Any]:
    return {k: getattr(args, k) for k in _MODE_PARAMS[mode] if getattr(args, k) is not None}


def _positive(text: str | None, dimension: str, flag: str, *, zero_ok: bool = False) -> float:
    value = _quantity(text, dimension, flag)
    if not (value >= 0 if zero_ok else value > 0):
        raise UsageError(f"{flag} {text!r} must be {'>= 0' if zero_ok else 'positive'}")
    return value


@contextlib.contextmanager
def _read_guard(path: str, what: str) -> Iterator[None]:
    """The parts/pendulum readers meet binary data as UnicodeDecodeError: one line naming the file."""
    try:
        yield
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a text (TOML) {what} file") from None


def _quantity(text: str | None, dimension: str, flag: str) -> float:
    from benchtool.records.parts_file import parse_quantity

    if text is None:
        raise UsageError(f"{flag} is required here")
    try:
        value = parse_quantity(text, dimension)
    except ValueError as exc:
        raise UsageError(f"{flag}: {exc}") from None
    return value


# --- parts ---------------------------------------------------------------------------------------------
def _parts(args: argparse.Namespace) -> dict[str, Any]:
    from benchtool.model.inertia import mass_properties, propagate_linear, propagate_montecarlo
    from benchtool.records.parts_file import PartsFileError, load_parts

    try:
        with _read_guard(args.parts, "parts"):
            pf = load_parts(args.parts)
    except PartsFileError as exc:
        raise UsageError(str(exc)) from None
    if not 2 <= args.samples <= 1_000_000:
        raise UsageError(f"--samples must be 2 to 1,000,000, got {args.samples}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    try:
        mp = mass_properties(pf.parts)
    except ValueError as exc:
        raise UsageError(f"{args.parts}: {exc}") from None
    unc = None
    if args.uncertainty == "linear":
        unc = propagate_linear(pf.parts)
    elif args.uncertainty == "montecarlo":
        unc = propagate_montecarlo(pf.parts, samples=args.samples, seed=args.seed)
    out: dict[str, Any] = {"name": pf.name, "description": pf.description, "source": pf.path, **mp.to_dict()}
    if pf.notes:
        out["notes"] = pf.notes
    if unc is not None:
        out["uncertainty"] = unc.to_dict()
    about = None
    if args.about:
        about = _point(args.about)
        out["about_m"] = list(about)
        out["inertia_about_kg_m2"] = mp.about(about).tolist()
    return {"json": out, "text": _parts_text(pf, mp, unc, about)}


def _point(text: str) -> tuple[float, float, float]:
    from benchtool.records.parts_file import UNITS

    unit = next((u for u in sorted(UNITS["length"], key=len, reverse=True) if text.endswith(u)), None)
    if unit is None:
        raise UsageError(f"--about {text!r}: end with a length unit, e.g. 0,0,0.02m")
    try:
        xyz = tuple(float(v) * UNITS["length"][unit] for v in text[: -len(unit)].split(","))
    except ValueError:
        raise UsageError(f"--about {text!r}: three comma-separated numbers and a unit") from None
    if len(xyz) != 3:
        raise UsageError(f"--about {text!r}: three coordinates needed")
    if not all(np.isfinite(xyz)):
        raise UsageError(f"--about {text!r}: the coordinates must be finite")
    return xyz  # type: ignore[return-value]


def _parts_text(pf, mp, unc, about) -> str:
    J = np.where(np.abs(mp.inertia_kg_m2) < 1e-12, 0.0, mp.inertia_kg_m2)  # no "-0.000000" from rounding
    com = np.where(np.abs(mp.com_m) < 1e-12, 0.0, mp.com_m)
    lines = [f"{pf.name}: {len(pf.parts)} parts, total mass {mp.mass_kg:.4f} kg",
             f"centre of mass (m): [{com[0]:.5f}, {com[1]:.5f}, {com[2]:.5f}]",
             "inertia tensor about the centre of mass (kg m^2):"]
    for i in range(3):
        row = "  [" + "  ".join(f"{J[i, j]: .6f}" for j in range(3)) + " ]"
        if unc is not None:
            row += "   +- [" + "  ".join(f"{unc.inertia_kg_m2[i, j]:.6f}" for j in range(3)) + "]"
        lines.append(row)
    pm = "  ".join(f"{v:.6f}" for v in mp.principal_kg_m2)
    if unc is not None:
        pm += "   +- " + "  ".join(f"{v:.6f}" for v in unc.principal_kg_m2)
    lines.append(f"principal moments (kg m^2): {pm}")
    for k in range(3):
        ax = np.where(np.abs(mp.principal_axes[:, k]) < 1e-12, 0.0, mp.principal_axes[:, k])
        lines.append(f"  axis {k + 1}: [{ax[0]: .4f}, {ax[1]: .4f}, {ax[2]: .4f}]")
    if unc is not None:
        how = "linear"
        if unc.method == "montecarlo":
            how = f"Monte Carlo, {unc.samples} samples, seed {unc.seed}"
        lines.append(f"uncertainty: 1 sigma from the parts' tolerances ({how})")
        for label, share in unc.budget[:5]:
            lines.append(f"  {share:6.1%} of var(trace J) from {label}")
    lines.append("")
    head = ("part", "n", "mass_kg", "Jxx", "Jyy", "Jzz", "of Jxx", "of Jzz")
    lines.append("{:<16} {:>2} {:>8} {:>10} {:>10} {:>10} {:>7} {:>7}".format(*head))
    for c in mp.contributions:
        d = np.diag(c.total_kg_m2)
        lines.append(f"{c.name[:16]:<16} {c.count:>2} {c.mass_kg:>8.4f} {d[0]:>10.6f} {d[1]:>10.6f} "
                     f"{d[2]:>10.6f} {d[0] / J[0, 0]:>7.1%} {d[2] / J[2, 2]:>7.1%}")
    if about is not None:
        Ja = mp.about(about)
        lines.append("")
        lines.append(f"about ({about[0]:g}, {about[1]:g}, {about[2]:g}) m: diag "
                     f"{Ja[0, 0]:.6f} {Ja[1, 1]:.6f} {Ja[2, 2]:.6f} kg m^2")
    return "\n".join(lines)


# --- pendulum ------------------------------------------------------------------------------------------
def _pendulum(args: argparse.Namespace) -> dict[str, Any]:
    from benchtool.model.pendulum import G0, KINDS, pendulum_inertia
    from benchtool.records.parts_file import PartsFileError, load_pendulum

    if args.pendulum in KINDS:
        kind = args.pendulum
        mass = _quantity(args.mass, "mass", "--mass")
        length = _quantity(args.length, "length", "--length")
        spacing = _quantity(args.spacing, "length", "--spacing")
        if not args.periods:
            raise UsageError("--periods is required (timed periods in s, comma-separated)")
        times = [_quantity(v if v.strip()[-1:].isalpha() else v + "s", "time", "--periods")
                 for v in args.periods.split(",") if v.strip()]
        swings, tare, g = args.swings, args.tare_kg_m2, G0 if args.g_m_s2 is None else args.g_m_s2
    else:
        if not Path(args.pendulum).suffix == ".toml":
            raise UsageError(f"--pendulum {args.pendulum!r}: give bifilar, trifilar or a .toml file")
        try:
            with _read_guard(args.pendulum, "pendulum"):
                spec = load_pendulum(args.pendulum)
        except PartsFileError as exc:
            raise UsageError(str(exc)) from None
        kind, mass, length, spacing = spec.kind, spec.mass_kg, spec.length_m, spec.spacing_m
        times = spec.times_s
        swings, tare, g = spec.swings_per_timing, spec.tare_kg_m2, spec.g_m_s2
    from_file = args.pendulum not in KINDS
    check_number(f"{args.pendulum}: tare_kg_m2" if from_file else "--tare-kg-m2", tare, ge=0)
    # Earth's surface gravity spans 9.76-9.84 m/s^2: 0 once fell back to g0, 98.1 went through
    check_number(f"{args.pendulum}: g_m_s2" if from_file else "--g-m-s2", g, ge=9.7, le=9.9, unit=" m/s^2")
    try:
        res = pendulum_inertia(kind, mass, length, spacing, times, swings_per_timing=swings, tare_kg_m2=tare,
                               g=g)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not res.J_kg_m2 > 0:
        raise UsageError(f"J = {res.J_kg_m2:.6g} kg m^2 after subtracting the tare {tare:g}: the tare is "
                         "larger than what was measured")
    lo, hi = res.ci95_kg_m2
    what = "wire spacing" if kind == "bifilar" else "attachment radius"
    text = "\n".join([
        f"{kind} pendulum: m = {mass:.4g} kg, L = {length:.4g} m, {what} = {spacing:.4g} m, "
        f"g = {g:.6g} m/s^2",
        f"period: {res.period_s:.5f} s (mean of {res.timings} timings of {swings} swing(s), "
        f"standard error {res.period_sem_s:.5f} s)",
        f"J = {res.J_kg_m2:.6f} kg m^2" + (f" (after subtracting the tare {tare:g})" if tare else ""),
        f"95 % interval from the timings' scatter: [{lo:.6f}, {hi:.6f}] kg m^2" if res.timings > 1
        else "one timing: no interval (time several swings)",
    ])
    return {"json": {"method": "pendulum", **res.to_dict()}, "text": text}


# --- identification ------------------------------------------------------------------------------------
def _identify(args: argparse.Namespace) -> dict[str, Any]:
    from benchtool.analysis.identify import identify_log
    from benchtool.records.logdata import LogReadError, read_log

    try:
        motors = tuple(int(m) for m in args.motors.split(","))
    except ValueError:
        raise UsageError(f"--motors {args.motors!r}: two output numbers, e.g. 3,4") from None
    if len(motors) != 2 or not all(1 <= m <= 16 for m in motors) or motors[0] == motors[1]:
        raise UsageError(f"--motors {args.motors!r}: two different output numbers in 1..16")
    lag = None if args.lag == "auto" else _positive(args.lag, "time", "--lag", zero_ok=True)
    window = _positive(args.window, "time", "--window")
    arm = _positive(args.arm, "length", "--arm") if args.arm else None
    # each scales the torque: zero or negative gave J = 0 or J < 0 as a result
    check_number("--ct-N-per-us", args.ct_N_per_us, gt=0, unit=" N/us")
    check_number("--ct-per-volt", args.ct_per_volt, unit=" per V")
    check_number("--ct-ref-V", args.ct_ref_V, gt=0, unit=" V")
    check_number("--from-s", args.from_s, unit=" s")
    check_number("--to-s", args.to_s, unit=" s")
    if args.from_s is not None and args.to_s is not None and not args.from_s < args.to_s:
        raise UsageError(f"--from-s {args.from_s:g} must be before --to-s {args.to_s:g}")
    if (args.ct_per_volt is None) != (args.ct_ref_V is None):
        raise UsageError("--ct-per-volt and --ct-ref-V go together")
    if args.ct_per_volt is not None and args.ct_N_per_us is None:
        raise UsageError("--ct-per-volt needs the calibrated --ct-N-per-us at --ct-ref-V")
    t_range = None
    if args.from_s is not None or args.to_s is not None:
        t_range = (-np.inf if args.from_s is None else args.from_s,
                   np.inf if args.to_s is None else args.to_s)
    try:
        log = read_log(args.identify)
    except LogReadError as exc:
        raise UsageError(str(exc)) from None
    try:
        res, series = identify_log(
            log, torque=args.torque, axis=args.axis, c_T_N_per_us=args.ct_N_per_us, arm_d_m=arm,
            motors=motors, c_T_per_volt=args.ct_per_volt, c_T_ref_voltage_V=args.ct_ref_V, clock=args.clock,
            coulomb=not args.no_coulomb, bias=not args.no_bias, gravity=args.gravity, lag_s=lag,
            window_s=window, t_range_s=t_range)
    except ValueError as exc:
        raise UsageError(f"{args.identify}: {exc}") from None
    if not res.J_kg_m2 > 0:
        raise UsageError(f"{args.identify}: identified J = {res.J_kg_m2:.6g} kg m^2 is not positive: check "
                         "c_T, d and --motors (the sign of the torque)")
    out = {"method": "identification", "log": str(args.identify), "axis": args.axis,
           "torque_source": series.torque_source, "clock": series.clock, **res.to_dict()}
    lines = [f"{args.identify}: {args.axis}, {res.n} attitude samples, {res.n_windows} windows of motion "
             f"({res.window_s:g} s), {series.clock} clock",
             f"torque: {series.torque_source}"]
    for name, unit in (("J_kg_m2", "kg m^2"), ("viscous_Nm_s_rad", "N m s/rad"), ("coulomb_Nm", "N m"),
                       ("gravity_Nm", "N m"), ("bias_Nm", "N m")):
        if name in res.ci95:
            lo, hi = res.ci95[name]
            lines.append(f"  {name:<17} {getattr(res, name): .6f} {unit:<10} 95 % [{lo: .6f}, {hi: .6f}]")
    lines.append(f"  lag {res.lag_s * 1000:.1f} ms ({'estimated' if res.lag_estimated else 'given'}), "
                 f"residual RMS {res.residual_rms_Nm:.5f} N m")
    lines += [f"  note: {n}" for n in res.notes]
    return {"json": out, "text": "\n".join(lines)}
