"""Benchmark of the log readers alone (issue 15: the decoder towards memory speed, >= 100 MB/s), in one
process, against pymavlink's decoding in the same run:

    python benchmarks/bench_decode.py [--work DIR] [--peer-mb 4]

The logs are bench_export.py's (made there when absent: a mixed and an output-heavy tlog, a copter .bin and
the real .bin repeated). For each, benchtool's `read_log(path, frames=False)` of every type and of two
types (the export path: only their checksums verified), best of 3, in MB/s of log; and pymavlink reading
the first `--peer-mb` MB of the same log (mavutil's tlog reader, DFReader for a .bin: every message
decoded), in MB/s. The page cache holds the logs for both (each is read once before timing).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TWO_TYPES = {"tlog": ["ATTITUDE", "SERVO_OUTPUT_RAW"], "bin": ["ATT", "RATE"]}


def ours(path: Path, types: list[str] | None) -> tuple[float, float]:
    """MB/s by wall time and by CPU time (the steadier one on a shared host), best of 3 each."""
    from benchtool.records.logdata import read_log

    wall = cpu = float("inf")
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        read_log(path, types=types, frames=False)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    mb = path.stat().st_size / 1e6
    return mb / wall, mb / cpu


def peer(path: Path, mb: float) -> tuple[float, float]:
    """pymavlink on the first `mb` MB (a copy cut there: both of its readers read a whole file)."""
    cut = Path(tempfile.mkdtemp(prefix="bench_decode_")) / path.name
    with open(path, "rb") as src:
        cut.write_bytes(src.read(int(mb * 1e6)))
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        if path.suffix == ".tlog":
            from pymavlink import mavutil

            conn = mavutil.mavlink_connection(str(cut), dialect="ardupilotmega")
            while conn.recv_msg() is not None:
                pass
        else:
            from pymavlink import DFReader

            reader = DFReader.DFReader_binary(str(cut))
            while reader.recv_msg() is not None:
                pass
        size = cut.stat().st_size / 1e6
        return size / (time.perf_counter() - t0), size / (time.process_time() - c0)
    finally:
        cut.unlink()
        cut.parent.rmdir()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None, help="bench_export.py's folder of logs (made when absent)")
    ap.add_argument("--mb", type=float, default=40.0, help="log size when they are made")
    ap.add_argument("--peer-mb", type=float, default=4.0, help="MB of each log pymavlink decodes")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.gettempdir()) / "benchtool_bench_logs"
    work.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_export.py"), "--work", str(work),
                    "--mb", str(args.mb), "--step", "make"], check=True)
    with open("/proc/loadavg") as fh:
        load = " ".join(fh.read().split()[:3])
    print(f"load average {load}; MB/s of log by wall / CPU time (benchtool best of 3, pymavlink once on "
          f"{args.peer_mb:g} MB)")
    print("log | MB | benchtool all types | benchtool two types | pymavlink | ratio all types (CPU)")
    for name in ("bench.tlog", "heavy.tlog", "heavy.bin", "bench.bin"):
        path = work / name
        kind = "tlog" if name.endswith(".tlog") else "bin"
        with open(path, "rb") as fh:  # into the page cache
            while fh.read(1 << 24):
                pass
        every, two, theirs = ours(path, None), ours(path, TWO_TYPES[kind]), peer(path, args.peer_mb)
        print(f"{name} | {path.stat().st_size / 1e6:.1f} | {every[0]:.0f} / {every[1]:.0f} | "
              f"{two[0]:.0f} / {two[1]:.0f} | {theirs[0]:.2f} / {theirs[1]:.2f} | "
              f"{every[1] / theirs[1]:.0f}x")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
