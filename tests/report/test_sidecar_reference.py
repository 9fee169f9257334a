"""The reference of a stock ArduCopter's tlog from the step runner's sidecar (its ATTITUDE_TARGET is its own
attitude controller's target, not the contract's echo)."""

from __future__ import annotations

import math

from benchtool.report.sidecars import reference_from_sidecar


def test_steps_from_the_first_send_to_the_end_on_the_run_axis():
    side = {"reference": {"steps": [
        {"roll_deg": 0.0, "board_start_s": 100.0, "board_end_s": 102.0},
        {"roll_deg": -45.0, "pitch_deg": 0.0, "board_start_s": 102.0, "board_end_s": 107.0},
    ]}}
    steps = reference_from_sidecar(side, 90.0)
    assert [(a, b) for a, b, *_ in steps] == [(10.0, 12.0), (12.0, 17.0)]
    assert steps[1][2] == -math.radians(45.0) and steps[1][3] == 0.0


def test_no_usable_steps_is_no_reference():
    assert reference_from_sidecar(None, 0.0) == []
    assert reference_from_sidecar({"reference": {"steps": [{"roll_deg": 1.0}]}}, 0.0) == []
    assert reference_from_sidecar({"reference": {"steps": [
        {"roll_deg": 1.0, "board_start_s": 5.0, "board_end_s": 5.0}]}}, 0.0) == []
    assert reference_from_sidecar({"reference": "rc"}, 0.0) == []
