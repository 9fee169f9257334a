"""The controller against the spec's independent test vectors (234 states, both variants)."""

import json

import numpy as np
import pytest

from benchtool.model.controller import control, potential_energy
from benchtool.model.params import TABLE_3_1, ControllerParams

FIELDS = ("tau", "T", "D", "phi", "theta", "kappa_xy", "kappa_z", "d_phi", "d_z")


@pytest.fixture(scope="module")
def vectors(controller_spec):
    return json.loads((controller_spec / "controller-vectors.json").read_text())


def test_params_are_table_3_1(vectors):
    p = ControllerParams(**vectors["params"])
    assert p == TABLE_3_1


@pytest.mark.parametrize("variant", ["corrected", "thesis"])
def test_all_cases_match(vectors, variant):
    params = ControllerParams(**vectors["params"]).replace(variant=variant)
    cases = vectors["cases"]
    q = np.array([c["q"] for c in cases])
    w = np.array([c["w"] for c in cases])
    out = control(q, w, params)
    for name in FIELDS:
        ref = np.array([c[variant][name] for c in cases])
        got = getattr(out, name)
        # 1e-9 relative; theta from acos and atan2 differ by ~1e-16 absolute at tiny angles
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12, err_msg=f"{variant} {name}")
    # one at a time (the plant's scalar path) gives the same numbers
    for i in (0, 57, 180, 233):
        one = control(q[i], w[i], params)
        np.testing.assert_allclose(one.tau, out.tau[i], rtol=1e-13, atol=1e-15)


def test_potential_energy(vectors):
    cases = vectors["cases"]
    q = np.array([c["q"] for c in cases])
    ref = np.array([c["E_pot_corrected"] for c in cases])
    np.testing.assert_allclose(potential_energy(q, TABLE_3_1), ref, rtol=1e-9, atol=1e-14)
