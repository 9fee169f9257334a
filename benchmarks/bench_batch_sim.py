"""Batched against scalar simulation of the Table 3.2 scenario (run on demand, not a test).

1,000 runs (periodic rule, 1 kHz, 2.5 s, RK4 at 1 ms, J = J^ + dJ with |dJ_ij| <= 10 % of J^_11, seeded) in
one vectorised pass, against a straightforward scalar loop of the same model in the same process: the same
`simulate` engine with 1-D arrays, one run at a time. A subset of the scalar runs is timed and the time per
run extrapolated. Prints the time per run of each and their ratio, checks that the update counts are
identical and the final states equal to 1e-9 relative, and reports the batch's peak memory (tracemalloc).

    python benchmarks/bench_batch_sim.py [--runs 1000] [--scalar-runs 5] [--seed 0] [--rule periodic] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tracemalloc

import numpy as np

from benchtool.model.params import TABLE_3_1
from benchtool.model.rules import make_rule
from benchtool.sim.core import RigidBodyPlant, simulate
from benchtool.sim.scenarios import TABLE_3_2_Q0, TABLE_3_2_W0, perturbed_inertias

RATE_HZ = 1000.0
DURATION_S = 2.5
SUBSTEPS = 1  # 1 ms RK4 at 1 kHz


def run_batch(Js: np.ndarray, x0: np.ndarray, rule_name: str = "periodic"):
    n = len(Js)
    rule = make_rule(rule_name, TABLE_3_1, batch_shape=(n,))
    return simulate(
        RigidBodyPlant(Js),
        TABLE_3_1,
        rule,
        np.tile(x0, (n, 1)),
        RATE_HZ,
        DURATION_S,
        substeps=SUBSTEPS,
        full=False,
    )


def run_scalar(J: np.ndarray, x0: np.ndarray, rule_name: str = "periodic"):
    rule = make_rule(rule_name, TABLE_3_1)
    return simulate(
        RigidBodyPlant(J), TABLE_3_1, rule, x0, RATE_HZ, DURATION_S, substeps=SUBSTEPS, full=False
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scalar-runs", type=int, default=5, help="scalar runs timed (spread over the batch)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rule", default="periodic", help="triggering rule (default periodic)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    Js = perturbed_inertias(TABLE_3_1.J_hat, args.runs, 0.1, np.random.default_rng(args.seed))
    x0 = RigidBodyPlant.initial_state(TABLE_3_2_Q0, TABLE_3_2_W0)

    t0 = time.perf_counter()
    batch = run_batch(Js, x0, args.rule)
    t_batch = time.perf_counter() - t0

    picks = np.unique(np.linspace(0, args.runs - 1, args.scalar_runs).round().astype(int))
    t0 = time.perf_counter()
    scalars = [run_scalar(Js[i], x0, args.rule) for i in picks]
    t_scalar = (time.perf_counter() - t0) / len(picks)

    counts_equal = all(s.updates == batch.updates[i] for s, i in zip(scalars, picks))
    rel = max(
        float(
            np.max(np.abs(s.final_state - batch.final_state[i]) / np.maximum(np.abs(s.final_state), 1e-300))
        )
        for s, i in zip(scalars, picks)
    )
    # peak memory in a second batch pass (tracemalloc slows allocation, so it is kept out of the timing)
    tracemalloc.start()
    run_batch(Js, x0, args.rule)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    per_run_batch = t_batch / args.runs
    result = {
        "rule": args.rule,
        "runs": args.runs,
        "samples_per_run": batch.samples,
        "batch_total_s": round(t_batch, 3),
        "batch_per_run_ms": round(1e3 * per_run_batch, 4),
        "scalar_runs_timed": len(picks),
        "scalar_per_run_ms": round(1e3 * t_scalar, 2),
        "speedup": round(t_scalar / per_run_batch, 1),
        "update_counts_identical": counts_equal,
        "updates_per_run": sorted(set(batch.updates.tolist())),
        "max_final_state_rel_diff": rel,
        "final_states_within_1e-9": rel <= 1e-9,
        "batch_peak_memory_MB": round(peak / 2**20, 1),
    }
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(
            f"batch  : {args.runs} runs x {batch.samples} samples in {t_batch:.2f} s "
            f"({1e3 * per_run_batch:.2f} ms per run), peak memory {peak / 2**20:.1f} MB"
        )
        print(
            f"scalar : {1e3 * t_scalar:.0f} ms per run (mean of {len(picks)} runs, same engine, 1-D arrays)"
        )
        print(f"ratio  : {t_scalar / per_run_batch:.0f}x less time per run batched")
        print(
            f"checks : update counts identical = {counts_equal}; "
            f"final states max relative difference {rel:.2e} (<= 1e-9: {rel <= 1e-9})"
        )
    return 0 if counts_equal and rel <= 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
