"""Table 3.2 in the thesis variant: within 5 % of the printed counts (see docs/table-3-2.md)."""

import pytest

from benchtool.sim.scenarios import THESIS_TABLE_3_2, RunSpec, run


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
