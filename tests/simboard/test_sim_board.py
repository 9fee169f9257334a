"""The SimBoard's own waits: each timeout of the driver runs on the bench's clock, the same every time."""

from __future__ import annotations

import pytest

from benchtool.devices.board import BoardError, NoHeartbeat, ParamError
from benchtool.simboard import SimBench


def test_no_heartbeat_after_the_timeout_of_bench_time():
    bench = SimBench(faults=["link-drop@0"])
    with pytest.raises(NoHeartbeat, match="no heartbeat from sim:benchtool-plant within 3 s"):
        bench.board.connect(heartbeat_timeout_s=3.0)
    assert bench.t == pytest.approx(3.0, abs=1e-9)


def test_an_unanswered_parameter_times_out_the_same_way_every_time():
    spent = []
    for _ in range(2):
        bench = SimBench()
        bench.board.connect()
        t0 = bench.t
        with pytest.raises(ParamError):
            bench.board.get_param("NO_SUCH_PARAM", timeout_s=1.5, retries=3)  # 3 rounds of 0.5 s
        spent.append(bench.t - t0)
    assert spent[0] == spent[1] == pytest.approx(1.5, abs=1e-9)


def test_board_time_stalls_on_a_dropped_link():
    bench = SimBench(faults=["link-drop@1+5"])
    board = bench.board
    board.connect()
    with pytest.raises(BoardError, match="board time stalled at 0.98"):
        board.wait_board_time(2.0, stall_timeout_s=0.5)
    assert bench.t == pytest.approx(0.98 + 0.5, abs=1e-9)
    # the last heartbeat came at 0 s (the one at 1 s went into the dropped link): silent since, on the bench
    assert board.heartbeat_age_wall_s == pytest.approx(bench.t, abs=1e-9)


def test_a_stop_before_the_armed_heartbeat_still_disarms_the_board():
    """The host knows the armed state from a 1 Hz heartbeat: a stop (Ctrl-C) in the second after an arm
    command must disarm a board the host does not yet know is armed. Seen on ArduCopter SITL when the disarm
    was sent only `if self.armed`: the script drove the motors 14.6 s, until the firmware's auto-disarm."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    bench = SimBench()
    board = bench.board
    board.connect()
    board.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, wait_ack=False)
    assert bench.plant.armed and not board.armed  # armed on the board, not yet in a heartbeat
    assert board.stop_motors() == []
    assert not bench.plant.armed and bench.plant.outputs[:4] == [1000] * 4
