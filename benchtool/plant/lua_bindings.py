"""ArduPilot's Lua scripting environment, emulated: exactly the bindings the shipped on-board script calls.

A real Lua 5.3 interpreter (lupa) runs the script in a sandbox holding what ArduPilot gives a script (math,
table, string, utf8 and the bindings; no os, no debug), so the code under test is the file that goes on
the board. Each binding has the signature ArduPilot's own documentation gives it (`docs.lua`,
libraries/AP_Scripting/docs/docs.lua): BINDINGS lists name, parameters and which are optional, a test checks
the list against that file, and every call is checked against it at run time (a wrong arity or a float where
ArduPilot wants an integer raises, as the generated bindings do). What the bindings answer is the state in
`LuaBoard.emu` (a Lua table the plant or a test fills: attitude, gyro, armed, mode, RC, parameters, clock,
received MAVLink); what the script does with them is collected there too (servo overrides with their
expiry, DataFlash rows, MAVLink sent, STATUSTEXT).

Numbers: lupa's Lua has 64-bit integers and doubles, ArduPilot's 32-bit ones (LUA_32BITS). The uint32_t_ud
clock values wrap as on the board; what float32 does to the controller is measured separately
(docs/onboard-lua.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

#: binding -> parameter names as docs.lua declares them; a trailing "?" marks an optional parameter and
#: "..." a variable tail. "obj:method" for methods of a singleton or userdata, "name" for a global function.
BINDINGS: dict[str, tuple[str, ...]] = {
    "millis": (),
    "micros": (),
    "uint32_t_ud:toint": (),
    "uint32_t_ud:tofloat": (),
    "Parameter": ("name?",),
    "Parameter_ud:get": (),
    "param:add_table": ("table_key", "prefix", "num_params"),
    "param:add_param": ("table_key", "param_num", "name", "default_value"),
    "param:get": ("name",),
    "logger:write": ("name", "labels", "format", "units?", "multipliers?", "data1", "..."),
    "gcs:send_text": ("severity", "text"),
    "gcs:last_seen": (),
    "gcs:send_named_float": ("name", "value"),
    "arming:is_armed": (),
    "motors:get_spool_state": (),
    "vehicle:get_mode": (),
    "vehicle:has_ekf_failsafed": (),
    "battery:has_failsafed": (),
    "ahrs:get_quaternion": (),
    "ahrs:get_gyro": (),
    "Quaternion_ud:q1": ("value?",),
    "Quaternion_ud:q2": ("value?",),
    "Quaternion_ud:q3": ("value?",),
    "Quaternion_ud:q4": ("value?",),
    "Vector3f_ud:x": ("value?",),
    "Vector3f_ud:y": ("value?",),
    "Vector3f_ud:z": ("value?",),
    "rc:get_pwm": ("chan_num",),
    "rc:has_valid_input": (),
    "SRV_Channels:set_output_pwm_chan_timeout": ("chan", "pwm", "timeout_ms"),
    "mavlink:init": ("num_rx_msgid", "msg_queue_length"),
    "mavlink:register_rx_msgid": ("msg_id",),
    "mavlink:receive_chan": (),
    "mavlink:send_chan": ("chan", "msgid", "message"),
}

#: parameters ArduPilot's generated bindings read with luaL_checkinteger (a float must be integral)
_INTEGER_ARGS = {"table_key", "num_params", "param_num", "severity", "chan_num", "chan", "pwm", "timeout_ms",
                 "num_rx_msgid", "msg_queue_length", "msgid"}


def arity(binding: str) -> tuple[int, int | None]:
    """(minimum, maximum or None for a variable tail) argument count of a binding, self excluded."""
    params = BINDINGS[binding]
    required = sum(1 for p in params if not p.endswith("?") and p != "...")
    return required, (None if "..." in params else len(params))


def _checks_lua() -> str:
    """Lua: CHECK[binding] = {min, max, {integer arg positions}}."""
    rows = []
    for name, params in BINDINGS.items():
        lo, hi = arity(name)
        ints = [str(i + 1) for i, p in enumerate(params) if p.rstrip("?") in _INTEGER_ARGS]
        rows.append(f'["{name}"] = {{ {lo}, {-1 if hi is None else hi}, {{ {", ".join(ints)} }} }},')
    return "local CHECK = {\n" + "\n".join(rows) + "\n}\n"


# The emulated bindings, in Lua so that a call costs what a call costs (no Python round trip per binding).
_PRELUDE = r"""
local emu, CHECK = ...
local U32 = 4294967296

local function check(name, ...)
  local spec = CHECK[name]
  local n = select('#', ...)
  if n < spec[1] or (spec[2] >= 0 and n > spec[2]) then
    error(string.format("%s: %d argument(s), docs.lua has %d..%s", name, n, spec[1],
      spec[2] < 0 and "n" or tostring(spec[2])), 3)
  end
  for _, i in ipairs(spec[3]) do -- no table of the arguments: the check must not add to the heap it measures
    local v = i <= n and (select(i, ...)) or nil
    if v ~= nil and math.tointeger(v) == nil then
      error(string.format("%s: bad argument #%d (number has no integer representation)", name, i), 3)
    end
  end
  emu.calls[name] = (emu.calls[name] or 0) + 1
end

-- uint32_t_ud: a boxed unsigned 32-bit integer; arithmetic wraps, comparisons are unsigned
local U = {}
U.__index = U
local function u32(v) return setmetatable({ v = math.tointeger(v) % U32 }, U) end
local function raw(x) if getmetatable(x) == U then return x.v end return math.tointeger(x) % U32 end
U.__add = function(a, b) return u32(raw(a) + raw(b)) end
U.__sub = function(a, b) return u32(raw(a) - raw(b)) end
U.__lt = function(a, b) return raw(a) < raw(b) end
U.__le = function(a, b) return raw(a) <= raw(b) end
U.__eq = function(a, b) return raw(a) == raw(b) end
U.__tostring = function(a) return tostring(a.v) end
function U:toint() check("uint32_t_ud:toint") -- ArduPilot's 32-bit lua_Integer: the signed view
  if self.v >= 2147483648 then return self.v - U32 end
  return self.v
end
function U:tofloat() check("uint32_t_ud:tofloat") return self.v + 0.0 end

local env = {}
env.millis = function(...) check("millis", ...) return u32(emu.now_ms) end
env.micros = function(...) check("micros", ...) return u32(emu.now_us) end

-- parameters: emu.params is the board's store (name -> number)
local PU = {}
PU.__index = PU
function PU:get(...) check("Parameter_ud:get", ...) return emu.params[self.name] end
env.Parameter = function(...)
  check("Parameter", ...)
  local name = ...
  if name ~= nil and emu.params[name] == nil then error("No parameter: " .. tostring(name), 2) end
  return setmetatable({ name = name }, PU)
end
local tables = {}
env.param = {
  add_table = function(self, ...)
    check("param:add_table", ...)
    local key, prefix, n = ...
    if key < 0 or key > 200 or n < 1 or n > 63 then return false end
    if tables[key] and (tables[key].prefix ~= prefix or tables[key].n ~= n) then return false end
    tables[key] = { prefix = prefix, n = n }
    return true
  end,
  add_param = function(self, ...)
    check("param:add_param", ...)
    local key, num, name, default = ...
    local t = tables[key]
    if t == nil or num < 1 or num > t.n then return false end
    local full = t.prefix .. name
    if #full > 16 then return false end
    if emu.params[full] == nil then emu.params[full] = default end -- a saved value is kept
    return true
  end,
  get = function(self, ...) check("param:get", ...) return emu.params[...] end,
}

env.logger = {
  write = function(self, ...)
    check("logger:write", ...)
    local args = { ... }
    local name, labels, fmt = args[1], args[2], args[3]
    if #name > 4 then error("Name must be 4 or less chars long", 2) end
    if #labels >= 58 then error("labels must be less than 58 chars long", 2) end
    if #fmt >= 15 then error("format must be less than 15 chars long", 2) end
    local commas = 1
    for _ in labels:gmatch(",") do commas = commas + 1 end
    if commas ~= #fmt then error("label does not match format", 2) end
    local n = select('#', ...)
    local first
    if n - 5 == #fmt then first = 6 elseif n - 3 == #fmt then first = 4
    else error("format does not match No. of arguments", 2) end
    local row = { name = name, labels = labels, format = fmt, time_us = emu.now_us }
    if first == 6 then row.units, row.mults = args[4], args[5] end
    for i = first, n do
      local v, c = args[i], fmt:sub(i - first + 1, i - first + 1)
      if type(v) ~= "number" then
        error("logger:write: field " .. (i - first + 1) .. " is not a number", 2)
      end
      if (c == "B" or c == "I" or c == "i" or c == "H" or c == "h") and math.tointeger(v) == nil then
        error("logger:write: field " .. (i - first + 1) .. " must be an integer", 2)
      end
      row[#row + 1] = v
    end
    emu.log[#emu.log + 1] = row
  end,
}

env.gcs = {
  send_text = function(self, ...)
    check("gcs:send_text", ...)
    local sev, text = ...
    emu.texts[#emu.texts + 1] = { severity = sev, text = tostring(text), time_ms = emu.now_ms }
  end,
  last_seen = function(self, ...) check("gcs:last_seen", ...) return u32(emu.gcs_last_seen_ms) end,
  send_named_float = function(self, ...)
    check("gcs:send_named_float", ...)
    local name, value = ...
    emu.named[#emu.named + 1] = { name = name, value = value, time_ms = emu.now_ms }
  end,
}
env.arming = { is_armed = function(self, ...) check("arming:is_armed", ...) return emu.armed end }
env.motors = {
  -- AP_Motors::SpoolState: GROUND_IDLE (1) when armed, SHUT_DOWN (0) when not, unless emu.spool_state says
  get_spool_state = function(self, ...)
    check("motors:get_spool_state", ...)
    if emu.spool_state ~= nil then return emu.spool_state end
    return emu.armed and 1 or 0
  end,
}
env.vehicle = {
  get_mode = function(self, ...) check("vehicle:get_mode", ...) return emu.mode end,
  has_ekf_failsafed = function(self, ...) check("vehicle:has_ekf_failsafed", ...) return emu.ekf_failsafe end,
}
env.battery = {
  has_failsafed = function(self, ...) check("battery:has_failsafed", ...) return emu.battery_failsafe end,
}

local Q = {}
Q.__index = Q
for i = 1, 4 do
  Q["q" .. i] = function(self, ...) check("Quaternion_ud:q" .. i, ...) return self[i] end
end
local V3 = {}
V3.__index = V3
V3.x = function(self, ...) check("Vector3f_ud:x", ...) return self[1] end
V3.y = function(self, ...) check("Vector3f_ud:y", ...) return self[2] end
V3.z = function(self, ...) check("Vector3f_ud:z", ...) return self[3] end
env.ahrs = {
  get_quaternion = function(self, ...)
    check("ahrs:get_quaternion", ...)
    local q = emu.quat -- scalar-first w x y z, as ArduPilot's q1..q4
    if q == nil then return nil end
    return setmetatable({ q[1], q[2], q[3], q[4] }, Q)
  end,
  get_gyro = function(self, ...)
    check("ahrs:get_gyro", ...)
    local g = emu.gyro
    return setmetatable({ g[1], g[2], g[3] }, V3)
  end,
}
env.rc = {
  get_pwm = function(self, ...) check("rc:get_pwm", ...) return emu.rc[...] end,
  has_valid_input = function(self, ...) check("rc:has_valid_input", ...) return emu.rc_valid end,
}
env.SRV_Channels = {
  set_output_pwm_chan_timeout = function(self, ...)
    check("SRV_Channels:set_output_pwm_chan_timeout", ...)
    local chan, pwm, timeout = ...
    -- ArduPilot rounds the timeout up to whole main loops: any timeout > 0 holds for at least one
    emu.overrides[chan] = { pwm = pwm, set_ms = emu.now_ms, timeout_ms = timeout }
  end,
}
if emu.has_mavlink then
  env.mavlink = {
    init = function(self, ...) check("mavlink:init", ...) emu.mav_init = { ... } end,
    register_rx_msgid = function(self, ...)
      check("mavlink:register_rx_msgid", ...)
      if emu.mav_init == nil then error("mavlink:init not called", 2) end
      emu.rx_ids[...] = true
      return true
    end,
    receive_chan = function(self, ...)
      check("mavlink:receive_chan", ...)
      local q = emu.rx_queue
      if #q == 0 then return nil end
      local m = table.remove(q, 1)
      return m[1], m[2], u32(m[3])
    end,
    send_chan = function(self, ...)
      check("mavlink:send_chan", ...)
      local chan, msgid, payload = ...
      emu.tx[#emu.tx + 1] = { chan = chan, msgid = msgid, payload = payload }
      return true
    end,
  }
end
for _, lib in ipairs({ "math", "table", "string", "utf8" }) do env[lib] = _G[lib] end
for _, f in ipairs({ "assert", "error", "ipairs", "pairs", "pcall", "select", "tonumber", "tostring", "type",
                     "next", "rawget", "rawset", "rawequal", "setmetatable", "getmetatable", "xpcall" }) do
  env[f] = _G[f]
end
env._G = env
return env
"""


@dataclass
class ScriptResult:
    """What one run of the script's scheduled function returned."""

    alive: bool
    period_ms: int | None
    error: str | None = None


class LuaBoard:
    """One ArduPilot scripting VM with the emulated bindings and one loaded script."""

    def __init__(self, source: str, *, params: dict[str, float] | None = None, has_mavlink: bool = True,
                 max_memory: int | None = None, chunk_name: str = "benchtool_etc.lua") -> None:
        from lupa import lua53  # optional dependency: the 'lua' extra

        self.runtime = lua53.LuaRuntime(unpack_returned_tuples=True, register_eval=False, encoding="latin-1",
                                        max_memory=max_memory)
        lua = self.runtime
        self.emu = lua.table_from({
            "now_ms": 0, "now_us": 0, "gcs_last_seen_ms": 0, "armed": False, "mode": 0,
            "ekf_failsafe": False, "battery_failsafe": False, "rc_valid": False, "has_mavlink": has_mavlink,
        })
        for name in ("calls", "log", "texts", "named", "rc", "overrides", "rx_ids", "rx_queue", "tx"):
            self.emu[name] = lua.table()
        self.emu["params"] = lua.table_from(params or {})
        self.emu["quat"] = lua.table_from([1.0, 0.0, 0.0, 0.0])
        self.emu["gyro"] = lua.table_from([0.0, 0.0, 0.0])
        checks = lua.execute(_checks_lua() + "return CHECK")
        self.env = lua.execute(_PRELUDE, self.emu, checks)
        self._load = lua.eval("function(src, name, env) return load(src, '=' .. name, 't', env) end")
        self._call = lua.eval(
            "function(f) local r = table.pack(pcall(f)) return r.n, r[1], r[2], r[3] end")
        chunk = self._load(source, chunk_name, self.env)
        if isinstance(chunk, tuple):  # nil, message
            raise ValueError(f"{chunk_name}: does not load: {chunk[1]}")
        self.fn: object | None = chunk
        self.chunk_name = chunk_name
        self.last: ScriptResult | None = None
        self.instructions: list[int] = []  # per run, when counting

    # --- running ---------------------------------------------------------------------------------
    def run(self) -> ScriptResult:
        """Run the script's scheduled function once (the first call runs the chunk), as lua_scripts does:
        (function, delay) reschedules it, nothing ends it, an error ends it."""
        if self.fn is None:
            return ScriptResult(False, None, self.last.error if self.last else None)
        n, ok, fn, period = self._call(self.fn)
        if not ok:
            self.fn = None
            self.last = ScriptResult(False, None, str(fn))
        elif n >= 3 and fn is not None and period is not None:
            self.fn = fn
            self.last = ScriptResult(True, int(period))
        else:
            self.fn = None
            self.last = ScriptResult(False, None)
        return self.last

    def count_instructions(self, run: Callable[[], object]) -> int:
        """VM instructions executed by `run` (a count hook, as ArduPilot's SCR_VM_I_COUNT budget counts)."""
        # only the script's own instructions: the emulated bindings are Lua here but C on the board,
        # where each costs the one CALL instruction the script executes
        hook = self.runtime.eval(
            "function(f, src) local n = 0; local getinfo = debug.getinfo; "
            "debug.sethook(function() if getinfo(2, 'S').source == src then n = n + 1 end end, '', 1); "
            "f(); debug.sethook(); return n end")
        return int(hook(run, "=" + self.chunk_name))

    # --- state the bindings answer ---------------------------------------------------------------
    def set_time_us(self, t_us: int) -> None:
        self.emu.now_us = int(t_us) % (1 << 32)
        self.emu.now_ms = (int(t_us) // 1000) % (1 << 32)

    def set_attitude(self, quat_wxyz: tuple[float, float, float, float] | None,
                     gyro: tuple[float, float, float]) -> None:
        q = self.emu.quat
        if quat_wxyz is None:
            self.emu.quat = None
        else:
            if q is None:
                q = self.emu.quat = self.runtime.table()
            q[1], q[2], q[3], q[4] = (float(v) for v in quat_wxyz)
        g = self.emu.gyro
        g[1], g[2], g[3] = (float(v) for v in gyro)

    def set_rc(self, channels: dict[int, int], valid: bool) -> None:
        rc = self.emu.rc
        for ch in range(1, 9):
            rc[ch] = channels.get(ch)
        self.emu.rc_valid = bool(valid)

    def push_mavlink(self, raw: bytes, chan: int = 0) -> bool:
        """Queue a received message (mavlink_message_t bytes) if the script registered its id."""
        msgid = int.from_bytes(raw[9:12], "little")
        if not self.emu.rx_ids[msgid]:
            return False
        q = self.emu.rx_queue
        if len(q) >= 10:  # the queue length the script asked for; ArduPilot drops when full
            return False
        q[len(q) + 1] = self.runtime.table_from([raw, chan, int(self.emu.now_ms)])
        return True

    # --- what the script did ---------------------------------------------------------------------
    def active_overrides(self) -> dict[int, int]:
        """Servo channel (0-based) -> PWM of the overrides still in force at the current time."""
        out = {}
        now = int(self.emu.now_ms)
        for chan, o in self.emu.overrides.items():
            if o.timeout_ms > 0 and now - int(o.set_ms) < int(o.timeout_ms):
                out[int(chan)] = int(o.pwm)
        return out

    def take(self, name: str) -> list:
        """Drain one of the script's output lists (log, texts, named, tx) as Python values."""
        t = self.emu[name]
        items = [dict(t[i].items()) if hasattr(t[i], "items") else t[i] for i in range(1, len(t) + 1)]
        self.emu[name] = self.runtime.table()
        return items

    def calls(self) -> dict[str, int]:
        return {str(k): int(v) for k, v in self.emu.calls.items()}


def mavlink_message_t(msg) -> bytes:
    """The bytes ArduPilot hands a script for a received pymavlink message: mavlink_message_t's checksum,
    header fields and msgid, then the payload zero-filled to its full length (MAVLink 2 trims zeros)."""
    buf = bytes(msg.get_msgbuf())
    if buf[0] != 0xFD:
        raise ValueError("not a MAVLink 2 frame")
    length = buf[1]
    payload = buf[10:10 + length]
    crc = buf[10 + length:12 + length]
    full = msg.unpacker.size
    return crc + buf[:10] + payload + b"\0" * (full - len(payload))
