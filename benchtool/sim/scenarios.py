"""The thesis's scenarios: the 3-D case of section 3.3 (Table 3.2) and the one-axis stand step (chapter 5).

- table3.2: error quaternion q0 = [0.992 0.087 -0.008 0.087] normalised (phi0 = 169.97 deg, theta0 =
  10.51 deg; initial_state="angles" starts instead from the exact phi0 = 170 deg, theta0 = 10 deg that the
  thesis's text states, which rounds to that q0), w0 = [0 0 1.7] rad/s, Table 3.1 parameters, J = J^ (or
  J^ + dJ in a batch), 2.5 s.
- stand-step: the one-axis stand at rest at -45 deg roll, the reference +45 deg from t = 0 (the 90 deg step),
  Table 5.1 parameters with the thesis's inertia estimate J_x = 0.02, J_z = 0.032 kg m^2 (section 4.3, the
  value its firmware and simulations used; see docs/simulate.md), 50 Hz, 5 s.

The variant selects the controller's printed or corrected forms and the plant: the thesis variant drops the
gyroscopic term as the thesis's simulation did.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchtool.model.dynamics import OneAxisStand
from benchtool.model.params import TABLE_3_1, ControllerParams, table_5_1
from benchtool.model.quaternion import quat_mul
from benchtool.model.rules import make_rule
from benchtool.sim.core import RigidBodyPlant, SimResult, StandPlant, simulate

SCENARIOS: tuple[str, ...] = ("table3.2", "stand-step")

TABLE_3_2_Q0 = np.array([0.992, 0.087, -0.008, 0.087])
TABLE_3_2_W0 = np.array([0.0, 0.0, 1.7])
#: The initial errors the thesis's text states (section 3.3): phi0 = 170 deg, theta0 = 10 deg.
TABLE_3_2_PHI0_DEG = 170.0
TABLE_3_2_THETA0_DEG = 10.0
#: Where the table3.2 scenario starts: "printed" is TABLE_3_2_Q0 normalised (phi0 = 169.97 deg, theta0 =
#: 10.51 deg); "angles" the exact state of the stated angles, whose 3-decimal rounding is TABLE_3_2_Q0
#: (see table_3_2_q0 and docs/table-3-2.md).
INITIAL_STATES: tuple[str, ...] = ("printed", "angles")


def table_3_2_q0(initial_state: str = "printed") -> np.ndarray:
    """The error quaternion the table3.2 scenario starts from (unit norm, q4 >= 0).

    "angles": q = q_xy o q_z with q_xy = [sin(phi0/2), 0, 0, cos(phi0/2)] (tilt about x) and
    q_z = [0, 0, -sin(theta0/2), cos(theta0/2)] (negative yaw error): the only axis and sign for which the
    state of phi0 = 170 deg, theta0 = 10 deg rounds to the printed [0.992 0.087 -0.008 0.087].
    """
    if initial_state == "printed":
        return TABLE_3_2_Q0 / np.linalg.norm(TABLE_3_2_Q0)
    if initial_state == "angles":
        h_phi = math.radians(TABLE_3_2_PHI0_DEG) / 2.0
        h_th = math.radians(TABLE_3_2_THETA0_DEG) / 2.0
        q_xy = np.array([math.sin(h_phi), 0.0, 0.0, math.cos(h_phi)])
        q_z = np.array([0.0, 0.0, -math.sin(h_th), math.cos(h_th)])
        return quat_mul(q_xy, q_z)
    raise ValueError(
        f"initial_state: unknown initial state {initial_state!r} (choose from {', '.join(INITIAL_STATES)})"
    )

TABLE_3_2_DURATION_S = 2.5

#: Thesis's printed inertia estimate (section 4.3), used by Table 5.1 and its stand simulations.
STAND_J1 = 0.02
STAND_J2 = 0.032
STAND_START_DEG = -45.0
STAND_TARGET_DEG = 45.0
STAND_RATE_HZ = 50.0
STAND_DURATION_S = 5.0

#: Table 3.2 as printed (updates in the first 2.5 s) and the issue's independent check of the spec.
THESIS_TABLE_3_2: dict[int, dict[str, int]] = {
    100: {"3.12": 204, "3.17": 103, "3.18": 99, "periodic": 250},
    1000: {"3.12": 2019, "3.17": 152, "3.18": 145, "periodic": 2500},
}
INDEPENDENT_TABLE_3_2: dict[int, dict[str, int]] = {
    100: {"3.12": 202, "3.17": 88, "3.18": 98},
    1000: {"3.12": 2009, "3.17": 150, "3.18": 144},
}
#: Table 5.2 (the stand experiments, first 5 s at 50 Hz), for comparison only (real hardware).
THESIS_TABLE_5_2: dict[str, int] = {"3.12": 160, "3.17": 163, "3.18": 69, "periodic": 250}


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines a simulate run (what the CLI parses, what provenance records)."""

    scenario: str = "table3.2"
    rule: str = "periodic"
    alpha: float = 0.1
    delta_e: float = 0.1
    relative: bool = False
    rate_hz: float | None = None  # None: 100 Hz (table3.2), 50 Hz (stand-step)
    duration_s: float | None = None  # None: 2.5 s / 5 s
    variant: str = "corrected"
    runs: int = 1
    inertia_spread: float | None = None  # None: 0.1 when runs > 1, else 0
    seed: int = 0
    substeps: int | None = None
    jacobian_coords: str = "decomposition"
    initial_state: str = "printed"  # table3.2 only: "printed" q0 or the stated "angles" (table_3_2_q0)

    def resolved(self) -> RunSpec:
        from dataclasses import replace

        if self.scenario not in SCENARIOS:
            raise ValueError(
                f"scenario: unknown scenario {self.scenario!r} (choose from {', '.join(SCENARIOS)})"
            )
        rate = (
            self.rate_hz
            if self.rate_hz is not None
            else (100.0 if self.scenario == "table3.2" else STAND_RATE_HZ)
        )
        dur = self.duration_s
        if dur is None:
            dur = TABLE_3_2_DURATION_S if self.scenario == "table3.2" else STAND_DURATION_S
        spread = self.inertia_spread if self.inertia_spread is not None else (0.1 if self.runs > 1 else 0.0)
        if not (isinstance(rate, int | float) and rate > 0 and math.isfinite(rate)):
            raise ValueError(f"rate: must be a positive number of Hz, got {rate!r}")
        if not (isinstance(dur, int | float) and dur > 0 and math.isfinite(dur)):
            raise ValueError(f"duration: must be > 0 s, got {dur!r}")
        if self.initial_state not in INITIAL_STATES:
            raise ValueError(
                f"initial_state: unknown initial state {self.initial_state!r} "
                f"(choose from {', '.join(INITIAL_STATES)})"
            )
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ValueError(f"runs: must be an integer >= 1, got {self.runs!r}")
        if not (0.0 <= spread <= 0.5):
            raise ValueError(f"inertia-spread: must lie in [0, 0.5], got {spread!r}")
        return replace(self, rate_hz=float(rate), duration_s=float(dur), inertia_spread=float(spread))


def perturbed_inertias(
    J_hat: np.ndarray, n: int, spread: float, rng: np.random.Generator, nominal_first: bool = True
) -> np.ndarray:
    """n inertias J = J^ + dJ, dJ symmetric with |dJ_ij| <= spread J^_11 (uniform), J positive definite.

    Draws that are not positive definite are redrawn. With nominal_first, run 0 is J^ itself.
    """
    return InertiaStream(J_hat, spread, rng, nominal_first).take(n)


class InertiaStream:
    """The inertias of perturbed_inertias handed out in order, a block at a time (for chunked batches).

    take(a) then take(b) gives exactly perturbed_inertias(a + b) (the candidates are drawn from the one
    generator in the same order; a block's surplus candidates are kept for the next block).
    """

    def __init__(self, J_hat: np.ndarray, spread: float, rng: np.random.Generator,
                 nominal_first: bool = True) -> None:
        self.J_hat = np.asarray(J_hat, dtype=float)
        self.spread = float(spread)
        self.rng = rng
        self.nominal_pending = nominal_first
        self.pool = np.empty((0, 3, 3))

    def take(self, n: int) -> np.ndarray:
        out = np.empty((n, 3, 3))
        if n == 0:
            return out
        if self.spread == 0.0:
            out[:] = self.J_hat
            return out
        i = 0
        if self.nominal_pending:
            out[0] = self.J_hat
            self.nominal_pending = False
            i = 1
        bound = self.spread * self.J_hat[0, 0]
        while len(self.pool) < n - i:
            m = max(64, 2 * (n - i - len(self.pool)))
            upper = self.rng.uniform(-bound, bound, (m, 3, 3))
            dJ = np.triu(upper) + np.swapaxes(np.triu(upper, 1), -1, -2)
            J = self.J_hat + dJ
            self.pool = np.concatenate((self.pool, J[np.linalg.eigvalsh(J)[:, 0] > 0]))
        out[i:] = self.pool[: n - i]
        self.pool = self.pool[n - i :]
        return out


def _params(spec: RunSpec) -> ControllerParams:
    if spec.scenario == "table3.2":
        return TABLE_3_1.replace(variant=spec.variant)
    return table_5_1(STAND_J1, STAND_J2, variant=spec.variant)


def design_inertia(spec: RunSpec) -> np.ndarray:
    """J^ of the scenario (3, 3): the centre of its inertia perturbations."""
    if spec.scenario == "table3.2":
        return _params(spec).J_hat
    return np.diag([STAND_J1, STAND_J1, STAND_J2])


def inertia_stream(spec: RunSpec) -> InertiaStream:
    """The run-by-run inertias of a (resolved) spec: run i of any chunking is run i of one batch."""
    return InertiaStream(design_inertia(spec), spec.inertia_spread, np.random.default_rng(spec.seed))


def run(
    spec: RunSpec,
    *,
    full: bool = True,
    counts_only: bool = False,
    progress: Callable[[int], None] | None = None,
) -> SimResult:
    """Simulate a RunSpec (one run, or spec.runs runs in one vectorised batch); see core.simulate for
    full and counts_only."""
    spec = spec.resolved()
    J = inertia_stream(spec).take(spec.runs)
    return run_inertias(spec, J if spec.runs > 1 else J[0], full=full, counts_only=counts_only,
                        progress=progress)


def run_inertias(
    spec: RunSpec,
    J: np.ndarray,
    *,
    full: bool = True,
    counts_only: bool = False,
    progress: Callable[[int], None] | None = None,
    keep: int | None = None,
    metrics: bool = False,
    alpha: np.ndarray | None = None,
    delta_e: np.ndarray | None = None,
) -> SimResult:
    """Simulate the resolved spec's scenario for the given inertias: (3, 3) one run, (n, 3, 3) a batch of n
    (a chunk of a larger batch: spec.runs is not used). keep and metrics as core.simulate. alpha or
    delta_e (n,) replace the spec's with one value per run (several sweep points in one batch)."""
    params = _params(spec)
    n = 1 if J.ndim == 2 else len(J)
    batch = () if J.ndim == 2 else (n,)
    rule = make_rule(
        spec.rule,
        params,
        alpha=spec.alpha if alpha is None else alpha,
        delta_e=spec.delta_e if delta_e is None else delta_e,
        relative=spec.relative,
        batch_shape=batch,
        jacobian_coords=spec.jacobian_coords,
    )
    if spec.scenario == "table3.2":
        x0 = RigidBodyPlant.initial_state(table_3_2_q0(spec.initial_state), TABLE_3_2_W0)
        if batch:
            x0 = np.tile(x0, (n, 1))
        plant: Any = RigidBodyPlant(J, gyroscopic=spec.variant == "corrected")
    else:
        J_roll = J[:, 0, 0].copy() if batch else float(J[0, 0])
        target = math.radians(STAND_TARGET_DEG)
        plant = StandPlant(OneAxisStand(J_roll=J_roll), lambda t: target, STAND_J2)
        x0 = np.array([math.radians(STAND_START_DEG), 0.0])
        if batch:
            x0 = np.tile(x0, (n, 1))
    res = simulate(
        plant,
        params,
        rule,
        x0,
        spec.rate_hz,
        spec.duration_s,
        substeps=spec.substeps,
        full=full,
        counts_only=counts_only,
        progress=progress,
        keep=keep,
        metrics=metrics,
    )
    if spec.scenario == "stand-step":
        res.extra["roll_rad"] = _stand_roll(res, target)
    return res


def _stand_roll(res: SimResult, target: float) -> np.ndarray:
    """Roll angle from the recorded error (the stand's error is a pure roll: q1 = sin((ref - roll)/2))."""
    if res.q is None:
        return np.full_like(res.phi, np.nan)
    err = 2.0 * np.arctan2(res.q[..., 0], res.q[..., 3])
    return target - err


# --- Table 3.2 -------------------------------------------------------------------------------------
TABLE_RULES: tuple[str, ...] = ("3.12", "3.17", "3.18", "periodic")


def table_3_2(
    variants: tuple[str, ...] = ("thesis", "corrected"),
    rates: tuple[int, ...] = (100, 1000),
    *,
    jacobian_coords: str = "decomposition",
    initial_state: str = "printed",
    substeps: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """Table 3.2 recomputed: one row per (rate, rule): "printed" (the thesis), "independent" (the issue's
    check of the spec), the count per variant and "<variant>_diff_pct" against the printed count.
    initial_state: "printed" q0 or the stated "angles" (see table_3_2_q0)."""
    rows = []
    for rate in rates:
        for rule in TABLE_RULES:
            row: dict[str, Any] = {
                "rate_hz": rate,
                "rule": rule,
                "printed": THESIS_TABLE_3_2[rate][rule],
                "independent": INDEPENDENT_TABLE_3_2[rate].get(rule),
            }
            for variant in variants:
                spec = RunSpec(
                    "table3.2",
                    rule,
                    0.1,
                    0.1,
                    False,
                    float(rate),
                    TABLE_3_2_DURATION_S,
                    variant,
                    jacobian_coords=jacobian_coords,
                    substeps=substeps,
                    initial_state=initial_state,
                )
                count = run(spec, full=False, counts_only=True, progress=progress).updates
                row[variant] = count
                row[f"{variant}_diff_pct"] = 100.0 * (count - row["printed"]) / row["printed"]
            rows.append(row)
    return rows


def format_table(rows: list[dict[str, Any]], variants: tuple[str, ...] = ("thesis", "corrected")) -> str:
    """Table 3.2 as a Markdown table (counts, share of the baseline, difference to the thesis)."""
    head = ["f (Hz)", "rule", "thesis (printed)", "independent check"]
    for v in variants:
        head += [f"{v} variant", f"{v} vs printed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        base = r["rate_hz"] * TABLE_3_2_DURATION_S
        cells = [
            str(r["rate_hz"]),
            r["rule"],
            f"{r['printed']} ({100 * r['printed'] / base:.0f} %)",
            "-" if r["independent"] is None else str(r["independent"]),
        ]
        for v in variants:
            if v in r:
                cells += [f"{r[v]} ({100 * r[v] / base:.0f} %)", f"{r[f'{v}_diff_pct']:+.1f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
