"""The closed-loop simulator: sample at f, decide with a triggering rule, hold the torque, integrate with RK4.

One engine for single and batched runs: the plant state has leading batch axes (shape (..., n_state)), the
rule is made with the same batch_shape, and every model function broadcasts, so N runs are one vectorised
numpy pass. A single run is the same code with batch_shape = ().

At each sample k (t_k = k / f): measure the error quaternion q and body rate w; ask the rule; at an update,
compute the control law and commit it to the rule; record; integrate the plant over 1/f with the torque held
(zero-order hold) in `substeps` RK4 steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from benchtool.model.controller import control, decompose, lyapunov_terms
from benchtool.model.dynamics import OneAxisStand, RigidBodyRK4
from benchtool.model.params import ControllerParams
from benchtool.model.quaternion import IDENTITY, error_quaternion, from_euler, quat_conj
from benchtool.model.rules import TriggerRule

Array = NDArray[np.float64]

#: RK4 step used when substeps is not given: the largest step <= 1 ms that divides 1/f.
DEFAULT_MAX_STEP_S = 1e-3


def default_substeps(rate_hz: float, max_step_s: float = DEFAULT_MAX_STEP_S) -> int:
    return max(1, math.ceil((1.0 / rate_hz) / max_step_s - 1e-9))


class Plant(Protocol):
    """What the engine needs from a simulated plant (state arrays with leading batch axes)."""

    J: Array  # (..., 3, 3) true inertia, for V

    def measure(self, x: Array, t: float) -> tuple[Array, Array]: ...  # error quaternion, body rate

    def step(self, x: Array, tau: Array, dt: float, substeps: int) -> Array: ...


@dataclass
class RigidBodyPlant:
    """The free 3-DOF rigid body (2.9): x = [q_b, w]; the error is conj(q_b) o q_d for a fixed q_d."""

    J: Array
    q_desired: Array = field(default_factory=lambda: IDENTITY.copy())
    gyroscopic: bool = True

    def __post_init__(self) -> None:
        self.J = np.asarray(self.J, dtype=float)
        self.J_inv = np.linalg.inv(self.J)
        self._rk4 = RigidBodyRK4(self.J, self.gyroscopic, self.J_inv)

    def measure(self, x: Array, t: float) -> tuple[Array, Array]:
        return error_quaternion(x[..., :4], self.q_desired), x[..., 4:]

    def step(self, x: Array, tau: Array, dt: float, substeps: int) -> Array:
        return self._rk4.step(x, tau, dt, substeps)

    @staticmethod
    def initial_state(q_error: Array, w: Array, q_desired: Array = IDENTITY) -> Array:
        """The body state whose error quaternion is q_error: q_b = q_d o conj(q_error)."""
        from benchtool.model.quaternion import quat_mul

        q_error = np.asarray(q_error, dtype=float)
        q_error = q_error / np.linalg.norm(q_error, axis=-1, keepdims=True)
        qb = quat_mul(np.broadcast_to(q_desired, q_error.shape), quat_conj(q_error))
        return np.concatenate((qb, np.asarray(w, dtype=float)), axis=-1)


@dataclass
class StandPlant:
    """The one-axis stand: x = [roll, p]; the reference roll is a function of time (rad)."""

    stand: OneAxisStand
    reference: Callable[[float], float]
    J2: float = 0.0  # only enters V through w_z = 0

    def __post_init__(self) -> None:
        J = np.asarray(self.stand.J_roll, dtype=float)
        self.J = np.zeros(J.shape + (3, 3))
        self.J[..., 0, 0] = J
        self.J[..., 1, 1] = J
        self.J[..., 2, 2] = self.J2 if self.J2 > 0 else J

    def measure(self, x: Array, t: float) -> tuple[Array, Array]:
        roll = x[..., 0]
        ref = np.full_like(roll, self.reference(t))
        zero = np.zeros_like(roll)
        q = error_quaternion(from_euler(roll, zero, zero), from_euler(ref, zero, zero))
        w = np.stack((x[..., 1], zero, zero), axis=-1)
        return q, w

    def step(self, x: Array, tau: Array, dt: float, substeps: int) -> Array:
        r, p = self.stand.step(x[..., 0], x[..., 1], tau[..., 0], dt, substeps)
        return np.stack((r, p), axis=-1)


@dataclass
class SimResult:
    """Per-sample arrays, time first: t (n,), q (n, ..., 4), w (n, ..., 3), tau, phi, theta, V, Vdot, ..."""

    t: Array
    q: Array | None
    w: Array | None
    tau: Array | None
    phi: Array
    theta: Array
    phi_dot: Array
    s_phi: Array
    V: Array
    Vdot: Array
    updated: NDArray[np.bool_]
    final_state: Array
    rate_hz: float
    substeps: int
    params: ControllerParams
    extra: dict[str, Array] = field(default_factory=dict)
    metrics: dict[str, Array] | None = None  # per-run step metrics (simulate(metrics=True))

    @property
    def samples(self) -> int:
        return len(self.t)

    @property
    def updates(self) -> Array:
        """Updates per run (an int for a single run)."""
        u = np.count_nonzero(self.updated, axis=0)
        return int(u) if np.ndim(u) == 0 else u

    def run(self, i: int | None) -> SimResult:
        """One run of a batch (i=None for a single run)."""
        if i is None:
            return self

        def pick(a: Any) -> Any:
            return None if a is None else a[:, i]

        return SimResult(
            self.t,
            pick(self.q),
            pick(self.w),
            pick(self.tau),
            pick(self.phi),
            pick(self.theta),
            pick(self.phi_dot),
            pick(self.s_phi),
            pick(self.V),
            pick(self.Vdot),
            pick(self.updated),
            self.final_state[i],
            self.rate_hz,
            self.substeps,
            self.params,
            {k: v[:, i] for k, v in self.extra.items()},
        )

    def to_frame(self) -> pd.DataFrame:
        """The per-sample record of a single run as a DataFrame (units in the column names)."""
        if self.q is None or self.phi.ndim != 1:
            raise ValueError("to_frame: needs a single run recorded with full=True (use .run(i))")
        cols: dict[str, Any] = {"t_s": self.t}
        for j in range(4):
            cols[f"q{j + 1}"] = self.q[:, j]
        for j, ax in enumerate("xyz"):
            cols[f"w_{ax}_rad_s"] = self.w[:, j]
        cols["phi_rad"] = self.phi
        cols["theta_rad"] = self.theta
        cols["phi_dot_rad_s"] = self.phi_dot
        cols["s_phi_rad_s"] = self.s_phi
        for j, ax in enumerate("xyz"):
            cols[f"tau_{ax}_Nm"] = self.tau[:, j]
        cols["V_J"] = self.V
        cols["Vdot_W"] = self.Vdot
        cols["updated"] = self.updated.astype(np.int8)
        for k, v in self.extra.items():
            cols[k] = v
        return pd.DataFrame(cols)


def simulate(
    plant: Plant,
    params: ControllerParams,
    rule: TriggerRule,
    x0: Array,
    rate_hz: float,
    duration_s: float,
    *,
    substeps: int | None = None,
    full: bool = True,
    counts_only: bool = False,
    progress: Callable[[int], None] | None = None,
    keep: int | None = None,
    metrics: bool = False,
) -> SimResult:
    """Run the sampled loop for round(duration_s * rate_hz) samples from plant state x0 (..., n_state).

    The rule must be fresh (or reset) and made with batch_shape = x0.shape[:-1]. full=False skips the
    per-sample q, w, tau records (the batch benchmark); phi, theta, V, V-dot and the update flags are
    kept unless counts_only (then they are NaN: for update counts alone, e.g. Table 3.2).
    keep=K (a 1-D batch only) records the per-sample arrays of runs 0..K-1 alone (K = 0: none), so memory
    no longer grows with samples x runs. metrics=True computes the per-run step metrics online, without
    any per-sample record (see StepMetrics), into res.metrics.
    progress(k) is called with the number of samples done, every 100 samples.
    """
    if not (isinstance(rate_hz, int | float) and rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz: must be > 0, got {rate_hz!r}")
    if not (isinstance(duration_s, int | float) and duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s: must be > 0, got {duration_s!r}")
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    if n < 1:
        raise ValueError(f"duration_s: shorter than one sample at {rate_hz} Hz")
    sub = default_substeps(rate_hz) if substeps is None else int(substeps)
    if sub < 1:
        raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
    x = np.array(x0, dtype=float)
    batch = x.shape[:-1]
    scalar = batch == ()
    if keep is not None and len(batch) != 1:
        raise ValueError("keep: needs a 1-D batch of runs")
    sel: slice = slice(None) if keep is None else slice(0, max(0, int(keep)))
    rec_batch = batch if keep is None else (len(range(*sel.indices(batch[0]))),)
    # the control law only on the runs that update (a 1-D batch with a rule that stores rows in place)
    by_rows = len(batch) == 1 and hasattr(rule, "commit_rows")
    tau = np.zeros(batch + (3,))
    t = np.arange(n) * dt
    names = ("phi", "theta", "phi_dot", "s_phi", "V", "Vdot")
    if counts_only:  # read-only NaN views: no memory for N runs x n samples
        rec = {name: np.broadcast_to(np.float64(np.nan), (n,) + rec_batch) for name in names}
    else:
        rec = {name: np.full((n,) + rec_batch, np.nan) for name in names}
    updated = np.zeros((n,) + rec_batch, dtype=bool)
    qs = np.empty((n,) + rec_batch + (4,)) if full else None
    ws = np.empty((n,) + rec_batch + (3,)) if full else None
    taus = np.empty((n,) + rec_batch + (3,)) if full else None
    online = StepMetrics(n, dt) if metrics else None
    J_rec = plant.J if keep is None or np.ndim(plant.J) < 3 else plant.J[sel]
    p = params
    for k in range(n):
        q, w = plant.measure(x, t[k])
        m = rule.decide(q, w)
        d_all = decompose(q) if online is not None else None  # shared by the metrics and the control law
        if scalar:
            if m:
                out = control(q, w, p)
                rule.commit(q, w, out)
                tau = out.tau
        elif by_rows:
            rows = np.flatnonzero(m)
            if rows.size == m.size:
                out = control(q, w, p, d_all)
                rule.commit_rows(slice(None), q, w, out)  # type: ignore[attr-defined]
                tau[...] = out.tau
            elif rows.size:
                q_up, w_up = q[rows], w[rows]
                out = control(q_up, w_up, p)
                rule.commit_rows(rows, q_up, w_up, out)  # type: ignore[attr-defined]
                tau[rows] = out.tau
        elif np.any(m):
            out = control(q, w, p)
            rule.commit(q, w, out, m)
            tau = np.where(m[..., None], out.tau, tau)
        updated[k] = m if keep is None else m[sel]
        if online is not None:
            online.add(k, d_all, q, tau, m)
        if full:
            qs[k], ws[k], taus[k] = (q, w, tau) if keep is None else (q[sel], w[sel], tau[sel])
        if not counts_only and rec_batch != (0,):
            qr, wr, tr = (q, w, tau) if keep is None else (q[sel], w[sel], tau[sel])
            d, V, Vdot = lyapunov_terms(qr, wr, tr, J_rec, p)
            rec["phi"][k] = d.phi
            rec["theta"][k] = d.theta
            with np.errstate(divide="ignore", invalid="ignore"):
                rec["phi_dot"][k] = np.where(d.A > 0, -(d.qx * wr[..., 0] + d.qy * wr[..., 1]) / d.A, 0.0)
                rec["s_phi"][k] = np.where(
                    d.phi > p.phi_l,
                    -np.sqrt(np.abs(p.vphimax**2 - 2 * p.txy * (p.phi_l - d.phi) / p.J1)),
                    np.nan,
                )
            rec["V"][k] = V
            rec["Vdot"][k] = Vdot
        x = plant.step(x, tau, dt, sub)
        if progress is not None and (k + 1) % 100 == 0:
            progress(100)
    if progress is not None and n % 100:
        progress(n % 100)
    res = SimResult(
        t,
        qs,
        ws,
        taus,
        rec["phi"],
        rec["theta"],
        rec["phi_dot"],
        rec["s_phi"],
        rec["V"],
        rec["Vdot"],
        updated,
        x,
        float(rate_hz),
        sub,
        p,
    )
    if online is not None:
        res.metrics = online.result(t)
    return res


class StepMetrics:
    """The per-run step metrics, accumulated sample by sample (no per-sample record is kept).

    With e = max(phi, theta) (the decomposition's angles: the error `summary` settles; on the stand the roll
    error itself) and u0 the initial error's axis (q's vector part at sample 0):
    - settling_time_s: as `summary` (first sample time after which e stays within 2 % of its initial
      value; NaN: never); phi_settling_time_s: after which phi stays below 1 deg;
    - overshoot_pct: the largest e at the samples where the error has crossed zero (q_v.u0 < 0: it points
      the other way round), in % of the initial e; for the stand's roll step, the excursion past the
      target in % of the 90 deg step;
    - iae_deg_s: the sum of e over the samples times 1/f (the sampled error's integral), in deg s;
    - peak_torque_Nm: the largest ||tau|| commanded; updates; final_phi_deg, final_theta_deg.
    """

    def __init__(self, n: int, dt: float, settle_fraction: float = 0.02, phi_settle_deg: float = 1.0) -> None:
        self.n = n
        self.dt = dt
        self.settle_fraction = settle_fraction
        self.phi_settle = math.radians(phi_settle_deg)

    def add(self, k: int, d: Any, q: Array, tau: Array, updated: Any) -> None:
        """Sample k: d = decompose(q) (computed once a sample by the engine), q the error quaternion (its
        vector part's direction is all that is used here), tau the torque held from this sample on."""
        both = np.maximum(d.phi, d.theta)
        q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
        if k == 0:
            self.threshold = self.settle_fraction * both
            self.axis = (q1, q2, q3)  # the initial error axis, unnormalised: only signs are taken
            self.angle0 = both
            self.last_above = np.full(both.shape, -1)
            self.last_phi_above = np.full(both.shape, -1)
            self.past_zero = np.zeros(both.shape)
            self.iae = np.zeros(both.shape)
            self.peak_torque = np.zeros(both.shape)
            self.updates = np.zeros(both.shape, dtype=np.int64)
        np.copyto(self.last_above, k, where=both > self.threshold)
        np.copyto(self.last_phi_above, k, where=d.phi > self.phi_settle)
        u1, u2, u3 = self.axis
        crossed = q1 * u1 + q2 * u2 + q3 * u3 < 0.0  # the error now points the other way round
        np.maximum(self.past_zero, np.where(crossed, both, 0.0), out=self.past_zero)
        self.iae += both
        t1, t2, t3 = tau[..., 0], tau[..., 1], tau[..., 2]
        np.maximum(self.peak_torque, np.sqrt(t1 * t1 + t2 * t2 + t3 * t3), out=self.peak_torque)
        self.updates += updated
        self.final_phi, self.final_theta = d.phi, d.theta

    def _settle(self, last: Array, t: Array) -> Array:
        idx = last + 1
        return np.where(idx < self.n, t[np.minimum(idx, self.n - 1)], np.nan)

    def result(self, t: Array) -> dict[str, Array]:
        with np.errstate(divide="ignore", invalid="ignore"):
            overshoot = np.where(self.angle0 > 0, 100.0 * self.past_zero / self.angle0, 0.0)
        return {
            "updates": self.updates,
            "update_share": self.updates / self.n,
            "settling_time_s": self._settle(self.last_above, t),
            "phi_settling_time_s": self._settle(self.last_phi_above, t),
            "overshoot_pct": overshoot,
            "iae_deg_s": np.degrees(self.iae) * self.dt,
            "peak_torque_Nm": self.peak_torque,
            "final_phi_deg": np.degrees(self.final_phi),
            "final_theta_deg": np.degrees(self.final_theta),
        }


# --- metrics ---------------------------------------------------------------------------------------
def settling_time(t: Array, angle: Array, threshold: float) -> Array:
    """First sample time after which angle stays <= threshold (NaN if it never settles), per run."""
    above = angle > threshold  # (n, ...)
    n = len(t)
    any_above = above.any(axis=0)
    last = n - 1 - np.argmax(above[::-1], axis=0)  # last index above
    idx = np.where(any_above, last + 1, 0)
    return np.where(idx < n, t[np.minimum(idx, n - 1)], np.nan)


def summary(res: SimResult, settle_fraction: float = 0.02, phi_settle_deg: float = 1.0) -> dict[str, Any]:
    """The headline numbers of a single run (per-run lists for a batch).

    settling_time_s: the first sample time after which phi and theta both stay within settle_fraction (2 %)
    of the initial error max(phi_0, theta_0), the usual 2 % settling time; phi_settling_time_s: after which
    phi stays below phi_settle_deg (the thesis: "phi below 1 degree after about 1.2 s"). None: never settled.
    """
    both = np.maximum(res.phi, res.theta)
    upd = np.count_nonzero(res.updated, axis=0)
    st = settling_time(res.t, both, settle_fraction * both[0])
    phi_st = settling_time(res.t, res.phi, math.radians(phi_settle_deg))

    def conv(a: Any, fn: Callable[[Any], Any] = float) -> Any:
        if np.ndim(a) == 0:
            v = float(a)
            return None if math.isnan(v) else fn(v)
        return [conv(v, fn) for v in np.asarray(a)]

    return {
        "updates": conv(upd, int),
        "samples": res.samples,
        "update_ratio": conv(upd / res.samples),
        "settling_time_s": conv(st),
        "phi_settling_time_s": conv(phi_st),
        "max_vdot": conv(np.max(res.Vdot, axis=0)),
        "final_phi_deg": conv(np.degrees(res.phi[-1])),
        "final_theta_deg": conv(np.degrees(res.theta[-1])),
    }
