"""A ramp read as quasi-static data: the up and the down ramp fitted apart, the hysteresis between them, and
the ramp rate against the motor's time constant.

Why the time constant: a first-order motor (time constant tau) on a ramp of r us/s delivers the thrust of
the PWM r tau earlier, so each direction's curve is shifted by r tau (the up ramp reads low, the down ramp
high). Over a window, a through-origin slope moves by about r tau mean(u) / mean(u²) relatively (the
up/down mean cancels it to first order). A ramp is quasi-static when that bias is within the residual
tolerance; otherwise the fit refuses with the numbers. tau is given (--motor-tau), estimated from the step
transitions in the data, or, failing both, bounded by the hysteresis (if all of the down-minus-up thrust
were lag: see `hysteresis_tau_bound`, the PWM held between readings); a bound refuses only when the up
and down c_T also differ by more than twice the tolerance (the lag is then plainly there).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchtool.analysis.line_fit import FitError, fit_line
from benchtool.analysis.thrust_input import ThrustData
from benchtool.analysis.thrust_plateaus import Plateau, motor_tau


class RampTooFast(ValueError):
    """The ramp moves too fast for its thrust to be read as static."""


def ramp_rates(d: ThrustData, dirs: np.ndarray, sweeps: np.ndarray) -> dict[str, float]:
    """us/s per direction: the least-squares slope of PWM against time over each (sweep, direction) run,
    the median over runs."""
    out: dict[str, float] = {}
    for direction in ("up", "down"):
        rates = []
        for s in np.unique(sweeps):
            idx = np.flatnonzero((dirs == direction) & (sweeps == s))
            if len(idx) >= 3 and np.isfinite(d.t_s[idx]).all() and np.ptp(d.t_s[idx]) > 0:
                rates.append(abs(float(np.polyfit(d.t_s[idx], d.pwm_us[idx], 1)[0])))
        if rates:
            out[direction] = float(np.median(rates))
    return out


def hysteresis_tau_bound(lag_us: float, rate_us_per_s: float, samples_per_s: float | None) -> float:
    """The largest motor time constant that a down-minus-up shift of 2 `lag_us` (in PWM) can come from.

    Commanded continuously, a first-order motor reads `rate tau` behind: tau = lag / rate. But a ramp is
    usually commanded in steps (benchtool's moves the PWM at each scale reading; a stand's software at its
    own rate) and read a hold after each step: a step of d = rate T us, read T later, has decayed to
    d exp(-T / tau), and the steps before it add up to lag = d / (exp(T / tau) - 1), so
    tau = T / ln(1 + rate T / lag). That is never less than lag / rate (ln(1 + x) <= x), so with T the
    reading period (a hold no longer than it) it bounds tau whichever way the ramp was commanded, where
    lag / rate alone can be ten times too small (a 30 ms motor read at 10 Hz hides almost all of its lag).
    """
    if not samples_per_s or samples_per_s <= 0:
        return lag_us / rate_us_per_s
    period_s = 1.0 / samples_per_s
    return period_s / math.log1p(rate_us_per_s * period_s / lag_us)


def ramp_report(datas: list[tuple[ThrustData, dict]], plateaus: list[Plateau], window: tuple[float, float],
                through_origin: bool, *, tau_s: float | None, resid_tol: float, hysteresis: dict[str, Any]
                ) -> dict[str, Any]:
    """The ramp's numbers; raises RampTooFast when a known tau makes it too fast for a quasi-static fit."""
    lo, hi = window
    rates, bins, samples_per_s, tau_info = _ramp_timing(datas, tau_s)
    rate = max(rates.values()) if rates else math.nan
    fits = _direction_fits(plateaus, window, through_origin)
    window_u = np.array([p.u_us for p in plateaus if lo - 1 <= p.u_us <= hi + 1] or [lo, hi])
    shape = float(window_u.mean() / (window_u ** 2).mean()) if (window_u ** 2).mean() > 0 else math.nan
    out: dict[str, Any] = {
        "rate_us_per_s": rates, "bin_us": max(bins) if bins else None,
        "samples_per_s": float(np.median(samples_per_s)) if samples_per_s else None,
        "us_per_sample": rate / float(np.median(samples_per_s)) if samples_per_s and rates else None,
        "up": fits.get("up"), "down": fits.get("down"),
    }
    worst = hysteresis.get("max_abs_N")
    if worst is not None:
        u = np.array(sorted({round(p.u_us, 3) for p in plateaus if lo - 1 <= p.u_us <= hi + 1}))
        x = u if through_origin else u - u.mean()
        if len(x) and float(x @ x) > 0:
            # the most a thrust difference of up to max_abs_N at every level can move the slope
            out["c_T_hysteresis_N_per_us"] = float(worst * np.abs(x).sum() / (x @ x))
    if "up" in fits and "down" in fits:
        cu, cd = fits["up"]["c_T_N_per_us"], fits["down"]["c_T_N_per_us"]
        out["c_T_down_minus_up_N_per_us"] = cd - cu
        out["c_T_down_minus_up_rel"] = (cd - cu) / ((cu + cd) / 2) if cu + cd else math.nan
    _bound_tau_by_hysteresis(tau_info, hysteresis, fits, rate, out["samples_per_s"])
    out["motor_tau"] = tau_info
    _lag_and_bias(out, tau_info, rate, shape, window, resid_tol)
    return out


def _ramp_timing(datas: list[tuple[ThrustData, dict]], tau_s: float | None
                 ) -> tuple[dict[str, float], list, list[float], dict[str, Any]]:
    """Over the ramps: the fastest PWM rate per direction, the bins, the sampling rates and the motor's tau
    (given, or estimated from the first log)."""
    rates: dict[str, float] = {}
    bins, samples_per_s = [], []
    tau_info: dict[str, Any] = {"tau_s": tau_s, "how": "given (--motor-tau)"} if tau_s else {}
    for d, info in datas:
        for k, v in ramp_rates(d, info["directions"], info["sweeps"]).items():
            rates[k] = max(rates.get(k, 0.0), v)
        bins.append(info["bin_us"])
        dt = np.diff(d.t_s[np.isfinite(d.t_s)])
        if len(dt) and np.median(dt) > 0:
            samples_per_s.append(1.0 / float(np.median(dt)))
        if not tau_info:
            tau_info = motor_tau(d)
    return rates, bins, samples_per_s, tau_info


def _direction_fits(plateaus: list[Plateau], window: tuple[float, float], through_origin: bool
                    ) -> dict[str, Any]:
    """c_T fitted to the up and to the down ramp's bins in the window, each on its own."""
    lo, hi = window
    fits: dict[str, Any] = {}
    for direction in ("up", "down"):
        ins = [p for p in plateaus
               if p.direction == direction and lo - 1 <= p.u_us <= hi + 1 and p.level == 0]
        if len({round(p.u_us) for p in ins}) >= 2:
            u = np.array([p.u_us for p in ins])
            f = np.array([p.thrust_N for p in ins])
            try:
                fit = fit_line(u, f, through_origin)
            except FitError:
                continue
            fits[direction] = {"c_T_N_per_us": fit.c_T, "ci95_N_per_us": fit.ci95, "r2": fit.r2, "n": fit.n}
    return fits


def _bound_tau_by_hysteresis(tau_info: dict[str, Any], hysteresis: dict[str, Any], fits: dict[str, Any],
                             rate: float, samples_per_s: float | None) -> None:
    """Without a known tau, the up/down hysteresis bounds it (as if all of it were lag): sets tau_upper_s."""
    tau = tau_info.get("tau_s")
    bound = tau_info.get("tau_upper_s")
    hyst = hysteresis.get("mean_down_minus_up_N")
    c_mean = np.mean([f["c_T_N_per_us"] for f in fits.values()]) if fits else math.nan
    if tau is None and hyst is not None and rate > 0 and c_mean > 0:
        if hyst > 0:
            lag_bound = hysteresis_tau_bound(hyst / (2 * c_mean), rate, samples_per_s)
            bound = lag_bound if bound is None else min(bound, lag_bound)
            tau_info["how"] += ("; bounded by the hysteresis (as if all of it were lag, the PWM held "
                                "between readings)")
        else:
            tau_info["how"] += ("; the hysteresis has the opposite sign to a lag (down below up: the battery "
                                "sagging or the motor warming), so it bounds nothing")
    tau_info["tau_upper_s"] = bound


def _lag_and_bias(out: dict[str, Any], tau_info: dict[str, Any], rate: float, shape: float,
                  window: tuple[float, float], resid_tol: float) -> None:
    """The ramp's lag and the bias it puts in c_T into `out`; RampTooFast past the tolerance."""
    lo, hi = window
    tau = tau_info.get("tau_s")
    bound = tau_info["tau_upper_s"]
    used = tau if tau is not None else bound
    if used is not None and rate > 0:
        lag = rate * used
        bias = lag * shape
        out.update({"lag_us": lag, "c_T_bias_rel_per_direction": bias,
                    "lag_is": "known" if tau is not None else "an upper bound"})
        if tau is not None and bias > resid_tol:
            raise RampTooFast(
                f"the ramp is too fast for a quasi-static reading: {rate:.3g} us/s x motor tau {tau:.3g} s "
                f"({tau_info['how']}) = {lag:.3g} us of lag, a {100 * bias:.1f} % bias in c_T per direction "
                f"over [{lo:g}, {hi:g}] us (tolerance {100 * resid_tol:g} %): ramp slower than "
                f"{resid_tol / (tau * shape):.3g} us/s, or fit a step test")
        split = abs(out.get("c_T_down_minus_up_rel", 0.0))
        if tau is None and bias > resid_tol and split > 2 * resid_tol:
            raise RampTooFast(
                f"the ramp looks too fast for a quasi-static reading: at {rate:.3g} us/s the up and down "
                f"ramps' c_T differ by {100 * split:.1f} % with the down ramp above (a lag's sign); if all "
                f"of it is lag, motor tau <= {used:.3g} s, {lag:.3g} us of lag, a {100 * bias:.1f} % bias in "
                f"c_T per direction over [{lo:g}, {hi:g}] us (tolerance {100 * resid_tol:g} %): give "
                f"--motor-tau if it is less, ramp slower, or fit a step test")
        out["quasi_static"] = bias <= resid_tol
    else:
        out["quasi_static"] = None
        out["lag_us"] = None
