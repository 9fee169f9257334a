"""A reference step on a stand at rest: the script (and the plant's Python controller) update at once.

What real ArduCopter SITL showed (docs/sitl.md): after the -45 deg hold of table5_2's 3.17-0.1 the stand is
at rest, ahrs:get_gyro() reads a residual bias of a few 1e-4 rad/s, and (3.17)'s left side is linear in the
rate: with the bias pointing the favourable way it stays below zero, no update ever came and the stand held
-45 deg. The rule's stored state is about the error to the old reference, so a reference moved by more
than benchtool.model.rules.REFERENCE_STEP_DEG forces an update in both on-board controllers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchtool.model import controller as ctl
from benchtool.model import quaternion
from benchtool.model.params import table_5_1
from benchtool.model.rules import make_rule
from benchtool.plant.onboard import Onboard
from benchtool.protocols import board_contract as bc

from .conftest import board_params

BIAS = (0.00035, 0.0003, 0.0004)  # rad/s: what SITL's ahrs:get_gyro() read at rest, roll the favourable way
AT_MINUS_45 = (math.cos(math.radians(-22.5)), math.sin(math.radians(-22.5)), 0.0, 0.0)  # scalar-first
RC_MINUS_45, RC_PLUS_45 = 1000, 2000  # us of roll stick at ANGLE_MAX 45 deg


def test_the_python_rules_alone_never_fire_on_a_biased_stand_at_rest():
    """The finding itself: (3.8) and (3.17) fed the states SITL logged do not fire after the step."""
    cp = table_5_1(0.0145, 0.0265)
    body = quaternion.from_euler(math.radians(-45.0) + 0.006, 0.0, 0.0)
    w = np.array(BIAS)
    for name in ("3.8", "3.17"):
        rule = make_rule(name, cp, alpha=0.1)
        q = quaternion.error_quaternion(body, quaternion.from_euler(math.radians(-45.0), 0.0, 0.0))
        rule.decide(q, w)
        rule.commit(q, w, ctl.control(q, w, cp))
        after = quaternion.error_quaternion(body, quaternion.from_euler(math.radians(45.0), 0.0, 0.0))
        assert not rule.decide(after, w), name


def _rows(b) -> list:
    return b.board.take("log")


@pytest.mark.parametrize("rule", [1, 3])  # (3.8), (3.17)
def test_a_reference_step_at_rest_forces_an_update_on_the_script(bench, rule):
    b = bench(ETC_RULE=rule, ETC_ALPHA=0.1)
    b.arm()
    b.board.set_rc({1: RC_MINUS_45, 2: 1500, 3: 1000, 4: 1500}, True)
    for _ in range(100):  # 2 s on the -45 deg reference, at rest, the gyro biased
        assert b.step(quat=AT_MINUS_45, gyro=BIAS).alive
    hold = _rows(b)
    b.board.set_rc({1: RC_PLUS_45, 2: 1500, 3: 1000, 4: 1500}, True)
    assert b.step(quat=AT_MINUS_45, gyro=BIAS).alive
    (row,) = _rows(b)
    i = {name: k for k, (name, _) in enumerate(bc.EVENT_FIELDS)}
    off = 1  # a logged row is the Lua table of the event fields: 1-based
    assert row[off + i["updated"]] == 1
    assert row[off + i["updates"]] == hold[-1][off + i["updates"]] + 1
    assert row[off + i["tau_x"]] > 0.05  # a torque towards +45 deg (N.m), not the hold's ~0
    # 1 us of stick jitter (0.09 deg) is no reference step: no update forced by it
    before = row[off + i["updates"]]
    for k in range(20):
        b.board.set_rc({1: RC_PLUS_45 - (k % 2), 2: 1500, 3: 1000, 4: 1500}, True)
        b.step(quat=AT_MINUS_45, gyro=BIAS)
    rows = _rows(b)
    forced = [r for r in rows if r[off + i["updated"]] == 1]
    assert len(forced) < 20 and rows[-1][off + i["updates"]] - before == len(forced)


def test_the_plants_python_controller_updates_on_a_reference_step_too():
    params = board_params(ETC_RULE=3, ETC_ALPHA=0.1)
    onboard = Onboard(params)
    est = (math.radians(-45.0), 0.0, 0.0) + BIAS
    for _ in range(100):
        onboard.sample(est, (math.radians(-45.0), 0.0, 0.0), params)
    n = onboard.updates
    s = onboard.sample(est, (math.radians(45.0), 0.0, 0.0), params)
    assert s.updated and onboard.updates == n + 1 and onboard.tau[0] > 0.05
    s = onboard.sample(est, (math.radians(45.4), 0.0, 0.0), params)  # under 1 deg: the rule decides
    assert onboard.updates == n + 1 + int(s.updated)
