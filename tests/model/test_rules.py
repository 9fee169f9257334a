import numpy as np
import pytest

from benchtool.model import controller as C
from benchtool.model.params import TABLE_3_1
from benchtool.model.rules import RULES, make_rule
from benchtool.protocols.board_contract import RULE_NAMES

from ._states import random_states

RNG = np.random.default_rng(99)


def test_rule_names_match_the_board_contract():
    assert set(RULES) == set(RULE_NAMES)


@pytest.mark.parametrize("name", list(RULES))
def test_first_sample_always_updates(name):
    rule = make_rule(name, TABLE_3_1)
    q, w = random_states(RNG, 1)
    assert rule.decide(q[0], w[0]) is True
    rule.commit(q[0], w[0], C.control(q[0], w[0], TABLE_3_1))
    rule.reset()
    assert rule.decide(q[0], w[0]) is True


def test_periodic_updates_every_sample():
    rule = make_rule("periodic", TABLE_3_1)
    q, w = random_states(RNG, 50)
    for i in range(50):
        assert rule.decide(q[i], w[i])
        rule.commit(q[i], w[i], C.control(q[i], w[i], TABLE_3_1))


def _held(name, n=400, **kw):
    """A rule committed at random states, and perturbed states to evaluate it at."""
    q0, w0 = random_states(RNG, n, wmax=2.0)
    rule = make_rule(name, TABLE_3_1, batch_shape=(n,), **kw)
    out0 = C.control(q0, w0, TABLE_3_1)
    rule.commit(q0, w0, out0)
    dq = RNG.normal(size=q0.shape) * RNG.uniform(0, 0.05, (n, 1))
    q = q0 + dq
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w = w0 + RNG.normal(size=w0.shape) * RNG.uniform(0, 0.3, (n, 1))
    return rule, out0, q, w


def test_direct_rule_is_the_lyapunov_rate_test():
    """(3.8) fires iff V-dot(held torque) > -(1 - alpha) w_k'D_k w_k (eq. 3.6 with the exact gradient)."""
    alpha = 0.3
    rule, out0, q, w = _held("3.8", alpha=alpha)
    vdot = C.lyapunov_rate(q, w, out0.tau, None, TABLE_3_1)
    wk = rule.w_k
    wDw = np.einsum("ni,nij,nj->n", wk, out0.D, wk)
    margin = vdot + (1 - alpha) * wDw
    fires = rule.decide(q, w)
    clear = np.abs(margin) > 1e-12
    assert np.array_equal(fires[clear], (margin > 0)[clear])


def test_guaranteed_rule_keeps_vdot_nonpositive():
    rule, out0, q, w = _held("3.12")
    fires = rule.decide(q, w)
    vdot = C.lyapunov_rate(q, w, out0.tau, None, TABLE_3_1)
    assert np.all(vdot[~fires] <= 1e-12)
    assert 0 < np.count_nonzero(~fires) < len(fires)  # the test is not vacuous


def test_heuristic_rule_thresholds():
    for relative in (False, True):
        rule, out0, q, w = _held("3.18", delta_e=0.1, relative=relative)
        e = np.sqrt(np.sum((C.normalize_error(q) - rule.q_k) ** 2, 1) + np.sum((w - rule.w_k) ** 2, 1))
        xk = np.sqrt(np.sum(rule.q_k**2, 1) + np.sum(rule.w_k**2, 1))
        assert np.array_equal(rule.decide(q, w), e > (0.1 * xk if relative else 0.1))
    assert make_rule("3.18-relative", TABLE_3_1).relative


@pytest.mark.parametrize("coords", ["decomposition", "quaternion"])
def test_linearised_rule_uses_the_jacobian_at_the_last_update(coords):
    rule, out0, q, w = _held("3.17", alpha=0.1, jacobian_coords=coords)
    G = C.jacobian_T(rule.q_k, TABLE_3_1, coords)
    c = C.decomposition_coords if coords == "decomposition" else C.normalize_error
    dT = np.einsum("nij,nj->ni", G, c(q) - c(rule.q_k))
    lhs = -np.sum(w * dT, 1) - np.sum((w - rule.w_k) * rule.Dw_k, 1)
    assert np.array_equal(rule.decide(q, w), lhs > 0.1 * rule.wDw_k)
    assert rule.jacobian_evaluations == len(q)


@pytest.mark.parametrize("name", list(RULES))
def test_batch_equals_scalar_rules(name):
    n, steps = 6, 30
    q, w = random_states(RNG, n, wmax=1.0)
    batch = make_rule(name, TABLE_3_1, batch_shape=(n,))
    scalars = [make_rule(name, TABLE_3_1) for _ in range(n)]
    for _ in range(steps):
        q = q + RNG.normal(size=q.shape) * 0.02
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w = w + RNG.normal(size=w.shape) * 0.05
        m = batch.decide(q, w)
        out = C.control(q, w, TABLE_3_1)
        batch.commit(q, w, out, m)
        for i, r in enumerate(scalars):
            assert r.decide(q[i], w[i]) == m[i]
            if m[i]:
                r.commit(q[i], w[i], C.control(q[i], w[i], TABLE_3_1))
    assert list(batch.updates) == [r.updates for r in scalars]
    if name == "3.17":
        assert batch.jacobian_evaluations == int(batch.updates.sum())


@pytest.mark.parametrize(
    "kw,match", [({"alpha": 1.0}, "alpha"), ({"alpha": -0.1}, "alpha"), ({"delta_e": 0.0}, "delta_e")]
)
def test_bad_rule_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        make_rule("3.17", TABLE_3_1, **kw)
    with pytest.raises(ValueError, match="rule"):
        make_rule("3.99", TABLE_3_1)
