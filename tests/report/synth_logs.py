"""Synthetic tlogs written with pymavlink's own encoder, with their truth known by construction.

The roll follows the analytic second-order step response between reference holds; the event messages carry
seeded update flags. Host timestamps get seeded jitter so that the report must use the board's time fields.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.protocols.board_contract import EVENT_FIELDS, EVENT_INDEX, RuleCode

T_UNIX0 = 1_760_000_000.0


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    wd = wn * math.sqrt(1 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + math.acos(zeta))


@dataclass
class SynthTruth:
    path: Path
    loop_hz: float
    steps: list[tuple[float, float, float]]  # (t0_s, from_deg, to_deg)
    zeta: float
    wn: float
    updated: np.ndarray  # per loop sample
    vdot: np.ndarray
    params: dict[str, float] = field(default_factory=dict)


class _Writer:
    def __init__(self, path: Path):
        self.fh = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.mav = mavlink.MAVLink(self.fh, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True

    def send(self, t_unix: float, msg: mavlink.MAVLink_message) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.fh.write(struct.pack(">Q", int(round(t_unix * 1e6))) + buf)

    def close(self) -> None:
        self.fh.close()


def write_step_tlog(
    path: str | Path,
    *,
    duration_s: float = 10.0,
    loop_hz: float = 50.0,
    steps: tuple[tuple[float, float], ...] = ((1.0, -45.0), (5.0, 45.0)),
    start_deg: float = 0.0,
    zeta: float = 0.4,
    wn: float = 5.0,
    rule: RuleCode = RuleCode.HEURISTIC,
    alpha: float = 0.1,
    delta_e: float = 0.1,
    update_prob: float = 0.3,
    seed: int = 1,
    events: bool = True,
    jitter_s: float = 0.004,
    speed: float = 1.0,
    burst_s: float = 0.0,
    sidecar: dict | None = None,
) -> SynthTruth:
    """A tlog as the replay plant streams it (ATTITUDE, ATTITUDE_TARGET, SERVO_OUTPUT_RAW, ETC events)."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * loop_hz))
    t = np.arange(n) / loop_hz
    ref = np.full(n, start_deg)
    roll = np.full(n, start_deg)
    truth_steps = []
    prev = start_deg
    for t0, to in steps:
        sel = t >= t0 - 1e-9
        ref[sel] = to
        y0 = roll[np.argmax(sel)]  # the response where the step finds it
        roll[sel] = y0 + (to - y0) * second_order(t[sel] - t0, zeta, wn)
        truth_steps.append((t0, prev, to))
        prev = to
    rate = np.gradient(np.radians(roll), t)
    updated = rng.random(n) < update_prob
    updated[0] = True
    vdot = rng.normal(-0.5, 0.5, n)
    params = {
        "ETC_RULE": float(int(rule)),
        "ETC_LOOP_HZ": loop_hz,
        "ETC_ALPHA": alpha,
        "ETC_DELTA_E": delta_e,
    }

    w = _Writer(path)
    try:
        for i, (name, value) in enumerate(params.items()):
            w.send(
                T_UNIX0 - 0.5 + 0.01 * i,
                w.mav.param_value_encode(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, len(params), i),
            )
        boot0 = 20.0  # board time at the first sample (s)
        last_th = 0.0
        updates = 0
        tau = 0.0
        for k in range(n):
            tb = boot0 + t[k]
            # the host receives at board time / speed, in bursts of burst_s (a busy reader), with jitter
            th = t[k] / speed
            if burst_s > 0:
                th = (math.floor(th / burst_s) + 1) * burst_s
            th = T_UNIX0 + th + float(rng.uniform(0, jitter_s))
            th = last_th = max(th, last_th + 1e-6)  # a receiver stamps in the order it reads
            if k % int(loop_hz) == 0:
                w.send(
                    th,
                    w.mav.heartbeat_encode(
                        mavlink.MAV_TYPE_QUADROTOR,
                        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        0,
                        0,
                        mavlink.MAV_STATE_ACTIVE,
                    ),
                )
            r = math.radians(roll[k])
            w.send(th, w.mav.attitude_encode(int(round(tb * 1e3)), r, 0.0, 0.0, float(rate[k]), 0.0, 0.0))
            h = math.radians(ref[k]) / 2
            w.send(
                th,
                w.mav.attitude_target_encode(
                    int(round(tb * 1e3)), 0, [math.cos(h), math.sin(h), 0.0, 0.0], 0.0, 0.0, 0.0, 0.5
                ),
            )
            if updated[k]:
                updates += 1
                tau = 0.15 * math.tanh(math.radians(ref[k] - roll[k]) * 3)
            # Every update moves servo1 (1 us per update, cycling), so changes mark updates exactly.
            s1 = 1300 + (updates % 200)
            w.send(
                th,
                w.mav.servo_output_raw_encode(
                    int(round(tb * 1e6)) & 0xFFFFFFFF, 0, s1, 1350, 1350, 1350, 0, 0, 0, 0
                ),
            )
            if events:
                data = [0.0] * 58
                data[EVENT_INDEX["updated"]] = 1.0 if updated[k] else 0.0
                data[EVENT_INDEX["sample"]] = float(1000 + k)
                data[EVENT_INDEX["updates"]] = float(updates)
                data[EVENT_INDEX["V"]] = 1.0
                data[EVENT_INDEX["Vdot"]] = float(vdot[k])
                data[EVENT_INDEX["tau_x"]] = tau
                assert len(EVENT_FIELDS) <= 58
                w.send(th, w.mav.debug_float_array_encode(int(round(tb * 1e6)), b"ETC", int(rule), data))
    finally:
        w.close()
    if sidecar is not None:
        path.with_suffix(".json").write_text(json.dumps(sidecar), encoding="utf-8")
    return SynthTruth(path, loop_hz, truth_steps, zeta, wn, updated, vdot, params)
