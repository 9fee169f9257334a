"""The mixer (2.10)-(2.11): torques and collective to motor pulse widths, its inverse, and saturation.

u_i is the pulse width in microseconds above the 1000 us offset (the ESC receives 1000 + u_i), motors
numbered as the thesis's figure 2.1:
    T = c_T sum u_i;  tau_x = d c_T (u3 - u4);  tau_y = d c_T (u2 - u1);  tau_z = c_D (u3 + u4 - u1 - u2).
c_T in N/us (thrust per us of pulse width), c_D in N.m/us, d in m. Broadcasts over leading axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

PWM_OFFSET_US = 1000.0
U_MIN_US = 100.0
U_MAX_US = 600.0


def _check(c_T: float, c_D: float, d: float) -> None:
    if not c_T > 0:
        raise ValueError(f"c_T: must be > 0 N/us, got {c_T!r}")
    if not c_D >= 0:
        raise ValueError(f"c_D: must be >= 0 N.m/us, got {c_D!r}")
    if not d > 0:
        raise ValueError(f"d: must be > 0 m, got {d!r}")


def mix(tau: ArrayLike, collective_us: ArrayLike, c_T: float, c_D: float, d: float) -> Array:
    """Pulse widths u (..., 4) (us above 1000) producing torque tau (..., 3) around a collective (us/motor).

    The thrust is 4 c_T collective_us. With c_D = 0 yaw torque cannot be produced and tau_z is ignored.
    """
    _check(c_T, c_D, d)
    tau = np.asarray(tau, dtype=float)
    U = np.asarray(collective_us, dtype=float)
    X = tau[..., 0] / (d * c_T)  # u3 - u4
    Y = tau[..., 1] / (d * c_T)  # u2 - u1
    Z = tau[..., 2] / c_D if c_D > 0 else np.zeros_like(X)  # (u3 + u4) - (u1 + u2)
    u1 = U - 0.25 * Z - 0.5 * Y
    u2 = U - 0.25 * Z + 0.5 * Y
    u3 = U + 0.25 * Z + 0.5 * X
    u4 = U + 0.25 * Z - 0.5 * X
    return np.stack(np.broadcast_arrays(u1, u2, u3, u4), axis=-1)


def unmix(u: ArrayLike, c_T: float, c_D: float, d: float) -> tuple[Array, Array]:
    """(tau (..., 3) N.m, thrust (...) N) produced by pulse widths u (..., 4) (us above 1000)."""
    _check(c_T, c_D, d)
    u = np.asarray(u, dtype=float)
    u1, u2, u3, u4 = u[..., 0], u[..., 1], u[..., 2], u[..., 3]
    tau = np.stack((d * c_T * (u3 - u4), d * c_T * (u2 - u1), c_D * (u3 + u4 - u1 - u2)), axis=-1)
    return tau, c_T * (u1 + u2 + u3 + u4)


def saturate(u: ArrayLike, u_min: float = U_MIN_US, u_max: float = U_MAX_US) -> Array:
    """Clip pulse widths to the linear window [u_min, u_max] us (above 1000)."""
    if not u_min <= u_max:
        raise ValueError(f"u_min: must not exceed u_max ({u_min!r} > {u_max!r})")
    return np.clip(np.asarray(u, dtype=float), u_min, u_max)


def pwm_us(u: ArrayLike) -> Array:
    """The pulse width the ESC receives: 1000 + u (us)."""
    return PWM_OFFSET_US + np.asarray(u, dtype=float)


def roll_mix(tau_x: ArrayLike, collective_us: ArrayLike, c_T: float, d: float) -> tuple[Array, Array]:
    """One-axis stand: (u3, u4) (us above 1000) giving tau_x = d c_T (u3 - u4) around a collective."""
    if not c_T > 0:
        raise ValueError(f"c_T: must be > 0 N/us, got {c_T!r}")
    if not d > 0:
        raise ValueError(f"d: must be > 0 m, got {d!r}")
    half = 0.5 * np.asarray(tau_x, dtype=float) / (d * c_T)
    U = np.asarray(collective_us, dtype=float)
    return U + half, U - half


def roll_unmix(u3: ArrayLike, u4: ArrayLike, c_T: float, d: float) -> Array:
    """Roll torque (N.m) of motors 3 and 4."""
    return d * c_T * (np.asarray(u3, dtype=float) - np.asarray(u4, dtype=float))
