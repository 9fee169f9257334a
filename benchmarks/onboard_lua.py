"""The on-board Lua script's numbers for docs/onboard-lua.md: VM instructions per sample, heap, float32.

    python benchmarks/onboard_lua.py                  # cost per rule, float32 update counts (a few minutes)
    python benchmarks/onboard_lua.py --lua32 PATH     # also the heap and the vectors in a real LUA_32BITS VM

--lua32: a standalone `lua` built from Lua 5.3 source as ArduPilot builds it (LUA_32BITS: 32-bit integers and
floats; -m32 for 4-byte pointers as on the board), e.g. from the lua53 sources in lupa's sdist:
    gcc -m32 -O2 -DLUA_32BITS -o lua32 $(ls third-party/lua53/*.c | grep -v luac.c) -lm
The script then runs there with the same emulated bindings (plant/lua_bindings.py's prelude): its heap is
measured with the board's value sizes, and the controller of the 234 vectors in true float32 is compared with
the float32 emulation (plant/lua_float32.py) and the float64 model.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchtool.firmware.script import SCR_VM_I_COUNT_DEFAULT, render_script  # noqa: E402
from benchtool.plant import lua_bindings  # noqa: E402
from benchtool.protocols import board_contract as bc  # noqa: E402

COST_RULES = (("periodic", {}), ("3.8", {"alpha": 0.1}), ("3.12", {}), ("3.17", {"alpha": 0.1}),
              ("3.18", {"delta_e": 0.1}), ("3.18-relative", {"delta_e": 0.1}))


def cost() -> list[dict]:
    from benchtool.plant.lua_cost import stand_step_cost

    rows = []
    for rule, kw in COST_RULES:
        r = stand_step_cost(rule, **kw)
        rows.append(r)
        print(f"{rule:14s} updates {r['updates']:3d}/{r['samples']}  instructions/sample mean "
              f"{r['instructions_mean']:6.0f} max {r['instructions_max']:5d} (update max "
              f"{r['instructions_update_max']}, held max {r['instructions_held_max']}) = "
              f"{100.0 * r['instructions_max'] / SCR_VM_I_COUNT_DEFAULT:4.1f} % of SCR_VM_I_COUNT "
              f"{SCR_VM_I_COUNT_DEFAULT}", flush=True)
    return rows


def float32_counts(rates_32: tuple[float, ...]) -> list[dict]:
    from benchtool.plant.lua_float32 import simulate
    from benchtool.sim.scenarios import RunSpec, run

    rows = []
    cases = [("table3.2", rate) for rate in rates_32] + [("stand-step", None)]
    for scenario, rate in cases:
        for variant in ("corrected", "thesis"):
            for rule in ("periodic", "3.12", "3.17", "3.18"):
                t0 = time.monotonic()
                f32 = simulate(scenario, rule, rate_hz=rate, variant=variant)["updates"]
                py = run(RunSpec(scenario, rule, rate_hz=rate, variant=variant), full=False).updates
                rows.append({"scenario": scenario, "rate_hz": rate, "variant": variant, "rule": rule,
                             "float64_model": int(py), "float32_script": int(f32)})
                print(f"{scenario:10s} {rate or 50:6.0f} Hz {variant:9s} {rule:8s} float64 model {py:5d}  "
                      f"float32 script {f32:5d}  ({time.monotonic() - t0:.0f} s)", flush=True)
    return rows


_DRIVER = r"""
local CHECK = (load(CHECK_SRC))()
local emu = { now_ms = 1000, now_us = 1000000, gcs_last_seen_ms = 1000, armed = false, mode = 0,
  ekf_failsafe = false, battery_failsafe = false, rc_valid = false, has_mavlink = true,
  calls = {}, log = {}, texts = {}, named = {}, rc = {}, overrides = {}, rx_ids = {}, rx_queue = {}, tx = {},
  params = (load(PARAMS_SRC))(), quat = { 1.0, 0.0, 0.0, 0.0 }, gyro = { 0.0, 0.0, 0.0 } }
local env = (load(PRELUDE_SRC))(emu, CHECK)
local function mem() collectgarbage() collectgarbage() return collectgarbage("count") * 1024 end
local m0 = mem()
local chunk = assert(load(SCRIPT_SRC, "=benchtool_etc.lua", "t", env))
local m_loaded = mem()
local fn = chunk()
local m_init = mem()
emu.armed = true
emu.params.ETC_ENABLE = 1
local function sample(k)
  emu.now_ms = 1000 + 20 * k
  emu.now_us = emu.now_ms * 1000
  emu.gcs_last_seen_ms = emu.now_ms
  local a = 0.8 * math.sin(k * 0.05)
  emu.quat = { math.cos(a / 2), math.sin(a / 2), 0.0, 0.0 }
  emu.gyro = { 0.04 * math.cos(k * 0.05), 0.0, 0.0 }
  fn = fn()
  emu.log, emu.tx, emu.texts = {}, {}, {}
end
for k = 1, 200 do sample(k) end
local m_live = mem()
-- garbage one sample leaves: the GC stopped, the emulation's own records (rows, sent messages) not kept
env.logger.write = function() end
local send = env.mavlink.send_chan
env.mavlink.send_chan = function(self, chan, id, payload) end
collectgarbage("stop")
local g0 = collectgarbage("count") * 1024
for k = 201, 300 do sample(k) end
local garbage = (collectgarbage("count") * 1024 - g0) / 100
collectgarbage("restart")
env.mavlink.send_chan = send
print(string.format("HEAP %d %d %d %d %d", m0, m_loaded - m0, m_init - m0, m_live - m0, math.floor(garbage)))
local etc = env.benchtool_etc
for _, variant in ipairs({ 0, 1 }) do
  local P = (load(CPARAMS_SRC))()
  P.variant = variant
  for i, c in ipairs((load(CASES_SRC))()) do
    local out = etc.control(c[1], c[2], P)
    print(string.format("VEC %d %d %.9g %.9g %.9g", variant, i, out.tau[1], out.tau[2], out.tau[3]))
  end
end
"""


def _lua_table(obj) -> str:
    if isinstance(obj, dict):
        return "{" + ", ".join(f"[{json.dumps(k)}] = {_lua_table(v)}" for k, v in obj.items()) + "}"
    if isinstance(obj, list | tuple):
        return "{" + ", ".join(_lua_table(v) for v in obj) + "}"
    return repr(float(obj))


def lua32(binary: str, vectors_path: Path) -> dict:
    from benchtool.model.controller import control
    from benchtool.model.params import ControllerParams
    from benchtool.plant.lua_float32 import Float32Model

    vec = json.loads(vectors_path.read_text())
    cases = [[c["q"], c["w"]] for c in vec["cases"]]
    params = {p.name: float(p.default) for p in bc.ALL_PARAMS}
    params["SYSID_MYGCS"] = 255.0
    cp = ControllerParams(**vec["params"])
    cparams = {k: v for k, v in cp.to_dict().items() if k != "variant"}
    prelude = lua_bindings._PRELUDE
    src = _DRIVER
    for name, text in (("CHECK_SRC", lua_bindings._checks_lua() + "return CHECK"),
                       ("PARAMS_SRC", "return " + _lua_table(params)),
                       ("PRELUDE_SRC", prelude), ("SCRIPT_SRC", render_script()),
                       ("CPARAMS_SRC", "return " + _lua_table(cparams)),
                       ("CASES_SRC", "return " + _lua_table(cases))):
        src = src.replace(name, "[==[" + text + "]==]", 1)
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as f:
        f.write(src)
    out = subprocess.run([binary, f.name], capture_output=True, text=True, check=True).stdout.split("\n")
    heap = [int(v) for v in next(line for line in out if line.startswith("HEAP")).split()[1:]]
    got = {(int(p[1]), int(p[2])): [float(x) for x in p[3:]] for p in (line.split() for line in out)
           if p and p[0] == "VEC"}
    f32 = Float32Model()
    result = {"heap_vm_bytes": heap[0], "heap_script_compiled_bytes": heap[1],
              "heap_after_init_bytes": heap[2], "heap_live_engaged_bytes": heap[3],
              "garbage_per_sample_bytes": heap[4]}
    for variant, name in ((0, "corrected"), (1, "thesis")):
        p = cp.replace(variant=name)
        P = f32.params(p)
        rel64, rel_emul = [], []
        for i, (q, w) in enumerate(cases, start=1):
            true32 = np.array(got[(variant, i)])
            ref = np.asarray(control(np.array(q), np.array(w), p).tau)
            emul = np.array(f32.values(f32.etc.control(f32.vec(q), f32.vec(w), P).tau, 3))
            scale = max(float(np.max(np.abs(ref))), 1e-6)
            rel64.append(float(np.max(np.abs(true32 - ref))) / scale)
            rel_emul.append(float(np.max(np.abs(true32 - emul))) / scale)
        result[f"{name}_tau_float32_vs_float64_max_rel"] = max(rel64)
        result[f"{name}_tau_float32_vs_emulation_max_rel"] = max(rel_emul)
    print(json.dumps(result, indent=1))
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lua32", help="a LUA_32BITS lua interpreter (see the module docstring)")
    ap.add_argument("--vectors", default=str(ROOT.parent / "shared" / "design" / "controller-vectors.json"))
    ap.add_argument("--rates", default="100,1000", help="Table 3.2 rates for the float32 counts (Hz)")
    ap.add_argument("--skip-float32", action="store_true")
    args = ap.parse_args(argv)
    print("== instructions per sample (stand step, 50 Hz, the whole script)")
    cost()
    if not args.skip_float32:
        print("== update counts: float64 model against the script in float32")
        float32_counts(tuple(float(r) for r in args.rates.split(",")))
    if args.lua32:
        print("== a real LUA_32BITS VM: heap and the 234 vectors")
        lua32(args.lua32, Path(args.vectors))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
