"""The shipped on-board script in a real Lua 5.3 VM (lupa) with the emulated ArduPilot bindings."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("lupa.lua53", reason="lupa (the 'lua' extra) is not installed")

from benchtool.firmware.script import render_script  # noqa: E402
from benchtool.plant.lua_bindings import LuaBoard  # noqa: E402
from benchtool.protocols import board_contract as bc  # noqa: E402


@pytest.fixture(scope="session")
def docs_lua(shared: Path) -> Path:
    path = shared / "ardupilot" / "docs.lua"
    if not path.is_file():
        pytest.skip("shared/ardupilot/docs.lua not present")
    return path


def board_params(**changes: float) -> dict[str, float]:
    params = {p.name: float(p.default) for p in bc.ALL_PARAMS}
    params["SYSID_MYGCS"] = 255.0
    params.update(changes)
    return params


class Bench:
    """A LuaBoard with the script loaded, a 50 Hz clock the test advances, a host that is alive."""

    def __init__(self, variant: str = "corrected", **params: float) -> None:
        self.board = LuaBoard(render_script(variant), params=board_params(**params))
        self.t_us = 1_000_000
        self.board.set_time_us(self.t_us)
        first = self.board.run()
        assert first.alive, first.error
        self.period_ms = first.period_ms

    @property
    def emu(self):
        return self.board.emu

    def step(self, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0, 0.0, 0.0), host_alive: bool = True):
        self.t_us += self.period_ms * 1000
        self.board.set_time_us(self.t_us)
        if host_alive:
            self.emu.gcs_last_seen_ms = self.emu.now_ms
        self.board.set_attitude(quat, gyro)
        return self.board.run()

    def arm(self) -> None:
        self.emu.params["ETC_ENABLE"] = 1
        self.emu.armed = True


@pytest.fixture
def bench():
    return Bench
