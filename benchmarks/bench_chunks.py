"""`simulate --runs N` in memory-sized chunks (run on demand, not a test): three checks (3 runs first, so
that the peak RSS of the children is its own).

1. Working memory of a chunk: tracemalloc's peak of one chunk of n and of 2n runs (Table 3.2, rule 3.17,
   1 kHz); the difference over n is the bytes a run costs, against chunks.BYTES_PER_RUN.
2. The 1,000-run command of issue 15 (`simulate --runs 1000 --rate 1000 --duration 2.5`), cut into chunks by
   a small --memory, against one batch of the same seed in the engine of an earlier commit (`--before`,
   extracted with git archive): every run's update count and settling time, and the statistics; the CPU
   time of each (the processes' user + system time: wall time on a shared machine measures the others).
3. Peak RSS of `simulate --runs 100000` (the process's ru_maxrss) against its --memory budget.

    python benchmarks/bench_chunks.py [--rule 3.17] [--big-runs 100000] [--big-duration 2.5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

OLD_BATCH = r"""
import json, sys
from benchtool.sim.core import summary
from benchtool.sim.report import batch_statistics
from benchtool.sim.scenarios import RunSpec, run
rule, runs, rate, duration, seed = sys.argv[1:6]
spec = RunSpec("table3.2", rule, rate_hz=float(rate), duration_s=float(duration), runs=int(runs),
               seed=int(seed))
res = run(spec, full=False)
per_run = summary(res)
per_run.pop("samples")
print(json.dumps({"per_run": per_run, "stats": batch_statistics(per_run)}))
"""


def chunk_bytes(rule: str, n: int) -> float:
    from benchtool.sim.chunks import chunk_tasks, run_chunk
    from benchtool.sim.scenarios import RunSpec

    peaks = []
    for runs in (n, 2 * n):
        spec = RunSpec("table3.2", rule, rate_hz=1000.0, duration_s=0.2, runs=runs, seed=1).resolved()
        _, J, _ = next(chunk_tasks(spec, runs))
        tracemalloc.start()
        run_chunk(spec, 0, J, 0)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    return (peaks[1] - peaks[0]) / n


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def thousand_run_check(rule: str, before: str, memory: str, engine: str = "numpy") -> dict:
    args = ["--rule", rule, "--runs", "1000", "--rate", "1000", "--duration", "2.5", "--seed", "0"]
    t0 = _child_cpu()
    env = {**os.environ, "BENCHTOOL_SIM_ENGINE": engine}
    new = json.loads(subprocess.run([sys.executable, "-m", "benchtool", "simulate", *args, "--memory", memory,
                                     "--json"], capture_output=True, text=True, check=True, cwd=ROOT,
                                    env=env).stdout)
    t_new = _child_cpu() - t0
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", before, "benchtool"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        t0 = _child_cpu()
        old = json.loads(subprocess.run([sys.executable, "-c", OLD_BATCH, rule, "1000", "1000", "2.5", "0"],
                                        env={"PYTHONPATH": tmp, "PATH": "/usr/bin:/bin"}, capture_output=True,
                                        text=True, check=True).stdout)
        t_old = _child_cpu() - t0
    same_updates = new["per_run"]["updates"] == old["per_run"]["updates"]
    same_settling = new["per_run"]["settling_time_s"] == old["per_run"]["settling_time_s"]
    diffs = {}
    for key in ("updates", "settling_time_s", "final_phi_deg", "final_theta_deg"):
        a, b = new["stats"][key], old["stats"][key]
        diffs[key] = max(abs(a[s] - b[s]) / max(abs(b[s]), 1e-300) for s in ("mean", "std", "min", "max"))
    return {"rule": rule, "chunks": new["chunks"], "per_run_updates_identical": same_updates,
            "per_run_settling_identical": same_settling, "stats_max_rel_diff": diffs,
            "updates_stats": {k: new["stats"]["updates"][k] for k in ("mean", "std", "min", "p5", "p95",
                                                                       "max")},
            "chunked_cpu_s": round(t_new, 1), "one_batch_cpu_s": round(t_old, 1)}


def big_run_rss(runs: int, duration: float, memory: str) -> dict:
    args = [sys.executable, "-m", "benchtool", "simulate", "--rule", "3.17", "--runs", str(runs),
            "--duration", str(duration), "--memory", memory, "--json"]
    t0 = time.perf_counter()
    out = subprocess.run(args, capture_output=True, text=True, check=True, cwd=ROOT).stdout
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    r = json.loads(out)
    from benchtool.sim.chunks import parse_memory

    budget_mb = parse_memory(memory) / 2**20
    return {"runs": runs, "duration_s": duration, "rate_hz": r["rate_hz"], "chunks": r["chunks"],
            "peak_rss_MB": round(peak_mb, 1), "budget_MB": budget_mb, "under_budget": peak_mb < budget_mb,
            "wall_s": round(wall, 1), "updates_mean": r["stats"]["updates"]["mean"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rule", default="3.17")
    ap.add_argument("--before", default="7bc4bb6")
    ap.add_argument("--chunk-memory", default="203MB", help="--memory of the 1,000-run check (forces chunks)")
    ap.add_argument("--engine", default="numpy",
                    help="BENCHTOOL_SIM_ENGINE of the 1,000-run check (numpy; numba needs --chunk-memory "
                         "363MB for the same chunks)")
    ap.add_argument("--big-runs", type=int, default=100_000)
    ap.add_argument("--big-duration", type=float, default=2.5)
    ap.add_argument("--big-memory", default="1GB")
    ap.add_argument("--skip", default="", help="comma list of checks to skip: bytes, thousand, big")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    skip = set(args.skip.split(","))
    result: dict = {}
    if "big" not in skip:  # first: ru_maxrss of the children is the largest child so far
        r = big_run_rss(args.big_runs, args.big_duration, args.big_memory)
        result["big"] = r
        if not args.json:
            print(f"{r['runs']} runs x {r['duration_s']} s at {r['rate_hz']:g} Hz in {r['chunks']['count']} "
                  f"chunks: peak RSS {r['peak_rss_MB']} MB, budget {r['budget_MB']:.0f} MB "
                  f"(under: {r['under_budget']}), {r['wall_s']} s")
    if "bytes" not in skip:
        from benchtool.sim.chunks import BYTES_PER_RUN

        measured = chunk_bytes(args.rule, 500)
        result["bytes_per_run"] = {"measured": round(measured), "assumed": BYTES_PER_RUN,
                                   "assumed_covers": measured <= BYTES_PER_RUN}
        if not args.json:
            print(f"chunk memory: {measured:.0f} bytes a run measured (tracemalloc), {BYTES_PER_RUN} assumed")
    if "thousand" not in skip:
        r = thousand_run_check(args.rule, args.before, args.chunk_memory, args.engine)
        result["thousand_runs"] = r
        if not args.json:
            print(f"1000 runs, rule {r['rule']}, 1 kHz, 2.5 s in {r['chunks']['count']} chunks of "
                  f"{r['chunks']['runs_per_chunk']}: per-run updates identical to one batch "
                  f"{r['per_run_updates_identical']}, settling {r['per_run_settling_identical']}; "
                  f"stats max rel diff {max(r['stats_max_rel_diff'].values()):.1e}; "
                  f"CPU {r['chunked_cpu_s']} s chunked, {r['one_batch_cpu_s']} s one batch (earlier engine)")
    if args.json:
        json.dump(result, sys.stdout, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
        print()
    ok = all(result.get("thousand_runs", {}).get(k, True) for k in ("per_run_updates_identical",))
    return 0 if ok and result.get("big", {}).get("under_budget", True) else 1


if __name__ == "__main__":
    raise SystemExit(main())
