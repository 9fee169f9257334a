"""Bifilar and trifilar pendulum formulas: hand-derived cases and the exact nonlinear pendulum integrated."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from benchtool.model.pendulum import (
    G0,
    bifilar_inertia,
    mean_period,
    pendulum_inertia,
    trifilar_inertia,
)


def test_bifilar_hand_derived_case():
    # m = 1.2 kg, L = 1.0 m, b = 0.4 m, T = 2.0 s: torque per rad m g (b/2)^2 / L = 0.470719 N m,
    # J = k T^2 / (4 pi^2) = 1.882877 / 39.47842 = 0.047694 kg m^2 (worked on paper with g = 9.80665).
    assert bifilar_inertia(1.2, 1.0, 0.4, 2.0) == pytest.approx(0.047694, abs=1e-6)


def test_trifilar_hand_derived_case():
    # m = 2 kg, L = 0.8 m, R = 0.15 m, T = 1.5 s: k = 2 g 0.0225 / 0.8 = 0.551624 N m/rad,
    # J = 0.551624 * 2.25 / 39.478 = 0.031439 kg m^2.
    assert trifilar_inertia(2.0, 0.8, 0.15, 1.5) == pytest.approx(0.031439, abs=1e-6)


def _exact_period(J: float, m: float, L: float, r: float, amplitude: float) -> float:
    """Integrate the exact pendulum: wires of length L from the top ring (radius r) to the body's attachment
    points (radius r); twisting by th lifts the body by h = L - sqrt(L² - 4 r² sin²(th/2)). Energy:
    1/2 J th'^2 + 1/2 m h'^2 + m g h. Returns the period from upward zero crossings."""

    def h_and_dh(th):
        s2 = 4 * r * r * math.sin(th / 2) ** 2
        root = math.sqrt(L * L - s2)
        dh = (2 * r * r * math.sin(th)) / (2 * root)  # d/dth of -root = (d s2/dth)/(2 root)
        return L - root, dh

    def rhs(_t, y):
        th, w = y
        _, dh = h_and_dh(th)
        eps = 1e-7  # d2h/dth2 numerically; it only matters at second order in the amplitude
        d2h = (h_and_dh(th + eps)[1] - h_and_dh(th - eps)[1]) / (2 * eps)
        # Lagrange: (J + m dh^2) th'' + m dh d2h th'^2 + m g dh = 0
        acc = -(m * dh * d2h * w * w + m * G0 * dh) / (J + m * dh * dh)
        return [w, acc]

    sol = solve_ivp(rhs, (0.0, 8.0), [amplitude, 0.0], max_step=0.005, rtol=1e-10, atol=1e-12,
                    dense_output=True)
    t = np.linspace(0.0, 8.0, 80001)
    th = sol.sol(t)[0]
    up = np.where((th[:-1] < 0) & (th[1:] >= 0))[0]
    tc = t[up] - th[up] * (t[up + 1] - t[up]) / (th[up + 1] - th[up])
    return float(np.mean(np.diff(tc)))


@pytest.mark.parametrize("kind,spacing,radius", [("bifilar", 0.4, 0.2), ("trifilar", 0.15, 0.15)])
def test_formula_recovers_the_exact_pendulums_inertia(kind, spacing, radius):
    J_true, m, L = 0.05, 1.2, 1.0
    T = _exact_period(J_true, m, L, radius, amplitude=0.01)
    res = pendulum_inertia(kind, m, L, spacing, [T])
    assert res.J_kg_m2 == pytest.approx(J_true, rel=2e-4)


def test_mean_period_from_timed_swings_and_interval():
    period, sem, n = mean_period([20.1, 20.3, 20.2], swings_per_timing=10)
    assert period == pytest.approx(2.02)
    assert sem == pytest.approx(0.01 / math.sqrt(3), rel=1e-9)
    assert n == 3
    res = pendulum_inertia("bifilar", 1.2, 1.0, 0.4, [20.1, 20.3, 20.2], swings_per_timing=10,
                           tare_kg_m2=0.001)
    assert res.J_kg_m2 == pytest.approx(bifilar_inertia(1.2, 1.0, 0.4, 2.02) - 0.001)
    lo, hi = res.ci95_kg_m2
    assert lo < res.J_kg_m2 < hi
    # the half-width: t(0.975, 2) * J * 2 sem / T
    assert hi - res.J_kg_m2 == pytest.approx(4.302653 * (res.J_kg_m2 + 0.001) * 2 * sem / 2.02, rel=1e-5)


def test_bad_pendulum_inputs():
    with pytest.raises(ValueError):
        pendulum_inertia("bifilar", 1.0, 1.0, 0.4, [])
    with pytest.raises(ValueError):
        pendulum_inertia("quadrifilar", 1.0, 1.0, 0.4, [2.0])
    with pytest.raises(ValueError):
        pendulum_inertia("bifilar", -1.0, 1.0, 0.4, [2.0])
