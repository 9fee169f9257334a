"""Benchmark of the plant's clock (issue 15): `benchtool.plant.sched.wait_until` with a spin (sleep to SPIN_S
before each absolute deadline, then poll) against the plain sleep to it, side by side in the same run:

    python benchmarks/bench_clock.py [--duration 60] [--rate 400] [--burners 0,2] [--plant] [--json]

For each number of CPU burners (`while True: pass` processes), these run at the same time, each in its own
process, for `duration` s at `rate` Hz:
- plain: deadlines t0 + k / rate, `wait_until(..., spin_s=0)`: one select() sleep to each deadline (the
  plant's PLANT_SPIN_S);
- spin: `wait_until` with SPIN_S (0.5 ms);
- plain+fifo, spin+fifo: the same two under the real-time policy SCHED_FIFO, priority 10 (what
  `chrt -f 10 benchtool plant ...` gives the plant; needs root or CAP_SYS_NICE, else reported unavailable);
- with --plant: the replay plant itself at --attitude-rate `rate`, ATTITUDE arrival gaps as its TCP client
  sees them (benchmarks/bench_plant.py's real-time measurement, whose own bare-timer peer runs too);
  `--plant fifo` runs the plant and that client under SCHED_FIFO (the burners never).
Reported: p99 and median of the period error |t_k - t_(k-1) - 1/rate|, the share of periods longer than
twice the period, the p99 lateness against the deadline, and the CPU each used (cores: CPU s / wall s, the
price of the spin). The goal is a p99 period error below 1 ms. On a shared host every number moves with the
other work on it: compare the rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import selectors
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchtool.plant.sched import SPIN_S, wait_until  # noqa: E402

KINDS = ("plain", "spin", "plain+fifo", "spin+fifo")


def timer(kind: str, rate_hz: float, duration_s: float) -> dict:
    """One timer loop; its wake-up times against absolute deadlines."""
    sel = selectors.DefaultSelector() if sys.platform == "win32" else selectors.SelectSelector()
    spin = SPIN_S if kind.startswith("spin") else 0.0
    if kind.endswith("+fifo"):  # what `chrt -f 10 benchtool plant ...` gives the plant
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (AttributeError, PermissionError, OSError) as exc:
            return {"kind": kind, "unavailable": str(exc)}
    period = 1.0 / rate_hz
    usage0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.monotonic() + 0.05
    wakes = []
    late = []
    for k in range(int(duration_s * rate_hz) + 1):
        due = t0 + k * period
        wait_until(due, sel.select, spin_s=spin)
        now = time.monotonic()
        wakes.append(now)
        late.append(now - due)
    wall = wakes[-1] - t0
    usage1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
    return summarise(kind, wakes, late, period) | {"cpu_cores": cpu / wall}


def summarise(kind: str, wakes: list[float], late: list[float] | None, period: float) -> dict:
    gaps = [b - a for a, b in zip(wakes, wakes[1:])]
    errors = sorted(abs(g - period) for g in gaps)
    out = {
        "kind": kind,
        "periods": len(gaps),
        "period_error_p99_ms": quantile(errors, 0.99) * 1e3,
        "period_error_median_ms": quantile(errors, 0.5) * 1e3,
        "over_2_periods_pct": 100.0 * sum(1 for g in gaps if g > 2 * period) / max(len(gaps), 1),
        "max_gap_ms": max(gaps) * 1e3 if gaps else float("nan"),
    }
    if late is not None:
        out["late_p99_ms"] = quantile(sorted(late), 0.99) * 1e3
    return out


def quantile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float("nan")
    return sorted_values[int(q * (len(sorted_values) - 1))]


def one_run(burners: int, rate_hz: float, duration_s: float, plant: str | None) -> list[dict]:
    burn = [sys.executable, "-c", "while True: pass"]
    hogs = [subprocess.Popen(burn, stdin=subprocess.DEVNULL) for _ in range(burners)]
    try:
        time.sleep(0.5 if burners else 0.0)  # the burners at full speed first
        me = [sys.executable, __file__, "--rate", repr(rate_hz), "--duration", repr(duration_s), "--timer"]
        timers = [subprocess.Popen(me + [kind], stdout=subprocess.PIPE, text=True)
                  for kind in KINDS]
        rows = []
        if plant:
            import bench_plant

            rt = bench_plant.bench_realtime(duration_s, rate_hz, fifo=plant == "fifo")
            gaps_pct = 100.0 * rt["gaps_over_2_periods"] / max(rt["received"] - 1, 1)
            label = "plant+fifo (client's view)" if plant == "fifo" else "plant (client's view)"
            rows.append({"kind": label, "periods": rt["received"] - 1,
                         "period_error_p99_ms": rt["period_error_p99_ms"],
                         "period_error_median_ms": rt["period_error_median_ms"],
                         "over_2_periods_pct": gaps_pct, "max_gap_ms": rt["max_gap_ms"],
                         "cpu_cores": rt["plant_cpu_cores"]})
            peer = rt["peer_timer_same_run"]
            rows.append({"kind": "bench_plant's bare timer", "late_p99_ms": peer["late_p99_ms"],
                         "over_2_periods_pct": 100.0 * peer["late_over_1_period"] / max(peer["wakeups"], 1)})
        for proc in timers:
            out, _ = proc.communicate(timeout=duration_s + 60)
            rows.append(json.loads(out))
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    return [{"burners": burners, **r} for r in rows]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument("--rate", type=float, default=400.0, help="Hz (default 400)")
    ap.add_argument("--burners", default="0,2", help="comma-separated numbers of CPU burners (default 0,2)")
    ap.add_argument("--plant", nargs="?", const="normal", choices=("normal", "fifo"), default=None,
                    help="also run the replay plant and its client meanwhile (fifo: both under SCHED_FIFO)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--timer", choices=KINDS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.timer:
        print(json.dumps(timer(args.timer, args.rate, args.duration)))
        return 0
    sys.path.insert(0, str(REPO / "benchmarks"))
    rows = []
    for burners in (int(b) for b in args.burners.split(",")):
        rows += one_run(burners, args.rate, args.duration, args.plant)
    if args.json:
        print(json.dumps(rows))
        return 0
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[:3]
    print(f"{args.rate:g} Hz, {args.duration:g} s per run, SPIN_S {SPIN_S * 1e3:g} ms, load average now "
          f"{' '.join(load)}")
    cols = ("burners", "kind", "period_error_p99_ms", "period_error_median_ms", "over_2_periods_pct",
            "late_p99_ms", "max_gap_ms", "cpu_cores", "unavailable")
    print(" | ".join(cols))
    for r in rows:
        cells = [r.get(c, "") for c in cols]
        print(" | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
