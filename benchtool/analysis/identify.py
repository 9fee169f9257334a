"""Roll inertia J and bearing friction of the one-axis stand, identified from a step log by least squares.

The model (one axis, roll angle th, rate w, applied torque tau):

    J w' = tau - b w - c sgn(w) - k sin(th) + tau_0

b viscous (N m s/rad), optionally c Coulomb (N m), k a centre-of-mass (gravity) term m g l (N m), tau_0 a
constant torque offset (N m; unequal motors at the hover pulse width make one). Rather than differentiate a
noisy rate, the equation is integrated over consecutive non-overlapping windows [a, b]:

    int_a^b tau dt = J (w_b - w_a) + b (th_b - th_a) + c int sgn(w) dt + k int sin(th) dt - tau_0 (b - a)

which is linear in the parameters, needs w only at window ends, and uses th for the viscous term (int w = dth
exactly). Each equation is divided by its window length so residuals are mean torques (N m). Non-overlapping
windows keep the residuals close to independent, so the ordinary least-squares covariance gives honest 95 %
intervals (Student t). The torque may pass through a first-order motor lag (`lag_s`, or estimated by the
smallest residual when `lag_s=None`); the lag is then integrated exactly for a torque held between samples.

J is identifiable only relative to the torque's scale: a torque computed from PWM with a c_T that is 5 % high
gives a J 5 % high. Use a calibrated c_T (at the log's battery voltage, see `torque_from_pwm`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal, stats

MODEL = "J w' = tau - b w - c sgn(w) - k sin(roll) + tau_0 (windowed integral least squares)"
PARAM_NAMES = ("J_kg_m2", "viscous_Nm_s_rad", "coulomb_Nm", "gravity_Nm", "bias_Nm")


@dataclass(frozen=True)
class IdentificationResult:
    J_kg_m2: float
    viscous_Nm_s_rad: float
    coulomb_Nm: float | None  # None when not fitted
    gravity_Nm: float | None  # k of k sin(roll): m g l, > 0 for a centre of mass below the axis
    bias_Nm: float | None  # tau_0, a constant torque added to the measured one
    ci95: dict[str, tuple[float, float]]  # per fitted parameter
    residual_rms_Nm: float  # RMS of the window-mean torque residuals
    n: int  # attitude samples used
    n_windows: int  # equations
    window_s: float
    lag_s: float  # first-order lag applied to the torque (fixed or estimated)
    lag_estimated: bool
    t_range_s: tuple[float, float]
    notes: list[str] = field(default_factory=list)

    @property
    def params(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in PARAM_NAMES if getattr(self, k) is not None}

    def to_dict(self) -> dict[str, Any]:
        return {"J_kg_m2": self.J_kg_m2, "viscous_Nm_s_rad": self.viscous_Nm_s_rad,
                "coulomb_Nm": self.coulomb_Nm, "gravity_Nm": self.gravity_Nm, "bias_Nm": self.bias_Nm,
                "ci95": {k: list(v) for k, v in self.ci95.items()}, "residual_rms_Nm": self.residual_rms_Nm,
                "n": self.n, "n_windows": self.n_windows, "window_s": self.window_s, "lag_s": self.lag_s,
                "lag_estimated": self.lag_estimated, "t_range_s": list(self.t_range_s), "notes": self.notes,
                "model": MODEL}


# --- torque ------------------------------------------------------------------------------------------------
def torque_from_pwm(pwm_plus_us: Sequence[float], pwm_minus_us: Sequence[float],
                    c_T_N_per_us: float | np.ndarray, arm_d_m: float) -> np.ndarray:
    """Roll torque of the stand's two motors, tau = d c_T (u_plus - u_minus) (the mixer (2.11): motor 3 is
    u_plus, motor 4 u_minus). The 1000 us offset cancels. `c_T_N_per_us` may be an array (per sample, e.g.
    at each sample's battery voltage)."""
    a = np.asarray(pwm_plus_us, dtype=float)
    b = np.asarray(pwm_minus_us, dtype=float)
    return arm_d_m * np.asarray(c_T_N_per_us, dtype=float) * (a - b)


def lagged_torque_integral(tau_t_s: np.ndarray, tau_Nm: np.ndarray, query_t_s: np.ndarray,
                           lag_s: float) -> np.ndarray:
    """int_{t0}^{t} y dt at each query time, where y is tau held between its samples (zero-order hold)
    passed through a first-order lag y' = (tau - y)/lag starting at y(t0) = tau_0. lag 0 = no lag."""
    t = np.asarray(tau_t_s, dtype=float)
    u = np.asarray(tau_Nm, dtype=float)
    dt = np.diff(t)
    y = np.empty_like(u)  # lag output at each sample time
    y[0] = u[0]
    if lag_s > 0:
        decay = np.exp(-dt / lag_s)
        # a linear recursion with varying steps; plain floats keep it fast (the lag search runs it 31 times)
        out, prev = [float(u[0])], float(u[0])
        for uk, dk in zip(u[:-1].tolist(), decay.tolist()):
            prev = uk + (prev - uk) * dk
            out.append(prev)
        y = np.asarray(out)
        seg = u[:-1] * dt + (y[:-1] - u[:-1]) * lag_s * (1.0 - decay)
    else:
        y[:] = u
        seg = u[:-1] * dt
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.asarray(query_t_s, dtype=float)
    k = np.clip(np.searchsorted(t, q, side="right") - 1, 0, len(t) - 1)
    s = np.clip(q - t[k], 0.0, None)
    part = u[k] * s
    if lag_s > 0:
        part = part + (y[k] - u[k]) * lag_s * (1.0 - np.exp(-s / lag_s))
    return cum[k] + part


def _cumtrapz(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def rate_from_roll(t_s: np.ndarray, roll_rad: np.ndarray, window: int = 7) -> np.ndarray:
    """Roll rate from roll by a Savitzky-Golay derivative (quadratic, `window` samples) on the mean step."""
    dt = float(np.median(np.diff(t_s)))
    window = max(5, window | 1)
    if len(t_s) < window:
        return np.gradient(roll_rad, t_s)
    return signal.savgol_filter(roll_rad, window, 2, deriv=1, delta=dt)


# --- the fit -----------------------------------------------------------------------------------------------
def _moving_windows(t: np.ndarray, moving: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Start and end sample indices of windows about window_s long that lie wholly inside runs of moving
    samples. A window that includes a stop, or rest, would need the static friction torque there, which can
    be anything in [-c, c]; kept, it would teach the bias and gravity terms the stiction."""
    starts, ends = [], []
    n = len(t)
    i = 0
    while i < n:
        if not moving[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and moving[j + 1]:
            j += 1
        a = i  # the run is [i, j]
        for k in range(i + 1, j + 1):
            if t[k] - t[a] >= window_s - 1e-9:
                starts.append(a)
                ends.append(k)
                a = k
        i = j + 1
    return np.asarray(starts, dtype=int), np.asarray(ends, dtype=int)


def _design(t, roll, rate, tau_t, tau, lag_s, window_s, coulomb, gravity, bias, deadband):
    # a smoothed rate with a dead band decides "moving": a stand held by stiction has zero rate, and
    # measurement noise would otherwise draw its sign at random there
    smooth = signal.savgol_filter(rate, 7, 2) if len(rate) >= 7 else rate
    moving = np.abs(smooth) > deadband
    a, b = _moving_windows(t, moving, window_s)
    n_par = 2 + coulomb + gravity + bias
    if len(a) <= n_par:
        raise ValueError(f"only {len(a)} windows of {window_s:g} s in which the stand keeps moving: "
                         "too little motion to fit")
    length = t[b] - t[a]
    tau_int = lagged_torque_integral(tau_t, tau, t, lag_s)
    y = (tau_int[b] - tau_int[a]) / length
    cols = [(rate[b] - rate[a]) / length, (roll[b] - roll[a]) / length]
    names = ["J_kg_m2", "viscous_Nm_s_rad"]
    if coulomb:
        sgn = _cumtrapz(t, np.sign(smooth))
        cols.append((sgn[b] - sgn[a]) / length)
        names.append("coulomb_Nm")
    if gravity:
        sin_int = _cumtrapz(t, np.sin(roll))
        cols.append((sin_int[b] - sin_int[a]) / length)
        names.append("gravity_Nm")
    if bias:
        cols.append(-np.ones_like(length))
        names.append("bias_Nm")
    return np.column_stack(cols), y, names


class RankDeficient(ValueError):
    """The regressors are linearly dependent on the selected data."""


def _solve(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int, int]:
    scale = np.sqrt((X**2).sum(axis=0))
    if np.any(scale == 0):
        raise ValueError("a regressor is identically zero: no excitation for it in the selected data")
    Xs = X / scale
    coef_s, _, rank, _ = np.linalg.lstsq(Xs, y, rcond=None)
    if rank < X.shape[1]:
        raise RankDeficient("the data do not separate the parameters (rank deficient): more excitation")
    coef = coef_s / scale
    resid = y - X @ coef
    dof = max(len(y) - X.shape[1], 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(Xs.T @ Xs) / np.outer(scale, scale)
    return coef, cov, float(np.sqrt(np.mean(resid**2))), dof, len(y)


def identify_one_axis(t_s: Sequence[float], roll_rad: Sequence[float], tau_Nm: Sequence[float], *,
                      rate_rad_s: Sequence[float] | None = None, tau_t_s: Sequence[float] | None = None,
                      coulomb: bool = True, gravity: bool = False, bias: bool = True,
                      window_s: float = 0.2, lag_s: float | None = None, max_lag_s: float = 0.15,
                      t_range_s: tuple[float, float] | None = None,
                      rate_deadband_rad_s: float = 0.05,
                      smooth_rate_samples: int = 5) -> IdentificationResult:
    """Fit J and friction to one axis of attitude and torque.

    t_s, roll_rad (and rate_rad_s if measured, else differentiated from roll) are the attitude samples;
    tau_Nm is the torque, held from each of its samples to the next, at tau_t_s (default t_s). lag_s=None
    estimates a first-order lag from torque to motion by the smallest residual over [0, max_lag_s] (the
    default; a float fixes it). Viscous friction is always fitted; Coulomb friction and a torque offset by
    default (dropped, with a note, when the data cannot separate them), a gravity term on request.
    t_range_s limits the attitude samples used (the torque before it still feeds the lag). A measured rate is
    smoothed over `smooth_rate_samples` (Savitzky-Golay, 0 = off); Coulomb friction uses sgn(rate) with a
    dead band of `rate_deadband_rad_s` (stiction holds a stand at exactly zero rate)."""
    t, roll, tau, tau_t = _checked_series(t_s, roll_rad, tau_Nm, tau_t_s)
    rate, notes = _rate_series(t, roll, rate_rad_s, smooth_rate_samples)
    if t_range_s is not None:
        keep = (t >= t_range_s[0]) & (t <= t_range_s[1])
        t, roll, rate = t[keep], roll[keep], rate[keep]
        if len(t) < 10:
            raise ValueError(f"only {len(t)} samples in the selected time range")
    # the torque must cover the attitude span, and the lag's unknown initial state must have died out
    # (5 time constants) before the first window
    settle = 5.0 * (max_lag_s if lag_s is None else lag_s)
    held = 2.0 * float(np.median(np.diff(tau_t)))  # the last torque sample is held about one interval
    inside = (t >= tau_t[0] + settle) & (t <= tau_t[-1] + held)
    t, roll, rate = t[inside], roll[inside], rate[inside]
    if len(t) < 10:
        raise ValueError("the torque and attitude samples hardly overlap in time")
    terms = {"coulomb": coulomb, "gravity": gravity, "bias": bias}

    def fit(lag: float):
        opts = (window_s, terms["coulomb"], terms["gravity"], terms["bias"], rate_deadband_rad_s)
        X, y, names = _design(t, roll, rate, tau_t, tau, lag, *opts)
        return (*_solve(X, y), names)

    _drop_inseparable_terms(fit, terms, 0.0 if lag_s is None else float(lag_s), notes)
    estimated = lag_s is None
    lag = _best_lag(fit, max_lag_s, notes) if estimated else float(lag_s)
    coef, cov, rms_final, dof, n_eq, names = fit(lag)
    tq = float(stats.t.ppf(0.975, dof))
    half = tq * np.sqrt(np.diag(cov))
    values = dict(zip(names, coef))
    ci = {n: (float(v - h), float(v + h)) for n, v, h in zip(names, coef, half)}
    if values["J_kg_m2"] <= 0:
        notes.append("J came out non-positive: the torque sign or the axis is probably wrong")
    if estimated:
        notes.append("the intervals do not include the uncertainty of the estimated lag")
    return IdentificationResult(
        J_kg_m2=float(values["J_kg_m2"]), viscous_Nm_s_rad=float(values["viscous_Nm_s_rad"]),
        coulomb_Nm=_opt(values, "coulomb_Nm"), gravity_Nm=_opt(values, "gravity_Nm"),
        bias_Nm=_opt(values, "bias_Nm"), ci95=ci, residual_rms_Nm=rms_final, n=len(t),
        n_windows=n_eq, window_s=window_s, lag_s=lag,
        lag_estimated=estimated, t_range_s=(float(t[0]), float(t[-1])), notes=notes)


def _checked_series(t_s: Sequence[float], roll_rad: Sequence[float], tau_Nm: Sequence[float],
                    tau_t_s: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, unwrapped roll, torque, torque times) as arrays; ValueError on a shape, a length, an order or a
    non-finite value that cannot be identified."""
    t = np.asarray(t_s, dtype=float)
    roll = np.unwrap(np.asarray(roll_rad, dtype=float))
    tau = np.asarray(tau_Nm, dtype=float)
    tau_t = t if tau_t_s is None else np.asarray(tau_t_s, dtype=float)
    if t.ndim != 1 or roll.shape != t.shape:
        raise ValueError("t_s and roll_rad must be 1-D and the same length")
    if tau.shape != tau_t.shape:
        raise ValueError("tau_Nm and its times must be the same length")
    if len(t) < 10 or len(tau) < 2:
        raise ValueError(f"too few samples ({len(t)} attitude, {len(tau)} torque)")
    if np.any(np.diff(t) <= 0) or np.any(np.diff(tau_t) < 0):
        raise ValueError("times must increase")
    for name, arr in (("roll", roll), ("torque", tau)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite values")
    return t, roll, tau, tau_t


def _rate_series(t: np.ndarray, roll: np.ndarray, rate_rad_s: Sequence[float] | None,
                 smooth_rate_samples: int) -> tuple[np.ndarray, list[str]]:
    """The rate (measured and smoothed, or differentiated from roll) and the notes that say which."""
    if rate_rad_s is None:
        return rate_from_roll(t, roll), ["rate differentiated from roll (Savitzky-Golay)"]
    rate = np.asarray(rate_rad_s, dtype=float)
    if rate.shape != t.shape or not np.all(np.isfinite(rate)):
        raise ValueError("rate_rad_s must be finite and as long as t_s")
    if smooth_rate_samples >= 5 and len(rate) >= smooth_rate_samples:
        # a symmetric (phase-free) smoothing of the measured rate: its noise at the window ends is an
        # error in a regressor, which biases J low by (noise variance / signal variance)
        rate = signal.savgol_filter(rate, smooth_rate_samples | 1, 2)
    return rate, []


def _drop_inseparable_terms(fit: Callable[[float], tuple], terms: dict[str, bool], lag: float,
                            notes: list[str]) -> None:
    """Drop (in `terms`, with a note) each term the data cannot separate (one step: sgn(w) is the constant
    bias) until the fit at `lag` has full rank; RankDeficient when even J and viscous friction have not."""
    while True:
        try:
            fit(lag)
            return
        except RankDeficient:
            drop = next((k for k in ("bias", "gravity", "coulomb") if terms[k]), None)
            if drop is None:
                raise
            terms[drop] = False
            notes.append(f"the {drop} term was dropped: the data do not separate it from the others")


def _best_lag(fit: Callable[[float], tuple], max_lag_s: float, notes: list[str]) -> float:
    """The lag of the smallest residual on a grid over [0, max_lag_s], refined by a parabola."""
    grid = np.linspace(0.0, max_lag_s, 31)
    rms = np.array([fit(float(g))[2] for g in grid])
    i = int(np.argmin(rms))
    lag = float(grid[i])
    if 0 < i < len(grid) - 1:  # parabola through the three best points
        r0, r1, r2 = rms[i - 1], rms[i], rms[i + 1]
        den = r0 - 2 * r1 + r2
        if den > 0:
            lag = float(grid[i] + 0.5 * (r0 - r2) / den * (grid[1] - grid[0]))
    elif i == len(grid) - 1:
        notes.append(f"estimated lag at the search limit {max_lag_s} s")
    return lag


def _opt(values: dict[str, float], key: str) -> float | None:
    return float(values[key]) if key in values else None



# --- from a log --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OneAxisSeries:
    """What the fit needs, pulled out of a log, on one clock (seconds)."""

    t_s: np.ndarray
    roll_rad: np.ndarray
    rate_rad_s: np.ndarray | None
    tau_t_s: np.ndarray
    tau_Nm: np.ndarray
    torque_source: str
    clock: str  # "board" (time_boot_ms / time_usec) or "host" (the log's timestamp column)


def _frame(log: Any, name: str):
    frame = log.messages.get(name) if hasattr(log, "messages") else None
    return frame if frame is not None and len(frame) else None


def _etc_rows(log: Any):
    from benchtool.protocols.board_contract import EVENT_MESSAGE, EVENT_NAME

    frame = _frame(log, EVENT_MESSAGE)
    if frame is None or "name" not in frame.columns:
        return None
    names = frame["name"].map(lambda v: v.decode(errors="replace") if isinstance(v, bytes) else str(v))
    rows = frame[names.str.rstrip("\x00") == EVENT_NAME]
    return rows if len(rows) else None


def one_axis_from_log(log: Any, *, torque: str = "auto", axis: str = "roll",
                      c_T_N_per_us: float | None = None, arm_d_m: float | None = None,
                      motors: tuple[int, int] = (3, 4),
                      c_T_per_volt: float | None = None, c_T_ref_voltage_V: float | None = None,
                      clock: str = "auto") -> OneAxisSeries:
    """Attitude and torque of one axis from a `benchtool.records.read_log` LogData.

    torque: "event" = the held torque the board reports in its ETC event (tau_x, board_contract.EVENT_FIELDS);
    "pwm" = d c_T (u_a - u_b) from SERVO_OUTPUT_RAW of `motors` (the mixer's motors 3 and 4 for roll), with
    c_T and d from the arguments or the log's ETC_CT / ETC_ARM_D; c_T may follow the battery voltage
    (SYS_STATUS) as c_T (1 + c_T_per_volt (V - c_T_ref_voltage_V)); "auto" = pwm when it can, else event.
    clock: "board" uses the board's own stamps (right for a plant run faster than real time), "host" the
    log's timestamp column; "auto" = board where every frame used has one."""
    if axis not in ("roll", "pitch"):
        raise ValueError(f"axis must be roll or pitch, got {axis!r}")
    if _frame(log, "ATTITUDE") is None and _frame(log, "ATT") is not None:
        log = _dataflash_as_mavlink(log)
    att = _frame(log, "ATTITUDE")
    if att is None:
        raise ValueError("the log has no ATTITUDE (tlog) or ATT (DataFlash) messages")
    servo = _frame(log, "SERVO_OUTPUT_RAW")
    etc = _etc_rows(log)
    params = dict(getattr(log, "params", {}) or {})
    c_T = c_T_N_per_us if c_T_N_per_us is not None else params.get("ETC_CT")
    arm = arm_d_m if arm_d_m is not None else params.get("ETC_ARM_D")
    cols = [f"servo{m}_raw" for m in motors]
    torque = _torque_kind(torque, servo, cols, c_T, arm, etc)
    tq_frame = servo if torque == "pwm" else etc
    board = "time_boot_ms" in att.columns and "time_usec" in tq_frame.columns
    if clock == "board" and not board:
        raise ValueError("the log lacks board time stamps (time_boot_ms / time_usec)")
    use_board = board if clock == "auto" else clock == "board"
    t_host = att["timestamp"].to_numpy(float)
    t_att = att["time_boot_ms"].to_numpy(float) / 1e3 if use_board else t_host

    def to_clock(host_t: np.ndarray, _host=t_host, _board=t_att) -> np.ndarray:
        """Host receive time -> the chosen clock via the ATTITUDE stamps (frames without board time)."""
        if not use_board:
            return host_t
        order = np.argsort(_host, kind="stable")
        return np.interp(host_t, _host[order], _board[order])

    if torque == "pwm":
        t_tau = servo["time_usec"].to_numpy(float) / 1e6 if use_board else servo["timestamp"].to_numpy(float)
        source = (f"d c_T (servo{motors[0]} - servo{motors[1]}), c_T = {float(c_T):.6g} N/us, "
                  f"d = {float(arm):g} m")
        tau = torque_from_pwm(servo[cols[0]], servo[cols[1]], float(c_T), float(arm))
        if axis == "pitch":
            source += " (pitch: check the motor pair's sign)"
    else:
        t_tau, tau, source = _event_torque(etc, axis, use_board, params.get("ETC_CT"), c_T,
                                           rescale=bool(c_T_per_volt or c_T_N_per_us is not None))
    if c_T_per_volt:
        tau, note = _voltage_scaled(log, tau, t_tau, c_T_per_volt, c_T_ref_voltage_V, to_clock)
        source += note
    # duplicates (a message logged twice) and out-of-order stamps would break the time integrals
    t_att, first = np.unique(t_att, return_index=True)
    order = np.argsort(t_tau, kind="stable")
    t_tau, tau = t_tau[order], np.asarray(tau, dtype=float)[order]
    t_tau, keep = np.unique(t_tau, return_index=True)
    tau = tau[keep]
    rate_col = "rollspeed" if axis == "roll" else "pitchspeed"
    rate = att[rate_col].to_numpy(float)[first] if rate_col in att.columns else None
    return OneAxisSeries(t_att, att[axis].to_numpy(float)[first], rate, t_tau, tau, source,
                         "board" if use_board else "host")


def _torque_kind(torque: str, servo: Any, cols: list[str], c_T: float | None, arm: float | None,
                 etc: Any) -> str:
    """"pwm" or "event": the torque asked for ("auto": pwm when the log gives all it needs), checked."""
    missing = None
    if servo is None:
        missing = "SERVO_OUTPUT_RAW"
    elif not all(c in servo.columns for c in cols):
        missing = ", ".join(cols)
    elif c_T is None:
        missing = "c_T (ETC_CT)"
    elif arm is None:
        missing = "d (ETC_ARM_D)"
    if torque == "auto":
        torque = "event" if missing else "pwm"
    if torque == "pwm" and missing:
        raise ValueError(f"a torque from PWM needs {missing}, which the log does not give")
    if torque == "event" and etc is None:
        raise ValueError("the log has no ETC event messages (DEBUG_FLOAT_ARRAY name ETC) to take torque from")
    if torque not in ("pwm", "event"):
        raise ValueError(f"torque must be auto, pwm or event, got {torque!r}")
    return torque


def _event_torque(etc: Any, axis: str, use_board: bool, board_ct: float | None, c_T: float | None, *,
                  rescale: bool) -> tuple[np.ndarray, np.ndarray, str]:
    """(time, torque, its source) of the held torque in the ETC events; with `rescale`, from the board's
    ETC_CT to `c_T` (the board computed the torque with its own)."""
    from benchtool.protocols.board_contract import EVENT_INDEX

    key = f"data[{EVENT_INDEX['tau_x' if axis == 'roll' else 'tau_y']}]"
    t_tau = etc["time_usec"].to_numpy(float) / 1e6 if use_board else etc["timestamp"].to_numpy(float)
    tau = etc[key].to_numpy(float)
    source = f"held torque {'tau_x' if axis == 'roll' else 'tau_y'} of the ETC event"
    if rescale:
        if board_ct is None:
            raise ValueError("rescaling the event torque to a calibrated c_T needs ETC_CT in the log")
        tau = tau * (float(c_T) / float(board_ct))
        source += f" x c_T {float(c_T):.6g} / ETC_CT {float(board_ct):.6g}"
    return t_tau, tau, source


@dataclass
class _Messages:
    messages: dict[str, Any]
    params: dict[str, float]


def _dataflash_as_mavlink(log: Any) -> _Messages:
    """An ArduPilot DataFlash log's ATT (degrees), IMU (rad/s), RCOU and BAT as the MAVLink frames the
    extraction reads; a DataFlash timestamp is already boot time, so it serves as both clocks."""
    import pandas as pd

    att = log.messages["ATT"]
    t = att["timestamp"].to_numpy(float)
    frames: dict[str, Any] = {}
    a = pd.DataFrame({"timestamp": t, "time_boot_ms": t * 1e3,
                      "roll": np.radians(att["Roll"].to_numpy(float)),
                      "pitch": np.radians(att["Pitch"].to_numpy(float))})
    imu = _frame(log, "IMU")
    if imu is not None and {"GyrX", "GyrY"} <= set(imu.columns):
        ti = imu["timestamp"].to_numpy(float)
        a["rollspeed"] = np.interp(t, ti, imu["GyrX"].to_numpy(float))
        a["pitchspeed"] = np.interp(t, ti, imu["GyrY"].to_numpy(float))
    frames["ATTITUDE"] = a
    rcou = _frame(log, "RCOU")
    if rcou is not None:
        tr = rcou["timestamp"].to_numpy(float)
        servo = {"timestamp": tr, "time_usec": tr * 1e6}
        servo.update({f"servo{k}_raw": rcou[f"C{k}"].to_numpy(float)
                      for k in range(1, 15) if f"C{k}" in rcou})
        frames["SERVO_OUTPUT_RAW"] = pd.DataFrame(servo)
    bat = _frame(log, "BAT")
    if bat is not None and "Volt" in bat.columns:
        frames["SYS_STATUS"] = pd.DataFrame({"timestamp": bat["timestamp"].to_numpy(float),
                                             "voltage_battery": bat["Volt"].to_numpy(float) * 1000.0})
    return _Messages(frames, dict(getattr(log, "params", {}) or {}))


def _voltage_scaled(log, tau, t_tau, per_volt, ref_V, to_clock) -> tuple[np.ndarray, str]:
    """tau x (1 + per_volt (V - ref_V)), V the battery voltage (SYS_STATUS) interpolated to each sample."""
    sys_status = _frame(log, "SYS_STATUS")
    if sys_status is None or ref_V is None:
        raise ValueError("c_T per volt needs SYS_STATUS voltages in the log and a reference voltage")
    volts = sys_status["voltage_battery"].to_numpy(float) / 1000.0
    v_at = np.interp(t_tau, to_clock(sys_status["timestamp"].to_numpy(float)), volts)
    factor = 1.0 + per_volt * (v_at - ref_V)
    return tau * factor, (f" x (1 + {per_volt:g}/V (V - {ref_V:g} V)), V {v_at.min():.2f}-{v_at.max():.2f} V")


def identify_log(log: Any, *, torque: str = "auto", axis: str = "roll", c_T_N_per_us: float | None = None,
                 arm_d_m: float | None = None, motors: tuple[int, int] = (3, 4),
                 c_T_per_volt: float | None = None, c_T_ref_voltage_V: float | None = None,
                 clock: str = "auto", **fit: Any) -> tuple[IdentificationResult, OneAxisSeries]:
    """`one_axis_from_log` then `identify_one_axis` (fit options passed through)."""
    series = one_axis_from_log(log, torque=torque, axis=axis, c_T_N_per_us=c_T_N_per_us, arm_d_m=arm_d_m,
                               motors=motors, c_T_per_volt=c_T_per_volt, c_T_ref_voltage_V=c_T_ref_voltage_V,
                               clock=clock)
    result = identify_one_axis(series.t_s, series.roll_rad, series.tau_Nm, rate_rad_s=series.rate_rad_s,
                               tau_t_s=series.tau_t_s, **fit)
    return result, series
