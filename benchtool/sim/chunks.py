"""Large batches in chunks sized to a memory budget, with the statistics streamed across the chunks.

One implementation for `simulate --runs N` and `sweep`: a batch of N runs is cut into chunks of at most
`chunk_runs(...)` runs; chunk c takes the next block of inertias from the spec's InertiaStream, so run i is
the same run whatever the chunking (and the same as in one batch of the same seed); each chunk is simulated
with online step metrics (core.StepMetrics, no per-sample record) and, for the chunk holding runs 0..K-1,
their time series (keep=K).

Statistics across chunks (StreamingStats): count, mean and variance are merged chunk by chunk (Chan et al.'s
pairwise update of mean and M2), min and max likewise. Quantiles cannot be merged exactly from summaries
(sketches such as t-digest are approximate), so the per-run values themselves are kept, 8 bytes per run and
metric (~80 bytes a run; 10^6 runs: 80 MB, counted in the budget), and the quantiles are exact
(numpy's linear interpolation, as np.quantile of the whole batch). NaN (a run that never settles) is left out
of a metric's statistics and counted separately.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchtool.sim.core import SimResult, default_substeps
from benchtool.sim.scenarios import RunSpec, inertia_stream, run_inertias

#: The per-run metrics of a chunk (core.StepMetrics), in table order.
METRICS: tuple[str, ...] = (
    "updates",
    "update_share",
    "settling_time_s",
    "phi_settling_time_s",
    "overshoot_pct",
    "iae_deg_s",
    "peak_torque_Nm",
    "final_phi_deg",
    "final_theta_deg",
)
QUANTILES: tuple[float, ...] = (0.05, 0.25, 0.5, 0.75, 0.95)

#: Memory of the interpreter with numpy, pandas and matplotlib imported (measured ~150 MB), kept out of
#: the budget a chunk may use.
BASE_BYTES = 200 * 2**20
#: What the compiled engine adds to that: numba and LLVM imported (benchmarks/bench_sim_speed.py: a
#: process's peak RSS ~150 MB above the numpy engine's at the same chunk).
COMPILED_ENGINE_BYTES = 160 * 2**20
#: Working memory of one run in a chunk: the plant and rule state and the temporaries of one closed-loop
#: step. benchmarks/bench_chunks.py measures ~1.5 KB with tracemalloc (rule 3.17, the costliest); 4 KB
#: leaves room for the allocator's overhead and fragmentation, which tracemalloc does not see.
BYTES_PER_RUN = 4096
#: Per sample of a kept time series: q, w, tau, phi, theta, phi-dot, s_phi, V, V-dot, updated.
BYTES_PER_SERIES_SAMPLE = 17 * 8 + 1
#: The cost of a run falls with the chunk's size (numpy's per-call cost is shared by more runs): measured
#: on rule 3.18, 1 kHz, 1.85 us a closed-loop step at 1,000 runs, 1.28 at 2,000, 0.90 at 4,000, 0.74 at
#: 8,000 (CPU time, loaded machine). Past ~16,000 the arrays leave the caches and the gain stops.
MAX_CHUNK_RUNS = 16384

_MEMORY = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kmgt]?i?b?)?\s*$", re.IGNORECASE)


def parse_memory(text: str | int | float) -> int:
    """'1GB', '512MB', '2G', '1.5e9' -> bytes (k, M, G, T are powers of 1024, as a memory size is)."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = _MEMORY.match(str(text))
        if not m:
            raise ValueError(f"memory: not a size like 1GB or 512MB: {text!r}")
        value, unit = float(m.group(1)), (m.group(2) or "").lower().rstrip("b").rstrip("i")
    scale = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}[unit]
    out = int(value * scale)
    if not out > 0:
        raise ValueError(f"memory: must be > 0, got {text!r}")
    return out


def samples_of(spec: RunSpec) -> int:
    return int(round(spec.rate_hz * spec.duration_s))


def chunk_runs(spec: RunSpec, memory_bytes: int, keep_series: int = 1, workers: int = 1) -> int:
    """Runs per chunk for a resolved spec: what fits in memory_bytes / workers after the interpreter and
    the kept series (and numba, for the compiled engine), at most MAX_CHUNK_RUNS. Raises ValueError when
    not even one run fits."""
    per_worker = memory_bytes / max(1, workers) - BASE_BYTES
    if engine_for(spec) == "numba":
        per_worker -= COMPILED_ENGINE_BYTES
    per_worker -= keep_series * samples_of(spec) * BYTES_PER_SERIES_SAMPLE
    per_worker -= spec.runs * len(METRICS) * 8  # the kept per-run values (exact quantiles)
    n = int(per_worker // BYTES_PER_RUN)
    if n < 1:
        need = max(1, workers) * (memory_bytes / max(1, workers) - per_worker + BYTES_PER_RUN)
        raise ValueError(f"memory: {memory_bytes / 2**20:.0f} MB cannot hold one chunk of this batch "
                         f"(about {need / 2**20:.0f} MB needed: the interpreter, the kept series and "
                         f"the per-run values); raise --memory")
    return max(1, min(n, MAX_CHUNK_RUNS, spec.runs))


def plan_chunks(runs: int, size: int) -> list[tuple[int, int]]:
    """[(start, stop)] covering 0..runs in chunks of at most `size` runs, as even as possible."""
    count = max(1, math.ceil(runs / size))
    edges = np.linspace(0, runs, count + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


@dataclass
class ChunkResult:
    start: int
    stop: int
    metrics: dict[str, np.ndarray]
    series: SimResult | None = None  # runs start..start+K-1 (only the first chunk keeps any)


#: Which engine runs a chunk: "auto" (the compiled one of benchtool.sim.fast when numba is installed and
#: it covers the spec, else numpy), "numpy", or "numba" (an error without numba).
ENGINE_ENV = "BENCHTOOL_SIM_ENGINE"
ENGINES = ("auto", "numpy", "numba")


def engine_for(spec: RunSpec) -> str:
    """The engine (numpy or numba) that runs this resolved spec's chunks, after BENCHTOOL_SIM_ENGINE."""
    choice = os.environ.get(ENGINE_ENV, "auto").strip().lower() or "auto"
    if choice not in ENGINES:
        raise ValueError(f"{ENGINE_ENV}: must be one of {', '.join(ENGINES)}, got {choice!r}")
    if choice == "numpy":
        return "numpy"
    if importlib.util.find_spec("numba") is None:
        if choice == "numba":
            raise ValueError(f"{ENGINE_ENV}=numba: numba is not installed (pip install 'benchtool[fast]')")
        return "numpy"
    from benchtool.sim import fast

    return "numba" if fast.supports(spec) else "numpy"


def run_chunk(spec: RunSpec, start: int, J: np.ndarray, keep: int = 0, **per_run: np.ndarray) -> ChunkResult:
    """Simulate runs start..start+len(J)-1 of a resolved spec (J: their inertias, (n, 3, 3)); per_run
    alpha= or delta_e= arrays (n,) replace the spec's value run by run.

    A pure function of its arguments: what a Dask worker runs (nothing but numbers travel). The compiled
    engine, where engine_for picks it, computes the metrics; the kept series (runs 0..keep-1) come from
    the numpy engine."""
    J = np.asarray(J, dtype=float)
    if engine_for(spec) == "numba":
        from benchtool.sim import fast

        metrics = fast.run_metrics(spec, J, **per_run)
        series = None
        if keep > 0:
            head = {k: v[:keep] for k, v in per_run.items()}
            series = run_inertias(spec, J[:keep], full=True, keep=keep, metrics=False, **head)
        return ChunkResult(start, start + len(J), metrics, series)
    res = run_inertias(spec, J, full=keep > 0, keep=keep, metrics=True, **per_run)
    metrics = res.metrics
    assert metrics is not None
    res.metrics = None  # the series travel without a second copy of the metrics
    return ChunkResult(start, start + len(J), metrics, res if keep > 0 else None)


def chunk_tasks(spec: RunSpec, size: int, keep: int = 0) -> Iterator[tuple[int, np.ndarray, int]]:
    """(start, inertias, keep) per chunk, in order; the inertias drawn block by block from the spec's seed."""
    stream = inertia_stream(spec)
    for a, b in plan_chunks(spec.runs, size):
        yield a, stream.take(b - a), (min(keep, b - a) if a == 0 else 0)


class StreamingStats:
    """Per-metric count, mean, std, min, max merged chunk by chunk; exact quantiles from the kept values."""

    def __init__(self, names: Iterable[str] = METRICS) -> None:
        self.names = tuple(names)
        self.runs = 0
        self.n = dict.fromkeys(self.names, 0)
        self.mean = dict.fromkeys(self.names, 0.0)
        self.m2 = dict.fromkeys(self.names, 0.0)
        self.min = dict.fromkeys(self.names, math.inf)
        self.max = dict.fromkeys(self.names, -math.inf)
        self.values: dict[str, list[np.ndarray]] = {k: [] for k in self.names}

    def add(self, metrics: dict[str, np.ndarray]) -> None:
        """Merge one chunk's per-run metrics (chunks must come in run order for values() to be in order)."""
        for k in self.names:
            v = np.asarray(metrics[k], dtype=float).ravel()
            self.values[k].append(v)
            v = v[np.isfinite(v)]
            nb = v.size
            if nb == 0:
                continue
            mb = float(v.mean())
            m2b = float(np.sum((v - mb) ** 2))
            na = self.n[k]
            n = na + nb
            delta = mb - self.mean[k]
            self.mean[k] += delta * nb / n
            self.m2[k] += m2b + delta * delta * na * nb / n
            self.n[k] = n
            self.min[k] = min(self.min[k], float(v.min()))
            self.max[k] = max(self.max[k], float(v.max()))
        self.runs += len(np.asarray(metrics[self.names[0]]).ravel())

    def column(self, name: str) -> np.ndarray:
        """Every run's value of one metric, in run order."""
        parts = self.values[name]
        return np.concatenate(parts) if parts else np.empty(0)

    def result(self) -> dict[str, dict[str, float | int | None]]:
        """{metric: {n, mean, std (ddof 1), min, max, p5, p25, p50, p75, p95, missing}}; None where n = 0."""
        out: dict[str, dict[str, float | int | None]] = {}
        for k in self.names:
            n = self.n[k]
            col = self.column(k)
            finite = col[np.isfinite(col)]
            row: dict[str, float | int | None] = {"n": n, "missing": int(col.size - n)}
            if n == 0:
                row.update(dict.fromkeys(("mean", "std", "min", "max"), None))
                row.update({_qname(q): None for q in QUANTILES})
            else:
                row["mean"] = self.mean[k]
                row["std"] = math.sqrt(self.m2[k] / (n - 1)) if n > 1 else 0.0
                row["min"] = self.min[k]
                row["max"] = self.max[k]
                for q, v in zip(QUANTILES, np.quantile(finite, QUANTILES)):
                    row[_qname(q)] = float(v)
            out[k] = row
        return out


def _qname(q: float) -> str:
    return f"p{round(100 * q)}"


@dataclass
class BatchResult:
    """A chunked batch: the streamed statistics, the kept series (runs 0..K-1) and how it was cut."""

    spec: RunSpec
    stats: StreamingStats
    series: SimResult | None
    chunk_size: int
    chunks: int
    substeps: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


#: map_fn(fn, iterable of argument tuples) -> iterable of results in order (builtin map by default, or a
#: Dask client's); results are merged in run order whatever the order they finish in.
MapFn = Callable[[Callable[..., ChunkResult], Iterable[tuple[Any, ...]]], Iterable[ChunkResult]]


def run_batched(
    spec: RunSpec,
    *,
    memory_bytes: int = 2**30,
    keep_series: int = 1,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    map_fn: MapFn | None = None,
) -> BatchResult:
    """spec.runs runs of a resolved spec in chunks that fit memory_bytes; progress(runs done) per chunk."""
    size = chunk_runs(spec, memory_bytes, keep_series, workers)
    count = len(plan_chunks(spec.runs, size))
    stats = StreamingStats()
    series = None
    results: Iterable[ChunkResult]
    if map_fn is None:  # lazily: one chunk's inertias in memory at a time
        results = (run_chunk(spec, a, J, k) for a, J, k in chunk_tasks(spec, size, keep_series))
    else:
        results = map_fn(run_chunk, [(spec, a, J, k) for a, J, k in chunk_tasks(spec, size, keep_series)])
    for r in results:
        stats.add(r.metrics)
        if r.series is not None:
            series = r.series
        if progress is not None:
            progress(r.stop - r.start)
    sub = spec.substeps or default_substeps(spec.rate_hz)
    return BatchResult(spec, stats, series, size, count, sub, {"engine": engine_for(spec)})
