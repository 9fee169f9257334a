"""A run: what a report needs from one log, on one time axis.

From a records.LogData (tlog or DataFlash): time, roll/pitch/yaw and their rates, the reference being tracked,
the torques (board contract's event message) or PWM (servo outputs), the event messages and the parameters.

Time: t_s = 0 at the log's first message, in board seconds. A tlog's host receive time is jittery, bursty
(a busy receiver reads buffered messages at once) and, against a plant run faster than real time (--speed),
not even the board's rate; so ATTITUDE's (receive time, time_boot_ms) pairs map receive time to board time
(piecewise linear), every message whose own board time field (time_boot_ms / time_usec) agrees with that map
within 2 s is placed by its own field, and the rest by the mapped receive time. Without a usable ATTITUDE
board clock (none, or running backwards: a reboot), receive time is used as is. DataFlash timestamps are
board time.
Angles are in rad in the frames, as MAVLink sends them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from benchtool.analysis.triggers import (
    event_rows,
    event_rows_from_dataflash,
    event_rows_from_named_float,
    servo_columns,
)
from benchtool.protocols.board_contract import EVENT_INDEX, EVENT_LOG_NAME

AXES = ("roll", "pitch", "yaw")


@dataclass
class Run:
    path: str
    duration_s: float
    time_base: str  # how t_s was made
    attitude: pd.DataFrame | None  # t_s, roll_rad, pitch_rad, yaw_rad
    rates: pd.DataFrame | None  # t_s, roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s
    reference: pd.DataFrame | None  # t_s, roll_rad, pitch_rad, yaw_rad
    reference_source: str
    torque: pd.DataFrame | None  # t_s, tau_x_Nm, tau_y_Nm, tau_z_Nm (held torques from the event message)
    pwm: pd.DataFrame | None  # t_s + servo columns (us)
    events: pd.DataFrame | None  # event messages + t_s
    params: dict[str, float] = field(default_factory=dict)
    clock_rate: float = 1.0  # board seconds per second of the log's timestamps
    message_counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def loop_hz(self) -> float | None:
        v = self.params.get("ETC_LOOP_HZ")
        return float(v) if v is not None and np.isfinite(v) and v > 0 else None


def quaternion_to_euler(w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Scalar-first quaternions -> (n, 3) roll, pitch, yaw (rad), aerospace ZYX as ATTITUDE reports them."""
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _get(log: Any, name: str) -> pd.DataFrame | None:
    df = log.get(name) if hasattr(log, "get") else log.messages.get(name)
    if df is None or len(df) == 0:
        return None
    return df


def _board_seconds(df: pd.DataFrame) -> np.ndarray | None:
    for col, scale in (("time_boot_ms", 1e-3), ("time_usec", 1e-6)):
        if col in df.columns:
            tb = df[col].to_numpy(float) * scale
            if len(tb) > 1 and np.all(np.diff(tb) >= 0) and tb[-1] > tb[0]:
                return tb
    return None


class _Clock:
    """Puts each message type on the run's time axis, in board seconds (see the module docstring)."""

    #: a message's own board time is used when it agrees with its mapped receive time within this (s)
    AGREE_S = 2.0

    def __init__(self, log: Any, is_tlog: bool):
        frames = [df for df in log.messages.values() if df is not None and len(df) and "timestamp" in df]
        self.origin = min((float(df["timestamp"].iloc[0]) for df in frames), default=0.0)
        self.end = max((float(df["timestamp"].iloc[-1]) for df in frames), default=0.0)
        self.rate = 1.0  # board seconds per host second, over the whole log
        self.shift = 0.0  # board time at t = 0
        self.fitted = False
        self.used_board: list[str] = []
        self._host = self._board = np.zeros(0)
        att = _get(log, "ATTITUDE")
        if not (is_tlog and att is not None and len(att) >= 2):
            return
        tb = _board_seconds(att)
        if tb is None:
            return
        # in the log's (receive) order; a receive clock stepped back (NTP) is held instead
        host = np.maximum.accumulate(att["timestamp"].to_numpy(float) - self.origin)
        # the link keeps the order: board time must not run backwards in receive order (no reboot, no wrap)
        if not np.all(np.diff(tb) >= 0):
            return
        self._host, self._board, self.fitted = host, tb, True
        span_h = host[-1] - host[0]
        if span_h > 0:
            self.rate = float((tb[-1] - tb[0]) / span_h)
        # t = 0 at the log's first message mapped to board time (at or before the first ATTITUDE sample:
        # a receiver that read a backlog first sees samples older than its first receive time)
        self.shift = float(self._map(np.array([0.0]))[0])

    def _map(self, host_rel: np.ndarray) -> np.ndarray:
        """Receive time (s since the first message) -> board time, through ATTITUDE's (receive, board) pairs;
        piecewise linear, so bursts of buffered messages and a plant at --speed are followed."""
        out = np.interp(host_rel, self._host, self._board)
        r = self.rate if math.isfinite(self.rate) and self.rate > 0 else 1.0
        lo, hi = host_rel < self._host[0], host_rel > self._host[-1]
        out[lo] = self._board[0] - (self._host[0] - host_rel[lo]) * r
        out[hi] = self._board[-1] + (host_rel[hi] - self._host[-1]) * r
        return out

    @property
    def duration_s(self) -> float:
        if not self.fitted:
            return self.end - self.origin
        return float(self._map(np.array([self.end - self.origin]))[0] - self.shift)

    def times(self, name: str, df: pd.DataFrame) -> np.ndarray:
        host = df["timestamp"].to_numpy(float) - self.origin
        if not self.fitted:
            return host
        mapped = self._map(host)
        tb = _board_seconds(df)
        if tb is not None and float(np.median(np.abs(tb - mapped))) < self.AGREE_S:
            self.used_board.append(name)
            return tb - self.shift
        return mapped - self.shift


def run_from_log(log: Any, path: str = "") -> Run:
    """The Run of a LogData (records.read_log or report.logread)."""
    path = path or str(getattr(log, "path", ""))
    is_tlog = "ATTITUDE" in log.messages or "HEARTBEAT" in log.messages
    clock = _Clock(log, is_tlog)
    notes: list[str] = []
    counts = {k: int(len(v)) for k, v in log.messages.items() if v is not None}

    attitude = rates = reference = torque = pwm = events = None
    reference_source = "none"
    att = _get(log, "ATTITUDE")
    df_att = _get(log, "ATT")
    if att is not None:
        t = clock.times("ATTITUDE", att)
        attitude = pd.DataFrame({"t_s": t, **{f"{a}_rad": att[a].to_numpy(float) for a in AXES}})
        if "rollspeed" in att.columns:
            rates = pd.DataFrame(
                {
                    "t_s": t,
                    "roll_rate_rad_s": att["rollspeed"].to_numpy(float),
                    "pitch_rate_rad_s": att["pitchspeed"].to_numpy(float),
                    "yaw_rate_rad_s": att["yawspeed"].to_numpy(float),
                }
            )
    elif df_att is not None and {"Roll", "Pitch", "Yaw"} <= set(df_att.columns):
        t = clock.times("ATT", df_att)
        attitude = pd.DataFrame(
            {"t_s": t, **{f"{a}_rad": np.radians(df_att[a.capitalize()].to_numpy(float)) for a in AXES}}
        )
    if rates is None:
        rate = _get(log, "RATE")
        imu = _get(log, "IMU")
        if rate is not None and {"R", "P", "Y"} <= set(rate.columns):
            rates = pd.DataFrame(
                {
                    "t_s": clock.times("RATE", rate),
                    **{f"{a}_rate_rad_s": np.radians(rate[c].to_numpy(float)) for a, c in zip(AXES, "RPY")},
                }
            )
        elif imu is not None and {"GyrX", "GyrY", "GyrZ"} <= set(imu.columns):
            rates = pd.DataFrame(
                {
                    "t_s": clock.times("IMU", imu),
                    **{
                        f"{a}_rate_rad_s": imu[c].to_numpy(float)
                        for a, c in zip(AXES, ("GyrX", "GyrY", "GyrZ"))
                    },
                }
            )
            notes.append("rates from IMU gyro (body rates)")

    tgt = _get(log, "ATTITUDE_TARGET")
    if tgt is not None and all(f"q[{i}]" in tgt.columns for i in range(4)):
        q = [tgt[f"q[{i}]"].to_numpy(float) for i in range(4)]
        eul = quaternion_to_euler(*q)
        ok = np.isfinite(eul).all(axis=1) & (np.abs(np.sqrt(sum(c * c for c in q)) - 1.0) < 0.1)
        if ok.any():
            t = clock.times("ATTITUDE_TARGET", tgt)[ok]
            reference = pd.DataFrame(
                {"t_s": t, "roll_rad": eul[ok, 0], "pitch_rad": eul[ok, 1], "yaw_rad": eul[ok, 2]}
            )
            reference_source = "ATTITUDE_TARGET (the board's echo of the tracked reference)"
    elif df_att is not None and {"DesRoll", "DesPitch", "DesYaw"} <= set(df_att.columns):
        t = clock.times("ATT", df_att)
        des = {f"{a}_rad": np.radians(df_att[f"Des{a.capitalize()}"].to_numpy(float)) for a in AXES}
        reference = pd.DataFrame({"t_s": t, **des})
        reference_source = "DataFlash ATT DesRoll/DesPitch/DesYaw"

    ev, ev_name = event_rows(_get(log, "DEBUG_FLOAT_ARRAY")), "DEBUG_FLOAT_ARRAY"
    if ev is None:  # a board's own .bin: the on-board script's ETC messages
        ev, ev_name = event_rows_from_dataflash(_get(log, EVENT_LOG_NAME)), EVENT_LOG_NAME
        if ev is not None:
            notes.append("trigger counts from the board's DataFlash ETC messages (the on-board script)")
    if ev is None:  # firmware without mavlink:send_chan: the script's NAMED_VALUE_FLOAT update counter
        hz = dict(getattr(log, "params", {}) or {}).get("ETC_LOOP_HZ")
        ev, ev_name = event_rows_from_named_float(_get(log, "NAMED_VALUE_FLOAT"), hz), "NAMED_VALUE_FLOAT"
        if ev is not None:
            notes.append("trigger counts from the script's NAMED_VALUE_FLOAT ETC_UPD (no V-dot, no torques)")
    if ev is not None:
        ev = ev.copy()
        ev["t_s"] = clock.times(ev_name, ev)
        events = ev
        tau_cols = {f"tau_{a}_Nm": f"data[{EVENT_INDEX[f'tau_{a}']}]" for a in "xyz"}
        if all(c in ev.columns for c in tau_cols.values()):
            torque = pd.DataFrame(
                {"t_s": ev["t_s"].to_numpy(float), **{k: ev[c].to_numpy(float) for k, c in tau_cols.items()}}
            )
    servo = _get(log, "SERVO_OUTPUT_RAW")
    name = "SERVO_OUTPUT_RAW"
    if servo is None:
        servo, name = _get(log, "RCOU"), "RCOU"
    if servo is not None:
        cols = servo_columns(servo)
        if cols:
            pwm = pd.DataFrame(
                {"t_s": clock.times(name, servo), **{c: servo[c].to_numpy(float) for c in cols}}
            )

    time_base = "log timestamps"
    if clock.fitted:
        used = ", ".join(clock.used_board)
        time_base = f"board time for {used}, receive time mapped to board time otherwise"
        if abs(clock.rate - 1.0) > 0.05:
            time_base += f" (the board clock ran {clock.rate:.3g}x the host clock)"
    return Run(
        path=path,
        duration_s=float(clock.duration_s),
        time_base=time_base,
        attitude=attitude,
        rates=rates,
        reference=reference,
        reference_source=reference_source,
        torque=torque,
        pwm=pwm,
        events=events,
        params=dict(getattr(log, "params", {}) or {}),
        clock_rate=float(clock.rate)
        if clock.fitted and math.isfinite(clock.rate) and clock.rate > 0
        else 1.0,
        message_counts=counts,
        notes=notes,
    )


def step_axis(run: Run, min_step_rad: float) -> str:
    """The axis whose reference moves most (roll on the one-axis stand); roll when nothing moves."""
    if run.reference is None or len(run.reference) < 2:
        return "roll"
    spreads = {}
    for a in AXES:
        r = run.reference[f"{a}_rad"].to_numpy(float)
        if a == "yaw":
            r = np.unwrap(r)
        spreads[a] = float(np.nanmax(r) - np.nanmin(r)) if len(r) else 0.0
    best = max(AXES, key=lambda a: spreads[a])
    return best if spreads[best] >= min_step_rad else "roll"
