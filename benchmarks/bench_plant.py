"""Benchmark of the replay plant (issue 3's targets), run on demand:

    python benchmarks/bench_plant.py [--duration 60] [--json]

1. Real time at --attitude-rate 400 for `duration` s: ATTITUDE must arrive at >= 95 % of the rate, with no
   gap over two periods and a p99 period error below 2 ms; the plant must use under half a core. Peers in
   the same run: the client's own CPU, and a bare Python timer loop at 400 Hz in a third process side by side
   (its lateness is what the machine alone costs any process at that moment).
2. --speed 20: a 10 s experiment (arm, -45 deg for 5 s, +45 deg for 5 s, paced by board time) must take
   under 1 s of wall time.
3. Command latency in BOARD time at --speed 1, 10 and 20 (benchtool.plant.latency): board seconds from a
   SET_ATTITUDE_TARGET to its echo in ATTITUDE_TARGET and from a motor test to SERVO_OUTPUT_RAW, with
   `--load N` CPU burners running meanwhile (a loaded host). The peer is the streams' own period (20 ms):
   an effect is due one period after the next control tick, so the ratio latency / period should be ~1.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import select
import selectors
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from benchtool.plant.latency import STREAM_PERIOD_S, measure  # noqa: E402
from benchtool.plant.launcher import start_plant  # noqa: E402

M = mavutil.mavlink
CLK = os.sysconf("SC_CLK_TCK")


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def bench_realtime(duration_s: float, rate_hz: float = 400.0, fifo: bool = False) -> dict:
    """The client reads the TCP socket itself and parses with pymavlink's MAVLink parser, stamping each
    ATTITUDE when its bytes arrive (mavutil's recv_match adds its own polling delays to what it sees).
    `fifo`: the plant and this client under SCHED_FIFO priority 10 (as `chrt -f 10` would run them)."""
    # the peer, in the same run: a bare timer loop at the same rate in its own process, side by side
    peer = subprocess.Popen(
        [sys.executable, __file__, "--timer-only", repr(duration_s + 1.0)], stdout=subprocess.PIPE, text=True
    )
    with start_plant(speed=1.0, attitude_rate=rate_hz, record=False) as plant:
        if fifo:
            for pid in (plant.pid, 0):
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(10))
        host, port = plant.mavlink_url.split(":")[1:]
        sock = socket.create_connection((host, int(port)))
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        arrivals: list[float] = []
        stamps: list[int] = []
        t_warm = time.monotonic() + 1.0  # skip the connection set-up
        cpu0 = me0 = w0 = None
        t_end = t_warm + duration_s
        while (now := time.monotonic()) < t_end:
            if cpu0 is None and now >= t_warm:
                cpu0, me0, w0 = _proc_cpu_s(plant.pid), _self_cpu_s(), now
            ready, _, _ = select.select([sock], [], [], 0.05)
            if not ready:
                continue
            data = sock.recv(65536)
            t_rx = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "ATTITUDE" and w0 is not None:
                    arrivals.append(t_rx)
                    stamps.append(msg.time_boot_ms)
        wall = time.monotonic() - w0
        cpu1, me1 = _proc_cpu_s(plant.pid), _self_cpu_s()
        sock.close()
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    peer_out, _ = peer.communicate(timeout=duration_s + 30)
    period = 1.0 / rate_hz
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    errors = sorted(abs(g - period) for g in gaps)
    p99 = errors[int(0.99 * (len(errors) - 1))] if errors else math.inf
    rate_frac = len(arrivals) / (wall * rate_hz)
    board_span_s = (stamps[-1] - stamps[0]) / 1000.0 if stamps else 0.0
    plant_cpu = (cpu1 - cpu0) / wall
    return {
        "duration_s": wall,
        "rate_hz": rate_hz,
        "received": len(arrivals),
        "rate_fraction": rate_frac,
        "gaps_over_2_periods": sum(1 for g in gaps if g > 2 * period),
        "max_gap_ms": max(gaps) * 1000 if gaps else math.inf,
        "period_error_p99_ms": p99 * 1000,
        "period_error_median_ms": statistics.median(errors) * 1000 if errors else math.inf,
        "board_time_per_wall_time": board_span_s / wall if wall else 0.0,
        "plant_cpu_cores": plant_cpu,
        "client_cpu_cores": (me1 - me0) / wall,
        "peer_timer_same_run": json.loads(peer_out),
        "pass": rate_frac >= 0.95 and all(g <= 2 * period for g in gaps) and p99 < 0.002 and plant_cpu < 0.5,
    }


def bench_timer_baseline(duration_s: float, rate_hz: float = 400.0) -> dict:
    """The peer: a bare Python loop waking at the same rate on this machine, right now. Its lateness is
    what the operating system alone costs any process here (2 shared cores)."""
    sel = selectors.SelectSelector()
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    late = []
    for k in range(1, int(duration_s * rate_hz) + 1):
        due = t0 + k * period
        wait = due - time.monotonic()
        if wait > 0:
            sel.select(wait)
        late.append(time.monotonic() - due)
    late.sort()
    return {
        "wakeups": len(late),
        "late_p50_ms": late[len(late) // 2] * 1000,
        "late_p99_ms": late[int(0.99 * (len(late) - 1))] * 1000,
        # an arrival gap exceeds two periods when one wake-up is more than a period late
        "late_over_1_period": sum(1 for x in late if x > period),
        "late_over_2_periods": sum(1 for x in late if x > 2 * period),
        "late_max_ms": late[-1] * 1000,
    }


def _quat(roll_deg: float) -> list[float]:
    r = math.radians(roll_deg) / 2
    return [math.cos(r), math.sin(r), 0.0, 0.0]


def bench_speed(speed: float = 20.0, experiment_s: float = 10.0) -> dict:
    with start_plant("--wait-client", speed=speed, record=False) as plant:
        conn = mavutil.mavlink_connection(plant.mavlink_url, source_system=255)
        conn.wait_heartbeat(timeout=10)
        w0 = time.monotonic()
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        start_ms = None
        stepped = False
        final_roll = None
        while True:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
            if msg is None:
                raise RuntimeError("plant stopped streaming")
            if start_ms is None:
                start_ms = msg.time_boot_ms
                w0 = time.monotonic()
                conn.mav.set_attitude_target_send(0, 1, 1, 0b111, _quat(-45), 0, 0, 0, 0.5)
            elapsed = (msg.time_boot_ms - start_ms) / 1000.0
            if not stepped and elapsed >= experiment_s / 2:
                conn.mav.set_attitude_target_send(0, 1, 1, 0b111, _quat(45), 0, 0, 0, 0.5)
                stepped = True
            if elapsed >= experiment_s:
                final_roll = math.degrees(msg.roll)
                break
        wall = time.monotonic() - w0
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        conn.close()
    return {
        "speed": speed,
        "experiment_board_s": experiment_s,
        "wall_s": wall,
        "ideal_wall_s": experiment_s / speed,
        "final_roll_deg": final_roll,
        "pass": wall < 1.0,
    }


def bench_latency(load: int, speeds: tuple[float, ...] = (1.0, 10.0, 20.0)) -> dict:
    burn = [sys.executable, "-c", "while True: pass"]
    burners = [subprocess.Popen(burn, stdin=subprocess.DEVNULL) for _ in range(load)]
    out: dict = {"load_burners": load, "stream_period_s": STREAM_PERIOD_S}
    try:
        for speed in speeds:
            n, hold = (4, 0.25) if speed == 1.0 else (12, 0.5)
            w0 = time.monotonic()
            lat = measure(speed, n, hold)
            wall = time.monotonic() - w0
            ref, mot = lat["reference"], lat["motor"]
            out[f"speed_{speed:g}"] = {
                "reference_echo_median_s": statistics.median(ref),
                "reference_echo_max_s": max(ref),
                "motor_test_max_s": max(mot),
                "max_over_period": max(ref + mot) / STREAM_PERIOD_S,
                "wall_s": wall,
            }
    finally:
        for b in burners:
            b.kill()
            b.wait()
    out["pass"] = all(v["reference_echo_max_s"] <= 0.5 for k, v in out.items() if k.startswith("speed_"))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="real-time run length (s)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--load", type=int, default=2, help="CPU burners during the latency part (default 2)")
    ap.add_argument("--timer-only", type=float, metavar="S", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.timer_only:
        print(json.dumps(bench_timer_baseline(args.timer_only)))
        return 0
    result = {
        "realtime_400hz": bench_realtime(args.duration),
        "speed_20": bench_speed(),
        "latency_board_time": bench_latency(args.load),
    }
    if args.json:
        print(json.dumps(result))
    else:
        for name, r in result.items():
            print(name)
            for k, v in r.items():
                if isinstance(v, dict):
                    v = ", ".join(
                        f"{kk} {vv:.4g}" if isinstance(vv, float) else f"{kk} {vv}" for kk, vv in v.items()
                    )
                print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
        rt = result["realtime_400hz"]
        ratio = rt["plant_cpu_cores"] / max(rt["client_cpu_cores"], 1e-9)
        print(f"plant CPU / client CPU (same run): {ratio:.2f}")
    return 0 if all(r.get("pass", True) for r in result.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
