"""Run every benchmark in turn (`make bench`). Each prints its own ratios against the peer measured in the
same run; this runner only sequences them and reports which ones exited non-zero.

Benchmarks are run on demand, never as tests: they take minutes and their numbers depend on the machine.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: (script, arguments): the targets of issues 2, 3, 7, 14, 15 and 16
BENCHMARKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("bench_batch_sim.py", ()),
    ("bench_sim_speed.py", ()),
    ("bench_chunks.py", ()),
    ("bench_plant.py", ()),
    ("bench_export.py", ()),
    ("bench_report.py", ()),
    ("bench_decode.py", ()),
    ("bench_clock.py", ("--plant",)),
    ("bench_sitl.py", ()),  # skipped (exit 2) without the SITL binary
)


def main(argv: list[str] | None = None) -> int:
    only = set(argv if argv is not None else sys.argv[1:])
    failed = []
    for script, args in BENCHMARKS:
        if only and script not in only and script.removesuffix(".py") not in only:
            continue
        print(f"\n=== {script} {' '.join(args)}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, str(HERE / script), *args])
        print(f"=== {script}: exit {rc} in {time.monotonic() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(script)
    if failed:
        print(f"\nbenchmarks that exited non-zero: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
