"""Trigger counts on synthetic event streams whose counts are known by construction."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from benchtool.analysis.triggers import (
    SOURCE_EVENTS,
    SOURCE_NONE,
    SOURCE_SERVO,
    count_from_events,
    count_triggers,
    event_rows,
)
from benchtool.protocols.board_contract import EVENT_FIELDS, EVENT_INDEX


def event_stream(
    updated: np.ndarray,
    vdot: np.ndarray,
    loop_hz: float = 50.0,
    first_sample: int = 1000,
    updates_before: int = 37,
) -> pd.DataFrame:
    """DEBUG_FLOAT_ARRAY rows as the readers give them: name, time_usec, data[i] per EVENT_FIELDS."""
    n = len(updated)
    cols = {f"data[{i}]": np.zeros(n) for i in range(len(EVENT_FIELDS))}
    cols[f"data[{EVENT_INDEX['updated']}]"] = updated.astype(float)
    cols[f"data[{EVENT_INDEX['sample']}]"] = first_sample + np.arange(n, dtype=float)
    cols[f"data[{EVENT_INDEX['updates']}]"] = updates_before + np.cumsum(updated).astype(float)
    cols[f"data[{EVENT_INDEX['Vdot']}]"] = vdot
    t = np.arange(n) / loop_hz
    return pd.DataFrame(
        {
            "timestamp": 1.7e9 + t,
            "t_s": t,
            "name": "ETC",
            "array_id": 2,
            "time_usec": (20.0 + t) * 1e6,
            **cols,
        }
    )


@pytest.fixture
def stream():
    rng = np.random.default_rng(7)
    n = 600  # 12 s at 50 Hz
    updated = rng.random(n) < 0.4
    updated[0] = True
    vdot = rng.normal(-1.0, 1.0, n)
    return updated, vdot, event_stream(updated, vdot)


def test_count_in_window_with_loop_rate_param(stream):
    updated, vdot, df = stream
    res = count_from_events(df, window_s=5.0, loop_hz=50.0)
    assert res.source == SOURCE_EVENTS
    assert res.baseline_samples == 250
    assert res.updates == int(updated[:250].sum())
    assert res.percent == pytest.approx(100.0 * updated[:250].sum() / 250)
    assert res.total_updates == int(updated.sum())
    assert res.vdot_at_updates_window == int(updated[:250].sum())
    assert res.vdot_positive_window == int(((vdot > 0) & updated)[:250].sum())
    assert res.vdot_positive_total == int(((vdot > 0) & updated).sum())
    assert res.messages_missing == 0
    assert len(res.update_times_s) == updated.sum()


def test_lost_messages_do_not_change_the_count(stream):
    updated, vdot, df = stream
    rng = np.random.default_rng(3)
    keep = np.ones(len(df), dtype=bool)
    keep[rng.choice(np.arange(1, 240), 20, replace=False)] = False  # 20 messages lost inside the window
    res = count_from_events(df[keep].reset_index(drop=True), window_s=5.0, loop_hz=50.0)
    assert res.updates == int(updated[:250].sum())
    assert res.messages_missing == 20
    assert res.baseline_samples == 250


def test_window_by_board_time_without_loop_param(stream):
    updated, _, df = stream
    res = count_from_events(df, window_s=2.0, loop_hz=None)
    assert res.loop_hz == pytest.approx(50.0)
    assert res.baseline_samples == 100
    assert res.updates == int(updated[:100].sum())


def test_short_run_is_flagged():
    updated = np.ones(100, dtype=bool)
    res = count_from_events(event_stream(updated, np.zeros(100)), window_s=5.0, loop_hz=50.0)
    assert not res.window_complete
    assert res.updates == 100 and res.baseline_samples == 100
    assert "shorter" in res.note


def test_event_rows_filters_by_name(stream):
    _, _, df = stream
    other = df.copy()
    other["name"] = b"OTHER\x00\x00"
    mixed = pd.concat([other, df.assign(name=b"ETC\x00\x00\x00")]).reset_index(drop=True)
    ev = event_rows(mixed)
    assert len(ev) == len(df)


def test_servo_changes_inferred():
    n = 300
    t = np.arange(n) / 50.0
    pwm = np.full((n, 4), 1350.0)
    change_at = np.array([3, 10, 11, 50, 120, 249, 250, 299])
    for k in change_at:
        pwm[k:, k % 4] += 5.0
    df = pd.DataFrame({"t_s": t, "timestamp": t, **{f"servo{i + 1}_raw": pwm[:, i] for i in range(4)}})
    res = count_triggers(None, df, window_s=5.0, infer_updates=True)
    assert res.source == SOURCE_SERVO
    assert res.updates == int(np.count_nonzero(change_at < 250))
    assert res.baseline_samples == 249  # 250 messages in the window, the first has no predecessor
    assert res.total_updates == len(change_at)
    assert "inferred" in res.note


def test_nothing_to_count():
    res = count_triggers(None, None, window_s=5.0)
    assert res.source == SOURCE_NONE and res.updates is None and res.note
