"""What one control sample of the shipped script costs in the Lua VM: instructions and heap.

The whole script runs (its update function, bindings and all) on the stand-step scenario of benchtool.sim:
the stand starts at -45 deg, one SET_ATTITUDE_TARGET asks for +45 deg, the script closes the loop through
its held torque. ArduPilot counts a script's VM instructions per run of its update function with a count
hook and stops it past SCR_VM_I_COUNT (lua_scripts::run_next_script); the same hook counts here, the
script's own instructions only (a binding is C on the board: one CALL instruction in the script).

The heap is not measured here: lupa's VM is a 64-bit build and also holds the emulation. benchmarks/
onboard_lua.py --lua32 measures it in a LUA_32BITS VM with the board's value sizes (docs/onboard-lua.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.firmware.script import render_script
from benchtool.plant.lua_bindings import LuaBoard, mavlink_message_t
from benchtool.protocols import board_contract as bc
from benchtool.protocols.attitude import euler_to_quat


class _Null:
    def write(self, b: bytes) -> None:
        pass


def _target_message(roll_rad: float) -> bytes:
    mav = mavlink.MAVLink(_Null(), srcSystem=255, srcComponent=190)
    msg = mav.set_attitude_target_encode(0, 1, 1, 0b111, euler_to_quat(roll_rad, 0.0, 0.0), 0, 0, 0, 0.5)
    msg.pack(mav)
    return mavlink_message_t(msg)


def stand_step_cost(rule: str, *, alpha: float = 0.1, delta_e: float = 0.1, loop_hz: float = 50.0,
                    duration_s: float = 5.0) -> dict[str, Any]:
    """Instructions per sample (all, at updates, at held samples) of the script on the simulated stand
    step, and its update count."""
    from benchtool.model.dynamics import OneAxisStand
    from benchtool.model.params import table_5_1
    from benchtool.sim import scenarios as sc
    from benchtool.sim.core import StandPlant, default_substeps

    cp = table_5_1(sc.STAND_J1, sc.STAND_J2)
    params = {p.name: float(p.default) for p in bc.ALL_PARAMS}
    params.update(cp.to_board_params())
    params.update({"ETC_RULE": float(bc.RULE_NAMES[rule]), "ETC_ALPHA": alpha, "ETC_DELTA_E": delta_e,
                   "ETC_LOOP_HZ": loop_hz, "ETC_ENABLE": 1.0, "SYSID_MYGCS": 255.0})
    board = LuaBoard(render_script(), params=params)
    t_us = 1_000_000
    board.set_time_us(t_us)
    first = board.run()
    if not first.alive:
        raise ValueError(f"script did not start: {first.error}")
    period_ms = int(first.period_ms)
    target = math.radians(sc.STAND_TARGET_DEG)
    plant = StandPlant(OneAxisStand(J_roll=sc.STAND_J1), lambda t: target, sc.STAND_J2)
    x = np.array([math.radians(sc.STAND_START_DEG), 0.0])
    board.emu.armed = True
    board.push_mavlink(_target_message(target))
    etc = board.env.benchtool_etc
    dt = period_ms / 1000.0
    sub = default_substeps(1.0 / dt)
    n = int(round(duration_s / dt))
    per_sample, at_update, held = [], [], []
    for _ in range(n):
        t_us += period_ms * 1000
        board.set_time_us(t_us)
        board.emu.gcs_last_seen_ms = board.emu.now_ms
        roll, rate = float(x[0]), float(x[1])
        board.set_attitude(euler_to_quat(roll, 0.0, 0.0), (rate, 0.0, 0.0))
        updates_before = int(etc.state.updates)
        count = board.count_instructions(board.run)
        per_sample.append(count)
        (at_update if int(etc.state.updates) > updates_before else held).append(count)
        tau = np.array([float(etc.state.tau[i]) for i in (1, 2, 3)])
        x = plant.step(x, tau, dt, sub)
        board.take("log")
        board.take("tx")
    return {
        "rule": rule, "alpha": alpha, "delta_e": delta_e, "samples": n, "updates": len(at_update),
        "instructions_mean": float(np.mean(per_sample)), "instructions_max": int(max(per_sample)),
        "instructions_update_max": int(max(at_update)) if at_update else None,
        "instructions_held_max": int(max(held)) if held else None,
        "final_roll_deg": math.degrees(float(x[0])),
    }
