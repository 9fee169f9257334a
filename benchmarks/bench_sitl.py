"""Benchmark: ArduCopter SITL on benchtool's stand physics, in board seconds per wall second (issue 12).

    python benchmarks/bench_sitl.py [--board-s 60] [--speedup 1000] [--json]

The target: the JSON backend keeps the firmware at >= 5x real time with the stand physics. Measured
uncapped (SIM_SPEEDUP 1000: lockstep, so the firmware runs as fast as the physics answers), after boot,
with a MAVLink client reading every message on the firmware's link as a tool does. The peer, in the same
run: the same firmware on a trivial physics (a constant state, no integration), i.e. what the firmware and
the UDP exchange alone allow on this machine; the ratio says what the stand physics costs on top.
Needs the SITL binary ($BENCHTOOL_SITL or ../shared/ardupilot-sitl/arducopter).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchtool.plant.server import PlantConfig  # noqa: E402
from benchtool.plant.sitl.plant import FRAME_HZ, SitlOptions, sitl_plant  # noqa: E402

TARGET_X = 5.0


def _binary() -> str:
    env = os.environ.get("BENCHTOOL_SITL")
    if env:
        return env
    return str(Path(__file__).resolve().parents[2] / "shared" / "ardupilot-sitl" / "arducopter")


_CLIENT = """
import sys, time
from pymavlink import mavutil
conn = mavutil.mavlink_connection(sys.argv[1], source_system=255)
conn.wait_heartbeat(timeout=30)
n = 0
while True:
    if conn.recv_match(blocking=True, timeout=0.1) is not None:
        n += 1
"""


def _start_client(url: str) -> subprocess.Popen:
    """A tool's link in a process of its own (as `benchtool step` is): reads and parses every message."""
    return subprocess.Popen([sys.executable, "-c", _CLIENT, url])


def _trivial(plant) -> None:
    """The peer: the same exchange with no integration at all (the state stays at rest)."""
    plant.physics.advance_to = lambda t_s: None


def measure(board_s: float, speedup: float, trivial: bool, with_client: bool = True,
            rate_hz: float = FRAME_HZ) -> dict:
    cfg = PlantConfig(speed=speedup, scale_pty=not trivial)
    with sitl_plant(cfg, SitlOptions(binary=_binary(), frame_hz=rate_hz)) as plant:
        if trivial:
            _trivial(plant)
        client = _start_client(f"tcp:127.0.0.1:{plant.mavlink_port}") if with_client else None
        time.sleep(1.0)
        t0_board, frames0 = plant.backend.t_s, plant.backend.frames
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        fw0 = _cpu_s(plant.firmware.pid)
        w0 = time.monotonic()
        while plant.backend.t_s - t0_board < board_s and time.monotonic() - w0 < 10 * board_s:
            time.sleep(0.1)
        wall = time.monotonic() - w0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        fw1 = _cpu_s(plant.firmware.pid)
        done = plant.backend.t_s - t0_board
        frames = plant.backend.frames - frames0
        if client is not None:
            client.kill()
            client.wait(5)
    ours = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    return {
        "physics": "trivial (peer)" if trivial else "stand (benchtool.plant.physics)",
        "board_s": round(done, 2),
        "wall_s": round(wall, 2),
        "speed_x": round(done / wall, 2),
        "frames": frames,
        "us_per_frame_ours": round(1e6 * ours / max(frames, 1), 1),  # the physics process
        "firmware_cpu_s": round(fw1 - fw0, 2),
        "client": with_client,
        "sim_rate_hz": rate_hz,
    }


def _cpu_s(pid: int | None) -> float:
    if pid is None:
        return 0.0
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--board-s", type=float, default=60.0, help="board seconds to run each (default 60)")
    p.add_argument("--speedup", type=float, default=1000.0, help="SIM_SPEEDUP cap (default 1000: uncapped)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if not Path(_binary()).is_file():
        print(f"bench_sitl: no SITL binary at {_binary()} (set BENCHTOOL_SITL)", file=sys.stderr)
        return 2
    stand = measure(args.board_s, args.speedup, trivial=False)
    peer = measure(args.board_s, args.speedup, trivial=True)
    result = {
        "stand": stand,
        "peer": peer,
        "stand_vs_peer": round(stand["speed_x"] / peer["speed_x"], 3),
        "target_x": TARGET_X,
        "ok": stand["speed_x"] >= TARGET_X,
        "cpus": os.cpu_count(),
        "load_avg": [round(x, 2) for x in os.getloadavg()],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for r in (stand, peer):
            print(f"{r['physics']:34s} {r['speed_x']:6.2f}x real time "
                  f"({r['board_s']} board s in {r['wall_s']} s; "
                  f"{r['us_per_frame_ours']} us of ours per frame, firmware {r['firmware_cpu_s']} s CPU)")
        print(f"stand physics / trivial peer: {result['stand_vs_peer']:.3f}; target >= {TARGET_X:g}x: "
              f"{'met' if result['ok'] else 'NOT met'} (load average {result['load_avg']})")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
