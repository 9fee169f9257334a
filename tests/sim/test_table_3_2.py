"""Table 3.2 in the thesis variant: within 5 % of the printed counts (see docs/table-3-2.md)."""

import math

import numpy as np
import pytest

from benchtool.model.controller import decompose
from benchtool.model.params import TABLE_3_1
from benchtool.model.rules import make_rule
from benchtool.sim.core import RigidBodyPlant, simulate
from benchtool.sim.scenarios import (
    TABLE_3_2_Q0,
    TABLE_3_2_W0,
    THESIS_TABLE_3_2,
    RunSpec,
    run,
    table_3_2_q0,
)


def _count(rule, rate, variant="thesis", coords="decomposition"):
    spec = RunSpec(rule=rule, rate_hz=float(rate), variant=variant, jacobian_coords=coords)
    return run(spec, full=False, counts_only=True).updates


CELLS = [(100, "3.12"), (100, "3.17"), (100, "3.18"), (1000, "3.12"), (1000, "3.18")]


@pytest.mark.slow
@pytest.mark.parametrize("rate,rule", CELLS)
def test_thesis_variant_within_5_percent(rate, rule):
    printed = THESIS_TABLE_3_2[rate][rule]
    assert abs(_count(rule, rate) - printed) <= 0.05 * printed


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="(3.17) at 1 kHz: 134 with Appendix A's coordinates (-12 %), see docs")
def test_linearised_rule_at_1khz_within_5_percent():
    assert abs(_count("3.17", 1000) - 152) <= 0.05 * 152


@pytest.mark.slow
def test_linearised_rule_depends_on_the_jacobian_coordinates():
    """Quaternion coordinates move the 100 Hz cell to the independent check's 88 and bring 1 kHz to 5 %."""
    q100 = _count("3.17", 100, coords="quaternion")
    assert abs(q100 - 88) <= 0.05 * 88 and abs(q100 - 103) > 0.05 * 103
    q1000 = _count("3.17", 1000, coords="quaternion")
    assert abs(q1000 - 152) <= 0.05 * 152


def test_corrected_guaranteed_rule_is_more_conservative():
    """T* carries the factor 2 in the corrected variant: a larger bound, more updates than 204."""
    assert _count("3.12", 100, "corrected") > 1.1 * THESIS_TABLE_3_2[100]["3.12"]


# --- rule (3.17): what the printed data fix and what they do not (docs/table-3-2.md, "Rule (3.17)") ---------
def test_stated_angles_round_to_the_printed_initial_quaternion():
    """phi0 = 170 deg, theta0 = 10 deg (section 3.3's text) is the state the printed q0 rounds; the printed
    q0 itself, normalised, has theta0 = 10.51 deg."""
    q = table_3_2_q0("angles")
    d = decompose(q)
    assert math.degrees(float(d.phi)) == pytest.approx(170.0, abs=1e-9)
    assert math.degrees(float(d.theta)) == pytest.approx(10.0, abs=1e-9)
    np.testing.assert_array_equal(np.round(q, 3), TABLE_3_2_Q0)
    assert math.degrees(float(decompose(table_3_2_q0("printed")).theta)) == pytest.approx(10.51, abs=0.01)


def _box_counts(rule, rate, coords="decomposition", n=24, seed=0):
    """Counts for n initial states uniform in the rounding box of the printed q0 (+-0.0005 per component)."""
    rng = np.random.default_rng(seed)
    Q = TABLE_3_2_Q0 + rng.uniform(-5e-4, 5e-4, (n, 4))
    p = TABLE_3_1.replace(variant="thesis")
    r = make_rule(rule, p, alpha=0.1, delta_e=0.1, batch_shape=(n,), jacobian_coords=coords)
    x0 = RigidBodyPlant.initial_state(Q, np.tile(TABLE_3_2_W0, (n, 1)))
    plant = RigidBodyPlant(p.J_hat, gyroscopic=False)
    return simulate(plant, p, r, x0, float(rate), 2.5, full=False, counts_only=True).updates


@pytest.mark.slow
def test_linearised_cells_are_not_fixed_by_the_printed_precision_of_q0():
    """Within the rounding of q0, (3.18) moves by at most 2 % but (3.17) spreads over more than the whole
    +-5 % band at 1 kHz in both coordinates: the cell cannot tell the readings apart."""
    heuristic = _box_counts("3.18", 1000)
    assert heuristic.max() - heuristic.min() <= 0.02 * 145
    for coords in ("decomposition", "quaternion"):
        lin = _box_counts("3.17", 1000, coords)
        assert lin.max() - lin.min() > 2 * 0.05 * 152, coords


@pytest.mark.slow
def test_stated_angles_swap_which_reading_meets_the_printed_cells():
    """From the stated angles the quaternion reading is within 5 % in both columns and Appendix A's in
    neither; the other rules stay within 5 % (docs: a fact about this state, not evidence for a reading)."""

    def count(rule, rate, coords="decomposition"):
        spec = RunSpec(
            rule=rule, rate_hz=float(rate), variant="thesis", jacobian_coords=coords, initial_state="angles"
        )
        return run(spec, full=False, counts_only=True).updates

    for rate in (100, 1000):
        printed = THESIS_TABLE_3_2[rate]["3.17"]
        assert abs(count("3.17", rate, "quaternion") - printed) <= 0.05 * printed
        assert abs(count("3.17", rate) - printed) > 0.05 * printed
        for rule in ("3.12", "3.18"):
            assert (
                abs(count(rule, rate) - THESIS_TABLE_3_2[rate][rule]) <= 0.05 * THESIS_TABLE_3_2[rate][rule]
            )
