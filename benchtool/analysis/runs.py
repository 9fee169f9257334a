"""A run: what a report needs from one log, on one time axis.

From a records.LogData read with frames (tlog, DataFlash or PX4 ULog; DataFlash and ULog layouts through
benchtool.records.layouts): time, roll/pitch/yaw and their rates, the reference being tracked,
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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pandas as pd

from benchtool.analysis.triggers import (
    event_rows,
    event_rows_from_dataflash,
    event_rows_from_named_float,
    servo_columns,
)
from benchtool.protocols.board_contract import EVENT_INDEX, EVENT_LOG_NAME
from benchtool.records.layouts import FlightSignals, LoopPair, flight_signals

AXES = ("roll", "pitch", "yaw")


class FrameLog(Protocol):
    """What a Run is made from: a log whose tables are DataFrames. `records.LogData[pd.DataFrame]`
    (records.read_log's default shape) is one, and so is another reader's log with the same frames (the
    tests' pymavlink reference); `kind`, `params` and `path` are read where the log has them."""

    @property
    def messages(self) -> Mapping[str, pd.DataFrame]: ...

    def get(self, msg_type: str) -> pd.DataFrame | None:
        """The frame of `msg_type`; None or an empty frame when the log has none."""
        ...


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
    #: "angle" / "rate" -> axis -> target and measured value (for the response estimate), on t_s
    loops: dict[str, dict[str, LoopPair]] = field(default_factory=dict)
    batteries: list[dict[str, Any]] = field(default_factory=list)  # per instance: t_s, voltage_V, current_A
    kind: str = ""

    def loop_hz(self) -> float | None:
        v = self.params.get("ETC_LOOP_HZ")
        return float(v) if v is not None and np.isfinite(v) and v > 0 else None


def quaternion_to_euler(w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Scalar-first quaternions -> (n, 3) roll, pitch, yaw (rad), aerospace ZYX as ATTITUDE reports them."""
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _get(log: FrameLog, name: str) -> pd.DataFrame | None:
    df = log.get(name)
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

    def __init__(self, log: FrameLog, is_tlog: bool):
        frames = [df for df in log.messages.values() if df is not None and len(df) and "timestamp" in df]
        # a message logged before any clock (a 3.1 DataFlash log's FMT, MSG) has no time: NaN
        firsts = [float(df["timestamp"].iloc[0]) for df in frames]
        lasts = [float(df["timestamp"].iloc[-1]) for df in frames]
        self.origin = min((t for t in firsts if math.isfinite(t)), default=0.0)
        self.end = max((t for t in lasts if math.isfinite(t)), default=0.0)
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


def run_from_log(log: FrameLog, path: str = "") -> Run:
    """The Run of a log read with frames (records.read_log, report.logread)."""
    path = path or str(getattr(log, "path", ""))
    is_tlog = "ATTITUDE" in log.messages or "HEARTBEAT" in log.messages
    clock = _Clock(log, is_tlog)
    notes: list[str] = []
    counts = {k: int(len(v)) for k, v in log.messages.items() if v is not None}
    # each part puts its messages on the clock in this order (clock.used_board lists them so)
    attitude, rates = _attitude_and_rates(log, clock, notes)
    reference, reference_source = _reference(log, clock)
    events, torque = _events_and_torque(log, clock, notes)
    kind = str(getattr(log, "kind", ""))
    signals = flight_signals(log)
    if kind == "ulog":
        attitude, reference, rates, reference_source = _ulog_frames(signals, clock.origin)
    pwm = _pwm(log, clock, signals)
    loops = _loops(signals, clock.origin)
    if is_tlog and attitude is not None and reference is not None:
        loops["angle"] = {
            a: LoopPair(reference["t_s"].to_numpy(float), reference[f"{a}_rad"].to_numpy(float),
                        attitude["t_s"].to_numpy(float), attitude[f"{a}_rad"].to_numpy(float),
                        "ATTITUDE_TARGET / ATTITUDE")
            for a in AXES
        }
    notes += signals.notes
    return Run(
        kind=kind,
        loops=loops,
        batteries=[{**b, "t_s": b["t_s"] - clock.origin} for b in signals.batteries],
        path=path,
        duration_s=float(clock.duration_s),
        time_base=_time_base(clock),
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


def _attitude_and_rates(log: FrameLog, clock: _Clock, notes: list[str]
                        ) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
    """Attitude (ATTITUDE, else DataFlash ATT) and body rates (ATTITUDE's, else RATE, else IMU's gyro)."""
    attitude = rates = None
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
    return attitude, rates


def _reference(log: FrameLog, clock: _Clock) -> tuple[pd.DataFrame | None, str]:
    """The tracked reference and where it comes from: ATTITUDE_TARGET's quaternion, else ATT.Des*."""
    tgt = _get(log, "ATTITUDE_TARGET")
    df_att = _get(log, "ATT")
    if tgt is not None and all(f"q[{i}]" in tgt.columns for i in range(4)):
        q = [tgt[f"q[{i}]"].to_numpy(float) for i in range(4)]
        eul = quaternion_to_euler(*q)
        ok = np.isfinite(eul).all(axis=1) & (np.abs(np.sqrt(sum(c * c for c in q)) - 1.0) < 0.1)
        if ok.any():
            t = clock.times("ATTITUDE_TARGET", tgt)[ok]
            reference = pd.DataFrame(
                {"t_s": t, "roll_rad": eul[ok, 0], "pitch_rad": eul[ok, 1], "yaw_rad": eul[ok, 2]}
            )
            return reference, "ATTITUDE_TARGET (the board's echo of the tracked reference)"
    elif df_att is not None and {"DesRoll", "DesPitch", "DesYaw"} <= set(df_att.columns):
        t = clock.times("ATT", df_att)
        des = {f"{a}_rad": np.radians(df_att[f"Des{a.capitalize()}"].to_numpy(float)) for a in AXES}
        return pd.DataFrame({"t_s": t, **des}), "DataFlash ATT DesRoll/DesPitch/DesYaw"
    return None, "none"


def _events_and_torque(log: FrameLog, clock: _Clock, notes: list[str]
                       ) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
    """The event messages on the run's time axis (the board contract's DEBUG_FLOAT_ARRAY, else the on-board
    script's DataFlash ETC, else its NAMED_VALUE_FLOAT counter) and the held torques they carry."""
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
    if ev is None:
        return None, None
    ev = ev.copy()
    ev["t_s"] = clock.times(ev_name, ev)
    tau_cols = {f"tau_{a}_Nm": f"data[{EVENT_INDEX[f'tau_{a}']}]" for a in "xyz"}
    torque = None
    if all(c in ev.columns for c in tau_cols.values()):
        torque = pd.DataFrame(
            {"t_s": ev["t_s"].to_numpy(float), **{k: ev[c].to_numpy(float) for k, c in tau_cols.items()}}
        )
    return ev, torque


def _pwm(log: FrameLog, clock: _Clock, signals: FlightSignals) -> pd.DataFrame | None:
    """The servo outputs (us): the layouts' (RCOU, actuator_outputs), else SERVO_OUTPUT_RAW's servo
    columns."""
    if signals.servo is not None:  # RCOU Chan1/Ch1/C1 or actuator_outputs, as C1..
        return pd.DataFrame({**signals.servo, "t_s": signals.servo["t_s"] - clock.origin})
    servo = _get(log, "SERVO_OUTPUT_RAW")
    if servo is not None:
        cols = servo_columns(servo)
        if cols:
            return pd.DataFrame(
                {"t_s": clock.times("SERVO_OUTPUT_RAW", servo), **{c: servo[c].to_numpy(float) for c in cols}}
            )
    return None


def _time_base(clock: _Clock) -> str:
    if not clock.fitted:
        return "log timestamps"
    used = ", ".join(clock.used_board)
    time_base = f"board time for {used}, receive time mapped to board time otherwise"
    if abs(clock.rate - 1.0) > 0.05:
        time_base += f" (the board clock ran {clock.rate:.3g}x the host clock)"
    return time_base


def _shifted(pair: LoopPair, origin: float) -> LoopPair:
    return LoopPair(pair.t_target - origin, pair.target, pair.t_actual - origin, pair.actual, pair.source,
                    pair.unit)


def _loops(signals: FlightSignals, origin: float) -> dict[str, dict[str, LoopPair]]:
    out = {}
    for loop, pairs in (("angle", signals.angle), ("rate", signals.rate)):
        if pairs:
            out[loop] = {a: _shifted(p, origin) for a, p in pairs.items()}
    return out


def _ulog_frames(signals: FlightSignals, origin: float):
    """attitude, reference, rates (and the reference's source) of a ULog, as the other logs have them."""
    attitude = reference = rates = None
    source = "none"
    if signals.angle:
        first = signals.angle["roll"]
        attitude = pd.DataFrame({"t_s": first.t_actual - origin,
                                 **{f"{a}_rad": signals.angle[a].actual for a in AXES}})
        reference = pd.DataFrame({"t_s": first.t_target - origin,
                                  **{f"{a}_rad": signals.angle[a].target for a in AXES}})
        source = "vehicle_attitude_setpoint (q_d)"
    if signals.rate:
        first = signals.rate["roll"]
        rates = pd.DataFrame({"t_s": first.t_actual - origin,
                              **{f"{a}_rate_rad_s": signals.rate[a].actual for a in AXES}})
    return attitude, reference, rates, source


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
