"""The triggering rules of chapter 3: when to recompute the (otherwise held) control torque.

One implementation for the simulator, the replay plant and any analysis that re-evaluates a log. A rule is
evaluated at every sample against its own stored state (x_k, D_k, T(q_k), ... of the last update):

    rule = make_rule("3.17", params, alpha=0.1)
    rule.reset()
    if rule.decide(q, w):            # the first sample after reset always updates
        out = control(q, w, params)
        rule.commit(q, w, out)       # store x_k, D_k, T(q_k), the Jacobian at q_k (only now)
        tau_held = out.tau

Batch mode: make_rule(..., batch_shape=(N,)) keeps per-run state; decide returns a bool array and
commit(q, w, out, mask) stores only where mask is true. q is the error quaternion (normalised and sign-fixed
here, as in the controller), w the body rate (rad/s).
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from benchtool.model.controller import (
    ControlOutput,
    artificial_torque,
    decomposition_coords,
    jacobian_T,
    normalize_error,
    t_star,
)
from benchtool.model.params import ControllerParams

Array = NDArray[np.float64]

#: Rule names (the keys of board_contract.RULE_NAMES; a test checks they agree) and what they are.
RULES: dict[str, str] = {
    "periodic": "baseline: update at every sample",
    "3.8": "direct: w'[T(q_k) - T(q)] - (w - w_k)'D_k w_k > alpha w_k'D_k w_k",
    "3.12": "guaranteed: w'T(q_k) + ||w|| ||T*(q)|| - (w - w_k)'D_k w_k > w_k'D_k w_k",
    "3.17": "linearised: -w'[grad T(q_k)](q - q_k) - (w - w_k)'D_k w_k > alpha w_k'D_k w_k",
    "3.18": "heuristic: ||x - x_k|| > delta_e",
    "3.18-relative": "heuristic, relative: ||x - x_k|| > delta_e ||x_k||",
}


@runtime_checkable
class TriggerRule(Protocol):
    name: str

    def reset(self) -> None: ...

    def decide(self, q: ArrayLike, w: ArrayLike) -> bool | NDArray[np.bool_]: ...

    def commit(
        self, q: ArrayLike, w: ArrayLike, out: ControlOutput, mask: ArrayLike | None = None
    ) -> None: ...


#: A reference that has moved by more than this (the angle between the reference attitudes) since the
#: reference of the last control update forces an update, whatever the rule says. The rules' stored state
#: (T(q_k), the (3.17) Jacobian at q_k) is about the error to the old reference, and the Lyapunov rules (3.8)
#: and (3.17) cannot fire on a stand at rest: their left side is linear in the body rate, so a gyro whose
#: residual bias points the favourable way keeps it below zero for ever (real ArduCopter SITL, table5_2's
#: 3.17-0.1: ahrs:get_gyro() read +0.0003 rad/s at rest and the stand never left -45 deg). 1 deg is 11 us
#: of RC stick at ANGLE_MAX 45 deg: receiver jitter does not force updates. The thesis's references are
#: steps at t = 0, which the first update after reset covers, so its numbers (Tables 3.2, 5.2) are the
#: same with it and without it (tests/model/test_reference_forced.py).
REFERENCE_STEP_DEG = 1.0
#: |q_ref . q_ref_k| below this: the references differ by more than REFERENCE_STEP_DEG (the angle between
#: two attitudes is 2 acos|a . b|). The on-board Lua script is rendered with this number.
REFERENCE_STEP_COS = math.cos(math.radians(REFERENCE_STEP_DEG) / 2.0)


def _dot(a: Array, b: Array) -> Array:
    return np.sum(a * b, axis=-1)


def reference_moved(q_ref: ArrayLike, q_ref_k: ArrayLike | None) -> bool | NDArray[np.bool_]:
    """Whether the reference attitude q_ref has turned by more than REFERENCE_STEP_DEG from q_ref_k, the
    reference of the last update (unit quaternions, any sign; None or NaN: no update yet, so False: the
    first sample after reset updates anyway)."""
    if q_ref_k is None:
        return False
    with np.errstate(invalid="ignore"):
        cos = np.abs(_dot(np.asarray(q_ref, dtype=float), np.asarray(q_ref_k, dtype=float)))
        moved = cos < REFERENCE_STEP_COS
    return bool(moved) if np.ndim(moved) == 0 else moved


class ReferenceForced:
    """A rule with the reference-move forced update: what the on-board controllers evaluate (the plant's
    Python one and the Lua script alike). decide(q, w, q_ref) is the rule's decision or'ed with
    `reference_moved(q_ref, reference of the last update)`; commit(q, w, out, mask, q_ref) stores q_ref with
    the rule's state. Without q_ref (a reference that does not move, as the simulator's) it is the rule."""

    def __init__(self, rule: TriggerRule) -> None:
        self.rule = rule
        self.name = rule.name
        self.q_ref_k: Array | None = None

    def reset(self) -> None:
        self.rule.reset()
        self.q_ref_k = None

    def decide(self, q: ArrayLike, w: ArrayLike, q_ref: ArrayLike | None = None) -> bool | NDArray[np.bool_]:
        fires = self.rule.decide(q, w)
        if q_ref is None:
            return fires
        moved = reference_moved(q_ref, self.q_ref_k)
        return (bool(fires) or bool(moved)) if np.ndim(fires) == 0 else np.logical_or(fires, moved)

    def commit(self, q: ArrayLike, w: ArrayLike, out: ControlOutput, mask: ArrayLike | None = None,
               q_ref: ArrayLike | None = None) -> None:
        self.rule.commit(q, w, out, mask)
        if q_ref is None:
            return
        ref = np.asarray(q_ref, dtype=float)
        if mask is None:
            self.q_ref_k = ref.copy()
            return
        m = np.asarray(mask, dtype=bool)[..., None]
        if self.q_ref_k is None:  # NaN: no update yet (reference_moved is False there)
            self.q_ref_k = np.full(np.broadcast_shapes(ref.shape, m.shape[:-1] + (4,)), np.nan)
        self.q_ref_k = np.where(m, ref, self.q_ref_k)


class _Rule:
    """Shared state handling: x_k, D_k w_k, w_k'D_k w_k, whether an update happened since reset."""

    name = "?"

    def __init__(self, params: ControllerParams, batch_shape: tuple[int, ...] = ()) -> None:
        self.params = params
        self.batch_shape = tuple(batch_shape)
        self.reset()

    def reset(self) -> None:
        s = self.batch_shape
        self.has = np.zeros(s, dtype=bool)
        self.q_k = np.zeros(s + (4,))
        self.q_k[..., 3] = 1.0
        self.w_k = np.zeros(s + (3,))
        self.D_k = np.zeros(s + (3, 3))
        self.Dw_k = np.zeros(s + (3,))
        self.wDw_k = np.zeros(s)
        self.T_k = np.zeros(s + (3,))
        self.updates = np.zeros(s, dtype=np.int64)

    # subclasses: _fires(q, w) -> bool array (q normalised); _store(q, w, out, mask) for extra state
    def _fires(self, q: Array, w: Array) -> Array:  # pragma: no cover - abstract
        raise NotImplementedError

    def _store(self, q: Array, w: Array, out: ControlOutput, mask: Array) -> None:
        return None

    def decide(self, q: ArrayLike, w: ArrayLike) -> bool | NDArray[np.bool_]:
        qn = normalize_error(q)
        w = np.asarray(w, dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            fires = np.logical_or(~self.has, self._fires(qn, w))
        return bool(fires) if fires.ndim == 0 else fires

    def commit(self, q: ArrayLike, w: ArrayLike, out: ControlOutput, mask: ArrayLike | None = None) -> None:
        qn = normalize_error(q)
        w = np.asarray(w, dtype=float)
        m = np.ones(self.batch_shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        m = np.broadcast_to(m, self.batch_shape)
        if not np.any(m):
            return
        D = np.asarray(out.D, dtype=float)
        Dw = np.einsum("...ij,...j->...i", D, w)
        m1 = m[..., None]
        self.q_k = np.where(m1, qn, self.q_k)
        self.w_k = np.where(m1, w, self.w_k)
        self.D_k = np.where(m[..., None, None], D, self.D_k)
        self.Dw_k = np.where(m1, Dw, self.Dw_k)
        self.wDw_k = np.where(m, _dot(w, Dw), self.wDw_k)
        self.T_k = np.where(m1, np.asarray(out.T, dtype=float), self.T_k)
        self.has = self.has | m
        self.updates = self.updates + m
        self._store(qn, w, out, m)

    def commit_rows(
        self, rows: NDArray[np.intp] | slice, q: ArrayLike, w: ArrayLike, out: ControlOutput
    ) -> None:
        """commit for the runs `rows` of a 1-D batch only: q, w and out hold those runs alone.

        The same state as commit(q_all, w_all, out_all, mask) with mask true at `rows`, stored in place; the
        simulator uses it to run the control law only on the runs that update (a few % at 1 kHz).
        """
        qn = normalize_error(q)
        w = np.asarray(w, dtype=float)
        D = np.asarray(out.D, dtype=float)
        Dw = np.einsum("...ij,...j->...i", D, w)
        self.q_k[rows] = qn
        self.w_k[rows] = w
        self.D_k[rows] = D
        self.Dw_k[rows] = Dw
        self.wDw_k[rows] = _dot(w, Dw)
        self.T_k[rows] = np.asarray(out.T, dtype=float)
        self.has[rows] = True
        self.updates[rows] += 1
        self._store_rows(rows, qn, w, out)

    def _store_rows(self, rows: NDArray[np.intp] | slice, q: Array, w: Array, out: ControlOutput) -> None:
        return None

    def _damping_terms(self, w: Array) -> Array:
        """(w - w_k)' D_k w_k"""
        return _dot(w - self.w_k, self.Dw_k)


class Periodic(_Rule):
    name = "periodic"

    def decide(self, q: ArrayLike, w: ArrayLike) -> bool | NDArray[np.bool_]:
        # every sample updates: what _Rule.decide returns, without normalising q first
        shape = np.broadcast_shapes(np.shape(q)[:-1], self.batch_shape)
        return True if shape == () else np.ones(shape, dtype=bool)

    def _fires(self, q: Array, w: Array) -> Array:
        return np.ones(np.broadcast_shapes(q.shape[:-1], self.batch_shape), dtype=bool)


class Direct(_Rule):
    """(3.8): evaluates T(q) at every sample (the expensive, discarded rule)."""

    name = "3.8"

    def __init__(self, params: ControllerParams, alpha: float, batch_shape: tuple[int, ...] = ()) -> None:
        self.alpha = alpha
        super().__init__(params, batch_shape)

    def _fires(self, q: Array, w: Array) -> Array:
        T = artificial_torque(q, self.params)
        return _dot(w, self.T_k - T) - self._damping_terms(w) > self.alpha * self.wDw_k


class Guaranteed(_Rule):
    """(3.12) with the bound T* (3.13)."""

    name = "3.12"

    def _fires(self, q: Array, w: Array) -> Array:
        ts = np.sqrt(np.sum(t_star(q, self.params) ** 2, axis=-1))
        wn = np.sqrt(_dot(w, w))
        return _dot(w, self.T_k) + wn * ts - self._damping_terms(w) > self.wDw_k


class Linearised(_Rule):
    """(3.17): T linearised at q_k; the Jacobian is computed only at updates (in the chosen coordinates)."""

    name = "3.17"

    def __init__(
        self,
        params: ControllerParams,
        alpha: float,
        batch_shape: tuple[int, ...] = (),
        coords: str = "decomposition",
    ) -> None:
        if coords not in ("decomposition", "quaternion"):
            raise ValueError(f"coords: must be 'decomposition' or 'quaternion', got {coords!r}")
        self.alpha = alpha
        self.coords = coords
        self.jacobian_evaluations = 0
        super().__init__(params, batch_shape)

    def _coords(self, q: Array) -> Array:
        return decomposition_coords(q) if self.coords == "decomposition" else q

    def reset(self) -> None:
        super().reset()
        n = 5 if self.coords == "decomposition" else 4
        self.c_k = np.zeros(self.batch_shape + (n,))
        self.G_k = np.zeros(self.batch_shape + (3, n))

    def _store(self, q: Array, w: Array, out: ControlOutput, mask: Array) -> None:
        if self.batch_shape == ():
            self.c_k = self._coords(q)
            self.G_k = jacobian_T(q, self.params, self.coords)
            self.jacobian_evaluations += 1
            return
        qm = np.broadcast_to(q, self.batch_shape + (4,))[mask]  # only the runs that update
        self.c_k = self.c_k.copy()
        self.G_k = self.G_k.copy()
        self.c_k[mask] = self._coords(qm)
        self.G_k[mask] = jacobian_T(qm, self.params, self.coords)
        self.jacobian_evaluations += int(np.count_nonzero(mask))

    def _store_rows(self, rows: NDArray[np.intp] | slice, q: Array, w: Array, out: ControlOutput) -> None:
        self.c_k[rows] = self._coords(q)
        self.G_k[rows] = jacobian_T(q, self.params, self.coords)
        self.jacobian_evaluations += len(q)

    def _fires(self, q: Array, w: Array) -> Array:
        dT = np.einsum("...ij,...j->...i", self.G_k, self._coords(q) - self.c_k)
        return -_dot(w, dT) - self._damping_terms(w) > self.alpha * self.wDw_k


class Heuristic(_Rule):
    """(3.18): ||[q - q_k; w - w_k]|| > delta_e, or > delta_e ||x_k|| in the relative form."""

    name = "3.18"

    def __init__(
        self, params: ControllerParams, delta_e: float, relative: bool, batch_shape: tuple[int, ...] = ()
    ) -> None:
        self.delta_e = delta_e
        self.relative = relative
        if relative:
            self.name = "3.18-relative"
        super().__init__(params, batch_shape)

    def _fires(self, q: Array, w: Array) -> Array:
        e2 = _dot(q - self.q_k, q - self.q_k) + _dot(w - self.w_k, w - self.w_k)
        if self.relative:
            x2 = _dot(self.q_k, self.q_k) + _dot(self.w_k, self.w_k)
            return e2 > self.delta_e**2 * x2
        return e2 > self.delta_e**2


def make_rule(
    name: str,
    params: ControllerParams,
    *,
    alpha: Any = 0.1,
    delta_e: Any = 0.1,
    relative: bool = False,
    batch_shape: tuple[int, ...] = (),
    jacobian_coords: str = "decomposition",
) -> TriggerRule:
    """A fresh rule by name ("periodic", "3.8", "3.12", "3.17", "3.18", "3.18-relative").

    alpha is used by (3.8) and (3.17) and must lie in [0, 1[ (0 only makes sense for (3.8), figure 3.2);
    delta_e > 0 by (3.18); relative=True turns "3.18" into "3.18-relative". jacobian_coords picks the
    coordinates of (3.17)'s linearisation: "decomposition" (qx, qy, qz, qp, qw) (Appendix A) or "quaternion".
    In a batch, alpha and delta_e may also be arrays of batch_shape: one value per run (a sweep simulates
    several parameter values in one batch; each run's numbers are those of a batch of its value alone).
    """
    if name not in RULES:
        raise ValueError(f"rule: unknown rule {name!r} (choose from {', '.join(RULES)})")
    if not isinstance(params, ControllerParams):
        raise ValueError("params: must be a ControllerParams")
    shape = tuple(int(n) for n in batch_shape)
    alpha = _parameter("alpha", alpha, shape, lambda a: 0.0 <= a < 1.0, "must lie in [0, 1[")
    delta_e = _parameter("delta_e", delta_e, shape, lambda d: d > 0.0 and np.isfinite(d), "must be > 0")
    if name == "periodic":
        return Periodic(params, shape)
    if name == "3.8":
        return Direct(params, alpha, shape)
    if name == "3.12":
        return Guaranteed(params, shape)
    if name == "3.17":
        return Linearised(params, alpha, shape, jacobian_coords)
    return Heuristic(params, delta_e, relative or name == "3.18-relative", shape)


def _parameter(name: str, value: Any, shape: tuple[int, ...], ok: Any, problem: str) -> Any:
    """A float, or (per run) a float array of the batch's shape, every value checked."""
    if isinstance(value, np.ndarray) and shape:
        if value.shape != shape or not np.issubdtype(value.dtype, np.number):
            raise ValueError(f"{name}: per-run values must be numbers of the batch's shape {shape}")
        if not all(ok(float(v)) for v in np.unique(value)):
            raise ValueError(f"{name}: {problem}, got {value!r}")
        return value.astype(float)
    if not (isinstance(value, int | float) and not isinstance(value, bool) and ok(value)):
        raise ValueError(f"{name}: {problem}, got {value!r}")
    return float(value)
