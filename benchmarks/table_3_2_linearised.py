"""Rule (3.17) in Table 3.2: which readings give which counts, and how well the printed data fix them.

Run on demand (not a test; about 30 s). The evidence behind docs/table-3-2.md, section "Rule (3.17)":

1. Readings: the thesis variant's (3.17) counts (alpha = 0.1, first 2.5 s) at 100 Hz and 1 kHz for each
   reading of the rule that the thesis leaves open, from the printed q0 and from the stated angles
   (phi0 = 170 deg, theta0 = 10 deg, which round to the printed q0): Appendix A's coordinates or the
   quaternion's; the tangent (exact on the sphere) quaternion Jacobian; w_k instead of w in -w'[grad T] q_hat;
   the exact T(q) - T(q_k) instead of the linearisation (that is rule (3.8)); the plant with the gyroscopic
   term; the window [0, 2.5] s with its end point; an unnormalised q0 never renormalised anywhere.
2. Box: the counts of every rule for initial states drawn uniformly in the rounding box of the printed
   q0 (each component +-0.0005, then normalised): the spread the printed data leave, and how often each
   reading lands within 5 % of the printed cells. Also the smallest q4 seen (is the sign fix ever used?).
3. Mechanism: at 1 kHz, the count against the longest hold between 0.3 and 0.6 s (the update that falls in
   the switch from accelerating to braking) and against the rebound of phi after its first minimum.

    python benchmarks/table_3_2_linearised.py [--box 300] [--seed 7] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import benchtool.model.controller as C
import benchtool.model.rules as R
from benchtool.model.dynamics import rk4_step
from benchtool.model.params import TABLE_3_1
from benchtool.model.quaternion import quat_conj
from benchtool.model.rules import Linearised, make_rule
from benchtool.provenance import provenance
from benchtool.sim.core import RigidBodyPlant, simulate
from benchtool.sim.scenarios import TABLE_3_2_Q0, TABLE_3_2_W0, THESIS_TABLE_3_2, table_3_2_q0

P = TABLE_3_1.replace(variant="thesis")
RATES = (100.0, 1000.0)
DURATION_S = 2.5
ALPHA = 0.1


class RateAtUpdate(Linearised):
    """(3.17) with w_k in place of w in -w'[grad T(q_k)] q_hat (the damping terms unchanged)."""

    def _fires(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        dT = np.einsum("...ij,...j->...i", self.G_k, self._coords(q) - self.c_k)
        return -np.sum(self.w_k * dT, axis=-1) - self._damping_terms(w) > self.alpha * self.wDw_k


class TangentQuaternion(Linearised):
    """(3.17) in quaternion coordinates with the Jacobian of T(q/|q|), G (I - q_k q_k'): exact on the sphere
    (the default quaternion Jacobian extends T off the sphere through the five coordinates instead)."""

    def __init__(self, params: Any, alpha: float) -> None:
        super().__init__(params, alpha, (), "quaternion")

    def _store(self, q: np.ndarray, w: np.ndarray, out: Any, mask: np.ndarray) -> None:
        super()._store(q, w, out, mask)
        self.G_k = self.G_k @ (np.eye(4) - np.outer(q, q))


class CorrectedJacobian(Linearised):
    """(3.17) with the corrected T's Jacobian (factor 2 in T_tp) while the controller runs the printed T."""

    def _store(self, q: np.ndarray, w: np.ndarray, out: Any, mask: np.ndarray) -> None:
        self.c_k = self._coords(q)
        self.G_k = C.jacobian_T(q, P.replace(variant="corrected"), self.coords)


class MixedDifferences(Linearised):
    """Appendix A's partials times quaternion differences: q_hat_x, _y, _z, _w = q_hat_1, _2, _3, _4 and
    q_hat_p = qp - qp_k (a literal misreading of (3.15) with (3.3); not a principled reading)."""

    def __init__(self, params: Any, alpha: float) -> None:
        super().__init__(params, alpha, (), "decomposition")

    def reset(self) -> None:
        super().reset()
        self.q_raw_k = np.array([0.0, 0.0, 0.0, 1.0])

    def _store(self, q: np.ndarray, w: np.ndarray, out: Any, mask: np.ndarray) -> None:
        super()._store(q, w, out, mask)
        self.q_raw_k = q

    def _fires(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        d = q - self.q_raw_k
        dc = np.array([d[0], d[1], d[2], C.decomposition_coords(q)[3] - self.c_k[3], d[3]])
        return -w @ (self.G_k @ dc) - self._damping_terms(w) > self.alpha * self.wDw_k


def _run(
    rule: Any,
    q0: np.ndarray,
    rate: float,
    *,
    gyroscopic: bool = False,
    duration: float = DURATION_S,
    full: bool = False,
) -> Any:
    x0 = RigidBodyPlant.initial_state(q0, np.broadcast_to(TABLE_3_2_W0, np.shape(q0)[:-1] + (3,)))
    return simulate(
        RigidBodyPlant(P.J_hat, gyroscopic=gyroscopic),
        P,
        rule,
        x0,
        rate,
        duration,
        full=full,
        counts_only=not full,
    )


def _unnormalised(coords: str, q0: np.ndarray, rate: float) -> int:
    """q0 scaled to the printed norm (0.99963) and never renormalised: not by the plant, the controller or
    the rule (normalize_error only sign-fixes while this runs)."""

    def sign_fix_only(q: Any) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return q * np.where(q[..., 3] < 0.0, -1.0, 1.0)[..., None]

    class RawPlant(RigidBodyPlant):
        def step(self, x: np.ndarray, tau: np.ndarray, dt: float, substeps: int) -> np.ndarray:
            return rk4_step(x, tau, dt, self.J, substeps, self.gyroscopic, self.J_inv, normalize=False)

    saved = C.normalize_error, R.normalize_error
    C.normalize_error = R.normalize_error = sign_fix_only
    try:
        q = q0 / np.linalg.norm(q0) * np.linalg.norm(TABLE_3_2_Q0)
        x0 = np.concatenate((quat_conj(q), TABLE_3_2_W0))
        rule = make_rule("3.17", P, alpha=ALPHA, jacobian_coords=coords)
        return simulate(
            RawPlant(P.J_hat, gyroscopic=False), P, rule, x0, rate, DURATION_S, full=False, counts_only=True
        ).updates
    finally:
        C.normalize_error, R.normalize_error = saved


READINGS: dict[str, Callable[[np.ndarray, float], int]] = {
    "Appendix A coordinates (default)": lambda q0, f: _run(make_rule("3.17", P, alpha=ALPHA), q0, f).updates,
    "quaternion coordinates": lambda q0, f: (
        _run(make_rule("3.17", P, alpha=ALPHA, jacobian_coords="quaternion"), q0, f).updates
    ),
    "quaternion, tangent Jacobian": lambda q0, f: _run(TangentQuaternion(P, ALPHA), q0, f).updates,
    "Appendix A, w_k in the T term": lambda q0, f: _run(RateAtUpdate(P, ALPHA), q0, f).updates,
    "quaternion, w_k in the T term": lambda q0, f: (
        _run(RateAtUpdate(P, ALPHA, (), "quaternion"), q0, f).updates
    ),
    "exact T(q) - T(q_k), i.e. (3.8)": lambda q0, f: _run(make_rule("3.8", P, alpha=ALPHA), q0, f).updates,
    "Appendix A, gyroscopic plant": lambda q0, f: (
        _run(make_rule("3.17", P, alpha=ALPHA), q0, f, gyroscopic=True).updates
    ),
    "quaternion, gyroscopic plant": lambda q0, f: (
        _run(make_rule("3.17", P, alpha=ALPHA, jacobian_coords="quaternion"), q0, f, gyroscopic=True).updates
    ),
    "Appendix A, window [0, 2.5] s": lambda q0, f: (
        _run(make_rule("3.17", P, alpha=ALPHA), q0, f, duration=DURATION_S + 1.0 / f).updates
    ),
    "Appendix A, corrected T's Jacobian": lambda q0, f: _run(CorrectedJacobian(P, ALPHA), q0, f).updates,
    "quaternion, corrected T's Jacobian": lambda q0, f: (
        _run(CorrectedJacobian(P, ALPHA, (), "quaternion"), q0, f).updates
    ),
    "mixed q_hat (not principled)": lambda q0, f: _run(MixedDifferences(P, ALPHA), q0, f).updates,
    "Appendix A, unnormalised q0": lambda q0, f: _unnormalised("decomposition", q0, f),
    "quaternion, unnormalised q0": lambda q0, f: _unnormalised("quaternion", q0, f),
}


def readings() -> list[dict[str, Any]]:
    rows = []
    for name, count in READINGS.items():
        row: dict[str, Any] = {"reading": name}
        for state in ("printed", "angles"):
            for f in RATES:
                row[f"{state}_{int(f)}"] = int(count(table_3_2_q0(state), f))
        rows.append(row)
    return rows


BOX_RULES = (
    ("3.12", {}),
    ("3.18", {}),
    ("3.17", {"jacobian_coords": "decomposition"}),
    ("3.17", {"jacobian_coords": "quaternion"}),
)


def box(n: int, seed: int) -> dict[str, Any]:
    """Counts over n initial states uniform in the rounding box of the printed q0."""
    rng = np.random.default_rng(seed)
    Q = TABLE_3_2_Q0 + rng.uniform(-5e-4, 5e-4, (n, 4))
    out: dict[str, Any] = {"n": n, "seed": seed, "cells": []}
    counts: dict[tuple[str, float], np.ndarray] = {}
    min_q4 = math.inf
    mech: dict[str, Any] = {}
    for rule, kw in BOX_RULES:
        label = rule if not kw else f"{rule} {kw['jacobian_coords']}"
        for f in RATES:
            full = rule == "3.17" and f == 1000.0
            res = _run(make_rule(rule, P, alpha=ALPHA, delta_e=0.1, batch_shape=(n,), **kw), Q, f, full=full)
            u = np.asarray(res.updates)
            counts[label, f] = u
            printed = THESIS_TABLE_3_2[int(f)][rule]
            out["cells"].append(
                {
                    "rule": label,
                    "rate_hz": int(f),
                    "printed": printed,
                    "min": int(u.min()),
                    "median": float(np.median(u)),
                    "max": int(u.max()),
                    "within_5pct": float(np.mean(np.abs(u - printed) <= 0.05 * printed)),
                }
            )
            if full:
                min_q4 = min(min_q4, float(res.q[..., 3].min()))
                mech[label] = _mechanism(res, u)
    for coords in ("decomposition", "quaternion"):
        a, b = counts[f"3.17 {coords}", 100.0], counts[f"3.17 {coords}", 1000.0]
        out[f"3.17 {coords}: both cells within 5 % of 103 / 152"] = float(
            np.mean((np.abs(a - 103) <= 5.15) & (np.abs(b - 152) <= 7.6))
        )
        out[f"3.17 {coords}: both cells within 5 % of the independent 88 / 150"] = float(
            np.mean((np.abs(a - 88) <= 4.4) & (np.abs(b - 150) <= 7.5))
        )
    # the same counts for 40 states within 1e-6 of the printed q0: a property of the state, not of rounding
    Ql = TABLE_3_2_Q0 + np.random.default_rng(seed + 1).uniform(-1e-6, 1e-6, (40, 4))
    local = {}
    for coords in ("decomposition", "quaternion"):
        for f in RATES:
            u = np.asarray(
                _run(
                    make_rule("3.17", P, alpha=ALPHA, batch_shape=(40,), jacobian_coords=coords), Ql, f
                ).updates
            )
            local[f"3.17 {coords} {int(f)} Hz"] = [int(u.min()), int(u.max())]
    out["within_1e-6_of_printed_q0_min_max"] = local
    out["min_q4_3.17_1kHz"] = min_q4
    out["mechanism_1kHz"] = mech
    return out


#: The two switches from accelerating to braking: phi's (about 0.36 s) and theta's (about 1.2 s).
SWITCH_WINDOWS_S = ((0.3, 0.6), (1.0, 1.6))


def _mechanism(res: Any, counts: np.ndarray) -> dict[str, Any]:
    """Per run: the longest hold in each switch window, the counts before and after 1 s, the yaw torque
    committed by the update that starts the hold in the theta switch, and phi's rebound after its first
    minimum (before 1.2 s); summarised as min / median / max and correlations with the total count."""
    t, upd = res.t, res.updated
    phi = np.degrees(res.phi)
    cut = int(np.searchsorted(t, 1.2))
    holds = np.full((len(SWITCH_WINDOWS_S), upd.shape[1]), np.nan)
    tau_z = np.full(upd.shape[1], np.nan)
    rebounds = np.empty(upd.shape[1])
    for i in range(upd.shape[1]):
        idx = np.nonzero(upd[:, i])[0]
        for j, (a, b) in enumerate(SWITCH_WINDOWS_S):
            sel = idx[(t[idx] >= a) & (t[idx] < b)]
            if len(sel) > 1:
                g = np.diff(t[sel])
                holds[j, i] = 1e3 * g.max()
                if j == 1:
                    tau_z[i] = res.tau[sel[int(np.argmax(g))], i, 2]
        k = int(np.argmin(phi[:cut, i]))
        rebounds[i] = phi[k:cut, i].max() - phi[k, i]
    early = upd[t < 1.0].sum(axis=0)

    def mmm(a: np.ndarray) -> list[float]:
        return [float(np.nanmin(a)), float(np.nanmedian(a)), float(np.nanmax(a))]

    def corr(a: np.ndarray) -> float:
        ok = np.isfinite(a)
        return float(np.corrcoef(counts[ok], a[ok])[0, 1]) if np.std(a[ok]) > 0 else 0.0

    return {
        "updates_before_1s": mmm(early),
        "updates_from_1s": mmm(counts - early),
        "longest_hold_ms": {f"{a}-{b} s": mmm(h) for (a, b), h in zip(SWITCH_WINDOWS_S, holds, strict=True)},
        "corr_count_hold": {f"{a}-{b} s": corr(h) for (a, b), h in zip(SWITCH_WINDOWS_S, holds, strict=True)},
        "tau_z_held_in_theta_switch_Nm": mmm(tau_z),
        "corr_count_tau_z_held": corr(tau_z),
        "phi_rebound_deg": mmm(rebounds),
    }


def _fmt(v: Any) -> str:
    if isinstance(v, dict):
        return "; ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return " / ".join(f"{x:.4g}" for x in v)
    return f"{v:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--box", type=int, default=300, help="initial states in the rounding box (300)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = readings()
    bx = box(a.box, a.seed)
    result = {
        "provenance": provenance("bench.table_3_2_linearised", box=a.box, seed=a.seed, alpha=ALPHA),
        "readings": rows,
        "box": bx,
        "elapsed_s": time.perf_counter() - t0,
    }
    if a.json:
        print(json.dumps(result, indent=1))
        return 0
    print("(3.17), alpha = 0.1, thesis variant; printed 103 / 152, independent check 88 / 150")
    print(f"{'reading':36s} {'printed q0':>16s} {'stated angles':>16s}")
    for r in rows:
        print(
            f"{r['reading']:36s} {r['printed_100']:7d} {r['printed_1000']:7d}  "
            f"{r['angles_100']:7d} {r['angles_1000']:7d}"
        )
    print(f"\nrounding box of the printed q0: {bx['n']} initial states (seed {bx['seed']})")
    print(f"{'rule':22s} {'f':>5s} {'printed':>7s} {'min':>5s} {'median':>7s} {'max':>5s} {'P(5 %)':>7s}")
    for c in bx["cells"]:
        print(
            f"{c['rule']:22s} {c['rate_hz']:5d} {c['printed']:7d} {c['min']:5d} {c['median']:7.1f} "
            f"{c['max']:5d} {c['within_5pct']:7.2f}"
        )
    for k, v in bx.items():
        if k.startswith("3.17"):
            print(f"{k}: {v:.2f}")
    print(f"within 1e-6 of the printed q0 (min, max): {bx['within_1e-6_of_printed_q0_min_max']}")
    print(f"smallest q4 in the 1 kHz (3.17) runs: {bx['min_q4_3.17_1kHz']:.4f} (the sign fix never acts)")
    for k, m in bx["mechanism_1kHz"].items():
        print(f"{k} at 1 kHz (min / median / max over the box):")
        for key, val in m.items():
            print(f"   {key}: {_fmt(val)}")
    print(f"({result['elapsed_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
