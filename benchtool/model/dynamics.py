"""Rigid-body attitude dynamics (eq. 2.9) and the one-axis roll stand, integrated with RK4.

State of the 3-DOF body: x = [q_b (4, scalar-last, body -> reference), w (3, body rate, rad/s)] as one array
(..., 7). q_b' = 1/2 q_b o [w, 0]; J w' = (J w) x w + tau (the gyroscopic term; the thesis's simulation
dropped it, gyroscopic=False reproduces that). J is any symmetric positive-definite (3, 3) matrix, or a batch
(..., 3, 3). Everything broadcasts over leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from benchtool.model.quaternion import body_rate_derivative
from benchtool.units import STANDARD_GRAVITY_M_S2

Array = NDArray[np.float64]

G_STANDARD = STANDARD_GRAVITY_M_S2  # m/s^2


def _matvec(M: Array, v: Array) -> Array:
    # explicit sum (not einsum/matmul) so batched and scalar runs round identically
    return M[..., 0] * v[..., 0:1] + M[..., 1] * v[..., 1:2] + M[..., 2] * v[..., 2:3]


def _cross(a: Array, b: Array) -> Array:
    # written out: np.cross's axis juggling costs more than the arithmetic at these sizes
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1), axis=-1)


def rigid_body_derivative(
    q_body: ArrayLike,
    w: ArrayLike,
    tau: ArrayLike,
    J: ArrayLike,
    gyroscopic: bool = True,
    J_inv: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """(q_b', w') of eq. (2.9) for torque tau (N.m) and inertia J (kg.m^2)."""
    w = np.asarray(w, dtype=float)
    J = np.asarray(J, dtype=float)
    Ji = np.linalg.inv(J) if J_inv is None else np.asarray(J_inv, dtype=float)
    rhs = np.asarray(tau, dtype=float)
    if gyroscopic:
        rhs = _cross(_matvec(J, w), w) + rhs
    return body_rate_derivative(q_body, w), _matvec(Ji, rhs)


def _rows(M: Array) -> tuple[Array, ...]:
    """The nine entries of (..., 3, 3) as contiguous arrays (row-major), so the inner loop never strides."""
    return tuple(M[..., i, j].copy() for i in range(3) for j in range(3))


def _deriv(
    x: tuple[Array, ...],
    tau: tuple[Array, ...],
    J: tuple[Array, ...],
    Ji: tuple[Array, ...],
    gyroscopic: bool,
) -> tuple[Array, ...]:
    """d/dt [q_b, w], component by component (the inner loop of every simulation).

    x, tau, J and Ji are tuples of components (7, 3, 9, 9 arrays of the batch shape): stacking into
    (..., 7) and slicing strided columns cost more than the arithmetic at batch sizes of 10^3-10^4.
    """
    q1, q2, q3, q4, w1, w2, w3 = x
    t1, t2, t3 = tau
    if gyroscopic:
        h1 = J[0] * w1 + J[1] * w2 + J[2] * w3
        h2 = J[3] * w1 + J[4] * w2 + J[5] * w3
        h3 = J[6] * w1 + J[7] * w2 + J[8] * w3
        t1 = h2 * w3 - h3 * w2 + t1
        t2 = h3 * w1 - h1 * w3 + t2
        t3 = h1 * w2 - h2 * w1 + t3
    return (
        0.5 * (q4 * w1 + q2 * w3 - q3 * w2),
        0.5 * (q4 * w2 + q3 * w1 - q1 * w3),
        0.5 * (q4 * w3 + q1 * w2 - q2 * w1),
        -0.5 * (q1 * w1 + q2 * w2 + q3 * w3),
        Ji[0] * t1 + Ji[1] * t2 + Ji[2] * t3,
        Ji[3] * t1 + Ji[4] * t2 + Ji[5] * t3,
        Ji[6] * t1 + Ji[7] * t2 + Ji[8] * t3,
    )


#: the rows of a cross product a x b = a[_NEXT] * b[_PREV] - a[_PREV] * b[_NEXT] (component i: i+1, i+2)
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _deriv_stacked(x: Array, tau: Array, Jc: tuple[Array, ...], Jic: tuple[Array, ...], gyroscopic: bool,
                   out: Array) -> Array:
    """_deriv on the stacked state x (7, ...) into out (7, ...): the same products and sums in the same
    order, element by element, done on the three components of a vector at once (a third of numpy's calls).

    Jc[j], Jic[j]: column j of J and J^-1, (3, ...), so that J w = Jc[0] w1 + Jc[1] w2 + Jc[2] w3 row by row
    as _deriv's h1, h2, h3.
    """
    q, w, q4 = x[:3], x[4:], x[3]
    w1, w2, w3 = x[4], x[5], x[6]
    w_next, w_prev = w[_NEXT], w[_PREV]
    t = tau
    if gyroscopic:
        h = Jc[0] * w1 + Jc[1] * w2 + Jc[2] * w3
        t = h[_NEXT] * w_prev - h[_PREV] * w_next + t
    # q-dot 1..3: 0.5 (q4 w_i + q_{i+1} w_{i+2} - q_{i+2} w_{i+1}); q-dot 4: -0.5 q.w
    np.multiply(0.5, q4 * w + q[_NEXT] * w_prev - q[_PREV] * w_next, out=out[:3])
    np.multiply(-0.5, x[0] * w1 + x[1] * w2 + x[2] * w3, out=out[3, ...])
    t1, t2, t3 = t[0], t[1], t[2]
    np.add(Jic[0] * t1 + Jic[1] * t2, Jic[2] * t3, out=out[4:])
    return out


class RigidBodyRK4:
    """RK4 of eq. (2.9) for one inertia J (3, 3) or a batch (..., 3, 3), with J's entries unpacked once.

    The simulator keeps one per plant; `rk4_step` builds one per call. Same arithmetic either way. The step
    works on the stacked state (7, ...) with _deriv_stacked: _deriv's arithmetic in a third of the calls.
    """

    def __init__(self, J: ArrayLike, gyroscopic: bool = True, J_inv: ArrayLike | None = None) -> None:
        J = np.asarray(J, dtype=float)
        Ji = np.linalg.inv(J) if J_inv is None else np.asarray(J_inv, dtype=float)
        self.J = _rows(J)
        self.Ji = _rows(Ji)
        # column j of J as (3, ...): rows J[0, j], J[1, j], J[2, j], contiguous
        self.Jc = tuple(np.ascontiguousarray(np.moveaxis(J[..., :, j], -1, 0)) for j in range(3))
        self.Jic = tuple(np.ascontiguousarray(np.moveaxis(Ji[..., :, j], -1, 0)) for j in range(3))
        self.gyroscopic = gyroscopic

    def _columns(self, ndim: int) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
        """Jc, Jic with the batch axes of a state of ndim batch axes (an unbatched J broadcasts)."""
        def fit(c: Array) -> Array:
            return c.reshape((3,) + (1,) * (ndim - (c.ndim - 1)) + c.shape[1:])

        return tuple(fit(c) for c in self.Jc), tuple(fit(c) for c in self.Jic)

    def step(self, state: ArrayLike, tau: ArrayLike, dt: float, substeps: int = 1,
             normalize: bool = True) -> Array:
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
        x0 = np.asarray(state, dtype=float)
        tau = np.asarray(tau, dtype=float)
        shape = np.broadcast_shapes(x0.shape[:-1], tau.shape[:-1])
        # components first and contiguous: one copy (none when the state is a step's own output)
        x = np.ascontiguousarray(np.moveaxis(np.broadcast_to(x0, shape + (7,)), -1, 0))
        t = np.ascontiguousarray(np.moveaxis(np.broadcast_to(tau, shape + (3,)), -1, 0))
        Jc, Jic = self._columns(len(shape))
        g = self.gyroscopic
        h = dt / substeps
        hh = 0.5 * h
        h6 = h / 6.0
        k1, k2, k3, k4 = (np.empty((7,) + shape) for _ in range(4))
        for _ in range(substeps):
            _deriv_stacked(x, t, Jc, Jic, g, k1)
            _deriv_stacked(x + hh * k1, t, Jc, Jic, g, k2)
            _deriv_stacked(x + hh * k2, t, Jc, Jic, g, k3)
            _deriv_stacked(x + h * k3, t, Jc, Jic, g, k4)
            x = x + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out = np.empty((7,) + shape)
        if normalize:
            q1, q2, q3, q4 = x[0], x[1], x[2], x[3]
            n = np.sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)
            np.divide(x[:4], n, out=out[:4])
        else:
            out[:4] = x[:4]
        out[4:] = x[4:]
        # (..., 7) as a view of the component-first buffer: its columns stay contiguous for the next step
        # and for the measurement
        return np.moveaxis(out, 0, -1)


def rk4_step(
    state: ArrayLike,
    tau: ArrayLike,
    dt: float,
    J: ArrayLike,
    substeps: int = 1,
    gyroscopic: bool = True,
    J_inv: ArrayLike | None = None,
    normalize: bool = True,
) -> Array:
    """Advance x = [q_b, w] by dt with the torque held constant (zero-order hold), RK4 in `substeps` steps.

    normalize re-projects q_b on the unit sphere after the step (RK4 drifts off it at O(h^5)).
    """
    if substeps < 1:
        raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
    return RigidBodyRK4(J, gyroscopic, J_inv).step(state, tau, dt, substeps, normalize)


def kinetic_energy(w: ArrayLike, J: ArrayLike) -> Array:
    w = np.asarray(w, dtype=float)
    return 0.5 * np.sum(w * _matvec(np.asarray(J, dtype=float), w), axis=-1)


def angular_momentum_norm(w: ArrayLike, J: ArrayLike) -> Array:
    """|J w| (body frame; conserved in free rotation because the rotation preserves lengths)."""
    Jw = _matvec(np.asarray(J, dtype=float), np.asarray(w, dtype=float))
    return np.sqrt(np.sum(Jw * Jw, axis=-1))


@dataclass(frozen=True)
class OneAxisStand:
    """The thesis's one-axis stand (section 4.4): roll about a cable through one arm.

    J_roll (kg.m^2) about the cable; bearing friction viscous_Nms (N.m.s/rad) and coulomb_Nm (N.m,
    smoothed as coulomb_Nm tanh(p / coulomb_smoothing_rad_s) so RK4 sees a smooth right-hand side);
    a centre-of-mass offset of com_offset_m (m, positive = above the cable) with mass mass_kg gives the
    gravity torque m g l sin(roll) (destabilising above, restoring for a negative offset).
    """

    J_roll: float | Array
    viscous_Nms: float = 0.0
    coulomb_Nm: float = 0.0
    mass_kg: float = 0.0
    com_offset_m: float = 0.0
    coulomb_smoothing_rad_s: float = 0.01
    g: float = G_STANDARD

    def __post_init__(self) -> None:
        # J_roll may be an array (a batch of stands with perturbed inertia)
        J = np.asarray(self.J_roll, dtype=float)
        if not (np.all(np.isfinite(J)) and np.all(J > 0)):
            raise ValueError(f"J_roll: must be > 0, got {self.J_roll!r}")
        for name in ("viscous_Nms", "coulomb_Nm", "mass_kg"):
            if not math.isfinite(getattr(self, name)) or not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if not self.coulomb_smoothing_rad_s > 0:
            raise ValueError("coulomb_smoothing_rad_s: must be > 0")

    def accel(self, roll: ArrayLike, p: ArrayLike, tau_x: ArrayLike) -> Array:
        """p' (rad/s^2) for roll (rad), roll rate p (rad/s) and applied roll torque tau_x (N.m)."""
        roll = np.asarray(roll, dtype=float)
        p = np.asarray(p, dtype=float)
        acc = np.asarray(tau_x, dtype=float)
        # a term whose coefficient is 0 adds exactly 0: skipped (the same numbers, a quarter of the work
        # for the frictionless stand the thesis simulated)
        if self.viscous_Nms or self.coulomb_Nm:
            acc = acc - (self.viscous_Nms * p + self.coulomb_Nm * np.tanh(p / self.coulomb_smoothing_rad_s))
        if self._gravity_gain:
            acc = acc + self._gravity_gain * np.sin(roll)
        return acc / self.J_roll

    @property
    def _gravity_gain(self) -> float:
        return self.mass_kg * self.g * self.com_offset_m

    @property
    def state_free(self) -> bool:
        """True when p' depends on the torque alone (no friction, no gravity torque)."""
        return not (self.viscous_Nms or self.coulomb_Nm or self._gravity_gain)

    def step(
        self, roll: ArrayLike, p: ArrayLike, tau_x: ArrayLike, dt: float, substeps: int = 1
    ) -> tuple[Array, Array]:
        """Advance (roll, p) by dt with tau_x held, RK4 in `substeps` steps."""
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
        r = np.asarray(roll, dtype=float)
        v = np.asarray(p, dtype=float)
        h = dt / substeps
        if self.state_free:  # the torque is held: p' is one constant over the whole step
            # the general loop below with a1 = a2 = a3 = a4 = a, its constant products taken out once
            a = self.accel(r, v, tau_x)
            half_ha, ha, a_sum = 0.5 * h * a, h * a, a + 2.0 * a + 2.0 * a + a
            for _ in range(substeps):
                v2 = v + half_ha  # = v3
                v4 = v + ha
                r = r + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v2 + v4)
                v = v + (h / 6.0) * a_sum
            return r, v
        for _ in range(substeps):
            a1 = self.accel(r, v, tau_x)
            r2, v2 = r + 0.5 * h * v, v + 0.5 * h * a1
            a2 = self.accel(r2, v2, tau_x)
            r3, v3 = r + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = self.accel(r3, v3, tau_x)
            r4, v4 = r + h * v3, v + h * a3
            a4 = self.accel(r4, v4, tau_x)
            r = r + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return r, v
