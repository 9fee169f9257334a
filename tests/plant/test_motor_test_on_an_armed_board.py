"""A motor test on an armed board, as ArduCopter 4.5 runs it (seen on its SITL, ArduCopter/motor_test.cpp):
ACCEPTED, and its end disarms the motor layer only, never the arming state. The heartbeat then says
disarmed, and a disarm is ACCEPTED and does nothing until a new motor test arms the motor layer again. A
script that reads only arming:is_armed() drives on (benchtool's did, on SITL): the script now stops on the
motors' spool state too. And a host's stop must disarm before it ends a motor test: MavlinkBoard.stop_motors
sends the disarm first. In process, on the SimBench's clock; the Lua script's own stop is
test_the_script_stops_when_a_motor_test_shuts_the_motors_down (the plant with --onboard lua)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from benchtool.simboard import SimBench

PWM_MIN = 1000


def _driving_bench() -> SimBench:
    """Armed, the controller holding a -45 deg reference: the rolling pair apart."""
    bench = SimBench(seed=3)
    board = bench.board
    board.connect()
    board.arm(force=True)
    for _ in range(40):  # 2 s of references at 20 Hz
        board.send_attitude_target(roll=math.radians(-45.0))
        board.wait_board_time(board.board_time_s + 0.05)
    assert bench.plant.armed and _driven(bench)
    return bench


def _driven(bench: SimBench) -> bool:
    return any(p > PWM_MIN + 20 for p in bench.plant.outputs[:4])


def _motor_test(board, pwm: float) -> int | None:
    return board.command_long(M.MAV_CMD_DO_MOTOR_TEST, 1, M.MOTOR_TEST_THROTTLE_PWM, pwm, 0.5, 1,
                              M.MOTOR_TEST_ORDER_SEQUENCE)


def _disarm(board) -> int | None:
    return board.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)


def test_a_motor_test_ended_on_an_armed_board_leaves_it_armed_and_its_disarm_does_nothing():
    bench = _driving_bench()
    board = bench.board
    assert _motor_test(board, 1000) == M.MAV_RESULT_ACCEPTED  # not refused while armed
    assert _motor_test(board, 0) == M.MAV_RESULT_ACCEPTED  # the end-of-test pulse: the motor layer off
    board.wait_board_time(board.board_time_s + 1.2)  # a heartbeat since
    assert not board.armed  # the heartbeat says disarmed
    assert bench.plant.armed  # the arming state did not change ...
    assert bench.plant.outputs[:4] == [PWM_MIN] * 4  # ... but the controller stopped: motors shut down
    assert _disarm(board) == M.MAV_RESULT_ACCEPTED  # accepted ...
    board.wait_board_time(board.board_time_s + 0.5)
    assert bench.plant.armed  # ... and nothing changed
    # a new motor test arms the motor layer again: the controller stays stopped (the script's stop is latched
    # until a disarm), and a disarm now takes
    assert _motor_test(board, 1000) == M.MAV_RESULT_ACCEPTED
    for _ in range(6):  # 0.3 s: within the test's 0.5 s timeout, which would shut the motor layer again
        board.send_attitude_target(roll=math.radians(-45.0))
        board.wait_board_time(board.board_time_s + 0.05)
        assert bench.plant.outputs[:4] == [PWM_MIN] * 4
    assert _disarm(board) == M.MAV_RESULT_ACCEPTED
    assert not bench.plant.armed and bench.plant.outputs[:4] == [PWM_MIN] * 4


def test_after_a_disarm_the_controller_drives_again():
    """The stop is latched until a disarm, not for ever: armed afresh, the controller drives."""
    bench = _driving_bench()
    board = bench.board
    assert _motor_test(board, 1000) == M.MAV_RESULT_ACCEPTED
    assert _motor_test(board, 0) == M.MAV_RESULT_ACCEPTED
    assert _motor_test(board, 1000) == M.MAV_RESULT_ACCEPTED  # the motor layer armed: a disarm takes
    assert _disarm(board) == M.MAV_RESULT_ACCEPTED
    board.wait_board_time(board.board_time_s + 1.2)
    assert not bench.plant.armed
    board.arm(force=True)
    for _ in range(40):
        board.send_attitude_target(roll=math.radians(-45.0))
        board.wait_board_time(board.board_time_s + 0.05)
    assert _driven(bench)


def test_the_hosts_stop_disarms_an_armed_board_in_one_round():
    """stop_motors sends the disarm before its motor-test stops: one call leaves the board disarmed with every
    output at minimum (with the disarm last, the plant, like the firmware, kept the script driving)."""
    bench = _driving_bench()
    board = bench.board
    assert board.stop_motors() == []
    assert not bench.plant.armed and bench.plant.outputs[:4] == [PWM_MIN] * 4
    board.wait_board_time(board.board_time_s + 1.2)
    assert not board.armed and bench.plant.outputs[:4] == [PWM_MIN] * 4


def test_the_hosts_stop_disarms_a_board_another_stations_motor_test_left_half_disarmed():
    """Another station's motor test ended on the armed board: the arming state is armed, the motor layer off,
    and a disarm does nothing. The host's stop disarms amid its own motor tests, which arm the motor layer
    again, so the board ends disarmed (with the disarms only first and last it stayed armed)."""
    bench = _driving_bench()
    board = bench.board
    assert _motor_test(board, 1000) == M.MAV_RESULT_ACCEPTED
    assert _motor_test(board, 0) == M.MAV_RESULT_ACCEPTED  # its end: half disarmed
    assert bench.plant.armed and bench.plant.motors_off_while_armed
    assert board.stop_motors() == []
    board.wait_board_time(board.board_time_s + 1.2)
    assert not bench.plant.armed and not bench.plant.motors_off_while_armed
    assert bench.plant.outputs[:4] == [PWM_MIN] * 4 and bench.plant.motor_test is None
