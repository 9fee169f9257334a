"""The script calls only what ArduPilot's binding documentation (docs.lua) has, with its arities."""

from __future__ import annotations

import re
from collections import defaultdict

import pytest

from benchtool.firmware.script import render_script
from benchtool.plant.lua_bindings import BINDINGS, LuaBoard, arity

#: the singletons and global functions ArduPilot gives a script (the names the script may call on)
SINGLETONS = ("param", "logger", "gcs", "arming", "vehicle", "battery", "ahrs", "rc", "SRV_Channels",
              "motors", "mavlink")
GLOBAL_FUNCTIONS = ("millis", "micros", "Parameter", "uint32_t")


def parse_docs(text: str) -> dict[str, list[tuple[int, int | None]]]:
    """binding -> every (required, total or None for varargs) argument count docs.lua declares for it."""
    out: dict[str, list[tuple[int, int | None]]] = defaultdict(list)
    optional: set[str] = set()
    for line in text.splitlines():
        m = re.match(r"---@param\s+(\w+)(\??)", line)
        if m:
            if m.group(2):
                optional.add(m.group(1))
            continue
        m = re.match(r"function\s+([\w.:]+)\((.*?)\)\s*end", line)
        if m:
            names = [a.strip() for a in m.group(2).split(",") if a.strip()]
            total = None if "..." in names else len(names)
            required = sum(1 for a in names if a != "..." and a not in optional)
            out[m.group(1)].append((required, total))
            optional = set()
        elif not line.startswith("--"):
            optional = set()
    return dict(out)


def allowed(decls: list[tuple[int, int | None]], n: int) -> bool:
    return any(lo <= n and (hi is None or n <= hi) for lo, hi in decls)


def _args(text: str, start: int) -> int:
    """Number of top-level arguments of the call whose '(' is at text[start]."""
    depth, i, commas, empty = 0, start, 0, True
    while True:
        c = text[i]
        if c in "([{":
            depth += 1
        elif c in ")]}":
            depth -= 1
            if depth == 0:
                return 0 if empty else commas + 1
        elif c == "," and depth == 1:
            commas += 1
        elif depth >= 1 and not c.isspace():
            empty = False
        i += 1


def _code(src: str) -> str:
    """The script without comments and string literals (so that neither can look like a call)."""
    src = re.sub(r'"(?:\\.|[^"\\])*"', '""', src)
    return re.sub(r"--[^\n]*", "", src)


def script_calls(src: str) -> list[tuple[str, int]]:
    """(binding, argument count) of every call on a singleton, a global binding function, or a userdata."""
    code = _code(src)
    calls = []
    for m in re.finditer(r"\b(\w+):(\w+)\s*\(", code):
        obj, method = m.group(1), m.group(2)
        calls.append((f"{obj}:{method}" if obj in SINGLETONS else f"?:{method}", _args(code, m.end() - 1)))
    for m in re.finditer(r"(?<![\w.:])(\w+)\s*\(", code):
        if m.group(1) in GLOBAL_FUNCTIONS:
            calls.append((m.group(1), _args(code, m.end() - 1)))
    for m in re.finditer(r"\b(\w+)\.(\w+)\b", code):
        if m.group(1) in SINGLETONS:  # feature tests such as `mavlink.send_chan`
            calls.append((f"{m.group(1)}:{m.group(2)}", -1))
    return calls


def check(src: str, docs: dict[str, list[tuple[int, int | None]]]) -> list[str]:
    methods_of_userdata = defaultdict(list)
    for name, decls in docs.items():
        if ":" in name and name.split(":")[0].endswith("_ud"):
            methods_of_userdata[name.split(":")[1]].extend(decls)
    problems = []
    for name, n in script_calls(src):
        decls = methods_of_userdata.get(name[2:]) if name.startswith("?:") else docs.get(name)
        if not decls:
            problems.append(f"{name}: not in docs.lua")
        elif n >= 0 and not allowed(decls, n):
            problems.append(f"{name}: called with {n} argument(s), docs.lua declares {decls}")
    return problems


@pytest.fixture(scope="module")
def docs(docs_lua):
    return parse_docs(docs_lua.read_text(encoding="utf-8"))


@pytest.mark.parametrize("variant", ["corrected", "thesis"])
def test_script_calls_only_documented_bindings(docs, variant):
    src = render_script(variant)
    calls = script_calls(src)
    assert len(calls) > 30  # the scan sees the calls (a broken regex must not pass vacuously)
    assert check(src, docs) == []


def test_check_catches_an_undocumented_binding_and_a_wrong_arity(docs):
    src = render_script()
    bad = src.replace("ahrs:get_gyro()", "ahrs:get_gyro_filtered()")
    assert any("get_gyro_filtered" in p for p in check(bad, docs))
    bad = src.replace("rc:get_pwm(1)", "rc:get_pwm(1, 2)")
    assert any("rc:get_pwm: called with 2" in p for p in check(bad, docs))
    bad = src.replace("millis()", "millis(1)")
    assert any(p.startswith("millis") for p in check(bad, docs))


def test_emulated_bindings_have_docs_signatures(docs):
    """Every emulated binding exists in docs.lua and accepts exactly the counts docs.lua allows."""
    for name in BINDINGS:
        key = name
        assert key in docs, f"{name}: emulated but not in docs.lua"
        lo, hi = arity(name)
        top = hi if hi is not None else lo + 3
        for n in range(0, top + 2):
            emulated = lo <= n and (hi is None or n <= hi)
            assert emulated == allowed(docs[key], n), f"{name} with {n} argument(s)"


def test_emulation_refuses_wrong_arity_and_float_where_integer():
    board = LuaBoard("return function() return nil end, 0")
    call = board.runtime.eval("function(env, code) return pcall(load(code, 'x', 't', env)) end")
    ok, err = call(board.env, "return rc:get_pwm()")
    assert not ok and "rc:get_pwm: 0 argument(s)" in err
    ok, err = call(board.env, "SRV_Channels:set_output_pwm_chan_timeout(0, 1350.5, 40)")
    assert not ok and "no integer representation" in err
    assert call(board.env, "SRV_Channels:set_output_pwm_chan_timeout(0, 1350.0, 40)") is True
    ok, err = call(board.env, "return os.time()")  # the sandbox has no os, as ArduPilot's
    assert not ok and "os" in err


def test_every_binding_the_script_runs_is_emulated(bench):
    """A run through engage, samples, a reference by MAVLink and a stop calls nothing outside BINDINGS."""
    b = bench()
    b.arm()
    for _ in range(5):
        assert b.step(quat=(0.99, 0.1, 0.0, 0.0), gyro=(0.2, 0.0, 0.0)).alive
    b.emu.armed = False
    assert b.step().alive
    assert set(b.board.calls()) <= set(BINDINGS)
    assert {"ahrs:get_quaternion", "ahrs:get_gyro", "SRV_Channels:set_output_pwm_chan_timeout",
            "logger:write", "mavlink:send_chan", "gcs:send_text"} <= set(b.board.calls())
