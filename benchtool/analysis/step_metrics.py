"""Step segmentation and step-response metrics, relative to each step's own start and end.

Definitions (MATLAB's `stepinfo(y, t, yfinal, yinit)`, which measures from the step's own start;
python-control's `step_info` measures from zero and so gets a -45 -> +45 step wrong):

- the step starts at t0 (the first reference sample at the new value) with the response at y_init = y(t0)
  (linearly interpolated) and ends at y_final = the new reference value; dy = y_final - y_init;
- the normalised response u(t) = (y(t) - y_init) / dy goes from 0 to 1 in either direction;
- rise time: from the last upward crossing of u = 0.1 before the first crossing of u = 0.9, to that crossing;
- settling time: from t0 to the time after which |y - y_final| stays within 2 % of |dy| (the band);
- overshoot: 100 * max(0, max u - 1) in % of |dy|; undershoot: 100 * max(0, -min u);
- peak time: from t0 to the maximum of u (refined between samples by a parabola); peak: y there;
- steady-state error: y_final - mean(y) over the last 10 % of the segment (at least one sample);
- IAE: the trapezoidal integral of |y_final - y| over the segment.

Crossing times are interpolated linearly between samples. A metric that cannot be measured is NaN and a
reason says why (never reached 90 %, never settled, entered the band only at the end, ...): never a wrong
number.
Pure numpy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

NAN = float("nan")


@dataclass
class StepMetrics:
    """Metrics of one step; times in s from the step instant t0, values in the caller's angle unit."""

    t0_s: float
    t_end_s: float
    ref_start: float  # the reference before the step
    ref_end: float  # the reference after the step (= y_final)
    y_init: float  # the response at t0
    step_size: float  # y_final - y_init (signed)
    rise_time_s: float = NAN
    rise_start_s: float = NAN  # from t0 to the 10 % crossing (where the rise time starts)
    settling_time_s: float = NAN
    overshoot_pct: float = NAN
    undershoot_pct: float = NAN
    peak_time_s: float = NAN
    peak: float = NAN
    ss_error: float = NAN
    iae: float = NAN  # unit * s
    n_samples: int = 0
    reasons: dict[str, str] = field(default_factory=dict)  # metric name -> why it is NaN / caveat

    @property
    def settled(self) -> bool:
        return math.isfinite(self.settling_time_s)

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["settled"] = self.settled
        return d


def _crossing_time(t: np.ndarray, u: np.ndarray, i: int, level: float) -> float:
    """Time at which u crosses `level` between samples i and i+1 (linear interpolation)."""
    u0, u1 = u[i], u[i + 1]
    if u1 == u0:
        return float(t[i + 1])
    frac = (level - u0) / (u1 - u0)
    frac = min(max(frac, 0.0), 1.0)
    return float(t[i] + frac * (t[i + 1] - t[i]))


def _refine_peak(t: np.ndarray, u: np.ndarray, k: int) -> tuple[float, float]:
    """The peak between samples: the vertex of the parabola through samples k-1, k, k+1 (when concave).

    Sampling at 50 Hz puts the sampled peak up to 10 ms off (about 1.5 % of a 0.7 s peak time); the vertex is
    exact for a locally quadratic response and never leaves [t[k-1], t[k+1]].
    """
    if k <= 0 or k >= len(t) - 1:
        return float(t[k]), float(u[k])
    x0, x1, x2 = t[k - 1] - t[k], 0.0, t[k + 1] - t[k]
    y0, y1, y2 = u[k - 1], u[k], u[k + 1]
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    if den == 0:
        return float(t[k]), float(u[k])
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    if not a < 0:
        return float(t[k]), float(u[k])
    xv = -b / (2 * a)
    if not x0 <= xv <= x2:
        return float(t[k]), float(u[k])
    uv = y1 + a * xv * xv + b * xv  # parabola a x^2 + b x + c with c = y1 (x1 = 0)
    return float(t[k] + xv), float(max(uv, y1))


def step_info(
    t: np.ndarray,
    y: np.ndarray,
    y_final: float,
    y_init: float | None = None,
    *,
    ref_start: float | None = None,
    settling_band: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    min_hold_samples: int = 3,
    min_hold_fraction: float = 0.02,
    tail_fraction: float = 0.1,
) -> StepMetrics:
    """Step metrics of the response (t, y) from t[0] (the step instant) to t[-1] (the end of the step).

    `y_init` defaults to y[0]. A response that enters the settling band with fewer than `min_hold_samples`
    samples, or less than `min_hold_fraction` of the segment's duration, left in the segment is reported as
    not settled: one cannot tell that it stays (a sustained oscillation sampled near a zero crossing would
    otherwise "settle" at the last sample).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError("t and y must be 1-D arrays of the same length")
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    t0 = float(t[0]) if len(t) else NAN
    y_init = float(y[0]) if (y_init is None and len(y)) else (NAN if y_init is None else float(y_init))
    m = StepMetrics(
        t0_s=t0,
        t_end_s=float(t[-1]) if len(t) else NAN,
        ref_start=NAN if ref_start is None else float(ref_start),
        ref_end=float(y_final),
        y_init=y_init,
        step_size=float(y_final) - y_init,
        n_samples=int(len(t)),
    )
    all_metrics = (
        "rise_time_s",
        "settling_time_s",
        "overshoot_pct",
        "undershoot_pct",
        "peak_time_s",
        "peak",
        "ss_error",
        "iae",
    )
    if len(t) < 3:
        for name in all_metrics:
            m.reasons[name] = f"only {len(t)} response samples in the step"
        return m
    dy = m.step_size
    if not math.isfinite(dy) or dy == 0.0:
        for name in all_metrics:
            m.reasons[name] = "the response already sits at the new reference (zero step size)"
        return m

    # Steady-state error and IAE: defined whatever the shape of the response.
    n_tail = max(1, int(round(tail_fraction * len(y))))
    m.ss_error = float(y_final - np.mean(y[-n_tail:]))
    m.iae = float(np.trapezoid(np.abs(y_final - y), t))

    u = (y - y_init) / dy
    k = _peak_and_overshoot(m, t, u)
    _rise_time(m, t, u, k, rise_limits)
    _settling_time(m, t, y, settling_band, min_hold_samples, min_hold_fraction)
    return m


def _peak_and_overshoot(m: StepMetrics, t: np.ndarray, u: np.ndarray) -> int:
    """Peak and overshoot in the direction of the step (u: the response as a fraction of the step); returns
    the index of the largest sample."""
    k = int(np.argmax(u))
    t_pk, u_pk = _refine_peak(t, u, k)
    m.peak_time_s = t_pk - m.t0_s
    m.peak = float(m.y_init + u_pk * m.step_size)
    m.overshoot_pct = float(100.0 * max(0.0, u_pk - 1.0))
    m.undershoot_pct = float(100.0 * max(0.0, -float(np.min(u))))
    return k


def _rise_time(m: StepMetrics, t: np.ndarray, u: np.ndarray, k: int, rise_limits: tuple[float, float]
               ) -> None:
    """Rise time from the last crossing of the low limit before the first reach of the high one."""
    lo, hi = rise_limits
    above_hi = np.nonzero(u >= hi)[0]
    if len(above_hi) == 0:
        m.reasons["rise_time_s"] = f"never reached {hi:.0%} of the step (max {100 * u[k]:.1f} %)"
        return
    j = int(above_hi[0])
    t_hi = float(t[0]) if j == 0 else _crossing_time(t, u, j - 1, hi)
    below_lo = np.nonzero(u[:j] < lo)[0]
    if len(below_lo) == 0:
        m.reasons["rise_time_s"] = f"the response started above {lo:.0%} of the step"
        return
    i = int(below_lo[-1])
    t_lo = _crossing_time(t, u, i, lo)
    m.rise_time_s = t_hi - t_lo
    m.rise_start_s = t_lo - m.t0_s


def _settling_time(m: StepMetrics, t: np.ndarray, y: np.ndarray, settling_band: float, min_hold_samples: int,
                   min_hold_fraction: float) -> None:
    """Settling time: the last sample outside the band, then the crossing into it (held long enough)."""
    y_final, t0 = m.ref_end, m.t0_s
    band = settling_band * abs(m.step_size)
    err = np.abs(y - y_final)
    outside = np.nonzero(err > band)[0]
    if len(outside) == 0:
        m.settling_time_s = 0.0
        return
    last = int(outside[-1])
    left = len(t) - 1 - last
    if left == 0:
        m.reasons["settling_time_s"] = (
            f"never settled: |error| {err[-1]:.3g} at the end of the step exceeds the "
            f"{settling_band:.0%} band ({band:.3g})"
        )
        return
    t_in = _crossing_time(t, err, last, band)
    held = float(t[-1] - t_in)
    if left < min_hold_samples or held < min_hold_fraction * float(t[-1] - t0):
        m.reasons["settling_time_s"] = (
            f"entered the {settling_band:.0%} band only {left} sample(s) ({held:.3g} s) before "
            "the end of the step: cannot tell that it settled"
        )
    else:
        m.settling_time_s = t_in - t0


# --- Segmentation ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepSegment:
    """A reference step: from hold value r0 to hold value r1 at t0, the new hold lasting until t_end."""

    index: int
    t0_s: float
    t_end_s: float
    r0: float
    r1: float

    @property
    def size(self) -> float:
        return self.r1 - self.r0


def _holds(t: np.ndarray, r: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """Maximal runs [i, j] of samples within `tol` of the run's first sample."""
    runs: list[tuple[int, int]] = []
    i = 0
    n = len(r)
    while i < n:
        j = i
        while j + 1 < n and abs(r[j + 1] - r[i]) <= tol:
            j += 1
        runs.append((i, j))
        i = j + 1
    return runs


def segment_steps(
    t: np.ndarray,
    ref: np.ndarray,
    *,
    min_step: float,
    tol: float,
    min_hold_s: float = 0.5,
    max_transition_s: float = 0.25,
    unit: str = "",
) -> tuple[list[StepSegment], str]:
    """Steps of a piecewise-constant reference, and a one-line note on what was (not) found.

    A step is a change of at least `min_step` between two holds (the reference within `tol` of its value for
    at least `min_hold_s`) with at most `max_transition_s` between the end of one and the start of the next.
    A continuously varying reference (a flight) has no holds and hence no steps. min_step/tol in ref's unit.
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(ref, dtype=float)
    keep = np.isfinite(t) & np.isfinite(r)
    t, r = t[keep], r[keep]
    if len(t) < 2:
        return [], f"the reference has {len(t)} sample(s)"
    holds = [(i, j) for i, j in _holds(t, r, tol) if t[j] - t[i] >= min_hold_s or j == len(t) - 1]
    # The last run may be short because the log stops; require at least two samples of it.
    holds = [(i, j) for i, j in holds if j > i]
    steps: list[StepSegment] = []
    for (i0, j0), (i1, j1) in zip(holds, holds[1:]):
        r0 = float(np.median(r[i0 : j0 + 1]))
        r1 = float(np.median(r[i1 : j1 + 1]))
        if abs(r1 - r0) < min_step:
            continue
        if t[i1] - t[j0] > max_transition_s + 1e-9:
            continue
        # The step instant: the first sample after the old hold (the reference echo's first changed sample).
        t0 = float(t[j0 + 1])
        steps.append(StepSegment(len(steps), t0, float(t[j1]), r0, r1))
    if steps:
        return (
            steps,
            f"{len(steps)} step(s) of at least {min_step:g}{unit} between holds of >= {min_hold_s:g} s",
        )
    spread = float(np.max(r) - np.min(r))
    if spread < min_step:
        return [], f"the reference never changes by {min_step:g}{unit} or more (spread {spread:.3g}{unit})"
    long_holds = sum(1 for i, j in holds if t[j] - t[i] >= min_hold_s)
    return [], (
        f"the reference varies (spread {spread:.3g}{unit}) but never steps between holds of at least "
        f"{min_hold_s:g} s ({long_holds} hold(s)): not a step log"
    )


def metrics_for_steps(
    t: np.ndarray, y: np.ndarray, steps: list[StepSegment], **kwargs: object
) -> list[StepMetrics]:
    """step_info for each segment: the response from t0 (interpolated) to the segment's end."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    out: list[StepMetrics] = []
    for s in steps:
        sel = (t > s.t0_s) & (t <= s.t_end_s)
        if len(t) >= 2 and t[0] <= s.t0_s <= t[-1]:
            y0 = float(np.interp(s.t0_s, t, y))
            ts = np.concatenate([[s.t0_s], t[sel]])
            ys = np.concatenate([[y0], y[sel]])
        else:
            ts, ys = t[sel], y[sel]
        out.append(step_info(ts, ys, s.r1, ref_start=s.r0, **kwargs))  # type: ignore[arg-type]
    return out
