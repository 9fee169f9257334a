"""Moment of inertia from a torsional (bifilar or trifilar) pendulum. Pure math, SI units.

Small-angle theory: the body hangs level on n equal vertical wires of length L, attached at distance R from
the vertical axis through its centre of mass, and twists about that axis. Each wire carries m g / n;
twisting by a small angle th swings its lower end sideways by R th, so its tension's horizontal component is
(m g / n) R th / L at lever arm R. The restoring torque is m g R² th / L for any n >= 2 (wires spread evenly),
so th'' = -(m g R² / (J L)) th and

    J = m g R² T² / (4 pi² L).

Bifilar: two wires a spacing b apart, R = b / 2, J = m g b² T² / (16 pi² L).
Trifilar: three wires on a circle of radius R (the platform's attachment radius), J = m g R² T² / (4 pi² L).

The period is the mean of several timings; a timing of k swings counts as one timing of T = t / k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from benchtool.units import STANDARD_GRAVITY_M_S2

#: Standard gravity (m/s²); pass the local value where known.
G0 = STANDARD_GRAVITY_M_S2

KINDS = ("bifilar", "trifilar")


def bifilar_inertia(mass_kg: float, length_m: float, spacing_m: float, period_s: float,
                    g: float = G0) -> float:
    """J of a body on two wires a spacing b apart: m g b² T² / (16 pi² L)."""
    return mass_kg * g * spacing_m**2 * period_s**2 / (16.0 * math.pi**2 * length_m)


def trifilar_inertia(mass_kg: float, length_m: float, radius_m: float, period_s: float,
                     g: float = G0) -> float:
    """J of a body on three wires on a circle of radius R: m g R² T² / (4 pi² L)."""
    return mass_kg * g * radius_m**2 * period_s**2 / (4.0 * math.pi**2 * length_m)


def attachment_radius(kind: str, spacing_m: float) -> float:
    """The wires' distance from the axis: half the spacing (bifilar), the spacing itself read as the
    attachment-circle radius (trifilar)."""
    if kind == "bifilar":
        return spacing_m / 2.0
    if kind == "trifilar":
        return spacing_m
    raise ValueError(f"unknown pendulum {kind!r} (choose from {', '.join(KINDS)})")


@dataclass(frozen=True)
class PendulumResult:
    kind: str
    mass_kg: float
    length_m: float
    spacing_m: float  # bifilar: wire spacing b; trifilar: attachment radius R
    period_s: float  # mean period
    period_sem_s: float  # standard error of the mean period (0 with one timing)
    timings: int
    J_kg_m2: float  # of whatever hangs, minus tare_kg_m2
    J_sem_kg_m2: float  # from the period's scatter only
    ci95_kg_m2: tuple[float, float]  # from the period's scatter only (t distribution)
    tare_kg_m2: float
    g_m_s2: float

    def to_dict(self) -> dict[str, object]:
        return {"kind": self.kind, "mass_kg": self.mass_kg, "length_m": self.length_m,
                "spacing_m": self.spacing_m, "period_s": self.period_s, "period_sem_s": self.period_sem_s,
                "timings": self.timings, "J_kg_m2": self.J_kg_m2, "J_sem_kg_m2": self.J_sem_kg_m2,
                "ci95_kg_m2": list(self.ci95_kg_m2), "tare_kg_m2": self.tare_kg_m2, "g_m_s2": self.g_m_s2}


def mean_period(times_s: Sequence[float], swings_per_timing: int = 1) -> tuple[float, float, int]:
    """Mean period and its standard error from timings of `swings_per_timing` full swings each."""
    t = np.asarray(times_s, dtype=float) / swings_per_timing
    if t.size == 0:
        raise ValueError("no timings")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("timings must be positive numbers")
    sem = float(np.std(t, ddof=1) / math.sqrt(t.size)) if t.size > 1 else 0.0
    return float(t.mean()), sem, int(t.size)


def pendulum_inertia(kind: str, mass_kg: float, length_m: float, spacing_m: float, times_s: Sequence[float],
                     *, swings_per_timing: int = 1, tare_kg_m2: float = 0.0, g: float = G0) -> PendulumResult:
    """J from a pendulum's geometry and timed swings; `tare_kg_m2` (an empty platform's J) is subtracted.

    `mass_kg` is everything that hangs (platform included when there is one)."""
    for name, value in (("mass", mass_kg), ("length", length_m), ("spacing", spacing_m)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive, got {value}")
    if swings_per_timing < 1:
        raise ValueError("swings per timing must be >= 1")
    period, sem, n = mean_period(times_s, swings_per_timing)
    radius = attachment_radius(kind, spacing_m)
    J_total = trifilar_inertia(mass_kg, length_m, radius, period, g)  # same law for both, R set per kind
    # J ~ T²: relative sigma doubles.
    j_sem = J_total * 2.0 * sem / period
    half = float(stats.t.ppf(0.975, n - 1)) * j_sem if n > 1 else 0.0
    J = J_total - tare_kg_m2
    return PendulumResult(kind, mass_kg, length_m, spacing_m, period, sem, n, J, j_sem, (J - half, J + half),
                          tare_kg_m2, g)
