"""Benchmark: `benchtool report` on a 100 MB DataFlash flight log, whole process. Target: < 20 s wall.

The log is written by benchtool.records.dataflash_writer in ArduCopter 4.7's layout (ATT at 50 Hz, RATE and
PIDR/PIDP/PIDY at 400 Hz, RCOU, two batteries; ~17 minutes of flight whose loops are known second-order
closed loops), so the report has all six response estimates to make, besides the step metrics of the
pilot's steps and the plots. The peer, measured in the same run: pymavlink's mavlogdump extracting ATT to
CSV from the same file (one type per run for a .bin; the first step of any analysis with pymavlink alone);
`--no-peer` skips it.
Printed: wall time, CPU time (user + sys, steadier on a shared machine), peak RSS, the ratio to the peer,
and whether the estimate's numbers are within 10 % of the log's true loops.

    python benchmarks/bench_report.py [--mb 100] [--work DIR] [--keep] [--repeat 3] [--no-peer]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "report"))

from bench_export import PY, run, run_many  # noqa: E402

TARGET_S = 20.0
BYTES_PER_S = 100_250  # of flight, in the 4.7 layout at the rates above


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mb", type=float, default=100.0)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true")
    args = ap.parse_args(argv)
    from test_report_response import true_step

    from benchtool.records.dataflash_writer import Loop, write_flight

    work = args.work or Path(tempfile.mkdtemp(prefix="bench-report-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "flight-4.7.bin"
    angle, rate = Loop(0.6, 12.0), Loop(0.7, 40.0)
    if not log.exists():
        write_flight(log, "4.7", duration_s=args.mb * 1e6 / BYTES_PER_S, angle_loop=angle, rate_loop=rate)
    size_mb = log.stat().st_size / 1e6
    out = work / "report"
    ours = run_many([PY, "-m", "benchtool", "report", str(log), "--out", str(out), "--json"], args.repeat)
    print(f"log: {size_mb:.1f} MB ({log})")
    print(f"benchtool report: {ours['wall_s']:.1f} s wall (range {ours['wall_s_range'][0]:.1f}-"
          f"{ours['wall_s_range'][1]:.1f}), {ours['cpu_s']:.1f} s CPU, {ours['rss_MB']:.0f} MB peak RSS; "
          f"target < {TARGET_S:g} s: {'met' if ours['wall_s'] < TARGET_S else 'MISSED'}")
    data = json.loads((out / "metrics.json").read_text())
    worst = 0.0
    for loop, truth in (("angle", angle), ("rate", rate)):
        exact = true_step(truth)
        for axis, est in data["runs"][0]["response_estimate"][loop].items():
            errs = {k: abs(est[k] / v - 1) for k, v in exact.items() if est.get(k) is not None}
            worst = max(worst, *errs.values())
            print(f"  {loop} {axis}: " + ", ".join(f"{k} {est[k]:.4g} (true {exact[k]:.4g})" for k in exact)
                  + f"; {est['windows_used']}/{est['windows_total']} windows")
    print(f"worst relative error of the estimate against the true loops: {100 * worst:.1f} % (limit 10 %)")
    if not args.no_peer:
        peer = run([PY, "-m", "pymavlink.tools.mavlogdump", "--format", "csv", "--types", "ATT", str(log)],
                   work / "peer.csv")
        print(f"peer (mavlogdump ATT to CSV): {peer['wall_s']:.1f} s wall, {peer['cpu_s']:.1f} s CPU; "
              f"benchtool's whole report is {peer['cpu_s'] / ours['cpu_s']:.1f}x less CPU")
    if not args.keep and args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if ours["wall_s"] < TARGET_S and worst < 0.10 else 1


if __name__ == "__main__":
    raise SystemExit(main())
