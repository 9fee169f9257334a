"""The sweep's motor is a motor-test number (ArduCopter's test order), mapped to an output by the board's
frame: in process on the SimBench (the plant numbers its motor test as ArduCopter; tests/plant and tests/sitl
check that against the firmware)."""

from __future__ import annotations

import pytest
from sweep_harness import run_sim_sweep

from benchtool.procedures.thrust_sweep import SweepConfig, plan_sweep
from benchtool.simboard import SimBench

PLAN = plan_sweep(1100, 1300, 100, dwell_s=0.5)


def test_motor_2_of_a_quad_x_is_output_4_the_stand_motor(tmp_path):
    """The stand's motor on output 4 is test motor B (2): the sweep drives it, times each step from output
    4's echo, and measures its thrust."""
    bench = SimBench(seed=2, stand_motor=4)
    run = run_sim_sweep(bench, PLAN, tmp_path, config=SweepConfig(motor=2))
    assert run.guard.reason == "completed" and run.error is None
    gain = bench.truth.motor_gain[3]
    for s in run.result["steps"]:
        assert s["settled"]
        expected = gain * bench.truth.thrust_N(s["pwm_us"] - 1000.0, s["voltage_V"])
        assert s["thrust_N"] == pytest.approx(expected, abs=1e-3)
    assert bench.board.motor_test_target(2).output == 4


def test_a_motor_the_frame_lacks_stops_before_anything_moves(tmp_path):
    """ArduCopter would accept motor 9 of a quad and spin nothing: the host reads the frame, stops first."""
    bench = SimBench(seed=2)
    run = run_sim_sweep(bench, PLAN, tmp_path, config=SweepConfig(motor=9))
    assert run.guard.reason == "motor 9: QUAD/X has motor-test numbers 1-4 (A-D), no motor 9"
    assert run.result == {} and not [r for r in run.raw.columns["pwm_us"] if float(r) > 1000]


def test_a_refused_motor_test_stops_the_sweep_naming_command_and_result(tmp_path):
    """A board that refuses the motor test stops the run at the first step with one line naming the command
    and the result: here the plant's one-controller lock, another ground station's motor test running
    (DENIED). (ArduCopter 4.5 refuses with FAILED when not landed or the safety switch is on; an armed board
    it accepts: tests/plant/test_motor_test_on_an_armed_board.py.)"""
    bench = SimBench(seed=2)
    bench.board.connect()
    bench.plant.owner = (77, 190)  # the motors belong to another ground station
    run = run_sim_sweep(bench, PLAN, tmp_path, config=SweepConfig(motor=1))
    assert run.guard.reason == "MAV_CMD_DO_MOTOR_TEST (motor 1 at 1,100 µs): DENIED"
    assert max(max(o) for _, o in run.at_stops) == 1000


def test_a_sweep_on_an_armed_board_stops_before_anything_moves(tmp_path):
    """ArduCopter accepts a motor test on an armed board, but an armed board's script holds the motors and
    the test's end leaves the board half disarmed: the sweep refuses first, in one line."""
    bench = SimBench(seed=2)
    bench.board.connect()
    bench.board.arm(force=True)
    bench.board.wait_board_time(bench.board.board_time_s + 1.1)  # the heartbeat says armed
    run = run_sim_sweep(bench, PLAN, tmp_path, config=SweepConfig(motor=1))
    assert run.guard.reason == "the board is armed: disarm it before a thrust sweep (it runs by motor test)"
    assert run.result == {}
    assert not bench.plant.armed  # and the guard's stop disarmed it
