"""Batched simulation speed before and after (run on demand, not a test).

"Before" is the engine of an earlier commit (`--before`, default 7bc4bb6: main before issue 16), extracted
with `git archive` into a temporary folder and run in a subprocess; "after" is this checkout. Both run the
same cases in the same run of this script, alternately, each case `--repeat` times. Times are the child's
CPU time (time.process_time), the best of the repeats: on a shared machine wall time mostly measures the
other users; CPU time still suffers their cache and memory-bandwidth contention. Per case: the time per run
and per closed-loop step, the ratio, whether every run's update count is identical, and the peak RSS of
the process that ran it.

- before: scenarios.run(spec, full=False), what `simulate --runs` and every Monte Carlo study needed (it
  records phi, theta, V and V-dot per sample, from which settling time and the rest are computed);
- after: chunks.run_chunk, the sweep's and `simulate --runs`'s path (online metrics, no record).

    python benchmarks/bench_sim_speed.py [--runs 1000,8000] [--repeat 2] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (scenario, rule, rate Hz, duration s): the issue's Table 3.2 case at 1 kHz, its event-triggered rules,
#: and the stand at 50 Hz (the sweep of docs/sweep.md)
CASES = (
    ("table3.2", "periodic", 1000.0, 2.5),
    ("table3.2", "3.17", 1000.0, 2.5),
    ("table3.2", "3.18", 1000.0, 2.5),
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
    t0 = time.process_time()
    updates = run_chunk(spec, 0, J, 0).metrics["updates"]
    elapsed = time.process_time() - t0
print(json.dumps({"elapsed_s": elapsed, "updates": np.asarray(updates).tolist(),
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _child(pythonpath: str, case: tuple, runs: int, mode: str) -> dict:
    env = {"PYTHONPATH": pythonpath, "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    args = [sys.executable, "-c", CHILD, case[0], case[1], str(case[2]), str(case[3]), str(runs), mode]
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="1000,8000", help="batch sizes, a comma list (1000,8000)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--before", default="7bc4bb6", help="git revision of the 'before' engine")
    ap.add_argument("--quick", action="store_true", help="a fifth of the duration (a rough look)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before, "benchtool"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        for case, runs in ((c, int(n)) for n in args.runs.split(",") for c in CASES):
            if args.quick:
                case = (*case[:3], case[3] / 5)
            best = {"before": None, "after": None}
            for _ in range(args.repeat):
                for mode, path in (("before", tmp), ("after", str(ROOT))):
                    r = _child(path, case, runs, mode)
                    if best[mode] is None or r["elapsed_s"] < best[mode]["elapsed_s"]:
                        best[mode] = r
            b, a = best["before"], best["after"]
            steps = round(case[2] * case[3])
            row = {
                "scenario": case[0], "rule": case[1], "rate_hz": case[2], "duration_s": case[3],
                "runs": runs,
                "before_ms_per_run": round(1e3 * b["elapsed_s"] / runs, 3),
                "after_ms_per_run": round(1e3 * a["elapsed_s"] / runs, 3),
                "before_us_per_step": round(1e6 * b["elapsed_s"] / runs / steps, 3),
                "after_us_per_step": round(1e6 * a["elapsed_s"] / runs / steps, 3),
                "speedup": round(b["elapsed_s"] / a["elapsed_s"], 2),
                "update_counts_identical": b["updates"] == a["updates"],
                "mean_updates": sum(a["updates"]) / runs,
                "before_peak_rss_MB": round(b["peak_rss_MB"], 1),
                "after_peak_rss_MB": round(a["peak_rss_MB"], 1),
            }
            results.append(row)
            if not args.json:
                print(f"{case[0]:>10} {case[1]:>8} {case[2]:>6g} Hz {case[3]:g} s, {runs} runs: before "
                      f"{row['before_ms_per_run']:.3f} ms/run ({row['before_us_per_step']:.2f} us/step, "
                      f"{row['before_peak_rss_MB']:.0f} MB), after {row['after_ms_per_run']:.3f} ms/run "
                      f"({row['after_us_per_step']:.2f} us/step, {row['after_peak_rss_MB']:.0f} MB): "
                      f"{row['speedup']:.2f}x, counts identical {row['update_counts_identical']}", flush=True)
    if args.json:
        json.dump(results, sys.stdout)
        print()
    return 0 if all(r["update_counts_identical"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
