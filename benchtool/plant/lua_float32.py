"""The shipped script's controller and rules in single precision, as ArduPilot's LUA_32BITS build runs them.

lupa's Lua computes in doubles; ArduPilot's in IEEE float32. Here every number the script's model computes
is a float32 box (a Lua table with arithmetic and comparison metamethods) whose value is rounded to float32
after every operation: +, -, *, / and sqrt rounded from the exact double result are exactly IEEE float32
(a double holds more than twice float32's precision); sin, cos and atan are within one float32 ulp of a
float32 libm. The parameters are float32 too (ArduPilot's AP_Float), and so are the attitude and gyro the
script reads. The physics stays in doubles: it is the world, not the board.

`simulate()` runs benchtool.sim's scenarios (Table 3.2, the stand step) with this float32 controller and
rule closing the loop, for the update counts of docs/onboard-lua.md ("What float32 does").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchtool.firmware.script import render_script
from benchtool.plant.lua_bindings import LuaBoard

_F32_MATH = r"""
local F = {}
local pack, unpack = string.pack, string.unpack
local function r(x) return (unpack("<f", pack("<f", x))) end
local function v(x) if getmetatable(x) == F then return x[1] end return x end
local function box(x) return setmetatable({ r(x) }, F) end
F.__add = function(a, b) return box(v(a) + v(b)) end
F.__sub = function(a, b) return box(v(a) - v(b)) end
F.__mul = function(a, b) return box(v(a) * v(b)) end
F.__div = function(a, b) return box(v(a) / v(b)) end
F.__unm = function(a) return box(-v(a)) end
F.__pow = function(a, b) return box(v(a) ^ v(b)) end
F.__lt = function(a, b) return v(a) < v(b) end
F.__le = function(a, b) return v(a) <= v(b) end
F.__eq = function(a, b) return v(a) == v(b) end
F.__tostring = function(a) return tostring(a[1]) end
local m = {}
for k, f in pairs(math) do m[k] = f end
m.pi = r(math.pi)
m.sqrt = function(x) return box(math.sqrt(v(x))) end
m.abs = function(x) return box(math.abs(v(x))) end
m.sin = function(x) return box(math.sin(v(x))) end
m.cos = function(x) return box(math.cos(v(x))) end
m.atan = function(y, x) return box(math.atan(v(y), x ~= nil and v(x) or 1.0)) end
m.floor = function(x) return math.floor(v(x)) end
return m, box, v
"""


class Float32Model:
    """The script's model functions (benchtool_etc.*) evaluated in float32."""

    def __init__(self, params: dict[str, float] | None = None) -> None:
        from benchtool.protocols import board_contract as bc

        p = {q.name: float(q.default) for q in bc.ALL_PARAMS} if params is None else dict(params)
        self.board = LuaBoard(render_script(), params=p, max_memory=None)
        math32, self.box, self.unbox = self.board.runtime.execute(_F32_MATH)
        self.board.env.math = math32  # before the chunk runs: the script captures math.* at load
        first = self.board.run()
        if not first.alive:
            raise ValueError(f"script did not load: {first.error}")
        self.etc = self.board.env.benchtool_etc

    def vec(self, xs) -> Any:
        return self.board.runtime.table_from([self.box(float(x)) for x in xs])

    def params(self, cp) -> Any:
        d = {k: self.box(float(v)) for k, v in cp.to_dict().items() if k != "variant"}
        d["variant"] = 0 if cp.variant == "corrected" else 1
        return self.board.runtime.table_from(d)

    def values(self, t, n: int) -> list[float]:
        return [float(self.unbox(t[i])) for i in range(1, n + 1)]


def simulate(scenario: str, rule: str, *, rate_hz: float | None = None, variant: str = "corrected",
             alpha: float = 0.1, delta_e: float = 0.1, float32: bool = True) -> dict[str, Any]:
    """One run of a benchtool.sim scenario with the script's controller and rule (float32, or the same code
    in doubles with float32=False) closing the loop: {"updates", "samples"}."""
    from benchtool.model.dynamics import OneAxisStand
    from benchtool.model.params import TABLE_3_1, table_5_1
    from benchtool.sim import scenarios as sc
    from benchtool.sim.core import RigidBodyPlant, StandPlant, default_substeps

    codes = {"periodic": 0, "3.8": 1, "3.12": 2, "3.17": 3, "3.18": 4, "3.18-relative": 5}
    if scenario == "table3.2":
        cp = TABLE_3_1.replace(variant=variant)
        rate = rate_hz or 100.0
        duration = sc.TABLE_3_2_DURATION_S
        plant: Any = RigidBodyPlant(cp.J_hat, gyroscopic=variant == "corrected")
        x = RigidBodyPlant.initial_state(sc.table_3_2_q0("printed"), sc.TABLE_3_2_W0)
    else:
        cp = table_5_1(sc.STAND_J1, sc.STAND_J2, variant=variant)
        rate = rate_hz or sc.STAND_RATE_HZ
        duration = sc.STAND_DURATION_S
        target = math.radians(sc.STAND_TARGET_DEG)
        plant = StandPlant(OneAxisStand(J_roll=sc.STAND_J1), lambda t: target, sc.STAND_J2)
        x = np.array([math.radians(sc.STAND_START_DEG), 0.0])
    model = Float32Model()
    if float32:
        vec, P = model.vec, model.params(cp)
    else:  # the same Lua code in doubles
        fresh = LuaBoard(render_script())
        fresh.run()
        model.etc = fresh.env.benchtool_etc
        rt = fresh.runtime
        vec = lambda xs: rt.table_from([float(v) for v in xs])  # noqa: E731
        model.unbox = float
        d = {k: float(v) for k, v in cp.to_dict().items() if k != "variant"}
        d["variant"] = 0 if variant == "corrected" else 1
        P = rt.table_from(d)
    etc = model.etc
    R = etc.new_rule(codes[rule], P, alpha, delta_e)
    dt = 1.0 / rate
    n = int(round(duration * rate))
    sub = default_substeps(rate)
    tau = np.zeros(3)
    updates = 0
    for k in range(n):
        q, w = plant.measure(x, k * dt)
        lq, lw = vec(q), vec(w)
        if etc.rule_decide(R, lq, lw):
            out = etc.control(lq, lw, P)
            etc.rule_commit(R, lq, lw, out)
            tau = np.array(model.values(out.tau, 3))
            updates += 1
        x = plant.step(x, tau, dt, sub)
    return {"updates": updates, "samples": n}
