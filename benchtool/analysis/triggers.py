"""Trigger counts: control updates within the first N s of a run, against the periodic baseline.

Two sources, and the result says which was used:

- "event-messages": the board contract's event message (DEBUG_FLOAT_ARRAY "ETC", one per control-loop sample).
  The window is the first round(N * loop_hz) control-loop samples by the board's own sample counter, and the
  update count comes from the board's own `updates` counter, so a message lost on the link changes neither
  (messages missing from the log are counted and reported). The baseline is the number of loop samples in the
  window: N * ETC_LOOP_HZ when the parameter is known, otherwise the samples the counter spans.
- "dataflash-etc": the same event record from the board's own DataFlash log (.bin): the on-board script
  (benchtool/firmware, docs/onboard-lua.md) writes one message ETC per sample with the EVENT_FIELDS in
  board_contract's EVENT_LOG_LABELS columns. Its rows are turned into the event-message layout (`data[i]`,
  time_usec from TimeUS) and counted by the same code, so a .bin and a tlog of one run give the same counts.
- "named-value-float": firmware whose scripts cannot send DEBUG_FLOAT_ARRAY gets one NAMED_VALUE_FLOAT per
  sample from the script, name NAMED_FLOAT_NAME ("ETC_UPD"), value = the board's update counter. The sample
  index comes from time_boot_ms at the loop rate (ETC_LOOP_HZ; else one message per sample), the updates
  from the counter, so a lost message changes neither. No V-dot, no torques.
- "servo-output-changes" (stock firmware, no event messages): an update is inferred wherever any servo output
  changes between consecutive SERVO_OUTPUT_RAW (or DataFlash RCOU) messages; the baseline is the number of
  servo messages in the window (one cannot observe more updates than messages). This misses updates that leave
  every output unchanged and cannot see above the message rate; the note says so.

V-dot at the updates (the event message's Vdot slot) and how many were positive: in the window and overall.
Pure numpy/pandas, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from benchtool.protocols.board_contract import (
    EVENT_FIELDS,
    EVENT_INDEX,
    EVENT_LOG_LABELS,
    EVENT_NAME,
    EVENT_NAMED_FLOAT,
)

SOURCE_EVENTS = "event-messages"
SOURCE_DATAFLASH = "dataflash-etc"
SOURCE_NAMED_FLOAT = "named-value-float"
NAMED_FLOAT_NAME = EVENT_NAMED_FLOAT  # the on-board script's fallback event record
SOURCE_SERVO = "servo-output-changes"
SOURCE_NONE = "none"


@dataclass
class TriggerCounts:
    source: str
    window_s: float
    updates: int | None = None  # control updates in the window
    baseline_samples: int | None = None  # periodic baseline: loop samples in the window
    percent: float | None = None  # 100 * updates / baseline_samples
    loop_hz: float | None = None
    loop_hz_source: str = ""
    window_complete: bool = True  # False when the run is shorter than the window
    total_updates: int | None = None  # over the whole run
    total_samples: int | None = None
    messages_in_window: int | None = None
    messages_missing: int | None = None  # loop samples the counter spans minus messages in the log
    vdot_at_updates_window: int | None = None  # updates in the window with a Vdot value
    vdot_positive_window: int | None = None
    vdot_at_updates_total: int | None = None
    vdot_positive_total: int | None = None
    note: str = ""
    # Per-update arrays for the plots (times in s on the run's time axis; not written to the CSV).
    update_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    vdot_at_updates: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    window_start_s: float = 0.0
    window_from: str = "the start of the log"  # where the window opens

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d.pop("update_times_s")
        d.pop("vdot_at_updates")
        return d


def event_rows(debug_float_array: pd.DataFrame | None) -> pd.DataFrame | None:
    """The board contract's event messages among DEBUG_FLOAT_ARRAY rows (name == "ETC"), sorted by sample."""
    df = debug_float_array
    if df is None or len(df) == 0:
        return None
    if "name" in df.columns:
        names = df["name"].map(_name_str)
        df = df[names == EVENT_NAME]
    if len(df) == 0 or _col("updated") not in df.columns or _col("sample") not in df.columns:
        return None
    # a row with a non-finite counter cannot be placed; a packet logged twice counts once
    finite = np.ones(len(df), dtype=bool)
    for name in ("sample", "updated", "updates"):
        if _col(name) in df.columns:
            finite &= np.isfinite(df[_col(name)].to_numpy(float))
    df = df[finite]
    if len(df) == 0:
        return None
    df = df.sort_values(_col("sample"), kind="stable").drop_duplicates(subset=[_col("sample")])
    return df.reset_index(drop=True)


def event_rows_from_dataflash(etc: pd.DataFrame | None) -> pd.DataFrame | None:
    """The board's DataFlash ETC rows in the event-message layout (then as `event_rows`), marked as such."""
    if etc is None or len(etc) == 0 or not set(EVENT_LOG_LABELS) <= set(etc.columns):
        return None
    cols: dict[str, object] = {}
    if "timestamp" in etc.columns:
        cols["timestamp"] = etc["timestamp"].to_numpy(float)
    if "TimeUS" in etc.columns:
        cols["time_usec"] = etc["TimeUS"].to_numpy(float)
    for (name, _), label in zip(EVENT_FIELDS, EVENT_LOG_LABELS):
        cols[_col(name)] = etc[label].to_numpy(float)
    rows = event_rows(pd.DataFrame(cols))
    if rows is not None:
        rows.attrs["trigger_source"] = SOURCE_DATAFLASH
    return rows


def event_rows_from_named_float(
    nvf: pd.DataFrame | None, loop_hz: float | None = None
) -> pd.DataFrame | None:
    """NAMED_VALUE_FLOAT "ETC_UPD" rows (the update counter, one per sample) in the event-message layout."""
    if nvf is None or len(nvf) == 0 or not {"name", "value", "time_boot_ms"} <= set(nvf.columns):
        return None
    df = nvf[nvf["name"].map(_name_str) == NAMED_FLOAT_NAME]
    if len(df) == 0:
        return None
    df = df.sort_values("time_boot_ms", kind="stable").drop_duplicates(subset=["time_boot_ms"])
    t_ms = df["time_boot_ms"].to_numpy(float)
    counter = np.rint(df["value"].to_numpy(float))
    if loop_hz is not None and math.isfinite(loop_hz) and loop_hz > 0:
        sample = np.rint((t_ms - t_ms[0]) * loop_hz / 1000.0) + 1.0
    else:
        sample = np.arange(1.0, len(df) + 1.0)
    updated = np.zeros(len(df))
    updated[1:] = np.diff(counter) > 0
    updated[0] = 1.0 if counter[0] == 1 else 0.0  # the board's first update ever; else unknown, not counted
    cols: dict[str, object] = {"time_usec": t_ms * 1000.0, _col("sample"): sample, _col("updated"): updated,
                               _col("updates"): counter}
    if "timestamp" in df.columns:
        cols["timestamp"] = df["timestamp"].to_numpy(float)
    rows = event_rows(pd.DataFrame(cols))
    if rows is not None:
        rows.attrs["trigger_source"] = SOURCE_NAMED_FLOAT
    return rows


def _name_str(v: object) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", "replace")
    return str(v).rstrip("\x00").strip()


def _col(name: str) -> str:
    return f"data[{EVENT_INDEX[name]}]"


def count_from_events(
    events: pd.DataFrame,
    window_s: float,
    loop_hz: float | None = None,
    time_column: str = "t_s",
) -> TriggerCounts:
    """Trigger counts from event messages (see the module docstring). `time_column` places updates in time."""
    sample = np.rint(events[_col("sample")].to_numpy(float)).astype(np.int64)
    updated = events[_col("updated")].to_numpy(float) > 0.5
    has_counter = _col("updates") in events.columns
    counter = np.rint(events[_col("updates")].to_numpy(float)).astype(np.int64) if has_counter else None
    vdot = events[_col("Vdot")].to_numpy(float) if _col("Vdot") in events.columns else None
    times = events[time_column].to_numpy(float) if time_column in events.columns else sample.astype(float)

    res = TriggerCounts(source=events.attrs.get("trigger_source", SOURCE_EVENTS), window_s=window_s)
    if loop_hz is not None and math.isfinite(loop_hz) and loop_hz > 0:
        res.loop_hz, res.loop_hz_source = float(loop_hz), "ETC_LOOP_HZ parameter"
    else:
        span_t = _board_span_s(events)
        if span_t and len(sample) > 1 and sample[-1] > sample[0]:
            res.loop_hz = float((sample[-1] - sample[0]) / span_t)
            res.loop_hz_source = "event message count over board time"
        else:
            res.loop_hz_source = "unknown"

    first = int(sample[0])
    if res.loop_hz_source == "ETC_LOOP_HZ parameter":
        n_window = int(round(window_s * res.loop_hz))
        in_win = (sample - first) < n_window
        res.window_complete = int(sample[-1] - first + 1) >= n_window
        res.baseline_samples = n_window if res.window_complete else int(sample[in_win][-1] - first + 1)
    else:
        # No declared loop rate: the window by board time (or the log's), the baseline by the sample counter.
        tb = _board_time_s(events)
        tb = tb - tb[0]
        in_win = tb < window_s
        res.window_complete = bool(tb[-1] >= window_s - 1e-9) if len(tb) else False
        res.baseline_samples = int(sample[in_win][-1] - first + 1)

    res.messages_in_window = int(np.count_nonzero(in_win))
    res.messages_missing = int(sample[in_win][-1] - first + 1 - res.messages_in_window)
    if counter is not None:
        before = int(counter[0] - (1 if updated[0] else 0))  # the counter includes the first sample's update
        last_in = int(np.nonzero(in_win)[0][-1])
        res.updates = int(counter[last_in] - before)
        res.total_updates = int(counter[-1] - before)
        flagged = int(np.count_nonzero(updated[in_win]))
        if flagged != res.updates:
            res.note = (
                f"the board's counter gives {res.updates} updates, the flags of the logged messages "
                f"{flagged} ({res.messages_missing} message(s) missing from the log)"
            )
    else:
        res.updates = int(np.count_nonzero(updated[in_win]))
        res.total_updates = int(np.count_nonzero(updated))
    res.total_samples = int(sample[-1] - first + 1)
    if res.baseline_samples:
        res.percent = 100.0 * res.updates / res.baseline_samples
    if not res.window_complete:
        short = f"the run is shorter than the {window_s:g} s window"
        res.note = f"{res.note}; {short}" if res.note else short

    res.update_times_s = times[updated]
    res.window_start_s = float(times[0])
    if vdot is not None:
        vd = vdot[updated]
        fin = np.isfinite(vd)
        res.vdot_at_updates = vd
        res.vdot_at_updates_total = int(np.count_nonzero(fin))
        res.vdot_positive_total = int(np.count_nonzero(vd[fin] > 0))
        vw = vdot[updated & in_win]
        res.vdot_at_updates_window = int(np.count_nonzero(np.isfinite(vw)))
        res.vdot_positive_window = int(np.count_nonzero(vw[np.isfinite(vw)] > 0))
    return res


def _board_time_s(events: pd.DataFrame) -> np.ndarray:
    """The board's sample time (time_usec) when it is usable, else the log's receive time."""
    if "time_usec" in events.columns:
        tb = events["time_usec"].to_numpy(float) * 1e-6
        if len(tb) > 1 and np.all(np.diff(tb) >= 0) and tb[-1] > tb[0]:
            return tb
    return events["timestamp"].to_numpy(float)


def _board_span_s(events: pd.DataFrame) -> float | None:
    tb = _board_time_s(events)
    span = float(tb[-1] - tb[0]) if len(tb) > 1 else 0.0
    return span if span > 0 else None


def servo_columns(df: pd.DataFrame) -> list[str]:
    """servoN_raw (MAVLink) or CN (DataFlash RCOU) columns, in channel order."""
    cols = [c for c in df.columns if c.startswith("servo") and c.endswith("_raw")]
    if cols:
        return sorted(cols, key=lambda c: int(c[5:-4]))
    rcou = [c for c in df.columns if len(c) > 1 and c[0] == "C" and c[1:].isdigit()]
    return sorted(rcou, key=lambda c: int(c[1:]))


def count_from_servo(
    servo: pd.DataFrame,
    window_s: float,
    time_column: str = "t_s",
    channels: list[str] | None = None,
    start_s: float | None = None,
) -> TriggerCounts:
    """Updates inferred from changes of the servo outputs between consecutive messages (stock firmware).

    The window is [start_s, start_s + window_s) (start_s None: the first message). Each message in it is one
    observable sample, compared with the message before it (the log's first message has none)."""
    cols = channels or servo_columns(servo)
    res = TriggerCounts(source=SOURCE_SERVO, window_s=window_s)
    if not cols or len(servo) < 2:
        res.source, res.note = SOURCE_NONE, "no servo output channels to infer updates from"
        return res
    t = servo[time_column].to_numpy(float)
    pwm = servo[cols].to_numpy(float)
    changed = np.zeros(len(t), dtype=bool)
    changed[1:] = np.any(np.diff(pwm, axis=0) != 0, axis=1)
    t_start = float(t[0]) if start_s is None else float(start_s)
    rel = t - t_start
    in_win = (rel >= 0) & (rel < window_s)
    res.window_complete = bool(rel[-1] >= window_s - 1e-9)
    res.messages_in_window = int(np.count_nonzero(in_win))
    observable = in_win.copy()
    observable[0] = False  # the log's first message has no predecessor: not an observable update
    res.baseline_samples = int(np.count_nonzero(observable))
    res.updates = int(np.count_nonzero(changed & in_win))
    res.total_updates = int(np.count_nonzero(changed))
    res.total_samples = len(t) - 1
    if len(t) > 1 and t[-1] > t[0]:
        res.loop_hz = float((len(t) - 1) / (t[-1] - t[0]))
        res.loop_hz_source = "servo message rate"
    if res.baseline_samples > 0:
        res.percent = 100.0 * res.updates / res.baseline_samples
    res.note = (
        f"inferred from changes of {len(cols)} servo output(s) between consecutive messages: the baseline "
        "is the servo message count, updates that leave every output unchanged are missed"
    )
    if not res.window_complete:
        res.note += f"; the run is shorter than the {window_s:g} s window"
    res.update_times_s = t[changed]
    res.window_start_s = t_start
    return res


def count_triggers(
    events: pd.DataFrame | None,
    servo: pd.DataFrame | None,
    window_s: float,
    loop_hz: float | None = None,
    time_column: str = "t_s",
    start_s: float | None = None,
    window_from: str = "the start of the log",
) -> TriggerCounts:
    """Event messages when the log has them, else servo-output changes, else nothing (with the reason).

    The window opens at `start_s` (on `time_column`; None = the first message), described by `window_from`.
    Totals over the whole run, and the per-update arrays the plots draw, cover every message.
    """
    if events is not None and len(events) > 0:
        frame, count = events, count_from_events
        args: tuple = (window_s, loop_hz, time_column)
    elif servo is not None and len(servo) > 1:
        res = count_from_servo(servo, window_s, time_column, start_s=start_s)
        res.window_from = window_from
        return res
    else:
        return TriggerCounts(
            source=SOURCE_NONE, window_s=window_s, note="the log has neither event messages nor servo outputs"
        )
    full = count(frame, *args)
    if start_s is None:
        full.window_from = window_from
        return full
    part = frame[frame[time_column].to_numpy(float) >= start_s]
    if len(part) < 2:
        full.window_from = window_from
        full.updates = full.percent = full.baseline_samples = None
        full.note = f"no {full.source} after the window start ({window_from})"
        return full
    res = count(part.reset_index(drop=True), *args)
    res.window_from = window_from
    for name in ("total_updates", "total_samples", "vdot_at_updates_total", "vdot_positive_total",
                 "update_times_s", "vdot_at_updates"):
        setattr(res, name, getattr(full, name))
    return res
