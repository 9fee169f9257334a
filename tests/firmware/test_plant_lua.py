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


def test_instructions_per_sample_fit_ardupilots_budget():
    """Counted by a VM count hook as ArduPilot counts them (SCR_VM_I_COUNT per run of the update function)."""
    from benchtool.firmware.script import SCR_VM_I_COUNT_DEFAULT
    from benchtool.plant.lua_cost import stand_step_cost

    r = stand_step_cost("3.17", alpha=0.1, duration_s=1.0)
    assert r["updates"] > 0 and r["instructions_held_max"] is not None
    assert 500 < r["instructions_held_max"] < r["instructions_update_max"] < SCR_VM_I_COUNT_DEFAULT / 2
    # loading runs under the same budget on the board (the chunk is the script's first run)
    from benchtool.firmware.script import render_script
    from benchtool.plant.lua_bindings import LuaBoard
    from tests.firmware.conftest import board_params

    board = LuaBoard(render_script(), params=board_params())
    assert 200 < board.count_instructions(board.run) < SCR_VM_I_COUNT_DEFAULT / 2
    assert board.last.alive


def test_float32_emulation_rounds_like_float32():
    """The float32 boxes differ from doubles by float32 rounding: more than 1e-9, less than 1e-5 relative."""
    import numpy as np

    from benchtool.model.controller import control
    from benchtool.model.params import TABLE_3_1
    from benchtool.plant.lua_float32 import Float32Model

    m = Float32Model()
    P = m.params(TABLE_3_1)
    q, w = np.array([0.3, -0.2, 0.1, 0.9]), np.array([0.4, -0.3, 0.2])
    got = np.array(m.values(m.etc.control(m.vec(q), m.vec(w), P).tau, 3))
    ref = np.asarray(control(q, w, TABLE_3_1).tau)
    rel = float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))
    assert 1e-9 < rel < 1e-5
    one = float(m.unbox(m.box(0.1)))
    assert one == float(np.float32(0.1)) != 0.1


def test_named_value_float_fallback_counts_as_the_dataflash_rows():
    """Firmware without mavlink:send_chan: one NAMED_VALUE_FLOAT per sample carries the update counter;
    the report counts from it what it counts from the DataFlash ETC rows of the same run, and says so."""
    import math

    from benchtool.analysis import triggers
    from benchtool.firmware.script import NAMED_FLOAT_NAME, render_script
    from benchtool.plant.dataflash_writer import dataflash_bytes
    from benchtool.plant.lua_bindings import LuaBoard
    from tests.firmware.conftest import board_params

    assert triggers.NAMED_FLOAT_NAME == NAMED_FLOAT_NAME
    b = LuaBoard(render_script(), params=board_params(ETC_RULE=4, ETC_ENABLE=1), has_mavlink=False)
    t_us = 1_000_000
    b.set_time_us(t_us)
    assert b.run().alive
    b.emu.armed = True
    for k in range(150):
        t_us += 20_000
        b.set_time_us(t_us)
        b.emu.gcs_last_seen_ms = b.emu.now_ms
        a = 0.5 * math.sin(0.08 * k)
        b.set_attitude((math.cos(a / 2), math.sin(a / 2), 0.0, 0.0), (0.04 * math.cos(0.08 * k), 0.0, 0.0))
        assert b.run().alive
    named = b.take("named")
    assert len(named) == 150 and b.take("tx") == []
    nvf = pd.DataFrame({"name": [n["name"] for n in named], "value": [n["value"] for n in named],
                        "time_boot_ms": [n["time_ms"] for n in named],
                        "timestamp": [n["time_ms"] / 1000.0 for n in named]})
    ev = triggers.event_rows_from_named_float(nvf, 50.0)
    etc = event_rows_from_dataflash(read_dataflash(dataflash_bytes(b.take("log"))).get("ETC"))
    a = count_triggers(ev, None, 2.0, 50.0)
    c = count_triggers(etc, None, 2.0, 50.0)
    assert a.source == triggers.SOURCE_NAMED_FLOAT
    assert 0 < a.updates < a.baseline_samples == c.baseline_samples == 100
    assert (a.updates, a.total_updates) == (c.updates, c.total_updates)


def test_the_script_stops_when_a_motor_test_shuts_the_motors_down():
    """A motor test on the armed board (a ground station's motor-test page): ArduCopter accepts it, and its
    end disarms the motor layer only, so the arming state stays armed and a disarm does nothing. The script
    reads the spool state and stops (latched) instead of driving motors the heartbeat reports stopped."""
    bench = StandBench("lua")
    bench.command(400, 1)
    bench.hold(-30.0, 1.0)
    assert bench.board.outputs[:4] != [1000] * 4  # the script drives the motors
    bench.command(209, 1, 1, 1000, 0.5, 1)  # a motor test at minimum, on the armed board
    bench.command(209, 1, 1, 0, 0, 1)  # and its end-of-test pulse
    bench.hold(-30.0, 0.5)
    board = bench.board
    assert board.armed and board.motors_off_while_armed  # the firmware's half-disarmed state
    assert board.outputs[:4] == [1000] * 4
    assert [t["text"] for t in board.onboard.texts].count("ETC: stopped: motors shut down") == 1
    bench.hold(-30.0, 0.5)  # latched: it does not take the motors back
    assert board.outputs[:4] == [1000] * 4
