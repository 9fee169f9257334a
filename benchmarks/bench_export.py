"""Benchmark: `benchtool export` against pymavlink's own tools, whole processes, in the same run.

1. tlogs generated with pymavlink's encoder, ATTITUDE and SERVO_OUTPUT_RAW to CSV, `benchtool export` vs
   `python -m pymavlink.tools.mavlogdump --format csv --types ATTITUDE,SERVO_OUTPUT_RAW` (one run for both
   types). Target >= 20x for each shape:
   a) mixed (~40 MB): the board contract's streams at their rates, the two exported a fifth of the packets;
   b) output-heavy (~1 M packets): both exported streams at 400 Hz, most of the log.
2. DataFlash .bin logs:
   a) copter-like, output-heavy (~40 MB): ATT and RATE at 400 Hz (with RCOU, BAT, MSG, PARM), ATT and RATE
      to CSV, one `benchtool export --types ATT,RATE` vs mavlogdump once per type (it takes one type from a
      .bin), the two runs' times added. Target >= 10x;
   b) the real ardupilot-test.BIN's data repeated to ~40 MB (a synthetic log when it is absent): ATT to CSV
      vs mavlogdump (DFReader with its compiled indexer, one type: start-up bound, no target), and every
      type vs a DFReader script that writes one CSV per type. Target >= 10x.
Values are compared after each pair as text: every field of every row of benchtool's CSV must be the text
the peer printed (both write Python's str() of pymavlink's value; the tlog timestamp, which mavlogdump
prints with 8 decimals, to those decimals).
Reported per process: wall time, CPU time (user + sys, steadier on a shared machine) and peak RSS;
for benchtool the median of `--repeat` runs (default 3) with their range, the peers run once.

    python benchmarks/bench_export.py [--mb 40] [--work DIR] [--keep] [--repeat 3] [--skip-all-types]
"""

from __future__ import annotations

import argparse
import csv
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
SHARED = Path(os.environ.get("BENCHTOOL_SHARED", REPO.parent / "shared"))  # as tests/conftest.py finds it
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


HEAVY_STREAMS = {  # output-heavy: the two exported streams at 400 Hz, the rest as a board sends them
    "HEARTBEAT": 1, "SYS_STATUS": 2, "BATTERY_STATUS": 2, "ATTITUDE": 400, "ATTITUDE_QUATERNION": 50,
    "ATTITUDE_TARGET": 50, "SERVO_OUTPUT_RAW": 400, "SYSTEM_TIME": 1, "PARAM_VALUE": 0.5, "STATUSTEXT": 0.2,
}


def make_logs(work: Path, mb: float) -> None:
    from records_ref import make_bin, make_tlog

    shapes = (("bench.tlog", STREAMS, None), ("heavy.tlog", HEAVY_STREAMS, 1e6 * mb / 40))
    for name, streams, target in shapes:
        path = work / name
        if path.exists():
            continue
        base = 20_000
        kw = dict(n=base, seed=42, msg_names=list(streams), weights=streams, signed_fraction=0.0,
                  v1_fraction=0.0)
        if target is None:  # a size in MB
            repeat = round(mb * 1e6 / len(make_tlog(None, **kw)))
        else:  # a number of packets
            repeat = round(target / base)
        make_tlog(path, repeat=max(1, repeat), **kw)
    binlog = work / "bench.bin"
    if not binlog.exists():
        real = SHARED / "realdata" / "ardupilot-test.BIN"
        seed = real.read_bytes() if real.is_file() else make_bin(None, n=3000, seed=4)
        binlog.write_bytes(grow_bin(seed, mb))
    heavy_bin = work / "heavy.bin"
    if not heavy_bin.exists():
        heavy_bin.write_bytes(copter_bin(mb))


#: a copter's ATT and RATE (ArduCopter 4.x layouts), RCOU, BAT, MSG and PARM: (type, name, format, columns)
COPTER_FORMATS = (
    (129, "PARM", "QNf", "TimeUS,Name,Value"),
    (130, "ATT", "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
    (131, "RATE", "Qfffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew"),
    (132, "RCOU", "QHHHHHHHH", "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8"),
    (133, "BAT", "QBfffffc", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp"),
    (134, "MSG", "QZ", "TimeUS,Message"),
)
_DF_NUMPY = {"Q": "<u8", "c": "<i2", "C": "<u2", "B": "u1", "f": "<f4", "H": "<u2", "N": "S16", "Z": "S64"}


def copter_bin(mb: float, seed: int = 7) -> bytes:
    """A DataFlash log the way a copter at 400 Hz logs it: per 0.1 s block of 40 main-loop ticks, 40 ATT and
    40 RATE, 5 RCOU, 1 BAT, and a MSG every 10 blocks; built with numpy (a 40 MB log in a second)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    dtypes = {name: np.dtype([("h0", "u1"), ("h1", "u1"), ("type", "u1")]
                             + [(f"f{i}", _DF_NUMPY[ch]) for i, ch in enumerate(fmt)])
              for _, name, fmt, _ in COPTER_FORMATS}
    fmt_dtype = np.dtype([("h0", "u1"), ("h1", "u1"), ("type", "u1"), ("Type", "u1"), ("Length", "u1"),
                          ("Name", "S4"), ("Format", "S16"), ("Columns", "S64")])
    head = bytearray()
    fmt_rec = np.zeros(1, fmt_dtype)
    fmt_self = (0x80, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    for mtype, name, fmt, cols in (fmt_self, *COPTER_FORMATS):
        length = fmt_dtype.itemsize if name == "FMT" else dtypes[name].itemsize
        fmt_rec[0] = (0xA3, 0x95, 0x80, mtype, length, name.encode(), fmt.encode(), cols.encode())
        head += fmt_rec.tobytes()
    types = {name: mtype for mtype, name, _, _ in COPTER_FORMATS}
    formats = {name: fmt for _, name, fmt, _ in COPTER_FORMATS}
    parm = np.zeros(30, dtypes["PARM"])
    parm["h0"], parm["h1"], parm["type"] = 0xA3, 0x95, types["PARM"]
    parm["f0"] = 1000 + np.arange(30)
    parm["f1"] = [f"ATC_RAT_RLL_P{i}".encode() for i in range(30)]
    parm["f2"] = rng.normal(size=30).astype(np.float32)
    head += parm.tobytes()
    block = ["ATT", "RATE"] * 40 + ["RCOU"] * 5 + ["BAT"]
    block_bytes = sum(dtypes[n].itemsize for n in block)
    blocks = max(1, round(mb * 1e6 / block_bytes))
    tick_us = 2500
    slots: dict[str, list[np.ndarray]] = {}
    for name in set(block):
        count = block.count(name) * blocks
        rec = np.zeros(count, dtypes[name])
        rec["h0"], rec["h1"], rec["type"] = 0xA3, 0x95, types[name]
        for i, ch in enumerate(formats[name]):
            col = f"f{i}"
            if i == 0:
                continue  # TimeUS below
            if ch == "f":
                rec[col] = rng.normal(0, 30, count).astype(np.float32)
            elif ch == "c":
                rec[col] = rng.integers(-4500, 4500, count)
            elif ch == "C":
                rec[col] = rng.integers(0, 36000, count)
            elif ch == "H":
                rec[col] = rng.integers(1000, 2000, count)
            else:
                rec[col] = rng.integers(0, 3, count)
        per_block = block.count(name)
        # TimeUS: the main-loop tick of each message (ATT and RATE every tick, RCOU every 8th, BAT every 40th)
        if name == "RCOU":
            ticks = (np.arange(count) // 5) * 40 + (np.arange(count) % 5) * 8
        elif name == "BAT":
            ticks = np.arange(count) * 40
        else:
            ticks = np.arange(count)
        rec["f0"] = 1_000_000 + ticks * tick_us
        slots[name] = [rec.reshape(blocks, per_block)]
    # interleave: block by block, the order of `block`
    out = np.zeros((blocks, block_bytes), np.uint8)
    col = 0
    taken = {n: 0 for n in slots}
    for name in block:
        rec = np.ascontiguousarray(slots[name][0][:, taken[name]])
        taken[name] += 1
        width = dtypes[name].itemsize
        out[:, col : col + width] = rec.view(np.uint8).reshape(blocks, width)
        col += width
    body = out.tobytes()
    msg = np.zeros(1, dtypes["MSG"])
    msg["h0"], msg["h1"], msg["type"] = 0xA3, 0x95, types["MSG"]
    msg["f0"], msg["f1"] = 999_000, b"ArduCopter V4.5"
    return bytes(head) + msg.tobytes() + body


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


def compare_tlog(mavlogdump_csv: Path, ours: Path, types: list[str]) -> int:
    """Every mavlogdump row of each type has benchtool's text in every field (the timestamp to its 8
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
        pairs = [(i, index[field], field) for i, field in cols]
        stamp = index["timestamp"]
        for a, b in zip(theirs, mine):
            if a[0] != f"{float(b[stamp]):.8f}":
                raise SystemExit(f"{mtype}: timestamp {b[stamp]} vs {a[0]}")
            for i, j, field in pairs:
                if a[i] != b[j]:
                    raise SystemExit(f"{mtype}.{field}: {b[j]!r} vs mavlogdump {a[i]!r}")
            compared += len(pairs)
    return compared


def compare_df(theirs_csv: Path, ours_csv: Path, skip_header_repeats: bool) -> int:
    """benchtool's CSV of a .bin type against DFReader's rows as text (the time column apart: DFReader's
    is GPS time, benchtool's boot time). mavlogdump repeats its header at every FMT of the type."""
    with open(theirs_csv, newline="") as fh:
        theirs = list(csv.reader(fh))
    head = theirs[0]
    theirs = [r for r in theirs[1:] if not (skip_header_repeats and r == head)]
    with open(ours_csv, newline="") as fh:
        mine = list(csv.reader(fh))
    names, mine = mine[0], mine[1:]
    if len(theirs) != len(mine):
        raise SystemExit(f"{ours_csv.name}: {len(mine)} rows, peer {len(theirs)}")
    ti = {n: i for i, n in enumerate(head)}
    mi = {n: i for i, n in enumerate(names)}
    # an int16[32] 'a' field is one list in DFReader's text, f[0]..f[31] in benchtool's
    pairs = [(ti[f], mi[f], f) for f in head if f != "timestamp" and f in mi]
    compared = 0
    for a, b in zip(theirs, mine):
        for i, j, f in pairs:
            if a[i] != b[j]:
                raise SystemExit(f"{ours_csv.stem}.{f}: {b[j]!r} vs peer {a[i]!r}")
        compared += len(pairs)
    return compared


def report(name: str, ours: dict, peer: dict, target: float | None, values: int) -> dict:
    ratio_wall = peer["wall_s"] / ours["wall_s"]
    ratio_cpu = peer["cpu_s"] / ours["cpu_s"]
    print(f"{name}:")
    for who, r in (("benchtool", ours), ("pymavlink", peer)):
        spread = ""
        if r.get("runs", 1) > 1:
            (w0, w1), (c0, c1) = r["wall_s_range"], r["cpu_s_range"]
            spread = f"  (median of {r['runs']}: wall {w0:.2f}-{w1:.2f} s, cpu {c0:.2f}-{c1:.2f} s)"
        if r.get("processes", 1) > 1:
            spread = f"  ({r['processes']} processes, times added)"
        print(f"  {who}  wall {r['wall_s']:7.2f} s  cpu {r['cpu_s']:7.2f} s  peak {r['rss_MB']:7.0f} MB"
              + spread)
    if target is None:
        verdict = "no target"
    else:
        met = min(ratio_wall, ratio_cpu) >= target
        verdict = f"target {target:.0f}x: {'ok' if met else 'BELOW TARGET'}"
    print(f"  speed-up   wall {ratio_wall:6.1f}x  cpu {ratio_cpu:6.1f}x  ({verdict}); "
          f"{values} values identical as text")
    return {"wall_x": ratio_wall, "cpu_x": ratio_cpu}


def run_peers(runs: list[tuple[list[str], Path | None]]) -> dict[str, float]:
    """The peer's processes one after the other: wall and CPU times added, the largest peak RSS."""
    results = [run(argv, out) for argv, out in runs]
    return {"wall_s": sum(r["wall_s"] for r in results), "cpu_s": sum(r["cpu_s"] for r in results),
            "rss_MB": max(r["rss_MB"] for r in results), "processes": len(results)}


TLOG_TYPES = ["ATTITUDE", "SERVO_OUTPUT_RAW"]
BIN_TYPES = ["ATT", "RATE"]


def pairs_of(work: Path, skip_all_types: bool) -> list[tuple]:
    """(name, target, benchtool's argv, the peer's runs) of every pair."""
    bt = [PY, "-m", "benchtool", "export"]
    mld = [PY, "-m", "pymavlink.tools.mavlogdump", "--format", "csv"]
    pairs = []
    tlog_types, bin_types = ",".join(TLOG_TYPES), ",".join(BIN_TYPES)
    for shape, log in (("mixed", "bench.tlog"), ("output-heavy", "heavy.tlog")):
        stem, path = log.split(".")[0], str(work / log)
        pairs.append((f"tlog ({shape}) ATTITUDE+SERVO_OUTPUT_RAW -> CSV vs mavlogdump", 20,
                      bt + [path, "--types", tlog_types, "--out", str(work / f"{stem}_bt")],
                      [(mld + ["--types", tlog_types, path], work / f"{stem}_mld.csv")]))
    heavy_bin = str(work / "heavy.bin")
    pairs.append((".bin (copter, output-heavy) ATT+RATE -> CSV vs mavlogdump once per type", 10,
                  bt + [heavy_bin, "--types", bin_types, "--out", str(work / "hbin_bt")],
                  [(mld + ["--types", t, heavy_bin], work / f"hbin_mld_{t}.csv") for t in BIN_TYPES]))
    pairs.append((".bin (real, repeated) ATT -> CSV vs mavlogdump (DFReader, indexed)", None,
                  bt + [str(work / "bench.bin"), "--types", "ATT", "--out", str(work / "bin_bt_att")],
                  [(mld + ["--types", "ATT", str(work / "bench.bin")], work / "bin_mavlogdump_att.csv")]))
    if not skip_all_types:
        (work / "bin_dfreader_all").mkdir(exist_ok=True)
        pairs.append((".bin (real, repeated) every type -> CSV vs a DFReader script", 10,
                      bt + [str(work / "bench.bin"), "--out", str(work / "bin_bt_all")],
                      [([PY, "-c", DFREADER_PEER, str(work / "bench.bin"), str(work / "bin_dfreader_all")],
                        None)]))
    return pairs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mb", type=float, default=40.0, help="size of each generated log (MB)")
    parser.add_argument("--work", default=None, help="folder for the logs and outputs (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder")
    parser.add_argument("--skip-all-types", action="store_true", help="skip the (slow) every-type .bin pair")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs of each benchtool process, median reported (default 3; peers run once)")
    parser.add_argument("--only", default=None, help="run only the pairs whose name contains this text")
    parser.add_argument("--step", choices=("make", "compare"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_export_"))
    work.mkdir(parents=True, exist_ok=True)
    if args.step == "make":
        make_logs(work, args.mb)
        return 0
    if args.step == "compare":
        return compare_all(work, args.skip_all_types, args.only)
    try:
        # the logs are made and the outputs compared in child processes: a child inherits its parent's
        # peak RSS at fork, so this process stays small for the peak-memory numbers to mean anything
        me = [PY, __file__, "--work", str(work), "--mb", str(args.mb)]
        subprocess.run(me + ["--step", "make"], check=True)
        sizes = ", ".join(f"{p.name} {p.stat().st_size / 1e6:.1f} MB" for p in sorted(work.glob("*.*"))
                          if p.suffix in (".tlog", ".bin"))
        print(f"{sizes}, in {work}")
        results = []
        for name, target, ours_argv, peer_runs in pairs_of(work, args.skip_all_types):
            if args.only and args.only not in name:
                continue
            results.append((name, target, run_many(ours_argv, args.repeat), run_peers(peer_runs)))
        extra = ["--skip-all-types"] if args.skip_all_types else []
        extra += ["--only", args.only] if args.only else []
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


def compare_all(work: Path, skip_all_types: bool, only: str | None) -> int:
    """Print the number of values found identical for each pair run (a mismatch exits with a message)."""
    checks = {
        "tlog (mixed)": lambda: compare_tlog(work / "bench_mld.csv", work / "bench_bt", TLOG_TYPES),
        "tlog (output-heavy)": lambda: compare_tlog(work / "heavy_mld.csv", work / "heavy_bt", TLOG_TYPES),
        ".bin (copter": lambda: sum(compare_df(work / f"hbin_mld_{t}.csv", work / "hbin_bt" / f"{t}.csv",
                                               True) for t in BIN_TYPES),
        "ATT -> CSV": lambda: compare_df(work / "bin_mavlogdump_att.csv", work / "bin_bt_att" / "ATT.csv",
                                         True),
        "every type": lambda: sum(compare_df(p, work / "bin_bt_all" / p.name, skip_header_repeats=False)
                                  for p in sorted((work / "bin_dfreader_all").glob("*.csv"))),
    }
    counts = []
    for name, *_ in pairs_of(work, skip_all_types):
        if only and only not in name:
            continue
        key = next(k for k in checks if k in name)
        counts.append(checks[key]())
    print(" ".join(str(c) for c in counts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
