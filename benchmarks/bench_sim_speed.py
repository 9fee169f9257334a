"""Batched simulation speed: the earlier engine, this numpy one and the compiled one (on demand, not a test).

Three engines run the same cases in one run of this script, alternately, each case `--repeat` times:
- before: the engine of an earlier commit (`--before`, default 7bc4bb6: main before issue 16's speed work),
  extracted with `git archive` into a temporary folder: scenarios.run(spec, full=False), which records phi,
  theta, V and V-dot per sample (what `simulate --runs` and every Monte Carlo study needed then);
- numpy: chunks.run_chunk of this checkout with BENCHTOOL_SIM_ENGINE=numpy (online metrics, no record);
- numba: the same with the compiled engine (benchtool.sim.fast), when numba is installed; its compilation
  (or loading from the cache) is done before the clock starts.

Times are the child's CPU time (time.process_time), the best of the repeats: on a shared machine wall time
mostly measures the other users (CPU time still suffers their cache and memory-bandwidth contention). Per
case: the time per run and per closed-loop step (sample) of each engine, the ratios against `before` and
against numpy, whether every run's update count is identical, the peak RSS of the process that ran it, and
the projected time of 10^6 runs on `--cores` cores (CPU time per run x 10^6 / cores; the batches measured
are small, so this is an extrapolation: numpy's cost per run still falls with the batch up to the 16,384-run
chunk cap, the compiled engine's does not).

Last, the peak RSS (getrusage of the child that ran it) of `benchtool simulate --runs 100000` in chunks of
the cap (`--rss-runs`, `--rss-engine`, `--rss-duration`; 0 runs skip it).

    python benchmarks/bench_sim_speed.py [--runs 1000] [--repeat 2] [--quick] [--rss-runs 100000] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (scenario, rule, rate Hz, duration s): the issue's Table 3.2 case at 1 kHz and at 100 Hz, its
#: event-triggered rules, and the stand at 50 Hz (the sweep of docs/sweep.md)
CASES = (
    ("table3.2", "periodic", 1000.0, 2.5),
    ("table3.2", "3.17", 1000.0, 2.5),
    ("table3.2", "3.18", 1000.0, 2.5),
    ("table3.2", "3.17", 100.0, 2.5),
    ("table3.2", "3.18", 100.0, 2.5),
    ("stand-step", "3.17", 50.0, 5.0),
    ("stand-step", "3.18", 50.0, 5.0),
)

CHILD = r"""
import json, resource, sys, time
import numpy as np
from benchtool.sim.scenarios import RunSpec
scenario, rule, rate, duration, runs, mode = sys.argv[1:7]
spec = RunSpec(scenario, rule, rate_hz=float(rate), duration_s=float(duration), runs=int(runs), seed=7)
if mode == "before":
    from benchtool.sim.scenarios import run
    t0 = time.process_time()
    updates = run(spec, full=False).updates
    elapsed = time.process_time() - t0
else:
    from benchtool.sim.chunks import chunk_tasks, run_chunk
    spec = spec.resolved()
    _, J, _ = next(chunk_tasks(spec, spec.runs))
    run_chunk(spec, 0, J[:1], 0)  # the compiled engine's compilation (or cache load) off the clock
    t0 = time.process_time()
    updates = run_chunk(spec, 0, J, 0).metrics["updates"]
    elapsed = time.process_time() - t0
print(json.dumps({"elapsed_s": elapsed, "updates": np.asarray(updates).tolist(),
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

RSS_CHILD = r"""
import contextlib, io, json, resource, sys, time
from benchtool.cli import main
out = io.StringIO()
t0 = time.process_time()
with contextlib.redirect_stdout(out):
    code = main(["simulate", *sys.argv[1:], "--json"])
cpu = time.process_time() - t0
r = json.loads(out.getvalue())
print(json.dumps({"code": code, "cpu_s": cpu, "chunks": r["chunks"],
                  "updates_mean": r["stats"]["updates"]["mean"],
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _env(pythonpath: str, engine: str | None) -> dict[str, str]:
    env = {"PYTHONPATH": pythonpath, "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    if "HOME" in os.environ:
        env["HOME"] = os.environ["HOME"]
    if engine:
        env["BENCHTOOL_SIM_ENGINE"] = engine
    return env


def _child(pythonpath: str, case: tuple, runs: int, mode: str) -> dict:
    engine = None if mode == "before" else mode
    args = [sys.executable, "-c", CHILD, case[0], case[1], str(case[2]), str(case[3]), str(runs), mode]
    out = subprocess.run(args, env=_env(pythonpath, engine), capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def rss_check(runs: int, engine: str, memory: str, duration: float) -> dict:
    """Peak RSS of `simulate --rule 3.17 --runs N` (Table 3.2, 100 Hz) in one child process (no per-sample
    record is kept, so the duration changes the time, not the memory)."""
    args = [sys.executable, "-c", RSS_CHILD, "--rule", "3.17", "--runs", str(runs), "--memory", memory,
            "--duration", str(duration)]
    out = subprocess.run(args, env=_env(str(ROOT), engine), capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    r.update({"runs": runs, "engine": engine, "memory": memory, "duration_s": duration})
    return r


def _row(case: tuple, runs: int, best: dict, cores: int) -> dict:
    steps = round(case[2] * case[3])
    row: dict = {"scenario": case[0], "rule": case[1], "rate_hz": case[2], "duration_s": case[3],
                 "runs": runs}
    first = next(iter(best))
    ref = best[first]["updates"]
    for mode, r in best.items():
        per_run = r["elapsed_s"] / runs
        row[f"{mode}_ms_per_run"] = round(1e3 * per_run, 4)
        row[f"{mode}_us_per_step"] = round(1e6 * per_run / steps, 4)
        row[f"{mode}_peak_rss_MB"] = round(r["peak_rss_MB"], 1)
        row[f"{mode}_1e6_runs_min"] = round(per_run * 1e6 / cores / 60, 1)
        row[f"{mode}_counts_identical"] = r["updates"] == ref
        if mode != "before" and "before" in best:
            row[f"{mode}_vs_before"] = round(best["before"]["elapsed_s"] / r["elapsed_s"], 2)
    if "numba" in best and "numpy" in best:
        row["numba_vs_numpy"] = round(best["numpy"]["elapsed_s"] / best["numba"]["elapsed_s"], 1)
    row["mean_updates"] = sum(ref) / runs
    return row


def _print_row(row: dict, modes: tuple[str, ...]) -> None:
    head = (f"{row['scenario']:>10} {row['rule']:>8} {row['rate_hz']:>6g} Hz {row['duration_s']:g} s, "
            f"{row['runs']} runs:")
    parts = []
    for m in modes:
        ratio = f", {row[m + '_vs_before']:.2f}x before" if m + "_vs_before" in row else ""
        parts.append(f"{m} {row[m + '_us_per_step']:.3f} us/step ({row[m + '_ms_per_run']:.3f} ms/run, "
                     f"{row[m + '_peak_rss_MB']:.0f} MB, 1e6 runs {row[m + '_1e6_runs_min']:g} min{ratio})")
    same = all(row[m + "_counts_identical"] for m in modes)
    tail = f"; numba {row['numba_vs_numpy']}x numpy" if "numba_vs_numpy" in row else ""
    print(head, "; ".join(parts) + tail + f"; counts identical {same}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="1000", help="batch sizes, a comma list (1000)")
    ap.add_argument("--engines", default="before,numpy,numba",
                    help="which engines, a comma list (before,numpy,numba; 'before' records every sample: "
                         "about 1 GB at 8,000 runs at 1 kHz)")
    ap.add_argument("--cases", default="", help="only these case numbers, a comma list (0-based; all)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--before", default="7bc4bb6", help="git revision of the 'before' engine")
    ap.add_argument("--cores", type=int, default=2, help="cores the 10^6-run projection divides by (2)")
    ap.add_argument("--quick", action="store_true", help="a fifth of the duration (a rough look)")
    ap.add_argument("--rss-runs", type=int, default=100_000, help="runs of the peak-RSS check (0: skip)")
    ap.add_argument("--rss-engine", default="auto", help="BENCHTOOL_SIM_ENGINE of the RSS check (auto)")
    ap.add_argument("--rss-memory", default="1GB")
    ap.add_argument("--rss-duration", type=float, default=2.5, help="s simulated in the RSS check (2.5)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    modes = tuple(m for m in args.engines.split(",") if m)
    if "numba" in modes and importlib.util.find_spec("numba") is None:
        modes = tuple(m for m in modes if m != "numba")
        if not args.json:
            print("numba is not installed: the compiled engine is not measured "
                  "(pip install 'benchtool[fast]')")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before, "benchtool"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        picked = [CASES[int(i)] for i in args.cases.split(",")] if args.cases else list(CASES)
        for case, runs in ((c, int(n)) for n in args.runs.split(",") for c in picked):
            if args.quick:
                case = (*case[:3], case[3] / 5)
            best: dict = {}
            for _ in range(args.repeat):
                for mode in modes:
                    r = _child(tmp if mode == "before" else str(ROOT), case, runs, mode)
                    if mode not in best or r["elapsed_s"] < best[mode]["elapsed_s"]:
                        best[mode] = r
            row = _row(case, runs, best, args.cores)
            results.append(row)
            if not args.json:
                _print_row(row, modes)
    rss = None
    if args.rss_runs > 0:
        rss = rss_check(args.rss_runs, args.rss_engine, args.rss_memory, args.rss_duration)
        if not args.json:
            print(f"simulate --rule 3.17 --runs {rss['runs']} (table3.2, 100 Hz, {rss['duration_s']:g} s, "
                  f"engine "
                  f"{args.rss_engine} -> {rss['chunks']['engine']}): {rss['chunks']['count']} chunks of "
                  f"{rss['chunks']['runs_per_chunk']} runs, peak RSS {rss['peak_rss_MB']:.0f} MB "
                  f"(--memory {rss['memory']}), CPU {rss['cpu_s']:.1f} s", flush=True)
    if args.json:
        json.dump({"cases": results, "rss": rss}, sys.stdout)
        print()
    identical = all(r[m + "_counts_identical"] for r in results for m in modes)
    return 0 if identical and (rss is None or rss["code"] == 0) else 1


if __name__ == "__main__":
    raise SystemExit(main())
