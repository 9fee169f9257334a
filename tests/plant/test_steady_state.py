"""The stand's steady-state error off a 45 degree reference is what the truth declares (docs/plant.md).

The board (its real Board and Onboard classes, in-process, driven by its scheduler with no sockets) holds
+45 degrees; the mean attitude estimate and true roll over the last seconds must sit where
`Truth.steady_roll_offset` puts them (motor mismatch and centre-of-mass torque over the controller's
stiffness, the estimator's bias), within the dry-friction band it declares.
"""

from __future__ import annotations

import math
import statistics

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.plant.board import Board, BoardOptions
from benchtool.plant.onboard import Onboard
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth

M = mavlink
REF_DEG = 45.0


def _hold(seed: int, com_offset_m: float, settle_s: float = 4.0, average_s: float = 4.0):
    truth = load_truth(None, seed=seed, overrides={("stand", "com_offset_m"): com_offset_m})
    ph = Physics(truth, dt_s=1e-3, seed=seed)
    sched = Scheduler()
    board = Board(ph, sched, lambda data: None, Recorder(None), BoardOptions(50.0))
    board.onboard = Onboard(board.params)
    board.start()
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    r = math.radians(REF_DEG) / 2
    for msg in (
        client.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        client.set_attitude_target_encode(0, 1, 1, 0b111, [math.cos(r), math.sin(r), 0, 0], 0, 0, 0, 0.5),
    ):
        board.on_data(0, msg.pack(client))
    assert board.armed and board.reference[0] == pytest.approx(math.radians(REF_DEG))
    est, true = [], []
    end = settle_s + average_s
    last = -1.0
    while (ev := sched.pop_due(end)) is not None:  # what the plant's loop does, without the sockets
        t, fn = ev
        ph.advance_to(t)
        board.t = t
        fn(t)
        if t >= settle_s and t - last >= 0.02 - 1e-9:  # one look per control period
            last = t
            est.append(math.degrees(ph.estimate()[0]))
            true.append(math.degrees(ph.roll))
    return truth, statistics.fmean(est) - REF_DEG, statistics.fmean(true) - REF_DEG


@pytest.mark.parametrize(("seed", "com_offset_m"), [(0, 0.0), (7, 0.0), (2, 0.004)])
def test_the_stand_rests_where_the_truth_says(seed: int, com_offset_m: float) -> None:
    truth, est_off, true_off = _hold(seed, com_offset_m)
    want = truth.steady_roll_offset(math.radians(REF_DEG), _defaults())
    band = want["friction_band_deg"]
    # the mean of ~200 noisy estimates (0.3 deg sd) is good to ~0.03 deg: the band dominates
    tol = band + 0.05
    assert est_off == pytest.approx(want["offset_estimate_deg"], abs=tol), (est_off, want)
    assert true_off == pytest.approx(want["offset_true_deg"], abs=tol), (true_off, want)
    # the estimate and the truth differ by the estimator's declared bias, to the noise's mean
    assert est_off - true_off == pytest.approx(math.degrees(truth.roll_bias_rad), abs=0.1)


def test_seed_7_is_off_by_more_than_friction_alone_explains() -> None:
    """The motor mismatch, not friction, sets the size of the offset (so the check above can fail)."""
    truth = load_truth(None, seed=7)
    want = truth.steady_roll_offset(math.radians(REF_DEG), _defaults())
    assert abs(want["offset_estimate_deg"]) > 5 * want["friction_band_deg"]


def _defaults() -> dict[str, float]:
    from benchtool.protocols import board_contract as bc

    return {p.name: float(p.default) for p in bc.ALL_PARAMS}
