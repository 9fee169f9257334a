"""The plant's stock-firmware board in-process, on a clock the test advances (no sockets, no wall time):
what it offers before and after the script, its reboot (silence, the clock restarting, parameters kept), and
a reboot refused while armed."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from benchtool.firmware.script import SCRIPT_NAME, render_script
from benchtool.plant import firmware as fw
from benchtool.plant.board import Board, BoardOptions
from benchtool.plant.firmware import Firmware, FirmwareOptions
from benchtool.plant.onboard import Onboard
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth


class Bench:
    """A plant board, what it sent (parsed), and a ground station's encoder."""

    def __init__(self, options: FirmwareOptions) -> None:
        self.sched = Scheduler()
        self.out = bytearray()
        physics = Physics(load_truth(None, seed=0), dt_s=0.001, seed=0)
        self.board = Board(physics, self.sched, self.out.extend, Recorder(None), BoardOptions())
        self.board.onboard = Onboard(self.board.params)
        self.board.firmware = Firmware(self.board, options)
        self.board.start()
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True

    def run_to(self, t: float) -> list:
        """Every event up to board time t; the messages the board sent meanwhile."""
        while (ev := self.sched.pop_due(t)) is not None:
            self.board.t = ev[0]
            ev[1](ev[0])
        self.board.t = t
        return self.take()

    def take(self) -> list:
        msgs = self.parser.parse_buffer(bytes(self.out)) or []
        self.out.clear()
        return msgs

    def send(self, msg) -> list:
        self.board.on_data(1, msg.pack(self.gcs))
        return self.take()

    def param_names(self) -> set[str]:
        return {m.param_id for m in self.send(self.gcs.param_request_list_encode(1, 1))
                if m.get_type() == "PARAM_VALUE"}

    def command(self, cmd: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        sent = self.send(self.gcs.command_long_encode(1, 1, cmd, 0, *p))
        acks = [m for m in sent if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1
        return acks[0].result


def test_stock_board_before_and_after_the_script_and_its_reboot():
    b = Bench(FirmwareOptions(stock=True))
    b.run_to(5.0)
    names = b.param_names()
    assert {"SCR_ENABLE", "SCR_HEAP_SIZE", "MOT_PWM_MIN"} <= names
    assert not any(n.startswith("ETC_") for n in names)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED  # no controller without it
    b.board.firmware.fs.dirs.add(fw.SCRIPTS_DIR)
    b.board.firmware.fs.files[f"{fw.SCRIPTS_DIR}/{SCRIPT_NAME}"] = bytearray(render_script().encode())
    b.send(b.gcs.param_set_encode(1, 1, b"SCR_ENABLE", 1, M.MAV_PARAM_TYPE_INT32))
    assert not any(n.startswith("ETC_") for n in b.param_names())  # not before a reboot
    assert b.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == M.MAV_RESULT_ACCEPTED
    assert any(m.get_type() == "ATTITUDE" for m in b.run_to(5.0 + fw.REBOOT_DELAY_S - 0.01))  # still up
    silent = b.run_to(5.0 + fw.REBOOT_DELAY_S + fw.BOOT_S - 0.01)
    assert silent == []  # rebooting: nothing sent
    assert b.param_names() == set()  # ... and nothing read
    back = b.run_to(5.0 + fw.REBOOT_DELAY_S + fw.BOOT_S + 1.5)
    kinds = {m.get_type() for m in back}
    assert {"HEARTBEAT", "ATTITUDE", "STATUSTEXT"} <= kinds
    att = [m for m in back if m.get_type() == "ATTITUDE"]
    assert att[0].time_boot_ms < 100 and att[-1].time_boot_ms <= 1500  # the clock started again
    texts = [m.text for m in back if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("ArduCopter V4.5.0") for t in texts)
    names = b.param_names()
    assert {"ETC_ENABLE", "ETC_RULE", "ETC_LOOP_HZ", "SCR_ENABLE"} <= names  # the script's table now
    read = b.send(b.gcs.param_request_read_encode(1, 1, b"SCR_ENABLE", -1))
    got = {m.param_id: m.param_value for m in read}
    assert got == {"SCR_ENABLE": 1.0}  # kept over the reboot
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("stock", [False, True])
def test_reboot_refused_while_armed(stock):
    b = Bench(FirmwareOptions(stock=stock))
    if stock:  # a stock board arms only with the script running
        b.board.firmware.fs.files[f"{fw.SCRIPTS_DIR}/{SCRIPT_NAME}"] = bytearray(render_script().encode())
        b.board.firmware.fs.dirs.add(fw.SCRIPTS_DIR)
        b.board.params["SCR_ENABLE"] = 1
        b.board.firmware._load_scripts()
    b.run_to(1.0)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert b.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == M.MAV_RESULT_FAILED
    assert b.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 3) == M.MAV_RESULT_UNSUPPORTED  # bootloader: no
    assert any(m.get_type() == "HEARTBEAT" for m in b.run_to(5.0))  # still running


def test_a_board_without_scripting_and_an_old_one():
    b = Bench(FirmwareOptions(stock=True, scripting=False, version=(4, 3, 7)))
    names = b.param_names()
    assert "SCR_ENABLE" not in names and not any(n.startswith("ETC_") for n in names)
    assert b.board.firmware.version_word() == (4 << 24) | (3 << 16) | (7 << 8) | 255


def test_a_lua_file_without_the_etc_table_offers_nothing():
    b = Bench(FirmwareOptions(stock=True))
    b.board.firmware.fs.dirs.add(fw.SCRIPTS_DIR)
    b.board.firmware.fs.files[f"{fw.SCRIPTS_DIR}/hello.lua"] = bytearray(b'gcs:send_text(6, "hello")\n')
    b.board.params["SCR_ENABLE"] = 1
    b.board.firmware._load_scripts()
    assert b.board.firmware.script_running is None and b.board.onboard is None
