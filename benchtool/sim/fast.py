"""The optional compiled engine: a chunk's closed loop with online step metrics, one numba loop per chunk.

`pip install 'benchtool[fast]'` (numba) makes the chunked engine of `simulate --runs` and `sweep`
(chunks.run_chunk) run each chunk here; without numba, or with BENCHTOOL_SIM_ENGINE=numpy, the numpy engine
(core.simulate) runs it. Both compute the same model:

- the rigid-body derivative is the model's own `dynamics._deriv`, compiled as it is;
- the control law, the decomposition and (3.17)'s Jacobian are `fast_control`, the model's expressions in
  the model's order of operations;
- the rules (periodic, 3.17 in decomposition coordinates, 3.18, 3.18-relative), the plants (free rigid
  body, frictionless stand) and core.StepMetrics are written out below, step for step as the numpy engine
  runs them (q normalised where it normalises, the same sums in the same order).

The numpy engine is the reference: tests/sim/test_fast.py compares every run's update count and metrics.
What it does not cover (rules 3.8 and 3.12, (3.17) in quaternion coordinates, kept time series) runs in
numpy. The loop is run by run (each run's state stays in registers; runs are independent), where numpy
goes sample by sample over the whole batch and pays its per-call cost some 700 times a sample.

Imported only when numba is installed (see `available`); nothing compiles at import.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from benchtool.model import dynamics
from benchtool.sim import fast_control as fc
from benchtool.sim.core import StepMetrics, default_substeps

jit = fc.jit
#: the model's rigid-body derivative, compiled as it is (it is scalar arithmetic on tuples of components)
deriv = numba.njit(cache=True, error_model="numpy")(dynamics._deriv)

PERIODIC, LINEARISED, HEURISTIC, HEURISTIC_RELATIVE = 0, 1, 2, 3
RULE_CODES = {"periodic": PERIODIC, "3.17": LINEARISED, "3.18": HEURISTIC,
              "3.18-relative": HEURISTIC_RELATIVE}
RIGID, STAND = 0, 1


@jit
def measure_rigid(x: np.ndarray, qd: np.ndarray) -> tuple[float, float, float, float]:
    """error_quaternion(q_b, q_d) = sign_fix(conj(q_b) o q_d), quaternion.quat_mul's expressions."""
    return error_quaternion(-1.0 * x[0], -1.0 * x[1], -1.0 * x[2], 1.0 * x[3], qd)


@jit
def error_quaternion(c1: float, c2: float, c3: float, c4: float, p: np.ndarray) -> tuple[float, ...]:
    p1, p2, p3, p4 = p[0], p[1], p[2], p[3]
    r1 = c4 * p1 + c1 * p4 + c2 * p3 - c3 * p2
    r2 = c4 * p2 + c2 * p4 + c3 * p1 - c1 * p3
    r3 = c4 * p3 + c3 * p4 + c1 * p2 - c2 * p1
    r4 = c4 * p4 - c1 * p1 - c2 * p2 - c3 * p3
    s = -1.0 if r4 < 0.0 else 1.0
    return r1 * s, r2 * s, r3 * s, r4 * s


@jit
def measure_stand(roll: float, qd: np.ndarray) -> tuple[float, float, float, float]:
    """StandPlant.measure: error_quaternion(from_euler(roll, 0, 0), qd = from_euler(ref, 0, 0))."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * 0.0), math.sin(0.5 * 0.0)
    b1 = sr * cp * cp - cr * sp * sp
    b2 = cr * sp * cp + sr * cp * sp
    b3 = cr * cp * sp - sr * sp * cp
    b4 = cr * cp * cp + sr * sp * sp
    return error_quaternion(-1.0 * b1, -1.0 * b2, -1.0 * b3, 1.0 * b4, qd)


@jit
def step_rigid(x: np.ndarray, t: tuple[float, float, float], J: tuple[float, ...], Ji: tuple[float, ...],
               gyro: bool, dt: float, sub: int) -> None:
    """RigidBodyRK4.step (normalised), in place on x (7,)."""
    h = dt / sub
    hh = 0.5 * h
    h6 = h / 6.0
    s = (x[0], x[1], x[2], x[3], x[4], x[5], x[6])
    for _ in range(sub):
        k1 = deriv(s, t, J, Ji, gyro)
        k2 = deriv((s[0] + hh * k1[0], s[1] + hh * k1[1], s[2] + hh * k1[2], s[3] + hh * k1[3],
                    s[4] + hh * k1[4], s[5] + hh * k1[5], s[6] + hh * k1[6]), t, J, Ji, gyro)
        k3 = deriv((s[0] + hh * k2[0], s[1] + hh * k2[1], s[2] + hh * k2[2], s[3] + hh * k2[3],
                    s[4] + hh * k2[4], s[5] + hh * k2[5], s[6] + hh * k2[6]), t, J, Ji, gyro)
        k4 = deriv((s[0] + h * k3[0], s[1] + h * k3[1], s[2] + h * k3[2], s[3] + h * k3[3],
                    s[4] + h * k3[4], s[5] + h * k3[5], s[6] + h * k3[6]), t, J, Ji, gyro)
        s = (s[0] + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
             s[1] + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
             s[2] + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
             s[3] + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
             s[4] + h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
             s[5] + h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
             s[6] + h6 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]))
    n = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + s[3] * s[3])
    x[0], x[1], x[2], x[3] = s[0] / n, s[1] / n, s[2] / n, s[3] / n
    x[4], x[5], x[6] = s[4], s[5], s[6]


@jit
def step_stand(x: np.ndarray, tau_x: float, J_roll: float, dt: float, sub: int) -> None:
    """OneAxisStand.step for the frictionless stand (its state_free branch), in place on x (roll, p)."""
    r, v = x[0], x[1]
    h = dt / sub
    a = tau_x / J_roll
    half_ha, ha, a_sum = 0.5 * h * a, h * a, a + 2.0 * a + 2.0 * a + a
    for _ in range(sub):
        v2 = v + half_ha
        v4 = v + ha
        r = r + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v2 + v4)
        v = v + (h / 6.0) * a_sum
    x[0], x[1] = r, v


@jit
def fires(rule: int, q: tuple[float, float, float, float], w: tuple[float, float, float], qk: np.ndarray,
          wk: np.ndarray, Dwk: np.ndarray, wDwk: float, ck: np.ndarray, Gk: np.ndarray, par: float) -> bool:
    """_fires of rules.Linearised / Heuristic at the normalised q; par: alpha, or delta_e ** 2."""
    if rule == LINEARISED:
        c = fc.coords(q[0], q[1], q[2], q[3])
        v0, v1, v2, v3, v4 = c[0] - ck[0], c[1] - ck[1], c[2] - ck[2], c[3] - ck[3], c[4] - ck[4]
        dT0 = Gk[0, 0] * v0 + Gk[0, 1] * v1 + Gk[0, 2] * v2 + Gk[0, 3] * v3 + Gk[0, 4] * v4
        dT1 = Gk[1, 0] * v0 + Gk[1, 1] * v1 + Gk[1, 2] * v2 + Gk[1, 3] * v3 + Gk[1, 4] * v4
        dT2 = Gk[2, 0] * v0 + Gk[2, 1] * v1 + Gk[2, 2] * v2 + Gk[2, 3] * v3 + Gk[2, 4] * v4
        damp = (w[0] - wk[0]) * Dwk[0] + (w[1] - wk[1]) * Dwk[1] + (w[2] - wk[2]) * Dwk[2]
        return -(w[0] * dT0 + w[1] * dT1 + w[2] * dT2) - damp > par * wDwk
    e0, e1, e2, e3 = q[0] - qk[0], q[1] - qk[1], q[2] - qk[2], q[3] - qk[3]
    f0, f1, f2 = w[0] - wk[0], w[1] - wk[1], w[2] - wk[2]
    err2 = (e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3) + (f0 * f0 + f1 * f1 + f2 * f2)
    if rule == HEURISTIC_RELATIVE:
        x2 = (qk[0] * qk[0] + qk[1] * qk[1] + qk[2] * qk[2] + qk[3] * qk[3]) + (
            wk[0] * wk[0] + wk[1] * wk[1] + wk[2] * wk[2])
        return err2 > par * x2
    return err2 > par


@jit
def run_one(plant: int, rule: int, x: np.ndarray, qd: np.ndarray, J: tuple[float, ...], Ji: tuple[float, ...],
            gyro: bool, P: np.ndarray, par: float, n: int, dt: float, sub: int, phi_settle: float,
            out: np.ndarray) -> None:
    """One run from state x (in place): the engine's loop (core.simulate) with StepMetrics.add, the metrics'
    accumulators into out (see run_chunk)."""
    qk, wk, Dwk, ck = np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(5)
    qk[3] = 1.0
    Gk = np.zeros((3, 5))
    wDwk, has, updates = 0.0, False, 0
    t1, t2, t3 = 0.0, 0.0, 0.0
    for k in range(n):
        if plant == RIGID:
            q = measure_rigid(x, qd)
            w = (x[4], x[5], x[6])
        else:
            q = measure_stand(x[0], qd)
            w = (x[1], 0.0, 0.0)
        update = True
        if rule != PERIODIC and has:
            qn = fc.normalize_error(q[0], q[1], q[2], q[3])
            update = fires(rule, qn, w, qk, wk, Dwk, wDwk, ck, Gk, par)
        d = fc.decompose(q[0], q[1], q[2], q[3])
        if update:
            t1, t2, t3, Dxx, Dxy, Dyy, Dzz = fc.control(d, w[0], w[1], w[2], P)
            qn = fc.normalize_error(q[0], q[1], q[2], q[3])
            Dwk[0] = Dxx * w[0] + Dxy * w[1] + 0.0 * w[2]
            Dwk[1] = Dxy * w[0] + Dyy * w[1] + 0.0 * w[2]
            Dwk[2] = 0.0 * w[0] + 0.0 * w[1] + Dzz * w[2]
            wDwk = w[0] * Dwk[0] + w[1] * Dwk[1] + w[2] * Dwk[2]
            qk[0], qk[1], qk[2], qk[3] = qn
            wk[0], wk[1], wk[2] = w
            if rule == LINEARISED:
                ck[0], ck[1], ck[2], ck[3], ck[4] = fc.coords(qn[0], qn[1], qn[2], qn[3])
                fc.jacobian(qn[0], qn[1], qn[2], qn[3], Gk, P)
            has = True
            updates += 1
        add_metrics(k, d, q, t1, t2, t3, phi_settle, out)
        if plant == RIGID:
            step_rigid(x, (t1, t2, t3), J, Ji, gyro, dt, sub)
        else:
            step_stand(x, t1, J[0], dt, sub)
    out[M_UPDATES] = updates


(M_THRESHOLD, M_U1, M_U2, M_U3, M_ANGLE0, M_LAST, M_LAST_PHI, M_PAST_ZERO, M_IAE, M_PEAK, M_UPDATES,
 M_FINAL_PHI, M_FINAL_THETA, N_ACC) = range(14)


@jit
def add_metrics(k: int, d: tuple[float, ...], q: tuple[float, ...], t1: float, t2: float, t3: float,
                phi_settle: float, out: np.ndarray) -> None:
    """core.StepMetrics.add for one run (settle_fraction 0.02); the accumulators in out."""
    phi, theta = d[7], d[8]
    both = fc.maximum(phi, theta)
    if k == 0:
        out[M_THRESHOLD] = 0.02 * both
        out[M_U1], out[M_U2], out[M_U3] = q[0], q[1], q[2]
        out[M_ANGLE0] = both
        out[M_LAST], out[M_LAST_PHI] = -1.0, -1.0
        out[M_PAST_ZERO], out[M_IAE], out[M_PEAK] = 0.0, 0.0, 0.0
    if both > out[M_THRESHOLD]:
        out[M_LAST] = k
    if phi > phi_settle:
        out[M_LAST_PHI] = k
    crossed = q[0] * out[M_U1] + q[1] * out[M_U2] + q[2] * out[M_U3] < 0.0
    out[M_PAST_ZERO] = fc.maximum(out[M_PAST_ZERO], both if crossed else 0.0)
    out[M_IAE] += both
    out[M_PEAK] = fc.maximum(out[M_PEAK], math.sqrt(t1 * t1 + t2 * t2 + t3 * t3))
    out[M_FINAL_PHI], out[M_FINAL_THETA] = phi, theta


@jit
def run_batch(plant: int, rule: int, x0: np.ndarray, qd: np.ndarray, Jr: np.ndarray, Jir: np.ndarray,
              gyro: bool, P: np.ndarray, par: np.ndarray, n: int, dt: float, sub: int,
              phi_settle: float) -> np.ndarray:
    """Every run of a chunk (Jr, Jir: the nine entries of J and J^-1 per run, (9, N)): (N, N_ACC)."""
    runs = Jr.shape[1]
    out = np.empty((runs, N_ACC))
    x = np.empty(x0.size)
    for i in range(runs):
        x[:] = x0
        J = (Jr[0, i], Jr[1, i], Jr[2, i], Jr[3, i], Jr[4, i], Jr[5, i], Jr[6, i], Jr[7, i], Jr[8, i])
        Ji = (Jir[0, i], Jir[1, i], Jir[2, i], Jir[3, i], Jir[4, i], Jir[5, i], Jir[6, i], Jir[7, i],
              Jir[8, i])
        run_one(plant, rule, x, qd, J, Ji, gyro, P, par[i], n, dt, sub, phi_settle, out[i])
    return out


# --- the Python side ---------------------------------------------------------------------------------
def supports(spec: Any) -> bool:
    """Whether a resolved RunSpec's chunks can run here (else they run in numpy)."""
    if spec.rule not in RULE_CODES:
        return False
    return spec.rule != "3.17" or spec.jacobian_coords == "decomposition"


def run_metrics(spec: Any, J: np.ndarray, alpha: np.ndarray | None = None,
                delta_e: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The per-run step metrics (StepMetrics.result) of a resolved spec for inertias J (n, 3, 3), as
    scenarios.run_inertias(spec, J, metrics=True) computes them."""
    from benchtool.model.quaternion import IDENTITY, from_euler
    from benchtool.sim import scenarios

    J = np.asarray(J, dtype=float)
    runs = len(J)
    params = scenarios._params(spec)
    rule = RULE_CODES[spec.rule]
    if rule == HEURISTIC and spec.relative:  # make_rule(relative=True) turns 3.18 into 3.18-relative
        rule = HEURISTIC_RELATIVE
    if rule == LINEARISED:
        par = np.broadcast_to(np.asarray(spec.alpha if alpha is None else alpha, dtype=float), (runs,))
    else:  # the rule compares with delta_e ** 2, computed as the rule computes it
        de = spec.delta_e if delta_e is None else np.asarray(delta_e, dtype=float)
        par = np.broadcast_to(np.asarray(de**2, dtype=float), (runs,))
    rate = float(spec.rate_hz)
    n = int(round(spec.duration_s * rate))
    sub = default_substeps(rate) if spec.substeps is None else int(spec.substeps)
    if spec.scenario == "table3.2":
        plant, gyro = RIGID, spec.variant == "corrected"
        x0 = scenarios.RigidBodyPlant.initial_state(scenarios.table_3_2_q0(spec.initial_state),
                                                    scenarios.TABLE_3_2_W0)
        qd = IDENTITY.copy()
        Jr = J.reshape(runs, 9).T.copy()
        Jir = np.linalg.inv(J).reshape(runs, 9).T.copy()
    else:
        plant, gyro = STAND, False
        x0 = np.array([math.radians(scenarios.STAND_START_DEG), 0.0])
        target = math.radians(scenarios.STAND_TARGET_DEG)
        qd = from_euler(np.array([target]), np.zeros(1), np.zeros(1))[0]
        Jr = np.zeros((9, runs))
        Jr[0] = J[:, 0, 0]  # the stand's J_roll
        Jir = Jr
    acc = run_batch(plant, rule, x0, qd, Jr, Jir, gyro, fc.param_vector(params), np.ascontiguousarray(par),
                    n, 1.0 / rate, sub, math.radians(1.0))
    m = StepMetrics(n, 1.0 / rate)
    m.angle0, m.past_zero, m.iae = acc[:, M_ANGLE0], acc[:, M_PAST_ZERO], acc[:, M_IAE]
    m.last_above, m.last_phi_above = acc[:, M_LAST].astype(int), acc[:, M_LAST_PHI].astype(int)
    m.peak_torque, m.updates = acc[:, M_PEAK], acc[:, M_UPDATES].astype(np.int64)
    m.final_phi, m.final_theta = acc[:, M_FINAL_PHI], acc[:, M_FINAL_THETA]
    return m.result(np.arange(n) * (1.0 / rate))

