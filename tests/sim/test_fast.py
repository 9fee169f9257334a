"""The optional compiled engine (benchtool.sim.fast, numba) against the numpy engine it must agree with."""

import numpy as np
import pytest

from benchtool.sim import chunks
from benchtool.sim.chunks import chunk_tasks, engine_for, run_chunk
from benchtool.sim.scenarios import RunSpec, run_inertias

numba = pytest.importorskip("numba")
from benchtool.sim import fast  # noqa: E402  (needs numba)

CASES = [
    # (scenario, rule, rate, duration, variant, parameter)
    ("table3.2", "periodic", 1000.0, 0.3, "corrected", {}),
    ("table3.2", "3.17", 1000.0, 0.6, "corrected", {}),
    ("table3.2", "3.18", 1000.0, 0.6, "corrected", {}),
    ("table3.2", "3.17", 100.0, 2.5, "thesis", {}),
    ("table3.2", "3.18-relative", 100.0, 2.5, "corrected", {}),
    ("table3.2", "3.18", 100.0, 2.5, "thesis", {"delta_e": 0.05}),
    ("stand-step", "3.17", 50.0, 5.0, "corrected", {"alpha": 0.3}),
    ("stand-step", "3.18", 50.0, 5.0, "thesis", {}),
    ("stand-step", "periodic", 50.0, 2.0, "corrected", {}),
    ("table3.2", "3.18", 100.0, 1.5, "corrected", {"relative": True, "delta_e": 0.2}),
    ("table3.2", "3.17", 200.0, 1.0, "corrected", {"initial_state": "angles", "substeps": 3}),
]


@pytest.mark.parametrize("scenario,rule,rate,duration,variant,param", CASES)
def test_compiled_engine_gives_the_numpy_engines_counts_and_metrics(scenario, rule, rate, duration, variant,
                                                                   param):
    spec = RunSpec(scenario, rule, rate_hz=rate, duration_s=duration, variant=variant, runs=12,
                   inertia_spread=0.2, seed=3, **param).resolved()
    _, J, _ = next(chunk_tasks(spec, spec.runs))
    ref = run_inertias(spec, J, full=False, keep=0, metrics=True).metrics
    got = fast.run_metrics(spec, J)
    assert ref["updates"].min() >= 1 and np.array_equal(got["updates"], ref["updates"])
    for name, values in ref.items():  # the same arithmetic: equal to the last bit on this machine
        np.testing.assert_allclose(got[name], values, rtol=1e-12, atol=0, equal_nan=True, err_msg=name)


def test_per_run_parameters_as_in_one_batch_per_value():
    spec = RunSpec("stand-step", "3.18", runs=6, seed=1).resolved()
    _, J, _ = next(chunk_tasks(spec, spec.runs))
    delta_e = np.array([0.01, 0.05, 0.1, 0.2, 0.3, 0.1])
    ref = run_inertias(spec, J, full=False, keep=0, metrics=True, delta_e=delta_e).metrics
    assert np.array_equal(fast.run_metrics(spec, J, delta_e=delta_e)["updates"], ref["updates"])
    alpha_spec = RunSpec("stand-step", "3.17", runs=6, seed=1).resolved()
    alpha = np.array([0.02, 0.1, 0.2, 0.3, 0.5, 0.9])
    ref = run_inertias(alpha_spec, J, full=False, keep=0, metrics=True, alpha=alpha).metrics
    assert np.array_equal(fast.run_metrics(alpha_spec, J, alpha=alpha)["updates"], ref["updates"])


def test_engine_choice(monkeypatch):
    spec = RunSpec("table3.2", "3.17", runs=4).resolved()
    monkeypatch.setenv(chunks.ENGINE_ENV, "numpy")
    assert engine_for(spec) == "numpy"
    monkeypatch.setenv(chunks.ENGINE_ENV, "auto")
    assert engine_for(spec) == "numba"
    # what the compiled engine does not cover runs in numpy
    assert engine_for(RunSpec("table3.2", "3.12", runs=4).resolved()) == "numpy"
    assert engine_for(RunSpec("table3.2", "3.17", runs=4, jacobian_coords="quaternion").resolved()) == "numpy"
    monkeypatch.setenv(chunks.ENGINE_ENV, "gpu")
    with pytest.raises(ValueError, match="BENCHTOOL_SIM_ENGINE"):
        engine_for(spec)


def test_run_chunk_keeps_the_numpy_series(monkeypatch):
    spec = RunSpec("table3.2", "3.18", rate_hz=100.0, duration_s=1.0, runs=5, seed=2).resolved()
    _, J, _ = next(chunk_tasks(spec, spec.runs))
    monkeypatch.setenv(chunks.ENGINE_ENV, "numba")
    compiled = run_chunk(spec, 0, J, keep=2)
    monkeypatch.setenv(chunks.ENGINE_ENV, "numpy")
    reference = run_chunk(spec, 0, J, keep=2)
    assert np.array_equal(compiled.metrics["updates"], reference.metrics["updates"])
    assert compiled.series is not None and reference.series is not None
    assert np.array_equal(compiled.series.updated, reference.series.updated)
    assert np.array_equal(compiled.series.q, reference.series.q)
