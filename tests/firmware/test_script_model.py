"""The script's controller and rules in the Lua VM against the Python model (vectors, trajectories)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchtool.model.controller import (
    artificial_torque,
    control,
    jacobian_T,
    normalize_error,
    potential_energy,
    t_star,
)
from benchtool.model.params import ControllerParams
from benchtool.model.rules import make_rule
from benchtool.sim.scenarios import RunSpec, run

FIELDS = ("phi", "theta", "kappa_xy", "kappa_z", "d_phi", "d_z")
F32 = dict(rtol=2e-6, atol=1e-7)  # float32 precision: what the board's 32-bit floats can hold anyway


@pytest.fixture(scope="module")
def lua():
    from tests.firmware.conftest import Bench

    return Bench().board


@pytest.fixture(scope="module")
def vectors(controller_spec):
    return json.loads((controller_spec / "controller-vectors.json").read_text())


def lua_params(board, p: ControllerParams):
    d = {k: v for k, v in p.to_dict().items() if k != "variant"}
    d["variant"] = 0 if p.variant == "corrected" else 1
    return board.runtime.table_from(d)


def _vec(board, xs):
    return board.runtime.table_from([float(x) for x in xs])


@pytest.mark.parametrize("variant", ["corrected", "thesis"])
def test_vectors_match_python_model_and_file(lua, vectors, variant):
    etc = lua.env.benchtool_etc
    p = ControllerParams(**vectors["params"]).replace(variant=variant)
    P = lua_params(lua, p)
    for case in vectors["cases"]:
        q, w = np.array(case["q"]), np.array(case["w"])
        out = etc.control(_vec(lua, q), _vec(lua, w), P)
        py = control(q, w, p)
        ref = case[variant]
        tau = [out.tau[i] for i in (1, 2, 3)]
        T = [out.T[i] for i in (1, 2, 3)]
        D = out.D
        Dm = [[D[1], D[2], 0.0], [D[2], D[3], 0.0], [0.0, 0.0, D[4]]]
        np.testing.assert_allclose(tau, py.tau, **F32, err_msg=f"tau {case['q']} {case['w']}")
        np.testing.assert_allclose(tau, ref["tau"], **F32)
        np.testing.assert_allclose(T, py.T, **F32)
        np.testing.assert_allclose(Dm, py.D, **F32)
        np.testing.assert_allclose(Dm, ref["D"], **F32)
        for name in FIELDS:
            np.testing.assert_allclose(out[name], getattr(py, name), **F32, err_msg=name)
            np.testing.assert_allclose(out[name], ref[name], **F32, err_msg=name)


@pytest.mark.parametrize("variant", ["corrected", "thesis"])
def test_torque_bound_jacobian_energy_match(lua, vectors, variant):
    etc = lua.env.benchtool_etc
    p = ControllerParams(**vectors["params"]).replace(variant=variant)
    P = lua_params(lua, p)
    for case in vectors["cases"][::3]:
        q = np.array(case["q"])
        qn = etc.normalize_error(_vec(lua, q))
        np.testing.assert_allclose(etc.artificial_torque(qn, P), artificial_torque(q, p), **F32)
        np.testing.assert_allclose(etc.t_star(qn, P), t_star(q, p), **F32)
        np.testing.assert_allclose(etc.potential_energy(qn, P), potential_energy(q, p), **F32)
        G, _ = etc.jacobian_T(qn, P)
        got = [[G[r][c] for c in range(1, 6)] for r in (1, 2, 3)]
        np.testing.assert_allclose(got, jacobian_T(q, p), rtol=2e-6, atol=1e-6)


RULES = [("periodic", {}), ("3.8", {"alpha": 0.1}), ("3.12", {}), ("3.17", {"alpha": 0.1}),
         ("3.17", {"alpha": 0.01}), ("3.18", {"delta_e": 0.1}), ("3.18-relative", {"delta_e": 0.1})]
CODES = {"periodic": 0, "3.8": 1, "3.12": 2, "3.17": 3, "3.18": 4, "3.18-relative": 5}


def python_margin(rule, q, w) -> tuple[float, float]:
    """(lhs - rhs, scale) of the Python rule's firing test at (q, w): how close to a tie the decision is."""
    from benchtool.model.rules import Direct, Guaranteed, Heuristic, Linearised, Periodic, _dot

    qn = normalize_error(q)
    if isinstance(rule, Periodic):
        return 1.0, 1.0
    norm = np.linalg.norm
    damping = rule._damping_terms(w)
    # the size of the terms that cancel in lhs - rhs: a tie is a difference at their rounding level
    scale = norm(w - rule.w_k) * norm(rule.Dw_k) + abs(rule.wDw_k)
    if isinstance(rule, Direct):
        T = artificial_torque(qn, rule.params)
        lhs, rhs = _dot(w, rule.T_k - T) - damping, rule.alpha * rule.wDw_k
        scale += norm(w) * (norm(rule.T_k) + norm(T))
    elif isinstance(rule, Guaranteed):
        ts = np.sqrt(np.sum(t_star(qn, rule.params) ** 2))
        lhs, rhs = _dot(w, rule.T_k) + norm(w) * ts - damping, rule.wDw_k
        scale += norm(w) * (norm(rule.T_k) + ts)
    elif isinstance(rule, Linearised):
        dT = rule.G_k @ (rule._coords(qn) - rule.c_k)
        lhs, rhs = -_dot(w, dT) - damping, rule.alpha * rule.wDw_k
        scale += norm(w) * norm(rule.G_k) * (norm(rule._coords(qn)) + norm(rule.c_k))
    else:
        assert isinstance(rule, Heuristic)
        lhs = _dot(qn - rule.q_k, qn - rule.q_k) + _dot(w - rule.w_k, w - rule.w_k)
        x2 = _dot(rule.q_k, rule.q_k) + _dot(rule.w_k, rule.w_k) if rule.relative else 1.0
        rhs = rule.delta_e**2 * x2
        scale = 2.0 + _dot(w, w) + _dot(rule.w_k, rule.w_k)
    return float(lhs - rhs), float(scale)


@pytest.mark.parametrize("scenario", ["table3.2", "stand-step"])
@pytest.mark.parametrize("rule,kw", RULES, ids=[f"{r}-{k}" for r, k in RULES])
def test_rule_decisions_match_along_a_recorded_trajectory(lua, scenario, rule, kw):
    """The Python simulator's run gives (q, w) per sample and its decisions; the Lua rule, fed the same
    samples and committing its own controller output, decides the same at every sample. The one allowance:
    an exact tie of the firing test (lhs = rhs to 1e-12 relative, e.g. a held torque in the flat part of
    Lambda against no damping), which the last bit of rounding decides; both then follow the recording."""
    spec = RunSpec(scenario, rule, alpha=kw.get("alpha", 0.1), delta_e=kw.get("delta_e", 0.1),
                   relative=rule == "3.18-relative", duration_s=1.5)
    res = run(spec)
    p = res.params
    etc = lua.env.benchtool_etc
    P = lua_params(lua, p)
    R = etc.new_rule(CODES[rule], P, kw.get("alpha", 0.1), kw.get("delta_e", 0.1))
    py_rule = make_rule(rule, p, alpha=kw.get("alpha", 0.1), delta_e=kw.get("delta_e", 0.1),
                        relative=rule == "3.18-relative")
    ties = 0
    for q, w, recorded in zip(res.q, res.w, res.updated):
        lq, lw = _vec(lua, q), _vec(lua, w)
        upd = bool(etc.rule_decide(R, lq, lw))
        assert bool(py_rule.decide(q, w)) == bool(recorded)
        if upd != bool(recorded):
            margin, scale = python_margin(py_rule, q, w)
            assert abs(margin) <= 1e-12 * max(scale, 1e-300), f"Lua {upd}, Python {recorded}, margin {margin}"
            ties += 1
        if recorded:
            etc.rule_commit(R, lq, lw, etc.control(lq, lw, P))
            py_rule.commit(q, w, control(q, w, p))
    assert ties <= max(3, 0.02 * len(res.updated))
    assert 0 < int(np.count_nonzero(res.updated)) <= len(res.updated)
