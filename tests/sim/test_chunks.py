"""Chunked batches: the same runs and statistics as one batch of the same seed, whatever the chunking."""

import numpy as np
import pytest

from benchtool.cli.simulate import main
from benchtool.sim.chunks import (
    MAX_CHUNK_RUNS,
    METRICS,
    StreamingStats,
    chunk_runs,
    chunk_tasks,
    parse_memory,
    plan_chunks,
    run_chunk,
)
from benchtool.sim.core import summary
from benchtool.sim.scenarios import RunSpec, inertia_stream, run


def _stats(spec, size):
    stats = StreamingStats()
    series = None
    for a, J, keep in chunk_tasks(spec, size, keep=2):
        r = run_chunk(spec, a, J, keep)
        stats.add(r.metrics)
        series = series or r.series
    return stats, series


@pytest.mark.parametrize("scenario,rule", [("table3.2", "3.17"), ("stand-step", "3.18")])
def test_chunks_give_the_runs_and_statistics_of_one_batch(scenario, rule):
    spec = RunSpec(scenario, rule, runs=23, seed=5, duration_s=1.0, rate_hz=50.0).resolved()
    one, series_one = _stats(spec, 23)
    many, series_many = _stats(spec, 4)
    for k in METRICS:  # per-run values bit for bit: the chunking changes nothing
        np.testing.assert_array_equal(one.column(k), many.column(k))
    a, b = one.result(), many.result()
    for k in METRICS:
        for s, v in a[k].items():
            if v is None:
                assert b[k][s] is None
            else:
                assert b[k][s] == pytest.approx(v, rel=1e-12, abs=1e-15), (k, s)
    # the kept series are runs 0 and 1, and agree with the recorded engine's summary
    assert series_one.phi.shape[1] == 2 and series_many.phi.shape[1] == 2
    recorded = run(spec, full=False)
    s = summary(recorded)
    assert one.column("updates").tolist() == s["updates"]
    st = [np.nan if v is None else v for v in s["settling_time_s"]]
    np.testing.assert_allclose(one.column("settling_time_s"), st, equal_nan=True, rtol=0, atol=0)
    np.testing.assert_allclose(one.column("final_phi_deg"), s["final_phi_deg"], rtol=1e-12, atol=1e-12)
    assert summary(series_many.run(0))["updates"] == s["updates"][0]


def test_inertia_stream_blocks_are_the_batch():
    spec = RunSpec("table3.2", runs=50, seed=3).resolved()
    whole = inertia_stream(spec).take(50)
    stream = inertia_stream(spec)
    parts = np.concatenate([stream.take(n) for n in (1, 9, 40)])
    np.testing.assert_array_equal(whole, parts)


def test_streaming_statistics_match_numpy():
    rng = np.random.default_rng(0)
    v = rng.normal(size=1000)
    v[::7] = np.nan
    stats = StreamingStats(["x"])
    for part in np.array_split(v, 9):
        stats.add({"x": part})
    r = stats.result()["x"]
    f = v[np.isfinite(v)]
    assert r["n"] == f.size and r["missing"] == v.size - f.size
    assert r["mean"] == pytest.approx(f.mean(), rel=1e-12)
    assert r["std"] == pytest.approx(f.std(ddof=1), rel=1e-12)
    assert r["p5"] == np.quantile(f, 0.05) and r["p95"] == np.quantile(f, 0.95)
    assert (r["min"], r["max"]) == (f.min(), f.max())


def test_memory_and_chunk_plans():
    assert parse_memory("1GB") == 2**30 and parse_memory("512MB") == 512 * 2**20
    assert parse_memory("2g") == 2 * 2**30 and parse_memory("1.5e9") == 1_500_000_000
    for bad in ("", "lots", "-1GB", "0"):
        with pytest.raises(ValueError, match="memory"):
            parse_memory(bad)
    assert plan_chunks(10, 4) == [(0, 3), (3, 7), (7, 10)]
    assert plan_chunks(3, 10) == [(0, 3)]
    spec = RunSpec("table3.2", runs=100_000, rate_hz=1000.0).resolved()
    assert 1 <= chunk_runs(spec, 2**30) <= MAX_CHUNK_RUNS
    with pytest.raises(ValueError, match="memory"):
        chunk_runs(spec, 100 * 2**20)


def test_simulate_runs_streams_statistics(capsys):
    import json

    assert main(["--rule", "3.18", "--duration", "0.5", "--runs", "12", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["chunks"]["count"] == 1 and out["chunks"]["kept_series"] == 1
    st = out["stats"]["updates"]
    assert st["n"] == 12 and st["min"] <= st["p5"] <= st["mean"] <= st["p95"] <= st["max"]
    assert out["per_run"]["updates"][0] == out["updates"]
    assert set(out["stats"]) == set(METRICS)


def test_simulate_memory_and_keep_series_errors(capsys):
    assert main(["--runs", "5", "--memory", "lots"]) == 2
    assert "--memory" in capsys.readouterr().err
    assert main(["--runs", "5", "--keep-series", "0"]) == 2
    assert "--keep-series" in capsys.readouterr().err
    assert main(["--runs", "400", "--memory", "210MB", "--rate", "1000", "--keep-series", "400"]) == 2
    assert "memory" in capsys.readouterr().err


def test_engine_without_numba_is_numpy(monkeypatch):
    import importlib.util

    from benchtool.sim import chunks

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "numba" else real(name, *a))
    spec = RunSpec("table3.2", "3.17", runs=4).resolved()
    monkeypatch.delenv(chunks.ENGINE_ENV, raising=False)
    assert chunks.engine_for(spec) == "numpy"
    monkeypatch.setenv(chunks.ENGINE_ENV, "numba")
    with pytest.raises(ValueError, match="numba is not installed"):
        chunks.engine_for(spec)
