"""Plateaus from each kind of thrust test: step logs, averaged step exports, ramps.

- Steps (a Tyto log of ESC steps, a benchtool raw.csv): runs of constant ESC signal lasting `min_s`, the
  first `settle_s` (the motor's transient) dropped, runs still moving rejected; benchtool: the samples the
  recorder flagged settled, by step.
- Averaged steps (RCbenchmark's "Steps test" export: one averaged row per step): each row is a plateau,
  its n the samples the export says it averaged (a ``Samples`` column) or 1.
- Ramps (a slow ramp up and down, sampled as the ESC value moves): quasi-static data, cut per direction into
  bins of PWM (`ramp_bin_us`); each bin's thrust is a local straight line through its samples read at the
  bin's centre, so the up and the down ramp meet at the same PWM levels (the hysteresis pairs them).

`classify` says which a file is (and why); `motor_tau` estimates the motor's time constant from the step
transitions a file holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from benchtool.analysis.thrust_input import ThrustData

TEST_KINDS = ("steps", "averaged-steps", "ramp")
_NICE_BINS_US = (25.0, 50.0, 100.0, 200.0)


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
    weight: float = 1.0  # in the fits: an averaged export's sample count (relative), else 1


def _mean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else math.nan


def _plateau(d: ThrustData, idx: np.ndarray, direction: str, offset: float) -> Plateau:
    f = d.thrust_N[idx]
    n = len(idx)
    sd = float(np.std(f, ddof=1)) if n > 1 else 0.0
    sweep = int(d.sweep[idx[0]]) if d.sweep is not None and np.isfinite(d.sweep[idx[0]]) else 0
    pwm = float(np.mean(d.pwm_us[idx]))
    return Plateau(pwm, pwm - offset, float(np.mean(f)), sd, sd / math.sqrt(n), n, float(np.mean(d.t_s[idx])),
                   _mean(d.voltage_V[idx]), _mean(d.current_A[idx]), sweep, direction, d.source)


def _runs(pwm: np.ndarray, tol: float) -> list[tuple[int, int]]:
    runs, start = [], 0
    for i in range(1, len(pwm) + 1):
        if i == len(pwm) or abs(pwm[i] - pwm[start]) > tol or abs(pwm[i] - pwm[i - 1]) > tol:
            runs.append((start, i))
            start = i
    return runs


def _held(d: ThrustData, a: int, b: int, min_s: float) -> bool:
    t = d.t_s[a:b]
    return b - a >= 3 and bool(np.isfinite(t).all()) and float(np.max(t) - np.min(t)) >= min_s


def classify(d: ThrustData, *, min_s: float = 1.0, pwm_tol_us: float = 0.5) -> tuple[str, str]:
    """(kind, why): "steps", "averaged-steps" or "ramp"."""
    if d.fmt == "benchtool":
        if d.phase is not None and bool(np.any(d.phase == "ramp")):
            return "ramp", "a benchtool ramp sweep (phase 'ramp')"
        return "steps", "a benchtool step sweep (the recorder's settled flags)"
    n = len(d.pwm_us)
    if n <= 2:
        return "averaged-steps", f"{n} data row(s)"
    if d.weight is not None and np.isfinite(d.weight).any():
        return "averaged-steps", "a sample-count column: one averaged row per step"
    held = sum(b - a for a, b in _runs(d.pwm_us, pwm_tol_us) if _held(d, a, b, min_s))
    if held >= 0.5 * n:
        return "steps", f"{held} of {n} rows held at constant ESC signal for {min_s:g} s or more"
    dp = np.abs(np.diff(d.pwm_us))
    moving = dp > pwm_tol_us
    steps = dp[moving]
    if moving.mean() < 0.5 and (not len(steps) or steps.max() > 5.0):
        return "steps", (f"the ESC signal jumps (by up to {steps.max() if len(steps) else 0:g} us) between "
                         f"held values ({held} of {n} rows held for {min_s:g} s or more)")
    if not np.isfinite(d.t_s).any():
        return "averaged-steps", "no time column and no ESC value held: one row per step"
    on_integers = np.mean(np.abs(d.pwm_us - np.round(d.pwm_us)) < 0.01) >= 0.9
    dt = np.diff(d.t_s)
    # one row per step: rows a step's dwell apart (a ramp logged on a grid is sampled faster)
    slow_rows = not np.isfinite(dt).all() or float(np.median(np.abs(dt))) >= 0.75
    if len(steps) and on_integers and slow_rows and moving.mean() >= 0.8:
        grid = float(np.round(steps.min()))
        if grid >= 1 and np.all(np.abs(steps / grid - np.round(steps / grid)) * grid < 0.01):
            return "averaged-steps", (f"every row a new ESC value on a {grid:g} us grid: one averaged "
                                      "row per step")
    return "ramp", f"the ESC signal moves between {int(moving.sum())} of {n - 1} consecutive rows"


def find_plateaus(d: ThrustData, *, min_s: float = 1.0, settle_s: float = 0.5, pwm_tol_us: float = 0.5,
                  offset_us: float = 1000.0) -> list[Plateau]:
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


def averaged_plateaus(d: ThrustData, *, offset_us: float = 1000.0) -> list[Plateau]:
    out, prev = [], None
    for i in range(len(d.pwm_us)):
        w = d.weight[i] if d.weight is not None and np.isfinite(d.weight[i]) and d.weight[i] >= 1 else 1
        p = _plateau(d, np.array([i]), "up" if prev is None or d.pwm_us[i] >= prev else "down", offset_us)
        p.n = int(w)
        p.weight = float(w)
        out.append(p)
        prev = d.pwm_us[i]
    return out


def ramp_directions(d: ThrustData, pwm_tol_us: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: "up", "down" or "hold", and the sweep number (a new one at each turn from down to up)."""
    if d.phase is not None and d.direction is not None and d.sweep is not None:  # benchtool: recorded
        dirs = np.where(d.phase == "ramp", d.direction, "hold").astype(object)
        return dirs, np.nan_to_num(d.sweep.astype(float))
    p = d.pwm_us
    n = len(p)
    dirs = np.full(n, "hold", dtype=object)
    if n >= 2:  # the change over +-3 samples: a slow ramp moves less than the tolerance between two
        i = np.arange(n)
        fwd = p[np.minimum(i + 3, n - 1)] - p
        back = p - p[np.maximum(i - 3, 0)]
        step = np.where(np.abs(fwd) > pwm_tol_us, fwd, back)
        dirs[step > pwm_tol_us] = "up"
        dirs[step < -pwm_tol_us] = "down"
    sweep = np.zeros(n)
    k, last = 0, None
    for i, s in enumerate(dirs):
        if s == "up" and last == "down":
            k += 1
        if s != "hold":
            last = s
        sweep[i] = k
    base = float(np.nanmin(d.sweep)) if d.sweep is not None and np.isfinite(d.sweep).any() else 0.0
    return dirs, sweep + base  # numbered after the files before this one


def auto_ramp_bin(d: ThrustData, dirs: np.ndarray) -> float:
    """The smallest of 25, 50, 100, 200 us holding three samples per bin and direction (at the median
    PWM step between samples)."""
    moving = np.flatnonzero(dirs != "hold")
    steps = np.abs(np.diff(d.pwm_us))[moving[moving < len(d.pwm_us) - 1]]
    per_sample = float(np.median(steps)) if len(steps) else 1.0
    return next((w for w in _NICE_BINS_US if w >= 3 * per_sample), _NICE_BINS_US[-1])


def ramp_plateaus(d: ThrustData, *, bin_us: float | None = None, offset_us: float = 1000.0,
                  min_s: float = 1.0, settle_s: float = 0.5) -> tuple[list[Plateau], dict]:
    """The ramp's bins per sweep and direction, plus plateaus where the ESC value was held (the rest at
    the start, a hold at the top). Returns (plateaus, {"bin_us", "noise_N", "directions", "sweeps"})."""
    dirs, sweep = ramp_directions(d)
    width = bin_us or auto_ramp_bin(d, dirs)
    held = ThrustData(d.source, d.fmt, d.t_s, d.pwm_us, d.thrust_N, d.voltage_V, d.current_A,
                      settled=None if d.settled is None else np.where(dirs == "hold", d.settled, 0.0),
                      step=d.step, sweep=d.sweep, direction=d.direction)
    out = find_plateaus(held, min_s=min_s, settle_s=settle_s, offset_us=offset_us)
    u = d.pwm_us - offset_us
    groups = []
    for s in np.unique(sweep):
        for direction in ("up", "down"):
            idx = np.flatnonzero((dirs == direction) & (sweep == s))
            if len(idx) == 0:
                continue
            b = np.round(u[idx] / width)
            for k in np.unique(b):
                sel = idx[b == k]
                if len(sel) >= 2 and k * width > 0.5:
                    groups.append((int(s), direction, k * width, sel))
    # one noise level for the ramp: the residuals of each bin's own straight line (n - 2 degrees of freedom)
    ss, dof = 0.0, 0
    fits = []
    for s, direction, centre, sel in groups:
        x, y = u[sel] - centre, d.thrust_N[sel]
        if np.ptp(x) > 0:
            slope, value = np.polyfit(x, y, 1)
            if len(sel) >= 3:
                r = y - (value + slope * x)
                ss, dof = ss + float(r @ r), dof + len(sel) - 2
        else:
            value = float(y.mean())
        fits.append((s, direction, centre, sel, float(value), x))
    noise = math.sqrt(ss / dof) if dof > 0 else 0.0
    for s, direction, centre, sel, value, x in fits:
        sxx = float(((x - x.mean()) ** 2).sum())
        se = noise * math.sqrt(1 / len(sel) + (x.mean() ** 2 / sxx if sxx > 0 else 0.0))
        out.append(Plateau(offset_us + centre, centre, value, noise, se, len(sel), float(np.mean(d.t_s[sel])),
                           _mean(d.voltage_V[sel]), _mean(d.current_A[sel]),
                           s, direction, d.source))
    info = {"bin_us": width, "noise_N": noise, "directions": dirs, "sweeps": sweep}
    return out, info


def motor_tau(d: ThrustData, *, pwm_tol_us: float = 0.5, min_jump_us: float = 20.0) -> dict:
    """The motor's time constant from the step transitions in the data: after each jump of the ESC value
    between two held runs, the thrust's remaining distance to its new level decays as exp(-t / tau); tau
    from the slope of its logarithm (samples between 80 % and 5 % of the jump left). When the first sample
    after a jump is already settled, only a bound: tau < its delay / ln(1 / what is left)."""
    runs = [(a, b) for a, b in _runs(d.pwm_us, pwm_tol_us) if b - a >= 3]
    taus, bounds = [], []
    f, t = d.thrust_N, d.t_s
    for (a0, b0), (a1, b1) in zip(runs, runs[1:], strict=False):
        if a1 != b0 or abs(d.pwm_us[a1] - d.pwm_us[b0 - 1]) < min_jump_us or not np.isfinite(t[a0:b1]).all():
            continue
        end = float(np.mean(f[a1 + (b1 - a1) // 2:b1]))
        start = float(f[b0 - 1])
        noise = float(np.std(f[a1 + (b1 - a1) // 2:b1]))
        jump = end - start
        if abs(jump) < max(10 * noise, 1e-3):
            continue
        left = (end - f[a1:b1]) / jump
        tt = t[a1:b1] - t[b0 - 1]
        ok = (left < 0.8) & (left > max(0.05, 3 * noise / abs(jump)))
        first = np.flatnonzero(ok)
        if len(first) >= 2 and first[-1] - first[0] == len(first) - 1 and np.ptp(tt[ok]) > 0:
            slope = np.polyfit(tt[ok], np.log(left[ok]), 1)[0]
            if slope < 0:
                taus.append(-1.0 / slope)
                continue
        if left[0] < 0.8 and tt[0] > 0:
            bounds.append(tt[0] / math.log(1.0 / max(left[0], 0.02)))
    if taus:
        return {"tau_s": float(np.median(taus)), "how": f"estimated from {len(taus)} step transition(s)"}
    if bounds:
        return {"tau_s": None, "tau_upper_s": float(np.median(bounds)),
                "how": f"the first sample after {len(bounds)} step(s) was already settled: only a bound"}
    return {"tau_s": None, "how": "no step transition in the data"}
