"""The plant runs the shipped script (--onboard lua): table5_2's counts, the event record, the .bin."""

from __future__ import annotations

import pandas as pd
import pytest

from benchtool.analysis.runs import run_from_log
from benchtool.analysis.triggers import (
    SOURCE_DATAFLASH,
    SOURCE_EVENTS,
    count_triggers,
    event_rows,
    event_rows_from_dataflash,
)
from benchtool.plant.dataflash_writer import write_rows
from benchtool.records.dataflash import read_dataflash
from tests.firmware.stand_campaign import StandBench, table_5_2_counts


@pytest.mark.slow
def test_table_5_2_counts_with_lua_equal_python_within_2_percent():
    python = table_5_2_counts("python")
    lua = table_5_2_counts("lua")
    assert python.keys() == lua.keys()
    for name in python:
        assert abs(lua[name] - python[name]) <= 0.02 * python[name], (name, lua[name], python[name])
    assert python["periodic"] == 250 and python["3.18-0.1"] < python["3.12"] < 250  # the counts are real


def _frame_from_messages(msgs) -> pd.DataFrame:
    rows = []
    for m in msgs:
        row = {"timestamp": m.time_usec * 1e-6, "time_usec": m.time_usec, "name": m.name}
        row.update({f"data[{i}]": v for i, v in enumerate(m.data)})
        rows.append(row)
    return pd.DataFrame(rows)


def test_dataflash_etc_counts_exactly_as_the_event_messages(tmp_path):
    bench = StandBench("lua")
    bench.set_param("ETC_RULE", 4)  # (3.18), delta_e 0.1: a held torque most of the time
    bench.command(400, 1)
    bench.hold(-30.0, 3.0)
    ob = bench.board.onboard
    assert len(ob.log_rows) == len(bench.events) >= 149  # 3 s at 50 Hz (the last tick is at the edge)
    path = write_rows(tmp_path / "board.bin", ob.log_rows)
    etc = event_rows_from_dataflash(read_dataflash(path).get("ETC"))
    tlog = event_rows(_frame_from_messages(bench.events))
    a = count_triggers(tlog, None, 2.0, 50.0)
    b = count_triggers(etc, None, 2.0, 50.0)
    assert a.source == SOURCE_EVENTS and b.source == SOURCE_DATAFLASH
    for name in ("updates", "baseline_samples", "total_updates", "total_samples", "percent"):
        assert getattr(a, name) == getattr(b, name), name
    assert 0 < a.updates < 100
    run = run_from_log(read_dataflash(path), str(path))
    assert run.events is not None and any("DataFlash ETC" in n for n in run.notes)


def test_lua_plant_streams_the_scripts_events_and_outputs():
    bench = StandBench("lua")
    bench.command(400, 1)
    bench.hold(20.0, 1.0)
    assert 49 <= len(bench.events) <= 50
    ev = bench.events[-1]
    assert ev.name == "ETC" and ev.data[1] == len(bench.events)  # the script's own sample counter
    assert bench.board.outputs[:4] != [1000] * 4  # the script's overrides drive the motors
    bench.command(400, 0)
    assert bench.board.outputs[:4] == [1000] * 4
