"""Mass properties of parts against textbook results, origin invariance, the thesis quad, uncertainty."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from benchtool.model.inertia import (
    Part,
    Pattern,
    Tolerance,
    box_inertia,
    mass_properties,
    parallel_axis,
    propagate_linear,
    propagate_montecarlo,
    rotation_matrix,
)
from benchtool.records.parts_file import load_parts

REPO = Path(__file__).resolve().parents[2]
THESIS_QUAD = REPO / "calibrations" / "thesis-quad.toml"


def test_solid_cube_is_isotropic_in_any_orientation():
    m, a = 2.0, 0.3
    expected = m * a * a / 6.0  # textbook: solid cube about its centre
    for rot in [(0, 0, 0), (30, 0, 0), (10, 20, 30), (45, 35.26, 0)]:
        mp = mass_properties([Part("cube", "box", m, {"size_x": a, "size_y": a, "size_z": a},
                                   positions_m=((0.5, -1.0, 2.0),), rotation_deg=rot)])
        np.testing.assert_allclose(mp.inertia_kg_m2, expected * np.eye(3), atol=1e-15)
        np.testing.assert_allclose(mp.com_m, [0.5, -1.0, 2.0])


def test_rod_about_an_end():
    m, L = 0.5, 1.2
    rod = Part("rod", "rod", m, {"length": L}, axis="x", positions_m=((L / 2, 0.0, 0.0),))
    mp = mass_properties([rod])
    # about its centre m L^2/12, about an end m L^2/3 (textbook), none about its own axis
    np.testing.assert_allclose(np.diag(mp.inertia_kg_m2), [0.0, m * L * L / 12, m * L * L / 12], atol=1e-15)
    np.testing.assert_allclose(mp.about([0.0, 0.0, 0.0]), np.diag([0.0, m * L * L / 3, m * L * L / 3]),
                               atol=1e-15)


def test_offset_point_masses_two_body_formula():
    # Two point masses: about their centre of mass J = mu (|r|^2 I - r r'), mu the reduced mass.
    m1, m2, r = 1.0, 3.0, np.array([1.0, 2.0, 2.0])
    parts = [Part("a", "point", m1, positions_m=((0.0, 0.0, 0.0),)),
             Part("b", "point", m2, positions_m=(tuple(r),))]
    mp = mass_properties(parts)
    mu = m1 * m2 / (m1 + m2)
    np.testing.assert_allclose(mp.inertia_kg_m2, mu * (9.0 * np.eye(3) - np.outer(r, r)), atol=1e-14)
    np.testing.assert_allclose(mp.com_m, m2 * r / (m1 + m2))
    assert mp.inertia_kg_m2[0, 1] == pytest.approx(-mu * 2.0)  # a product of inertia, negative


def test_rotated_box_by_hand():
    m, a, b, c = 1.0, 0.4, 0.2, 0.1
    Ixx, Iyy, Izz = m * (b * b + c * c) / 12, m * (a * a + c * c) / 12, m * (a * a + b * b) / 12
    th = math.radians(30.0)
    mp = mass_properties([Part("box", "box", m, {"size_x": a, "size_y": b, "size_z": c},
                               rotation_deg=(0.0, 0.0, 30.0))])
    cs, sn = math.cos(th), math.sin(th)
    by_hand = np.array([[Ixx * cs * cs + Iyy * sn * sn, (Ixx - Iyy) * sn * cs, 0.0],
                        [(Ixx - Iyy) * sn * cs, Ixx * sn * sn + Iyy * cs * cs, 0.0],
                        [0.0, 0.0, Izz]])
    np.testing.assert_allclose(mp.inertia_kg_m2, by_hand, atol=1e-15)
    # any rotation: principal moments are the box's, the principal axes the rotated box axes
    rot = (12.0, -40.0, 77.0)
    mp = mass_properties([Part("box", "box", m, {"size_x": a, "size_y": b, "size_z": c}, rotation_deg=rot)])
    np.testing.assert_allclose(mp.principal_kg_m2, sorted([Ixx, Iyy, Izz]), rtol=1e-12)
    R = rotation_matrix(*(math.radians(x) for x in rot))
    order = np.argsort([Ixx, Iyy, Izz])
    for k in range(3):
        assert abs(abs(mp.principal_axes[:, k] @ R[:, order[k]]) - 1.0) < 1e-9


def test_pattern_of_point_masses_on_a_ring():
    m, r = 0.1, 0.3
    mp = mass_properties([Part("p", "point", m, pattern=Pattern(4, r, z_m=0.0, start_deg=17.0))])
    np.testing.assert_allclose(mp.inertia_kg_m2, np.diag([2 * m * r * r, 2 * m * r * r, 4 * m * r * r]),
                               atol=1e-15)


def test_full_parallel_axis_term_is_not_md2_per_axis():
    # a point at (0.31, 0, 0.033): about x only the z offset counts, about z only x; products from x z
    J = parallel_axis(np.zeros((3, 3)), 1.0, [0.31, 0.0, 0.033])
    assert J[0, 0] == pytest.approx(0.033**2)
    assert J[2, 2] == pytest.approx(0.31**2)
    assert J[1, 1] == pytest.approx(0.31**2 + 0.033**2)
    assert J[0, 2] == pytest.approx(-0.31 * 0.033)


def _as_single_copies(parts: list[Part], shift: np.ndarray) -> list[Part]:
    """Every copy as its own part at an explicit, shifted position (patterns unrolled by hand)."""
    out = []
    for p in parts:
        if p.pattern is None:
            positions = tuple(tuple(np.add(q, shift)) for q in p.positions_m)
            out.append(Part(p.name, p.shape, p.mass_kg, p.dims_m, positions, axis=p.axis,
                            rotation_deg=p.rotation_deg))
            continue
        for k, ang in enumerate(p.pattern.angles_rad()):
            r = p.pattern.radius_m
            pos = np.array([r * math.cos(ang), r * math.sin(ang), p.pattern.z_m])
            roll, pitch, yaw = p.rotation_deg
            assert roll == pitch == 0.0  # enough for the thesis quad: a yaw about z composes additively
            out.append(Part(f"{p.name}{k}", p.shape, p.mass_kg, p.dims_m, (tuple(pos + shift),), axis=p.axis,
                            rotation_deg=(0.0, 0.0, yaw + math.degrees(ang))))
    return out


def test_invariance_to_the_choice_of_origin():
    parts = load_parts(THESIS_QUAD).parts
    ref = mass_properties(parts)
    for shift in ([0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [-0.3, 0.07, -4.0]):
        moved = mass_properties(_as_single_copies(parts, np.array(shift)))
        np.testing.assert_allclose(moved.inertia_kg_m2, ref.inertia_kg_m2, atol=1e-14)
        np.testing.assert_allclose(moved.com_m, ref.com_m + shift, atol=1e-12)
        np.testing.assert_allclose(mass_properties(parts, origin_m=shift).inertia_kg_m2, ref.inertia_kg_m2,
                                   atol=1e-14)


def test_thesis_quad_in_the_accepted_range_and_equal_to_a_hand_sum():
    mp = mass_properties(load_parts(THESIS_QUAD).parts)
    Jx, Jy, Jz = np.diag(mp.inertia_kg_m2)
    assert 0.013 <= Jx <= 0.016
    assert 0.025 <= Jz <= 0.028
    assert Jx == pytest.approx(Jy, rel=1e-12)
    assert mp.mass_kg == pytest.approx(4 * 0.056 + 4 * 0.008 + 0.486 + 4 * 0.015)
    # the hand sum, written out from the thesis's numbers (section 4.3), with the corrected formulas
    M = 0.802
    zc = (4 * 0.056 * 0.033 + 4 * 0.008 * 0.064) / M
    d, L, s = 0.31, 0.3, 0.013
    motor_x = 4 * 0.056 * (0.028**2 / 4 + 0.029**2 / 12) + 2 * 0.056 * d * d + 4 * 0.056 * (0.033 - zc) ** 2
    prop_x = 4 * 0.008 * (0.125**2 / 4 + 0.01**2 / 12) + 2 * 0.008 * d * d + 4 * 0.008 * (0.064 - zc) ** 2
    box_x = 0.486 * (0.08**2 + 0.138**2) / 12 + 0.486 * zc**2
    arm_x = (2 * 0.015 * (s * s + s * s) / 12  # the two arms along x: their thin axis
             + 2 * 0.015 * ((L * L + s * s) / 12 + 0.15**2)  # the two along y: length and offset
             + 4 * 0.015 * zc**2)
    motor_z = 4 * 0.056 * (0.028**2 / 2 + d * d)
    prop_z = 4 * 0.008 * (0.125**2 / 2 + d * d)
    box_z = 0.486 * (0.08**2 + 0.08**2) / 12
    arm_z = 4 * 0.015 * ((L * L + s * s) / 12 + 0.15**2)
    assert Jx == pytest.approx(motor_x + prop_x + box_x + arm_x, rel=1e-12)
    assert Jz == pytest.approx(motor_z + prop_z + box_z + arm_z, rel=1e-12)
    assert mp.com_m[2] == pytest.approx(zc)


def test_linear_uncertainty_of_a_point_mass_is_exact_and_matches_monte_carlo():
    m, r, sm, sr = 0.2, 0.5, 0.01, 0.002
    part = Part("p", "point", m, pattern=Pattern(2, r), tolerance=Tolerance(mass_kg=sm, position_m=sr))
    lin = propagate_linear([part])
    # Jz = 2 m r^2: dJz = 2 r^2 dm (+) 4 m r dr, independent
    expected = math.hypot(2 * r * r * sm, 4 * m * r * sr)
    assert lin.inertia_kg_m2[2, 2] == pytest.approx(expected, rel=1e-6)
    assert lin.mass_kg == pytest.approx(2 * sm, rel=1e-9)  # the two copies' mass moves together
    mc = propagate_montecarlo([part], samples=4000, seed=3)
    assert mc.inertia_kg_m2[2, 2] == pytest.approx(expected, rel=0.06)
    again = propagate_montecarlo([part], samples=4000, seed=3)
    assert again.inertia_kg_m2[2, 2] == mc.inertia_kg_m2[2, 2]  # seeded


def test_box_inertia_primitive():
    np.testing.assert_allclose(box_inertia(12.0, 1.0, 2.0, 3.0), np.diag([13.0, 10.0, 5.0]))
