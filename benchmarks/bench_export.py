"""Benchmark: `benchtool export` against pymavlink's own tools, whole processes, in the same run.

1. tlog (~40 MB, generated with pymavlink's encoder: the board contract's streams at their rates):
   ATTITUDE and SERVO_OUTPUT_RAW to CSV, `benchtool export` vs `python -m pymavlink.tools.mavlogdump
   --format csv --types ATTITUDE,SERVO_OUTPUT_RAW`. Target >= 20x.
2. DataFlash .bin (~40 MB, the real ardupilot-test.BIN repeated; a synthetic log when it is absent):
   a) ATT to CSV, `benchtool export --types ATT` vs `mavlogdump --format csv --types ATT` (DFReader);
   b) every message type, `benchtool export` vs a DFReader script that reads every message and writes
      one CSV per type. Target >= 10x.
Values are compared after each pair: every row and field of benchtool's CSV against the peer's.
Reported per process: wall time, CPU time (user + sys, steadier on a shared machine) and peak RSS;
for benchtool the median of `--repeat` runs (default 5) with their range, the peers run once.

    python benchmarks/bench_export.py [--mb 40] [--work DIR] [--keep] [--repeat 5]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "records"))  # the pymavlink-based log generators of the tests

PY = sys.executable
STREAMS = {  # message -> Hz, as benchtool.protocols.board_contract.STREAMS plus parameters and text
    "HEARTBEAT": 1, "SYS_STATUS": 2, "BATTERY_STATUS": 2, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50,
    "ATTITUDE_TARGET": 50, "SERVO_OUTPUT_RAW": 50, "SYSTEM_TIME": 1, "DEBUG_FLOAT_ARRAY": 50,
    "PARAM_VALUE": 0.5, "STATUSTEXT": 0.2,
}

DFREADER_PEER = r"""
import csv, sys
from pymavlink import DFReader
log = DFReader.DFReader_binary(sys.argv[1])
out, writers = sys.argv[2], {}
files = []
while True:
    m = log.recv_msg()
    if m is None:
        break
    t = m.get_type()
    w = writers.get(t)
    if w is None:
        f = open(f"{out}/{t}.csv", "w", newline="")
        files.append(f)
        w = writers[t] = csv.writer(f)
        w.writerow(m.get_fieldnames())
    w.writerow([getattr(m, c) for c in m.get_fieldnames()])
for f in files:
    f.close()
"""


def run(argv: list[str], stdout_path: Path | None = None) -> dict[str, float]:
    """Run one process; wall time, CPU (user + sys) and peak RSS of that process alone (os.wait4)."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    with open(stdout_path or os.devnull, "wb") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.DEVNULL, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed ({status}): {' '.join(argv)}")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "rss_MB": usage.ru_maxrss / 1024}


def run_many(argv: list[str], times: int) -> dict[str, float]:
    """`run` repeated: the median wall, CPU and peak RSS (a sub-second process is at the mercy of one
    scheduling hiccup on a shared machine; the peer's long run averages those out by itself), with the
    range of each."""
    runs = [run(argv) for _ in range(max(1, times))]
    out: dict[str, float] = {}
    for key in ("wall_s", "cpu_s", "rss_MB"):
        values = sorted(r[key] for r in runs)
        out[key] = values[len(values) // 2]
        out[key + "_range"] = (values[0], values[-1])
    out["runs"] = len(runs)
    return out


def make_logs(work: Path, mb: float) -> tuple[Path, Path]:
    from records_ref import make_bin, make_tlog

    tlog = work / "bench.tlog"
    if not tlog.exists():
        names = list(STREAMS)
        base = 20_000
        kw = dict(n=base, seed=42, msg_names=names, weights=STREAMS, signed_fraction=0.0, v1_fraction=0.0)
        probe = make_tlog(None, **kw)
        make_tlog(tlog, repeat=max(1, round(mb * 1e6 / len(probe))), **kw)
    binlog = work / "bench.bin"
    if not binlog.exists():
        real = REPO.parent / "shared" / "realdata" / "ardupilot-test.BIN"
        seed = real.read_bytes() if real.is_file() else make_bin(None, n=3000, seed=4)
        binlog.write_bytes(grow_bin(seed, mb))
    return tlog, binlog


def grow_bin(seed: bytes, mb: float) -> bytes:
    """A big DataFlash log from a small one: its FMT/FMTU/UNIT/MULT/PARM once, then its data messages
    again and again with TimeUS moved on each time (repeating the whole file would repeat the FMTs,
    which mavlogdump's CSV output turns into ever-growing header rows)."""
    import numpy as np

    from benchtool.records import read_dataflash

    log = read_dataflash(seed)
    fmt = log.get("FMT")
    length = dict(zip(fmt["Name"], fmt["Length"]))
    has_time = {name for name, cols in log.meta["defined_types"].items() if cols[1:2] == ["TimeUS"]}
    meta_types = {"FMT", "FMTU", "UNIT", "MULT", "PARM"}
    spans = [(int(o), name) for name, offs in log.meta["offsets"].items() for o in offs]
    spans.sort()
    head = b"".join(seed[o : o + length[t]] for o, t in spans if t in meta_types)
    body_parts, time_at, pos = [], [], 0
    for o, t in spans:
        if t in meta_types:
            continue
        if t in has_time:
            time_at.append(pos + 3)
        body_parts.append(seed[o : o + length[t]])
        pos += length[t]
    body = np.frombuffer(b"".join(body_parts), dtype=np.uint8)
    time_at = np.array(time_at)
    t_us = np.array([int.from_bytes(body[i : i + 8].tobytes(), "little") for i in time_at], dtype=np.uint64)
    step = np.uint64(int(t_us.max() - t_us.min()) + 100_000)
    copies = max(1, round(mb * 1e6 / body.size))
    out = bytearray(head)
    for k in range(copies):
        chunk = body.copy()
        moved = (t_us + np.uint64(k) * step).astype("<u8").view(np.uint8).reshape(-1, 8)
        chunk[time_at[:, None] + np.arange(8)] = moved
        out += chunk.tobytes()
    return bytes(out)


def _num(text: str):
    if text in ("", "nan"):
        return math.nan
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare_tlog(mavlogdump_csv: Path, ours: Path, types: list[str]) -> int:
    """Every mavlogdump row of each type equals benchtool's row (fields exactly, timestamp to its 8
    decimals). Returns the number of values compared."""
    with open(mavlogdump_csv, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    compared = 0
    for mtype in types:
        cols = [(i, h.split(".", 1)[1]) for i, h in enumerate(header) if h.startswith(mtype + ".")]
        theirs = [r for r in body if r[cols[0][0]] != ""]
        with open(ours / f"{mtype}.csv", newline="") as fh:
            mine = list(csv.reader(fh))
        names, mine = mine[0], mine[1:]
        if len(theirs) != len(mine):
            raise SystemExit(f"{mtype}: {len(mine)} rows, mavlogdump {len(theirs)}")
        index = {n: i for i, n in enumerate(names)}
        for a, b in zip(theirs, mine):
            if a[0] != f"{float(b[index['timestamp']]):.8f}":
                raise SystemExit(f"{mtype}: timestamp {b[index['timestamp']]} vs {a[0]}")
            for i, field in cols:
                if not _same(_num(a[i]), _num(b[index[field]])):
                    raise SystemExit(f"{mtype}.{field}: {b[index[field]]} vs mavlogdump {a[i]}")
                compared += 1
    return compared


def compare_df(theirs_csv: Path, ours_csv: Path, skip_header_repeats: bool) -> int:
    """benchtool's CSV of a .bin type against DFReader's rows (the time column apart: DFReader's is GPS
    time, benchtool's boot time). mavlogdump repeats its header at every FMT of the type."""
    with open(theirs_csv, newline="") as fh:
        theirs = list(csv.reader(fh))
    head = theirs[0]
    theirs = [r for r in theirs[1:] if not (skip_header_repeats and r == head)]
    with open(ours_csv, newline="") as fh:
        mine = list(csv.reader(fh))
    names, mine = mine[0], mine[1:]
    fields = [h for h in head if h != "timestamp"]
    if len(theirs) != len(mine):
        raise SystemExit(f"{ours_csv.name}: {len(mine)} rows, peer {len(theirs)}")
    ti = {n: i for i, n in enumerate(head)}
    mi = {n: i for i, n in enumerate(names)}
    compared = 0
    for a, b in zip(theirs, mine):
        for f in fields:
            if f not in mi:  # an int16[32] 'a' field: benchtool has f[0]..f[31]
                continue
            if not _same(_num(a[ti[f]]), _num(b[mi[f]])):
                raise SystemExit(f"{ours_csv.stem}.{f}: {b[mi[f]]} vs peer {a[ti[f]]}")
            compared += 1
    return compared


def report(name: str, ours: dict, peer: dict, target: float, values: int) -> dict:
    ratio_wall = peer["wall_s"] / ours["wall_s"]
    ratio_cpu = peer["cpu_s"] / ours["cpu_s"]
    print(f"{name}:")
    for who, r in (("benchtool", ours), ("pymavlink", peer)):
        spread = ""
        if r.get("runs", 1) > 1:
            (w0, w1), (c0, c1) = r["wall_s_range"], r["cpu_s_range"]
            spread = f"  (median of {r['runs']}: wall {w0:.2f}-{w1:.2f} s, cpu {c0:.2f}-{c1:.2f} s)"
        print(f"  {who}  wall {r['wall_s']:7.2f} s  cpu {r['cpu_s']:7.2f} s  peak {r['rss_MB']:7.0f} MB"
              + spread)
    verdict = "ok" if min(ratio_wall, ratio_cpu) >= target else "BELOW TARGET"
    print(f"  speed-up   wall {ratio_wall:6.1f}x  cpu {ratio_cpu:6.1f}x  (target {target:.0f}x: {verdict}); "
          f"{values} values identical")
    return {"wall_x": ratio_wall, "cpu_x": ratio_cpu}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mb", type=float, default=40.0, help="size of each generated log (MB)")
    parser.add_argument("--work", default=None, help="folder for the logs and outputs (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder")
    parser.add_argument("--skip-all-types", action="store_true", help="skip the (slow) every-type .bin pair")
    parser.add_argument("--repeat", type=int, default=5,
                        help="runs of each benchtool process, median reported (default 5; peers run once)")
    parser.add_argument("--step", choices=("make", "compare"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_export_"))
    work.mkdir(parents=True, exist_ok=True)
    if args.step == "make":
        make_logs(work, args.mb)
        return 0
    if args.step == "compare":
        return compare_all(work, args.skip_all_types)
    try:
        # the logs are made and the outputs compared in child processes: a child inherits its parent's
        # peak RSS at fork, so this process stays small for the peak-memory numbers to mean anything
        me = [PY, __file__, "--work", str(work), "--mb", str(args.mb)]
        subprocess.run(me + ["--step", "make"], check=True)
        tlog, binlog = work / "bench.tlog", work / "bench.bin"
        print(f"tlog {tlog.stat().st_size / 1e6:.1f} MB, bin {binlog.stat().st_size / 1e6:.1f} MB, in {work}")
        bt = [PY, "-m", "benchtool", "export"]
        mld = [PY, "-m", "pymavlink.tools.mavlogdump", "--format", "csv"]
        pairs = [
            ("tlog ATTITUDE+SERVO_OUTPUT_RAW -> CSV vs mavlogdump", 20,
             bt + [str(tlog), "--types", ",".join(TLOG_TYPES), "--out", str(work / "tlog_bt")],
             (mld + ["--types", ",".join(TLOG_TYPES), str(tlog)], work / "tlog_mavlogdump.csv")),
            (".bin ATT -> CSV vs mavlogdump (DFReader, indexed)", 10,
             bt + [str(binlog), "--types", "ATT", "--out", str(work / "bin_bt_att")],
             (mld + ["--types", "ATT", str(binlog)], work / "bin_mavlogdump_att.csv")),
        ]
        if not args.skip_all_types:
            (work / "bin_dfreader_all").mkdir(exist_ok=True)
            pairs.append((".bin every type -> CSV vs a DFReader script", 10,
                          bt + [str(binlog), "--out", str(work / "bin_bt_all")],
                          ([PY, "-c", DFREADER_PEER, str(binlog), str(work / "bin_dfreader_all")], None)))
        results = []
        for name, target, ours_argv, (peer_argv, peer_out) in pairs:
            results.append((name, target, run_many(ours_argv, args.repeat), run(peer_argv, peer_out)))
        extra = ["--skip-all-types"] if args.skip_all_types else []
        done = subprocess.run(me + ["--step", "compare"] + extra, capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"values differ: {done.stderr.strip()}")
        checked = done.stdout.split()
        for (name, target, ours, peer), values in zip(results, checked):
            report(name, ours, peer, target, int(values))
    finally:
        if not args.keep and not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


TLOG_TYPES = ["ATTITUDE", "SERVO_OUTPUT_RAW"]


def compare_all(work: Path, skip_all_types: bool) -> int:
    """Print the number of values found identical for each pair (a mismatch exits with a message)."""
    counts = [
        compare_tlog(work / "tlog_mavlogdump.csv", work / "tlog_bt", TLOG_TYPES),
        compare_df(work / "bin_mavlogdump_att.csv", work / "bin_bt_att" / "ATT.csv", True),
    ]
    if not skip_all_types:
        peer_files = sorted((work / "bin_dfreader_all").glob("*.csv"))
        counts.append(sum(compare_df(p, work / "bin_bt_all" / p.name, skip_header_repeats=False)
                          for p in peer_files))
    print(" ".join(str(c) for c in counts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
