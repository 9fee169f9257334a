"""The step response of a loop estimated from ordinary flight data, where no step was flown.

As ArduPilot's PID Review, PX4 Flight Review and PID-Analyzer do it: the measured value y (angle or rate) is
deconvolved by its target x over many overlapping windows, and the impulse responses are summed into step
responses and averaged. Unlike them, the numbers are printed, with their spread over the windows.

1. Resampling (`resample_pair`): each series is sorted, messages with the same stamp are averaged into one
   sample, then both are interpolated linearly onto one uniform grid at the slower series' median rate (so
   jittered stamps cost nothing), averaged down to at most ESTIMATE_HZ. A gap (a dropped log block: more than
   GAP_FACTOR median intervals without a sample in either series) splits the data into stretches; no window
   spans a gap.
2. Windows of WINDOW_S (2 s), half a window apart, within each stretch. A window whose target varies too
   little (standard deviation below MIN_EXCITATION) tells nothing about the loop and is left out: the result
   counts windows used and windows in total. Of more than MAX_WINDOWS excited windows (a flight of 10
   minutes and more), an evenly spread MAX_WINDOWS are deconvolved, and the rest counted as unsampled.
3. Per window, the impulse response h (RESPONSE_S long) solves the Wiener-regularised deconvolution
   min |y - h * x|^2 + lambda |h|^2, lambda = NSR x the window's input power: the Wiener solution for white
   noise and a white prior on h (Tikhonov). It is solved in the time domain, with the target's history
   before the window in the convolution, because the FFT form of the same filter on a tapered window
   (PID-Analyzer's) halves the overshoot of a known 9.5 % loop: the response inside a window depends on
   inputs before it. The normal equations are built in O(n) per lag by a recurrence along their diagonals,
   for all windows at once. The target's mean is taken from both signals; the step response is the running
   sum of h.
4. The mean of the windows' step responses and its spread (standard deviation per lag). Rise time (10-90 %
   of the final value), overshoot (% of the final value), settling time (into the +-5 % band for good: an
   estimate carries a ripple of a few %, on which a 2 % band would measure noise) and delay (time to 50 % of
   the final value, the textbook "delay time") of the mean response, by
   benchtool.analysis.step_metrics.step_info; the same numbers of each window (`window_metrics`, the same
   definitions for all windows at once, the peak taken at its sample) give the spread and the count of
   windows behind each. The final value is the mean over the last fifth of the response.
5. Nyquist: a loop whose bandwidth (0.35 / rise time) is not NYQUIST_MARGIN times below the Nyquist
   frequency of the log's rate cannot be measured from it; the numbers are withheld with the reason.

Pure numpy (+ step_info); no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from benchtool.analysis.step_metrics import step_info

WINDOW_S = 2.0
HOP_FRACTION = 0.5
RESPONSE_S = {"angle": 1.5, "rate": 0.5}
SETTLING_BAND = 0.05
NSR = 1.0e-3  # noise-to-signal power ratio of the Wiener regularisation
ESTIMATE_HZ = {"angle": 100.0, "rate": 200.0}  # the grid's highest rate: ample against loop bandwidths
BATCH = 256  # windows deconvolved at once
MAX_WINDOWS = 600  # deconvolved per loop and axis: the mean's error is then ~4 % of the windows' spread
GAP_FACTOR = 5.0
NYQUIST_MARGIN = 4.0  # Nyquist frequency / loop bandwidth needed
#: the least target variation (std over a window) that excites the loop: angles in rad, rates in rad/s
MIN_EXCITATION = {"rad": math.radians(1.0), "rad/s": math.radians(10.0)}
RELATIVE_EXCITATION = 0.05  # of the most excited window, where the unit is unknown
METRICS = ("rise_time_s", "overshoot_pct", "settling_time_s", "delay_s")
NAN = float("nan")


class ResampleError(ValueError):
    """Too little data to place two series on a common grid."""


@dataclass
class Segments:
    """Target and measured value on one uniform grid, in stretches without gaps."""

    fs_hz: float
    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  # (t, x, y) per stretch
    gaps: int = 0
    duplicates: int = 0
    rate_target_hz: float = NAN
    rate_actual_hz: float = NAN


@dataclass
class ResponseEstimate:
    loop: str  # "angle" or "rate"
    axis: str
    source: str
    fs_hz: float = NAN
    window_s: float = WINDOW_S
    windows_total: int = 0
    windows_used: int = 0
    windows_low_excitation: int = 0
    windows_unsampled: int = 0  # excited windows beyond MAX_WINDOWS, not deconvolved
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    mean: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    spread: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # std over windows
    final_value: float = NAN
    rise_time_s: float = NAN
    overshoot_pct: float = NAN
    settling_time_s: float = NAN
    delay_s: float = NAN
    #: metric -> {"std": spread over the windows, "windows": how many windows gave the metric}
    per_window: dict[str, dict[str, float]] = field(default_factory=dict)
    bandwidth_hz: float = NAN
    gaps: int = 0
    duplicates: int = 0
    reason: str | None = None
    metric_reasons: dict[str, str] = field(default_factory=dict)  # why a single number is NaN
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.reason is None

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {
            "source": self.source, "fs_hz": self.fs_hz, "window_s": self.window_s,
            "windows_used": self.windows_used, "windows_total": self.windows_total,
            "windows_low_excitation": self.windows_low_excitation,
            "windows_unsampled": self.windows_unsampled,
            "gaps": self.gaps,
            "duplicate_stamps": self.duplicates,
        }
        if self.reason is not None:
            d["reason"] = self.reason
        else:
            d.update({name: getattr(self, name) for name in METRICS})
            d.update({"final_value": self.final_value, "bandwidth_hz": self.bandwidth_hz,
                      "spread": self.per_window, "settling_band": SETTLING_BAND})
        if self.metric_reasons:
            d["reasons"] = dict(self.metric_reasons)
        if self.notes:
            d["notes"] = list(self.notes)
        return d


def _clean(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Sorted, finite, one sample per stamp (the mean of messages logged at the same time)."""
    t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
    keep = np.isfinite(t) & np.isfinite(v)
    t, v = t[keep], v[keep]
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    uniq, start, counts = np.unique(t, return_index=True, return_counts=True)
    if uniq.size == t.size:
        return t, v, 0
    sums = np.add.reduceat(v, start) if v.size else v
    return uniq, sums / counts, int(t.size - uniq.size)


def _median_dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else NAN


def resample_pair(t_x: np.ndarray, x: np.ndarray, t_y: np.ndarray, y: np.ndarray,
                  max_hz: float = 1000.0) -> Segments:
    """Target x and measured y on one uniform grid (see the module docstring, step 1)."""
    t_x, x, dup_x = _clean(t_x, x)
    t_y, y, dup_y = _clean(t_y, y)
    if t_x.size < 4 or t_y.size < 4:
        raise ResampleError(f"too few samples ({t_x.size} target, {t_y.size} measured)")
    dt_x, dt_y = _median_dt(t_x), _median_dt(t_y)
    fs = min(1.0 / dt_x, 1.0 / dt_y)
    # faster than needed: averaged over `k` samples, then every k-th kept (no aliasing of the fast log)
    k = max(1, int(math.ceil(fs / max_hz - 1e-9)))
    # stretches where both series have samples no further apart than GAP_FACTOR median intervals
    breaks: list[tuple[float, float]] = []
    for t, dt in ((t_x, dt_x), (t_y, dt_y)):
        d = np.diff(t)
        for i in np.flatnonzero(d > GAP_FACTOR * dt):
            breaks.append((float(t[i]), float(t[i + 1])))
    lo, hi = max(t_x[0], t_y[0]), min(t_x[-1], t_y[-1])
    spans: list[tuple[float, float]] = []
    start = lo
    for a, b in sorted(breaks):
        if a > start:
            spans.append((start, min(a, hi)))
        start = max(start, b)
    if start < hi:
        spans.append((start, hi))
    pieces = []
    for a, b in spans:
        grid = a + np.arange(int(math.floor((b - a) * fs)) + 1) / fs
        xs, ys = np.interp(grid, t_x, x), np.interp(grid, t_y, y)
        if k > 1:
            grid, xs, ys = (_mean_of(v, k) for v in (grid, xs, ys))
        if grid.size >= 4:
            pieces.append((grid, xs, ys))
    return Segments(fs / k, pieces, gaps=len(breaks), duplicates=dup_x + dup_y,
                    rate_target_hz=1.0 / dt_x, rate_actual_hz=1.0 / dt_y)


def _mean_of(v: np.ndarray, k: int) -> np.ndarray:
    n = v.size // k
    return v[: n * k].reshape(n, k).mean(axis=1)


def _pow2(n: int) -> int:
    return 1 << int(math.ceil(math.log2(max(n, 2))))


def window_steps(x: np.ndarray, y: np.ndarray, starts: np.ndarray, n: int, n_resp: int) -> np.ndarray:
    """The step responses (len(starts), n_resp) of y against x in the windows [s, s + n) (module docstring,
    step 3); each window also reads the n_resp - 1 target samples before it."""
    lags = np.arange(n_resp)
    # time-reversed, so that the regressor rows are xr[k : k + n_resp]: y_r[k] = sum_j h[j] xr[k + j]
    xh = x[starts[:, None] + np.arange(-(n_resp - 1), n)[None, :]]
    offset = xh.mean(axis=1, keepdims=True)
    xr = (xh - offset)[:, ::-1]
    yr = (y[starts[:, None] + np.arange(n)[None, :]] - offset)[:, ::-1]
    m = _pow2(xr.shape[1] + n_resp)
    fx = np.fft.rfft(xr, m)
    row = np.fft.irfft(np.conj(np.fft.rfft(xr[:, :n], m)) * fx, m)[:, :n_resp]  # G[0, d]
    rhs = np.fft.irfft(np.conj(np.fft.rfft(yr, m)) * fx, m)[:, :n_resp]
    # G[p + 1, q + 1] = G[p, q] + xr[n + p] xr[n + q] - xr[p] xr[q]: cumulative sums along each diagonal
    # laid out [window, lag d, step m] so that the running sum runs along contiguous memory
    pad = np.concatenate([xr, np.zeros((xr.shape[0], n_resp))], axis=1)
    view = np.lib.stride_tricks.sliding_window_view
    tail = view(pad[:, n:], n_resp - 1, axis=1)[:, :n_resp]  # [w, d, m] = pad[w, n + m + d], no copy
    head = view(pad, n_resp - 1, axis=1)[:, :n_resp]  # [w, d, m] = pad[w, m + d]
    ends = pad[:, None, n:n + n_resp - 1] * tail - pad[:, None, :n_resp - 1] * head
    cum = np.zeros((xr.shape[0], n_resp, n_resp))
    np.cumsum(ends, axis=2, out=cum[:, :, 1:])
    diag = np.abs(lags[None, :] - lags[:, None])
    low = np.minimum(lags[None, :], lags[:, None])
    gram = row[:, diag] + cum[:, diag, low]
    lam = NSR * np.trace(gram, axis1=1, axis2=2) / n_resp
    gram[:, lags, lags] += lam[:, None]
    h = np.linalg.solve(gram, rhs[..., None])[..., 0]
    return np.cumsum(h, axis=1)


def _one_or_none(x: np.ndarray, y: np.ndarray, s: int, n: int, n_resp: int) -> np.ndarray | None:
    try:
        return window_steps(x, y, np.array([s]), n, n_resp)
    except np.linalg.LinAlgError:
        return None


def _metrics(t: np.ndarray, step: np.ndarray) -> tuple[dict[str, float], float]:
    n_tail = max(1, step.size // 5)
    final = float(np.mean(step[-n_tail:]))
    if not (math.isfinite(final) and abs(final) > 1e-6):
        return {name: NAN for name in METRICS}, final
    m = step_info(t, step, final, 0.0, settling_band=SETTLING_BAND)
    u = step / final
    above = np.flatnonzero(u >= 0.5)
    delay = NAN
    if above.size and above[0] > 0:
        j = int(above[0])
        delay = float(t[j - 1] + (0.5 - u[j - 1]) / (u[j] - u[j - 1]) * (t[j] - t[j - 1]))
    return {"rise_time_s": m.rise_time_s, "overshoot_pct": m.overshoot_pct,
            "settling_time_s": m.settling_time_s, "delay_s": delay}, final


def _first_crossing(t: np.ndarray, u: np.ndarray, level: float) -> np.ndarray:
    """Per row of u, the interpolated time of the first sample at or above `level` (NaN: none, or at the
    first sample)."""
    above = u >= level
    j = np.argmax(above, axis=1)
    rows = np.arange(u.shape[0])
    ok = above[rows, j] & (j > 0)
    jj = np.maximum(j, 1)
    u0, u1 = u[rows, jj - 1], u[rows, jj]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.clip((level - u0) / (u1 - u0), 0.0, 1.0)
    out = t[jj - 1] + frac * (t[jj] - t[jj - 1])
    return np.where(ok, out, NAN)


def window_metrics(t: np.ndarray, steps: np.ndarray) -> dict[str, np.ndarray]:
    """Rise time, overshoot, settling time and delay of every row of `steps` (the definitions of
    `_metrics`, vectorised; the peak at its sample). NaN where a row does not give the number."""
    n_tail = max(1, steps.shape[1] // 5)
    final = steps[:, -n_tail:].mean(axis=1)
    good = np.isfinite(final) & (np.abs(final) > 1e-6)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = steps / np.where(good, final, np.nan)[:, None]
    t90 = _first_crossing(t, u, 0.9)
    # the rise starts at the last 10 % up-crossing before the 90 % one
    below = (u < 0.1) & (t[None, :] < np.nan_to_num(t90, nan=-1.0)[:, None])
    last_below = u.shape[1] - 1 - np.argmax(below[:, ::-1], axis=1)
    has_below = below.any(axis=1)
    rows = np.arange(u.shape[0])
    k = np.minimum(last_below, u.shape[1] - 2)
    u0, u1 = u[rows, k], u[rows, k + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        t10 = t[k] + np.clip((0.1 - u0) / (u1 - u0), 0.0, 1.0) * (t[k + 1] - t[k])
    rise = np.where(has_below & np.isfinite(t90), t90 - t10, NAN)
    overshoot = 100.0 * np.maximum(0.0, np.max(u, axis=1) - 1.0)
    err = np.abs(u - 1.0)
    outside = err > SETTLING_BAND
    last_out = u.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1)
    never = ~outside.any(axis=1)
    kk = np.minimum(last_out, u.shape[1] - 2)
    e0, e1 = err[rows, kk], err[rows, kk + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        t_in = t[kk] + np.clip((e0 - SETTLING_BAND) / (e0 - e1), 0.0, 1.0) * (t[kk + 1] - t[kk])
    settled = never | (last_out < u.shape[1] - 3)  # entered the band with samples to spare
    settling = np.where(never, 0.0, np.where(settled, t_in, NAN))
    nan = ~good
    return {name: np.where(nan, NAN, v) for name, v in (
        ("rise_time_s", rise), ("overshoot_pct", overshoot), ("settling_time_s", settling),
        ("delay_s", _first_crossing(t, u, 0.5)))}


def estimate_response(t_target: np.ndarray, target: np.ndarray, t_actual: np.ndarray, actual: np.ndarray, *,
                      loop: str = "angle", axis: str = "roll", source: str = "", unit: str = "rad",
                      window_s: float = WINDOW_S, response_s: float | None = None,
                      min_excitation: float | None = None) -> ResponseEstimate:
    """The step response of `actual` against `target` (module docstring); `reason` says why where none."""
    est = ResponseEstimate(loop=loop, axis=axis, source=source, window_s=window_s)
    try:
        seg = resample_pair(t_target, target, t_actual, actual, ESTIMATE_HZ.get(loop, 200.0))
    except ResampleError as exc:
        est.reason = str(exc)
        return est
    est.fs_hz, est.gaps, est.duplicates = seg.fs_hz, seg.gaps, seg.duplicates
    if seg.gaps:
        est.notes.append(f"{seg.gaps} gap(s) in the log: no window spans one")
    if seg.duplicates:
        est.notes.append(f"{seg.duplicates} message(s) with a repeated time stamp averaged")
    n_win = int(round(window_s * seg.fs_hz))
    n_resp = int(round((response_s or RESPONSE_S.get(loop, 1.0)) * seg.fs_hz))
    if n_win < 8 or n_resp < 4:
        est.reason = f"{seg.fs_hz:.3g} Hz is too slow for {window_s:g} s windows"
        return est
    used = _excited_windows(est, seg, n_win, n_resp, unit, min_excitation)
    if not used:
        return est
    chunks = _deconvolve(seg, used, n_win, n_resp)
    if not chunks:
        est.reason = "the deconvolution is singular in every window"
        return est
    t, values = _mean_step(est, chunks, n_resp, seg.fs_hz, len(used))
    _judge_metrics(est, t, values, seg.fs_hz)
    return est


def _excited_windows(est: ResponseEstimate, seg: Segments, n_win: int, n_resp: int, unit: str,
                     min_excitation: float | None) -> list[tuple[int, int]]:
    """The windows (piece, start) with enough excitation, at most MAX_WINDOWS of them; counts them into
    `est`, and sets its reason when there are none."""
    hop = max(1, int(round(n_win * HOP_FRACTION)))
    # a window needs n_resp - 1 target samples before it (the inputs its first outputs answer)
    windows = [(k, s) for k, (_, x, _) in enumerate(seg.pieces)
               for s in range(n_resp - 1, x.size - n_win + 1, hop)]
    est.windows_total = len(windows)
    if not windows:
        longest = max((p[0][-1] - p[0][0] for p in seg.pieces), default=0.0)
        need = est.window_s + (n_resp - 1) / seg.fs_hz
        est.reason = f"no {need:.3g} s stretch without a gap (longest {longest:.3g} s)"
        return []
    excitation = np.array([float(np.std(seg.pieces[k][1][s:s + n_win])) for k, s in windows])
    floor = min_excitation if min_excitation is not None else MIN_EXCITATION.get(unit)
    if floor is None:
        floor = RELATIVE_EXCITATION * float(excitation.max())
    used = [w for w, e in zip(windows, excitation) if e >= floor and e > 0]
    est.windows_low_excitation = est.windows_total - len(used)
    if len(used) > MAX_WINDOWS:  # a long flight: an evenly spread subset says as much, in a fraction of the
        # time
        est.windows_unsampled = len(used) - MAX_WINDOWS
        est.notes.append(f"{MAX_WINDOWS} of the {len(used)} excited windows deconvolved, evenly spread")
        used = [used[i] for i in np.linspace(0, len(used) - 1, MAX_WINDOWS).round().astype(int)]
    est.windows_used = len(used)
    if not used:
        shown = f"{math.degrees(floor):.3g} {unit.replace('rad', 'deg')}" if unit.startswith("rad") \
            else f"{floor:.3g} {unit}"
        est.reason = f"all {est.windows_total} windows have too little excitation (target std below {shown})"
    return used


def _deconvolve(seg: Segments, used: list[tuple[int, int]], n_win: int, n_resp: int) -> list[np.ndarray]:
    """Each used window's step response, in batches (a singular batch one window at a time)."""
    chunks = []
    for k, (_, x, y) in enumerate(seg.pieces):
        starts = np.array([s for kk, s in used if kk == k], dtype=np.int64)
        for b in range(0, starts.size, BATCH):
            try:
                chunks.append(window_steps(x, y, starts[b:b + BATCH], n_win, n_resp))
            except np.linalg.LinAlgError:  # a batch with a degenerate window: one at a time
                chunks += [_one_or_none(x, y, s, n_win, n_resp) for s in starts[b:b + BATCH]]
    return [c for c in chunks if c is not None]


def _mean_step(est: ResponseEstimate, chunks: list[np.ndarray], n_resp: int, fs_hz: float, n_used: int
               ) -> tuple[np.ndarray, dict[str, float]]:
    """The windows' mean step and its spread into `est`, with each metric's spread over the windows;
    returns the time axis and the mean step's metrics."""
    # lag k answers an input that changed between samples -1 and 0: on average dt / 2 before sample 0
    steps = np.concatenate([np.zeros((sum(c.shape[0] for c in chunks), 1)), np.concatenate(chunks)], axis=1)
    t = np.concatenate([[0.0], (np.arange(n_resp) + 0.5) / fs_hz])
    est.t_s, est.mean = t, steps.mean(axis=0)
    est.spread = steps.std(axis=0, ddof=1) if n_used > 1 else np.zeros(t.size)
    values, est.final_value = _metrics(t, est.mean)
    per = window_metrics(t, steps)
    for name in METRICS:
        vals = per[name]
        ok = np.isfinite(vals)
        est.per_window[name] = {"std": float(np.std(vals[ok], ddof=1)) if ok.sum() > 1 else NAN,
                                "windows": int(ok.sum())}
    return t, values


def _judge_metrics(est: ResponseEstimate, t: np.ndarray, values: dict[str, float], fs_hz: float) -> None:
    """The mean step's metrics into `est`, or its reason: no rise, or a log too slow for the loop's
    bandwidth (Nyquist)."""
    tr = values["rise_time_s"]
    if not math.isfinite(tr) or tr <= 0:
        est.reason = "the estimated response never rises from 10 % to 90 % of its final value"
        return
    est.bandwidth_hz = 0.35 / tr
    nyquist = fs_hz / 2.0
    if nyquist < NYQUIST_MARGIN * est.bandwidth_hz:
        est.reason = (f"log rate too low: {fs_hz:.3g} Hz (Nyquist {nyquist:.3g} Hz) against a loop "
                      f"bandwidth of about {est.bandwidth_hz:.3g} Hz (0.35 / rise time); the numbers need "
                      f"at least {2 * NYQUIST_MARGIN * est.bandwidth_hz:.3g} Hz")
        return
    why = {"settling_time_s": f"the mean response does not stay within the {SETTLING_BAND:.0%} band before "
                              f"the end of its {t[-1]:.3g} s",
           "delay_s": "the mean response is at 50 % already at its first sample",
           "overshoot_pct": "no final value"}
    for name in METRICS:
        setattr(est, name, values[name])
        if not math.isfinite(values[name]):
            est.metric_reasons[name] = why.get(name, "not measurable on the mean response")
