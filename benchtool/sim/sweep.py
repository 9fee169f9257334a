"""Sweeps: a grid over triggering rules, their parameters and sampling rates, each point a Monte Carlo batch
over the inertia, summarised per point; resumable, on one process or a Dask cluster.

A point is a resolved RunSpec: every point of a sweep uses the sweep's seed, so all points see the same
inertia draws (common random numbers: two points differ by their parameters, not by their samples), and
`benchtool simulate` with the point's rule, parameter, rate, --runs, --inertia-spread and --seed (its
`simulate_command`) re-runs it alone and gives the same per-run numbers.

Execution: every point is cut into chunks (benchtool.sim.chunks, the same chunking as `simulate --runs`);
the chunks of all missing points go to a map function (built-in map, or a Dask client); a point is written
to `<out>/points/<point_id>.npz` (its per-run metrics) as soon as its last chunk is in, so an interrupted
sweep keeps what it finished and a re-run computes only the missing points. The statistics of a point are
always computed from its per-run columns in run order, so the result does not depend on the chunking, the
number of workers or the order in which chunks finish.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from benchtool.jsonsafe import finite_or_none
from benchtool.sim.chunks import (
    METRICS,
    QUANTILES,
    ChunkResult,
    StreamingStats,
    chunk_runs,
    chunk_tasks,
    run_chunk,
)
from benchtool.sim.scenarios import RunSpec

#: Bumped when the metrics of a point change meaning: stored points of another version are recomputed.
POINT_VERSION = 1
#: The parameter each rule is swept over (None: the rule has none).
RULE_PARAMETER: dict[str, str | None] = {
    "periodic": None,
    "3.8": "alpha",
    "3.12": None,
    "3.17": "alpha",
    "3.18": "delta_e",
    "3.18-relative": "delta_e",
}
#: The thesis's own choices (section 3.3 and chapter 5): marked on the fronts, added to every grid.
THESIS_CHOICES: dict[str, float] = {"3.17": 0.1, "3.18": 0.1}
#: Statistics of each metric in the points table.
POINT_STATS: tuple[str, ...] = ("mean", "std", "min", "max", *(f"p{round(100 * q)}" for q in QUANTILES))


def parse_values(text: str, name: str = "values") -> list[float]:
    """'START:STOP:COUNT' (linear, both ends included), 'log:START:STOP:COUNT', or 'a,b,c'."""
    text = str(text).strip()
    try:
        if text.startswith("log:"):
            a, b, n = text[4:].split(":")
            start, stop, count = float(a), float(b), int(n)
            if not (start > 0 and stop > 0):
                raise ValueError(f"{name}: a log range needs START and STOP > 0, got {text!r}")
            values = np.geomspace(start, stop, count) if count > 1 else np.array([start])
        elif ":" in text:
            a, b, n = text.split(":")
            start, stop, count = float(a), float(b), int(n)
            values = np.linspace(start, stop, count) if count > 1 else np.array([start])
        else:
            values = np.array([float(v) for v in text.split(",") if v.strip()])
            count = len(values)
    except ValueError as exc:
        if str(exc).startswith(name):
            raise
        raise ValueError(
            f"{name}: not START:STOP:COUNT, log:START:STOP:COUNT or a comma list: {text!r}"
        ) from None
    if count < 1 or len(values) == 0:
        raise ValueError(f"{name}: COUNT must be >= 1, got {text!r}")
    if count > 10_000:
        raise ValueError(f"{name}: at most 10000 values, got {count}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name}: values must be finite, got {text!r}")
    # 12 significant digits: 0.1 from a linspace is the thesis's 0.1, and point ids are stable
    return sorted({float(f"{v:.12g}") for v in values})


@dataclass(frozen=True)
class RuleGrid:
    """One --rule and the values of its parameter (empty for a rule without one)."""

    rule: str
    values: tuple[float, ...] = ()


def build_points(base: RunSpec, rules: Iterable[RuleGrid], rates: Iterable[float]) -> list[RunSpec]:
    """The grid: rules x their values x rates, with the thesis's choice of each swept rule and the periodic
    baseline added at every rate. Each point a resolved RunSpec; sorted by rate, rule, parameter."""
    points: dict[str, RunSpec] = {}
    for rate in rates:
        specs = [replace(base, rule="periodic", rate_hz=float(rate))]
        for g in rules:
            param = RULE_PARAMETER[g.rule]
            values = set(g.values)
            if param is not None and g.rule in THESIS_CHOICES:
                values.add(THESIS_CHOICES[g.rule])
            if param is None:
                specs.append(replace(base, rule=g.rule, rate_hz=float(rate)))
            for v in sorted(values):
                specs.append(replace(base, rule=g.rule, rate_hz=float(rate), **{param: v}))  # type: ignore[misc]
        for s in specs:
            s = canonical(s.resolved())
            points[point_id(s)] = s
    return sorted(points.values(), key=lambda s: (s.rate_hz, s.rule, parameter_value(s) or 0.0))


def canonical(spec: RunSpec) -> RunSpec:
    """A rule's unused parameter at its default, relative folded into the rule name: one id per point."""
    param = RULE_PARAMETER[spec.rule]
    return replace(
        spec,
        alpha=spec.alpha if param == "alpha" else 0.1,
        delta_e=spec.delta_e if param == "delta_e" else 0.1,
        relative=spec.rule == "3.18-relative",
    )


def parameter_value(spec: RunSpec) -> float | None:
    param = RULE_PARAMETER[spec.rule]
    return None if param is None else float(getattr(spec, param))


def point_id(spec: RunSpec) -> str:
    """A stable short hash of everything that defines the point's numbers."""
    text = json.dumps({"v": POINT_VERSION, **asdict(spec)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def is_thesis_choice(spec: RunSpec) -> bool:
    v = parameter_value(spec)
    return v is not None and THESIS_CHOICES.get(spec.rule) == v


def simulate_command(spec: RunSpec) -> str:
    """The `benchtool simulate` line that re-runs this point alone with the same numbers."""
    parts = ["benchtool simulate", f"--scenario {spec.scenario}", f"--rule {spec.rule}"]
    param = RULE_PARAMETER[spec.rule]
    if param is not None:
        parts.append(f"--{param.replace('_', '-')} {getattr(spec, param):g}")
    parts += [f"--rate {spec.rate_hz:g}", f"--duration {spec.duration_s:g}", f"--variant {spec.variant}",
              f"--runs {spec.runs}", f"--inertia-spread {spec.inertia_spread:g}", f"--seed {spec.seed}"]
    if spec.substeps is not None:
        parts.append(f"--substeps {spec.substeps}")
    if spec.jacobian_coords != "decomposition":
        parts.append(f"--jacobian-coords {spec.jacobian_coords}")
    return " ".join(parts)


# --- stored points -------------------------------------------------------------------------------------
def point_path(out: Path, spec: RunSpec) -> Path:
    return out / "points" / f"{point_id(spec)}.npz"


def save_point(out: Path, spec: RunSpec, columns: dict[str, np.ndarray]) -> Path:
    """Write a finished point atomically (a half-written file is never taken for a finished point)."""
    path = point_path(out, spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, spec=np.array(json.dumps(asdict(spec))), **columns)
    os.replace(tmp, path)
    return path


def load_point(out: Path, spec: RunSpec) -> dict[str, np.ndarray] | None:
    """The per-run columns of a finished point, or None (missing, unreadable, another spec or version)."""
    path = point_path(out, spec)
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            if json.loads(str(data["spec"])) != json.loads(json.dumps(asdict(spec))):
                return None
            cols = {k: data[k] for k in METRICS}
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    if any(len(v) != spec.runs for v in cols.values()):
        return None
    return cols


# --- running --------------------------------------------------------------------------------------------
MapFn = Callable[[Callable[..., Any], list[tuple[Any, ...]]], Iterable[Any]]


def run_sweep(
    points: list[RunSpec],
    out: Path,
    *,
    memory_bytes: int = 2**30,
    workers: int = 1,
    map_fn: MapFn | None = None,
    progress: Callable[[RunSpec], None] | None = None,
    chunk_size: int | None = None,
) -> tuple[dict[str, dict[str, np.ndarray]], list[str]]:
    """Compute every point not yet stored in out/points; ({point_id: columns} of all points, computed ids).

    map_fn(fn, [args, ...]) returns the results of fn(*args) in any order (each result carries its point
    and first run); None runs them here, one after the other. progress(spec) is called per point finished
    (or found finished). chunk_size overrides the memory-sized chunks (the numbers do not depend on it).
    """
    columns: dict[str, dict[str, np.ndarray]] = {}
    todo: list[RunSpec] = []
    for spec in points:
        stored = load_point(out, spec)
        if stored is None:
            todo.append(spec)
        else:
            columns[point_id(spec)] = stored
            if progress is not None:
                progress(spec)
    tasks: list[tuple[Any, ...]] = []
    expected: dict[str, int] = {}
    groups: dict[str, list[RunSpec]] = {}
    for spec in todo:
        size = chunk_size or chunk_runs(spec, memory_bytes, keep_series=0, workers=workers)
        param = RULE_PARAMETER[spec.rule]
        if param is not None and 2 * spec.runs <= size:  # several values of this rule fit in one chunk
            key = json.dumps({**asdict(spec), param: None}, sort_keys=True)
            groups.setdefault(key, []).append(spec)
            continue
        chunks = list(chunk_tasks(spec, size))
        expected[point_id(spec)] = len(chunks)
        tasks += [([spec], a, J) for a, J, _ in chunks]
    for group in groups.values():
        # a run costs less in a larger batch (numpy's per-call cost is shared): pack the points of one
        # rule into chunks, one value per run, but keep at least one chunk per worker
        first = group[0]
        size = chunk_size or chunk_runs(first, memory_bytes, keep_series=0, workers=workers)
        per_chunk = max(1, min(size // first.runs, math.ceil(len(group) / max(1, workers))))
        _, J, _ = next(chunk_tasks(first, first.runs))  # the same inertias at every point (one seed)
        for i in range(0, len(group), per_chunk):
            tasks.append((group[i : i + per_chunk], 0, J))
        expected.update({point_id(s): 1 for s in group})
    by_id = {point_id(s): s for s in todo}
    pending: dict[str, list[Any]] = {pid: [] for pid in expected}
    results = (_call_task(*t) for t in tasks) if map_fn is None else map_fn(_call_task, tasks)
    for finished in results:
        for pid, chunk in finished:
            pending[pid].append(chunk)
            if len(pending[pid]) == expected[pid]:
                parts = sorted(pending.pop(pid), key=lambda c: c.start)
                cols = {k: np.concatenate([c.metrics[k] for c in parts]) for k in METRICS}
                save_point(out, by_id[pid], cols)
                columns[pid] = cols
                if progress is not None:
                    progress(by_id[pid])
    return columns, list(expected)


def _call_task(specs: list[RunSpec], start: int, J: np.ndarray) -> list[tuple[str, Any]]:
    """Runs start..start+len(J)-1 of each of the points `specs` (one rule, one value each), in one batch:
    [(point_id, ChunkResult)]. Each point's numbers are those of a batch of its own (elementwise maths)."""
    if len(specs) == 1:
        return [(point_id(specs[0]), run_chunk(specs[0], start, J, 0))]
    param = RULE_PARAMETER[specs[0].rule]
    assert param is not None
    n = len(J)
    values = np.repeat([float(getattr(s, param)) for s in specs], n)
    packed = run_chunk(specs[0], start, np.concatenate([J] * len(specs)), 0, **{param: values})
    out = []
    for i, s in enumerate(specs):
        metrics = {k: v[i * n : (i + 1) * n] for k, v in packed.metrics.items()}
        out.append((point_id(s), ChunkResult(start, start + n, metrics)))
    return out


# --- the table ------------------------------------------------------------------------------------------
def point_row(spec: RunSpec, cols: dict[str, np.ndarray]) -> dict[str, Any]:
    """One row of the points table: the point's definition and each metric's statistics."""
    stats = StreamingStats()
    stats.add(cols)
    res = stats.result()
    samples = int(round(spec.rate_hz * spec.duration_s))
    row: dict[str, Any] = {
        "point_id": point_id(spec),
        "scenario": spec.scenario,
        "rule": spec.rule,
        "parameter": RULE_PARAMETER[spec.rule] or "",
        "alpha": spec.alpha if RULE_PARAMETER[spec.rule] == "alpha" else None,
        "delta_e": spec.delta_e if RULE_PARAMETER[spec.rule] == "delta_e" else None,
        "rate_hz": spec.rate_hz,
        "duration_s": spec.duration_s,
        "samples": samples,
        "variant": spec.variant,
        "runs": spec.runs,
        "inertia_spread": spec.inertia_spread,
        "seed": spec.seed,
        "substeps": spec.substeps,
        "thesis_choice": is_thesis_choice(spec),
    }
    for m in METRICS:
        for s in POINT_STATS:
            row[f"{m}_{s}"] = res[m][s]
    settled = np.isfinite(cols["settling_time_s"])
    row["settled_share"] = float(np.mean(settled))
    row["simulate_command"] = simulate_command(spec)
    return row


def points_table(points: list[RunSpec], columns: dict[str, dict[str, np.ndarray]]) -> list[dict[str, Any]]:
    return [point_row(s, columns[point_id(s)]) for s in points]


def runs_frame(points: list[RunSpec], columns: dict[str, dict[str, np.ndarray]]) -> Any:
    """The tidy per-run table: one row per run of every point (point_id, run, the metrics)."""
    import pandas as pd

    frames = []
    for s in points:
        cols = columns[point_id(s)]
        frame = pd.DataFrame({"point_id": point_id(s), "run": np.arange(s.runs), **cols})
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def clean(value: Any) -> Any:
    """JSON-ready: NaN and infinities as None, numpy scalars as Python numbers."""
    return finite_or_none(value, arrays=False, paths=False, str_keys=False)
