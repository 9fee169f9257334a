"""The model's forced update when the reference moves (rules.REFERENCE_STEP_DEG, ReferenceForced).

One model for the simulator, the plant's Python controller and the Lua script (rendered with
REFERENCE_STEP_COS). The thesis's references are steps at t = 0: the first update after reset covers them, so
the forced update changes no count the simulator publishes (Tables 3.2 and 5.2), checked here run by run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchtool.firmware.script import render_script
from benchtool.model import controller as ctl
from benchtool.model import quaternion
from benchtool.model.params import table_5_1
from benchtool.model.rules import (
    REFERENCE_STEP_COS,
    REFERENCE_STEP_DEG,
    ReferenceForced,
    make_rule,
    reference_moved,
)
from benchtool.sim import scenarios as sc
from benchtool.sim.core import RigidBodyPlant, StandPlant, default_substeps

BIAS = np.array([0.00035, 0.0003, 0.0004])  # rad/s: what SITL's ahrs:get_gyro() read at rest


def _roll(deg: float) -> np.ndarray:
    return quaternion.from_euler(math.radians(deg), 0.0, 0.0)


def test_moved_means_more_than_one_degree_either_sign_and_batched():
    assert REFERENCE_STEP_DEG == 1.0
    assert not reference_moved(_roll(0.9), _roll(0.0)) and reference_moved(_roll(1.1), _roll(0.0))
    assert not reference_moved(-_roll(0.5), _roll(0.0))  # q and -q are one attitude
    assert not reference_moved(_roll(90.0), None)  # no update yet: the first one comes anyway
    got = reference_moved(np.stack([_roll(0.2), _roll(3.0)]), np.stack([_roll(0.0), np.full(4, np.nan)]))
    assert got.tolist() == [False, False]  # NaN: that run had no update yet
    assert f"local REF_STEP_COS = {REFERENCE_STEP_COS!r}" in render_script()  # the Lua script's number


@pytest.mark.parametrize("name", ["3.8", "3.17"])
def test_a_reference_step_at_rest_forces_one_update_and_jitter_none(name):
    cp = table_5_1(0.0145, 0.0265)
    body = quaternion.from_euler(math.radians(-45.0) + 0.006, 0.0, 0.0)
    rule = ReferenceForced(make_rule(name, cp, alpha=0.1))
    rule.reset()

    def sample(ref_deg: float) -> bool:
        q_ref = _roll(ref_deg)
        q = quaternion.error_quaternion(body, q_ref)
        if rule.decide(q, BIAS, q_ref):
            rule.commit(q, BIAS, ctl.control(q, BIAS, cp), q_ref=q_ref)
            return True
        return False

    assert sample(-45.0)  # the first after reset
    assert not any(sample(-45.0) for _ in range(50))  # at rest, biased gyro: the rule alone never fires
    assert sample(45.0)  # the step forces one
    assert not any(sample(45.0 - 0.09 * (k % 2)) for k in range(20))  # 1 us of stick: forces nothing


def test_batched_commit_keeps_the_reference_of_each_runs_last_update():
    cp = table_5_1(0.0145, 0.0265)
    rule = ReferenceForced(make_rule("3.18", cp, delta_e=10.0, batch_shape=(2,)))
    rule.reset()
    q = np.stack([quaternion.error_quaternion(_roll(0.0), _roll(10.0))] * 2)
    w = np.zeros((2, 3))
    refs = np.stack([_roll(10.0), _roll(10.0)])
    assert rule.decide(q, w, refs).tolist() == [True, True]
    rule.commit(q, w, ctl.control(q, w, cp), np.array([True, False]), q_ref=refs)
    moved = np.stack([_roll(20.0), _roll(20.0)])
    assert rule.decide(q, w, moved).tolist() == [True, True]  # run 0 by the reference, run 1 never updated
    assert np.isnan(rule.q_ref_k[1]).all()


def _count_with_the_forced_update(spec: sc.RunSpec) -> int:
    """The scenario's run sample by sample through ReferenceForced, fed the scenario's reference."""
    spec = spec.resolved()
    params = sc._params(spec)
    rule = ReferenceForced(make_rule(spec.rule, params, alpha=spec.alpha, delta_e=spec.delta_e))
    rule.reset()
    if spec.scenario == "table3.2":
        plant = RigidBodyPlant(params.J_hat, gyroscopic=spec.variant == "corrected")
        x = RigidBodyPlant.initial_state(sc.table_3_2_q0(spec.initial_state), sc.TABLE_3_2_W0)
        reference = lambda t: np.array([0.0, 0.0, 0.0, 1.0])  # noqa: E731 (the identity: body to level)
    else:
        target = math.radians(sc.STAND_TARGET_DEG)
        plant = StandPlant(sc.OneAxisStand(J_roll=sc.STAND_J1), lambda t: target, sc.STAND_J2)
        x = np.array([math.radians(sc.STAND_START_DEG), 0.0])
        reference = lambda t: quaternion.from_euler(plant.reference(t), 0.0, 0.0)  # noqa: E731
    dt, n = 1.0 / spec.rate_hz, int(round(spec.duration_s * spec.rate_hz))
    tau, updates = np.zeros(3), 0
    for k in range(n):
        q, w = plant.measure(x, k * dt)
        q_ref = reference(k * dt)
        if rule.decide(q, w, q_ref):
            out = ctl.control(q, w, params)
            rule.commit(q, w, out, q_ref=q_ref)
            tau, updates = out.tau, updates + 1
        x = plant.step(x, tau, dt, default_substeps(spec.rate_hz))
    return updates


@pytest.mark.parametrize("scenario", ["table3.2", "stand-step"])
@pytest.mark.parametrize("rule", ["3.8", "3.12", "3.17", "3.18"])
def test_the_simulators_published_counts_do_not_change(scenario, rule):
    spec = sc.RunSpec(scenario=scenario, rule=rule)
    published = int(sc.run(spec, counts_only=True).updated.sum())
    assert _count_with_the_forced_update(spec) == published
