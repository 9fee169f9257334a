"""The thrust fit: c_T over the linear PWM window, per battery level, from records alone.

Steps (each a pure function of the data, so each can be tested on its own):
1. Plateaus (`find_plateaus`): benchtool raw.csv samples flagged settled, grouped by step; Tyto samples
   grouped into runs of constant ESC signal, the first `settle_s` of each run (the motor's transient)
   dropped, runs shorter than `min_s` or whose two halves disagree (still moving) rejected. Slews never count.
2. Sign (`detect_sign`): the sign of the thrust-PWM slope (a pusher, or a scale under the motor, reads
   negative). Zero: plateaus at or below the PWM offset (motor stopped) give the scale's zero, subtracted.
3. Battery level (`fit_resistance`): the resting voltage V + I R, with R fitted from the samples as
   V = V_rest(t) - I R, V_rest a quadratic in time per file (ArduPilot's BAT.VoltR idea); levels by binning
   the plateaus' resting voltage (`--battery-bins N`), or one level per sweep.
4. Per level, over the window: c_T by least squares (through the origin, the thesis's T = c_T u, or affine
   T = a + c_T u), its 95 % interval (Student t on the plateau means), centred R², residual RMS, n.
5. `--window auto` (`auto_window`): the widest interval of u (pulse width above the offset) whose plateaus
   fit within the tolerance: every plateau within `resid_tol` (2 %) of its thrust (+3 standard errors + 1 mN),
   and every segment between neighbouring PWM levels with a slope within `slope_tol` (4 %) of the fitted
   c_T. The window is the intersection over the levels.
6. Across levels: c_T against resting voltage (a line), up/down hysteresis, a conservative recommendation
   (the lowest c_T over the expected voltage range: the thesis's argument, the reason is returned), tau_max =
   d c_T (u_max - u_min), and ArduPilot parameters (MOT_THST_EXPO fitted to ArduPilot's own curve).

Why the loaded voltage is also reported: on the replay plant (and on a real ESC) the slope follows the
terminal voltage, which sags with current; a through-origin least-squares slope equals c_T at the
u²-weighted mean terminal voltage of the window exactly when c_T is linear in voltage, so
`loaded_voltage_V` is that mean.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import cast

import numpy as np

from benchtool.analysis.fit_result import FitLevel, FitResult, VoltageTrend
from benchtool.analysis.line_fit import FitError, fit_line  # step 4; shared with the window and ramp
from benchtool.analysis.thrust_input import G0, ThrustData
from benchtool.analysis.thrust_plateaus import (  # noqa: F401 (find_plateaus: part of this module's API)
    Plateau,
    averaged_plateaus,
    classify,
    find_plateaus,
    ramp_plateaus,
)
from benchtool.analysis.thrust_ramp import RampTooFast, ramp_report
from benchtool.analysis.thrust_window import (  # noqa: F401 (window_ok: part of this module's API)
    auto_window,
    closest_window,
    describe_closest,
    linearity,
    passes,
    window_ok,
)
from benchtool.model.mixer import PWM_OFFSET_US  # the thesis's u = PWM - 1000 us, one definition


def detect_sign(plateaus: list[Plateau]) -> int:
    """The sign of the thrust-PWM slope over the plateaus above the offset; FitError (with the numbers)
    when there are too few PWM levels or the thrust does not rise with PWM (a dead load cell)."""
    u = np.array([p.u_us for p in plateaus])
    f = np.array([p.thrust_N for p in plateaus])
    levels = sorted(set(u.round(3)))
    span = f"thrust {f.min():.4g} to {f.max():.4g} N" if len(f) else "no thrust"
    if len(levels) < 2:
        raise FitError(f"plateaus at {len(levels)} PWM level(s) only ({span}): a fit needs two or more")
    above = u > 0.5
    if above.sum() >= 2 and len(set(u[above].round(3))) >= 2:
        u, f = u[above], f[above]
    slope, icpt = np.polyfit(u, f, 1)
    resid = f - (icpt + slope * u)
    noise = max(float(np.sqrt(np.mean(resid ** 2))), float(np.median([p.se_N for p in plateaus])), 1e-4)
    rise = abs(slope) * float(np.ptp(u))
    if rise < 5 * noise or rise < 0.01 * max(abs(f).max(), 1e-9):
        raise FitError(f"the thrust does not rise with PWM: {len(set(u.round(3)))} PWM levels "
                       f"{u.min() + 0.0:g}-{u.max():g} us above the offset, {span} (a rise of {rise:.3g} N "
                       f"against {noise:.2g} N of scatter): a dead or disconnected load cell?")
    return 1 if slope >= 0 else -1


def apply_sign_and_zero(plateaus: list[Plateau], sign: int, tare: str | float = "auto"
                        ) -> tuple[list[Plateau], float, dict]:
    """Flip the sign; report the thrust at the lowest command; subtract the zero: `tare` "auto" subtracts
    the reading with the motor stopped (u <= 0) when the data has one, "none" nothing, a number that."""
    for p in plateaus:
        p.thrust_N *= sign
    lowest = min(p.u_us for p in plateaus)
    at_min = [p for p in plateaus if abs(p.u_us - lowest) < 1.0]
    f_min = float(np.average([p.thrust_N for p in at_min], weights=[max(p.n, 1) for p in at_min]))
    rest = [p for p in plateaus if p.u_us <= 0.5]
    f_max = max(p.thrust_N for p in plateaus)
    info: dict = {"thrust_at_min_N": f_min, "at_u_us": lowest, "motor_stopped_at_min": bool(rest),
                  "mode": str(tare)}
    if tare == "none":
        zero, how = 0.0, "not tared (--tare none)"
    elif tare == "auto":
        if rest:
            zero = float(np.average([p.thrust_N for p in rest], weights=[max(p.n, 1) for p in rest]))
            how = f"tared: subtracted {zero:.4g} N read with the motor stopped"
        else:
            zero = 0.0
            how = (f"not tared: no reading with the motor stopped (the lowest command, u = {lowest:g} us, "
                   "spins it), the scale's zero taken as true")
    else:
        zero, how = float(tare), f"tared: subtracted {float(tare):.4g} N (--tare)"
    se_min = max((p.se_N for p in at_min), default=0.0)
    if f_min < -max(3 * se_min, 0.01 * abs(f_max), 2e-3):
        info["windmilling"] = True
        how += (f"; the thrust at the lowest command is below zero ({f_min:.4g} N): a windmilling propeller "
                "(air turning it against the motor) or a scale zeroed under load")
    else:
        info["windmilling"] = False
    info.update({"subtracted_N": zero, "note": how})
    for p in plateaus:
        p.thrust_N -= zero
    return [p for p in plateaus if p.u_us > 0.5], zero, info


# --- 3. battery level -------------------------------------------------------------------------------------
def fit_resistance(datas: list[ThrustData]) -> tuple[float, str]:
    """R (ohm) from V = V_rest(t) - I R, V_rest quadratic in time per file; (0, why) when not identifiable."""
    blocks, ys, currents = [], [], []
    nfiles = len(datas)
    for k, d in enumerate(datas):
        ok = np.isfinite(d.voltage_V) & np.isfinite(d.current_A) & np.isfinite(d.t_s)
        if ok.sum() < 10:
            continue
        t = d.t_s[ok] - d.t_s[ok].mean()
        span = max(np.ptp(t), 1e-9)
        cols = np.zeros((ok.sum(), 3 * nfiles + 1))
        cols[:, 3 * k:3 * k + 3] = np.column_stack([np.ones_like(t), t / span, (t / span) ** 2])
        cols[:, -1] = -d.current_A[ok]
        blocks.append(cols)
        ys.append(d.voltage_V[ok])
        currents.append(d.current_A[ok])
    if not blocks:
        return 0.0, "no voltage and current columns: battery level from the loaded voltage"
    amps = np.concatenate(currents)
    if np.ptp(amps) < 0.5:
        return 0.0, "current hardly varies: R not identifiable, taken as 0"
    a = np.vstack(blocks)
    keep = np.append(np.any(a[:, :-1] != 0, axis=0), True)  # drop the columns of files without data
    sol, *_ = np.linalg.lstsq(a[:, keep], np.concatenate(ys), rcond=None)
    r = float(sol[-1])
    if r < 0:
        return 0.0, f"fitted R was negative ({r:.4f} ohm): taken as 0"
    return r, "fitted: V = V_rest(t) - I R, V_rest quadratic in time per file"


def assign_levels(plateaus: list[Plateau], r_ohm: float, *, by: str = "resting-voltage",
                  bins: int = 1) -> int:
    for p in plateaus:
        p.resting_V = p.voltage_V + (p.current_A * r_ohm if math.isfinite(p.current_A) else 0.0)
    if by == "sweep":
        sweeps = sorted({p.sweep for p in plateaus})
        for p in plateaus:
            p.level = sweeps.index(p.sweep)
        return len(sweeps)
    v = np.array([p.resting_V for p in plateaus])
    if bins <= 1 or not np.isfinite(v).all() or np.ptp(v) == 0:
        for p in plateaus:
            p.level = 0
        return 1
    edges = np.linspace(v.min(), v.max(), bins + 1)
    raw = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, bins - 1)
    used = sorted(set(raw.tolist()), reverse=True)  # level 0 = the fullest battery
    for p, b in zip(plateaus, raw, strict=True):
        p.level = used.index(int(b))
    return len(used)


# --- 4. the line --------------------------------------------------------------------------------------------
def hysteresis(ps: list[Plateau], window: tuple[float, float]) -> dict[str, float | int]:
    """Down minus up thrust at the same PWM (same sweep where possible), inside the window."""
    diffs, rel = [], []
    ins = [p for p in ps if window[0] - 1 <= p.u_us <= window[1] + 1]
    for p in ins:
        if p.direction != "up":
            continue
        downs = [q for q in ins
                 if q.direction == "down" and abs(q.u_us - p.u_us) < 1.0 and q.level == p.level]
        same = [q for q in downs if q.sweep == p.sweep] or downs
        if same:
            d = float(np.mean([q.thrust_N for q in same])) - p.thrust_N
            diffs.append(d)
            rel.append(d / p.thrust_N if p.thrust_N else math.nan)
    if not diffs:
        return {"pairs": 0}
    return {"pairs": len(diffs), "mean_down_minus_up_N": float(np.mean(diffs)),
            "max_abs_N": float(np.max(np.abs(diffs))), "mean_relative": float(np.nanmean(rel))}


def thst_expo(ps: list[Plateau], spin_min: float, spin_max: float, pwm_min: float, pwm_max: float
              ) -> float | None:
    """MOT_THST_EXPO: ArduPilot's curve thrust = K ((1 - e) a + e a^2), a = (throttle - spin_min) /
    (spin_max - spin_min), throttle = (pwm - pwm_min) / (pwm_max - pwm_min); fitted for (K(1-e), K e)."""
    thr = (np.array([p.pwm_us for p in ps]) - pwm_min) / (pwm_max - pwm_min)
    a = (thr - spin_min) / (spin_max - spin_min)
    f = np.array([p.thrust_N for p in ps])
    ok = (a > 0) & (a <= 1.0 + 1e-9)
    if ok.sum() < 3:
        return None
    (alpha, beta), *_ = np.linalg.lstsq(np.column_stack([a[ok], a[ok] ** 2]), f[ok], rcond=None)
    k = alpha + beta
    return float(np.clip(beta / k, -1.0, 1.0)) if k > 0 else None


@dataclass
class FitOptions:
    window: tuple[float, float] | None = None  # None: auto
    through_origin: bool = True
    battery_by: str = "resting-voltage"
    battery_bins: int = 1
    voltage_range: tuple[float, float] | None = None
    arm_d_m: float = 0.31
    offset_us: float = PWM_OFFSET_US
    slope_tol: float = 0.04
    resid_tol: float = 0.02
    cells: int | None = None
    min_s: float = 1.0
    settle_s: float = 0.5
    tare: str | float = "auto"  # "auto", "none" or newtons to subtract
    test: str | None = None  # None: classified per file; "steps", "averaged-steps" or "ramp"
    ramp_bin_us: float | None = None  # None: from the ramp's sampling
    motor_tau_s: float | None = None  # None: estimated from the data's steps, or bounded by the hysteresis
    min_window_us: float = 0.0  # --window auto: the narrowest window worth having


def collect_plateaus(datas: list[ThrustData], opt: FitOptions
                     ) -> tuple[list[Plateau], list[dict], list[tuple[ThrustData, dict]]]:
    """Plateaus from every file by its kind of test; the kinds (and why); the ramps with their bins."""
    plateaus: list[Plateau] = []
    kinds, ramps = [], []
    for d in datas:
        kind, why = (opt.test, "given (--test)") if opt.test else classify(d, min_s=opt.min_s)
        kinds.append({"source": d.source, "kind": kind, "why": why})
        if kind == "ramp":
            ps, info = ramp_plateaus(d, bin_us=opt.ramp_bin_us, offset_us=opt.offset_us, min_s=opt.min_s,
                                     settle_s=opt.settle_s)
            ramps.append((d, info))
            kinds[-1]["bin_us"] = info["bin_us"]
        elif kind == "averaged-steps":
            ps = averaged_plateaus(d, offset_us=opt.offset_us)
        else:
            if d.settled is None and not np.isfinite(d.t_s).any():
                raise FitError(f"{d.source}: a step test without a time column: a plateau is {opt.min_s:g} s "
                               "held, so name the time with --time-column (and --time-unit)")
            ps = find_plateaus(d, min_s=opt.min_s, settle_s=opt.settle_s, offset_us=opt.offset_us)
        kinds[-1]["plateaus"] = len(ps)
        plateaus += ps
    return plateaus, kinds, ramps


def _auto(by_level: list[list[Plateau]], opt: FitOptions) -> tuple[float, float]:
    kw = {"slope_tol": opt.slope_tol, "resid_tol": opt.resid_tol, "min_width_us": opt.min_window_us}
    rich = [ps for ps in by_level if len({round(p.u_us) for p in ps}) >= 4]
    wins = [w for w in (auto_window(ps, opt.through_origin, **kw) for ps in rich) if w is not None]
    if not wins:
        wide = f" at least {opt.min_window_us:g} us wide" if opt.min_window_us else ""
        closest = closest_window(rich[0], opt.through_origin, **kw) if rich else None
        hint = (": " + describe_closest(closest, opt.resid_tol, opt.slope_tol)) if closest else (
            f" ({max((len({round(p.u_us) for p in ps}) for ps in by_level), default=0)} PWM levels)")
        raise FitError(f"--window auto: no interval of 4 or more PWM levels{wide} fits within the tolerance "
                       f"({opt.resid_tol:.0%} residuals, {opt.slope_tol:.0%} segment slopes){hint}")
    window = (max(w[0] for w in wins), min(w[1] for w in wins))
    if window[1] <= window[0]:
        raise FitError(f"--window auto: the levels' windows do not overlap ({wins})")
    return window


def _speed_at(datas: list[ThrustData], pwm_us: float) -> float | None:
    """The mean motor speed (rpm) of the samples at this PWM, when the files have a speed column."""
    speeds = []
    for d in datas:
        if d.speed_rad_s is not None:
            at = (np.abs(d.pwm_us - pwm_us) < 1.0) & np.isfinite(d.speed_rad_s)
            speeds += list(d.speed_rad_s[at])
    return float(np.mean(speeds)) * 60 / (2 * math.pi) if speeds else None


def fit_thrust(datas: list[ThrustData], opt: FitOptions) -> FitResult:
    """The fit (the module docstring's steps 1-6) over every file; FitError when the data cannot give it."""
    if opt.through_origin and opt.tare == "none":
        raise FitError("a through-origin fit needs tared data: --tare auto (or a value in N), or --affine")
    plateaus, kinds, ramps = collect_plateaus(datas, opt)
    if not plateaus:
        what = ", ".join(sorted({k["kind"] for k in kinds}))
        raise FitError(f"no settled plateau found in the data (read as {what}: "
                       f"{'; '.join(k['why'] for k in kinds)})")
    sign = detect_sign(plateaus)
    plateaus, zero, tare = apply_sign_and_zero(plateaus, sign, opt.tare)
    if tare["windmilling"]:
        turning = _speed_at(datas, opt.offset_us + tare["at_u_us"])
        if turning is not None:
            tare["speed_at_min_rpm"] = turning
            tare["note"] += f" (the motor turns at {turning:.0f} rpm there)" if turning > 1 else \
                " (the motor is still there: more likely a scale zeroed under load)"
    if not plateaus:
        raise FitError("no settled plateau above the PWM offset")
    r_ohm, r_note = fit_resistance(datas)
    if opt.battery_by == "sweep" and all(d.fmt != "benchtool" for d in datas) and len(datas) == 1:
        raise FitError("--battery-by sweep needs benchtool raw.csv files (a sweep column) or several files")
    nlev = assign_levels(plateaus, r_ohm, by=opt.battery_by, bins=opt.battery_bins)
    by_level = [[p for p in plateaus if p.level == k] for k in range(nlev)]

    if opt.window is None:
        window, window_how = _auto(by_level, opt), "auto"
    else:
        window, window_how = opt.window, "given"
    lo, hi = window
    levels = [lv for k, ps in enumerate(by_level) if (lv := level_fit(k, ps, window, opt)) is not None]
    if not levels:
        raise FitError(f"no battery level has two plateaus inside the window [{lo:g}, {hi:g}] us")
    vs_fit = voltage_trend(levels)
    rec, reason = _recommend(levels, vs_fit, opt.voltage_range)
    result = cast(FitResult, {
        "c_T_N_per_us": rec, "c_T_kgf_per_us": rec / G0, "recommendation_reason": reason,
        "window_us": [lo, hi], "window_how": window_how,
        "window_note": "pulse width above the PWM offset (offset_us), as the thesis's [100, 600] us",
        "offset_us": opt.offset_us, "model": "through-origin" if opt.through_origin else "affine",
        "levels": levels, "c_T_vs_voltage": vs_fit, "sign": sign, "zero_offset_N": zero,
        "R_ohm": r_ohm, "R_note": r_note, "battery_by": opt.battery_by,
        "hysteresis": hysteresis(plateaus, window),
        "tau_max_N_m": opt.arm_d_m * rec * (hi - lo), "arm_d_m": opt.arm_d_m,
        "tolerance": {"resid_rel": opt.resid_tol, "segment_slope_rel": opt.slope_tol},
        "plateaus": [asdict(p) for p in plateaus],
        "test": kinds, "tare": tare,
        "read": [{"path": d.source, "format": d.fmt, "esc": d.esc, **d.read} for d in datas],
    })
    if ramps:
        try:
            result["ramp"] = ramp_report(ramps, plateaus, window, opt.through_origin, tau_s=opt.motor_tau_s,
                                         resid_tol=opt.resid_tol, hysteresis=result["hysteresis"])
        except RampTooFast as exc:
            raise FitError(str(exc)) from None
    result["ardupilot"] = ardupilot_params(plateaus, window, opt, levels)
    return result


def level_fit(k: int, ps: list[Plateau], window: tuple[float, float], opt: FitOptions) -> FitLevel | None:
    """Battery level `k`'s line over the window (step 4), or None with fewer than two plateaus inside."""
    lo, hi = window
    ins = [p for p in ps if lo - 1.0 <= p.u_us <= hi + 1.0]
    if len(ins) < 2:
        return None
    u, f = np.array([p.u_us for p in ins]), np.array([p.thrust_N for p in ins])
    fit = fit_line(u, f, opt.through_origin, np.array([p.weight for p in ins]))
    lin = linearity(ins, opt.through_origin)
    v_term = np.array([p.voltage_V for p in ins])
    loaded = float((u ** 2 @ v_term) / (u @ u)) if np.isfinite(v_term).all() else math.nan
    return {
        "level": k, "voltage_V": float(np.nanmean([p.resting_V for p in ps])),
        "loaded_voltage_V": loaded, "c_T_N_per_us": fit.c_T, "ci95_N_per_us": fit.ci95,
        "c_T_kgf_per_us": fit.c_T / G0, "intercept_N": fit.intercept_N, "r2": fit.r2,
        "residual_rms_N": fit.rms_N, "n": fit.n, "n_samples": int(sum(p.n for p in ins)),
        "tau_max_N_m": opt.arm_d_m * fit.c_T * (hi - lo),
        "max_residual_N": lin["max_residual_N"], "max_residual_rel": lin["max_residual_rel"],
        "worst_segment_slope_rel": lin["worst_segment_slope_rel"],
        "linear_within_tolerance": passes(lin, opt.slope_tol, opt.resid_tol),
    }


def voltage_trend(levels: list[FitLevel]) -> VoltageTrend | None:
    """c_T against resting voltage, a line across two or more levels of distinct voltage (step 6)."""
    vs = np.array([lv["voltage_V"] for lv in levels])
    cs = np.array([lv["c_T_N_per_us"] for lv in levels])
    if len(levels) >= 2 and np.isfinite(vs).all() and np.ptp(vs) > 0:
        slope, icpt = np.polyfit(vs, cs, 1)
        return {"slope_N_per_us_per_V": float(slope), "intercept_N_per_us": float(icpt),
                "relative_per_V": float(slope / cs.mean())}
    return None


def _recommend(levels: list[FitLevel], vs_fit: VoltageTrend | None, vrange: tuple[float, float] | None
               ) -> tuple[float, str]:
    lowest = min(levels, key=lambda lv: lv["c_T_N_per_us"])
    why = ("an underestimate of c_T only makes the controller apply more torque than computed (oscillation "
           "near the set point); an overestimate takes control authority away as the battery drains "
           "(thesis, section 4.3)")
    if vrange is not None and vs_fit is not None:
        at = [vs_fit["intercept_N_per_us"] + vs_fit["slope_N_per_us_per_V"] * v for v in vrange]
        val = min(min(at), lowest["c_T_N_per_us"])
        return val, (f"the lowest c_T over the expected voltage range {vrange[0]:g}-{vrange[1]:g} V "
                     f"(c_T against voltage fitted across {len(levels)} levels): {why}")
    return lowest["c_T_N_per_us"], (f"the lowest c_T of the {len(levels)} measured battery level(s) "
                                    f"(at {lowest['voltage_V']:.2f} V resting): {why}")


def ardupilot_params(ps: list[Plateau], window: tuple[float, float], opt: FitOptions,
                     levels: list[FitLevel]) -> dict[str, float]:
    """ArduPilot's motor parameters from the plateaus (the fullest level's: set-ups use a charged pack).

    MOT_PWM_MIN/MAX: the ESC range, the offset and offset + 1000 us. MOT_SPIN_MIN ("where the thrust starts",
    ArduPilot's words): the lowest plateau with more than 1 % of the largest thrust. MOT_SPIN_MAX ("where the
    thrust saturates"): the highest plateau still gaining at least a quarter of c_T per us (the highest
    measured if none stops gaining). MOT_THST_EXPO: ArduPilot's curve fitted between them.
    MOT_BAT_VOLT_MAX/MIN:
    4.2 and 3.3 V per cell (ArduPilot's advice), the cell count from the highest resting voltage."""
    pwm_min, pwm_max = opt.offset_us, opt.offset_us + 1000.0
    full = [p for p in ps if p.level == 0] or ps
    pts = sorted(full, key=lambda p: p.u_us)
    fmax = max(p.thrust_N for p in pts)
    c_ref = levels[0]["c_T_N_per_us"]
    start = next((p for p in pts if p.thrust_N > 0.01 * fmax), pts[0])
    top = pts[-1]
    for p0, p1 in zip(pts, pts[1:], strict=False):
        if p0.u_us >= window[1] and p1.u_us > p0.u_us + 0.5 and \
                (p1.thrust_N - p0.thrust_N) / (p1.u_us - p0.u_us) < 0.25 * c_ref:
            top = p0
            break
    spin_min = (start.pwm_us - pwm_min) / (pwm_max - pwm_min)
    spin_max = (top.pwm_us - pwm_min) / (pwm_max - pwm_min)
    expo = thst_expo(full, spin_min, spin_max, pwm_min, pwm_max) if spin_max > spin_min else None
    vmax = max((p.resting_V for p in ps if math.isfinite(p.resting_V)), default=math.nan)
    cells = opt.cells or (max(1, round(vmax / 4.0)) if math.isfinite(vmax) else None)
    out: dict[str, float] = {"MOT_PWM_MIN": pwm_min, "MOT_PWM_MAX": pwm_max,
                             "MOT_SPIN_MIN": round(spin_min, 3), "MOT_SPIN_MAX": round(spin_max, 3)}
    if expo is not None:
        out["MOT_THST_EXPO"] = round(expo, 3)
    if cells:
        out["MOT_BAT_VOLT_MAX"] = round(4.2 * cells, 2)
        out["MOT_BAT_VOLT_MIN"] = round(3.3 * cells, 2)
    return out
