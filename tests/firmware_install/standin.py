"""A stand-in for the on-board script's Python API (`benchtool.firmware.script`), for the install tests:
its API, not its Lua."""

from __future__ import annotations

import types

#: Just enough Lua for the plant to recognise benchtool's script: the ETC_ parameter table it declares.
STANDIN_LUA = (
    "-- stand-in for benchtool's on-board script (tests only)\n"
    "local PARAM_TABLE_KEY = 42\n"
    'assert(param:add_table(PARAM_TABLE_KEY, "ETC_", 40), "ETC_ table")\n'
    + "".join(f"-- line {i:05d} of padding, so the upload takes many MAVFTP blocks\n" for i in range(300))
)


def standin_module() -> types.ModuleType:
    fake = types.ModuleType("benchtool.firmware.script")
    fake.SCRIPT_NAME = "benchtool_etc.lua"
    fake.HEAP_BYTES = 100 * 1024
    fake.render_script = lambda **kw: STANDIN_LUA  # noqa: ARG005
    fake.etc_defaults_parm = lambda: "ETC_RULE 0\nETC_ALPHA 0.1\n"
    return fake
