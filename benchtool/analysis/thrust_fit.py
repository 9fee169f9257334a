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

import numpy as np
from scipy import stats

from benchtool.analysis.thrust_input import G0, ThrustData
from benchtool.model.mixer import PWM_OFFSET_US  # the thesis's u = PWM - 1000 us, one definition


class FitError(ValueError):
    """The data cannot give the fit asked for (no plateau, no window...)."""


@dataclass
class Plateau:
    pwm_us: float
    u_us: float
    thrust_N: float
    sd_N: float
    se_N: float
    n: int
    t_s: float
    voltage_V: float
    current_A: float
    sweep: int
    direction: str
    source: str
    resting_V: float = math.nan
    level: int = 0


@dataclass
class LineFit:
    c_T: float
    intercept_N: float
    se: float
    ci95: float
    r2: float
    rms_N: float
    n: int


# --- 1. plateaus ------------------------------------------------------------------------------------------
def _plateau(d: ThrustData, idx: np.ndarray, direction: str, offset: float) -> Plateau:
    f = d.thrust_N[idx]
    n = len(idx)
    sd = float(np.std(f, ddof=1)) if n > 1 else 0.0
    sweep = int(d.sweep[idx[0]]) if d.sweep is not None and np.isfinite(d.sweep[idx[0]]) else 0
    pwm = float(np.mean(d.pwm_us[idx]))
    return Plateau(pwm, pwm - offset, float(np.mean(f)), sd, sd / math.sqrt(n), n, float(np.mean(d.t_s[idx])),
                   float(np.nanmean(d.voltage_V[idx])) if np.isfinite(d.voltage_V[idx]).any() else math.nan,
                   float(np.nanmean(d.current_A[idx])) if np.isfinite(d.current_A[idx]).any() else math.nan,
                   sweep, direction, d.source)


def _runs(pwm: np.ndarray, tol: float) -> list[tuple[int, int]]:
    runs, start = [], 0
    for i in range(1, len(pwm) + 1):
        if i == len(pwm) or abs(pwm[i] - pwm[start]) > tol or abs(pwm[i] - pwm[i - 1]) > tol:
            runs.append((start, i))
            start = i
    return runs


def find_plateaus(d: ThrustData, *, min_s: float = 1.0, settle_s: float = 0.5, pwm_tol_us: float = 0.5,
                  offset_us: float = PWM_OFFSET_US) -> list[Plateau]:
    out: list[Plateau] = []
    if d.settled is not None and d.step is not None:  # benchtool: the recorder flagged settled samples
        ok = d.settled > 0.5
        for a, b in _runs(np.where(ok, d.step, -1.0), 0.0):
            if not ok[a] or b - a < 3:
                continue
            direction = str(d.direction[a]) if d.direction is not None else "up"
            out.append(_plateau(d, np.arange(a, b), direction, offset_us))
        return out
    prev_pwm = None
    for a, b in _runs(d.pwm_us, pwm_tol_us):
        t = d.t_s[a:b]
        if b - a < 3 or t[-1] - t[0] < min_s:
            continue
        keep = np.arange(a, b)[t >= t[0] + settle_s]
        if len(keep) < 3:
            continue
        f = d.thrust_N[keep]
        half = len(f) // 2
        se = float(np.std(f, ddof=1)) / math.sqrt(len(f)) if len(f) > 1 else 0.0
        if abs(f[half:].mean() - f[:half].mean()) > max(6 * se, 0.03 * abs(f.mean()), 2e-3):
            continue  # still moving: not a plateau
        pwm = float(np.mean(d.pwm_us[keep]))
        direction = "up" if prev_pwm is None or pwm >= prev_pwm else "down"
        prev_pwm = pwm
        out.append(_plateau(d, keep, direction, offset_us))
    return out


# --- 2. sign and zero -------------------------------------------------------------------------------------
def detect_sign(plateaus: list[Plateau]) -> int:
    u = np.array([p.u_us for p in plateaus])
    f = np.array([p.thrust_N for p in plateaus])
    if len(set(u.round(3))) < 2:
        raise FitError(f"settled plateaus at {len(set(u.round(3)))} PWM level(s) only: a fit needs two or "
                       "more (a ramp has no plateaus)")
    slope = np.polyfit(u, f, 1)[0]
    return 1 if slope >= 0 else -1


def apply_sign_and_zero(plateaus: list[Plateau], sign: int) -> tuple[list[Plateau], float]:
    """Flip the sign; subtract the zero read with the motor stopped (u <= 0), if the data has it."""
    for p in plateaus:
        p.thrust_N *= sign
    rest = [p for p in plateaus if p.u_us <= 0.5]
    zero = float(np.average([p.thrust_N for p in rest], weights=[p.n for p in rest])) if rest else 0.0
    for p in plateaus:
        p.thrust_N -= zero
    return [p for p in plateaus if p.u_us > 0.5], zero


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
def fit_line(u: np.ndarray, f: np.ndarray, through_origin: bool = True) -> LineFit:
    n = len(u)
    if through_origin:
        if n < 1 or not np.any(u):
            raise FitError("no plateau inside the window")
        c = float(u @ f / (u @ u))
        a = 0.0
        dof = n - 1
        r = f - c * u
        se = math.sqrt((r @ r) / dof / (u @ u)) if dof > 0 else math.nan
    else:
        if n < 2 or np.ptp(u) == 0:
            raise FitError("an affine fit needs plateaus at two PWM levels inside the window")
        c, a = (float(x) for x in np.polyfit(u, f, 1))
        dof = n - 2
        r = f - (a + c * u)
        sxx = float(((u - u.mean()) ** 2).sum())
        se = math.sqrt((r @ r) / dof / sxx) if dof > 0 else math.nan
    ss_tot = float(((f - f.mean()) ** 2).sum())
    r2 = 1.0 - float(r @ r) / ss_tot if ss_tot > 0 else math.nan
    ci = float(stats.t.ppf(0.975, dof)) * se if dof > 0 else math.nan
    return LineFit(c, a, se, ci, r2, math.sqrt(float(r @ r) / n), n)


def _arrays(ps: list[Plateau]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array([p.u_us for p in ps]), np.array([p.thrust_N for p in ps]),
            np.array([p.se_N for p in ps]))


# --- 5. the window ------------------------------------------------------------------------------------------
def window_ok(ps: list[Plateau], through_origin: bool, *, slope_tol: float = 0.04, resid_tol: float = 0.02
              ) -> bool:
    u, f, se = _arrays(ps)
    fit = fit_line(u, f, through_origin)
    if fit.c_T <= 0:
        return False
    resid = f - (fit.intercept_N + fit.c_T * u)
    if np.any(np.abs(resid) > resid_tol * np.abs(f) + 3 * se + 1e-3):
        return False
    levels = sorted(set(np.round(u, 0)))
    means = [(lv, f[np.abs(u - lv) < 1.0].mean(), np.sqrt((se[np.abs(u - lv) < 1.0] ** 2).mean()
                                                            / max(1, int((np.abs(u - lv) < 1.0).sum()))))
             for lv in levels]
    for (u0, f0, s0), (u1, f1, s1) in zip(means, means[1:], strict=False):
        slope = (f1 - f0) / (u1 - u0)
        if abs(slope - fit.c_T) > slope_tol * fit.c_T + 3 * math.hypot(s0, s1) / (u1 - u0):
            return False
    return True


def auto_window(ps: list[Plateau], through_origin: bool = True, *, min_levels: int = 4,
                slope_tol: float = 0.04, resid_tol: float = 0.02) -> tuple[float, float] | None:
    """The widest [u_lo, u_hi] (at plateau PWM levels) that passes `window_ok`; None if there is none."""
    levels = sorted(set(np.round([p.u_us for p in ps], 0)))
    best: tuple[float, float] | None = None
    for i in range(len(levels)):
        for j in range(len(levels) - 1, i + min_levels - 2, -1):
            lo, hi = levels[i], levels[j]
            if best is not None and hi - lo <= best[1] - best[0]:
                break
            inside = [p for p in ps if lo - 1.0 <= p.u_us <= hi + 1.0]
            if window_ok(inside, through_origin, slope_tol=slope_tol, resid_tol=resid_tol):
                best = (float(lo), float(hi))
                break
    return best


# --- 6. across levels ---------------------------------------------------------------------------------------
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


def fit_thrust(datas: list[ThrustData], opt: FitOptions) -> dict:
    plateaus: list[Plateau] = []
    for d in datas:
        plateaus += find_plateaus(d, min_s=opt.min_s, settle_s=opt.settle_s, offset_us=opt.offset_us)
    if not plateaus:
        raise FitError("no settled plateau found in the data")
    sign = detect_sign(plateaus)
    plateaus, zero = apply_sign_and_zero(plateaus, sign)
    if not plateaus:
        raise FitError("no settled plateau above the PWM offset")
    r_ohm, r_note = fit_resistance(datas)
    if opt.battery_by == "sweep" and all(d.fmt == "tyto" for d in datas) and len(datas) == 1:
        raise FitError("--battery-by sweep needs benchtool raw.csv files (a sweep column) or several files")
    nlev = assign_levels(plateaus, r_ohm, by=opt.battery_by, bins=opt.battery_bins)
    by_level = [[p for p in plateaus if p.level == k] for k in range(nlev)]

    if opt.window is None:
        wins = [auto_window(ps, opt.through_origin, slope_tol=opt.slope_tol, resid_tol=opt.resid_tol)
                for ps in by_level if len({round(p.u_us) for p in ps}) >= 4]
        wins = [w for w in wins if w is not None]
        if not wins:
            raise FitError(f"--window auto: no interval of 4 or more PWM levels fits within the tolerance "
                           f"({opt.resid_tol:.0%} residuals, {opt.slope_tol:.0%} segment slopes)")
        window = (max(w[0] for w in wins), min(w[1] for w in wins))
        if window[1] <= window[0]:
            raise FitError(f"--window auto: the levels' windows do not overlap ({wins})")
        window_how = "auto"
    else:
        window, window_how = opt.window, "given"
    lo, hi = window

    levels = []
    for k, ps in enumerate(by_level):
        ins = [p for p in ps if lo - 1.0 <= p.u_us <= hi + 1.0]
        if len(ins) < 2:
            continue
        u, f, _ = _arrays(ins)
        fit = fit_line(u, f, opt.through_origin)
        v_term = np.array([p.voltage_V for p in ins])
        loaded = float((u ** 2 @ v_term) / (u @ u)) if np.isfinite(v_term).all() else math.nan
        levels.append({
            "level": k, "voltage_V": float(np.nanmean([p.resting_V for p in ps])),
            "loaded_voltage_V": loaded, "c_T_N_per_us": fit.c_T, "ci95_N_per_us": fit.ci95,
            "c_T_kgf_per_us": fit.c_T / G0, "intercept_N": fit.intercept_N, "r2": fit.r2,
            "residual_rms_N": fit.rms_N, "n": fit.n, "n_samples": int(sum(p.n for p in ins)),
            "tau_max_N_m": opt.arm_d_m * fit.c_T * (hi - lo),
        })
    if not levels:
        raise FitError(f"no battery level has two plateaus inside the window [{lo:g}, {hi:g}] us")

    vs = np.array([lv["voltage_V"] for lv in levels])
    cs = np.array([lv["c_T_N_per_us"] for lv in levels])
    vs_fit = None
    if len(levels) >= 2 and np.isfinite(vs).all() and np.ptp(vs) > 0:
        slope, icpt = np.polyfit(vs, cs, 1)
        vs_fit = {"slope_N_per_us_per_V": float(slope), "intercept_N_per_us": float(icpt),
                  "relative_per_V": float(slope / cs.mean())}
    rec, reason = _recommend(levels, vs_fit, opt.voltage_range)
    result = {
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
    }
    result["ardupilot"] = ardupilot_params(plateaus, window, opt, levels)
    return result


def _recommend(levels: list[dict], vs_fit: dict | None, vrange: tuple[float, float] | None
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
                     levels: list[dict]) -> dict:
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
