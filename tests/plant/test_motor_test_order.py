"""The plant's motor test numbers motors as ArduCopter does: by test order for FRAME_CLASS/FRAME_TYPE.

ArduCopter's motor_test.cpp hands param 1 to output_test_seq, which spins the output whose add_motor testing
order matches, and never reads param 6; only the motor under test is written (checked on its SITL:
tests/sitl/test_sitl_bench.py). In-process: the real Board on its scheduler, no sockets.
"""

from __future__ import annotations

import pytest

from benchtool.protocols import motor_order

from .test_gcs_failsafe import Bench, M, gcs


def _motor_test(c: M.MAVLink, motor: int, pwm: float = 1400, timeout_s: float = 30.0, count: int = 1,
                order: int = M.MOTOR_TEST_ORDER_DEFAULT):
    return c.command_long_encode(1, 1, M.MAV_CMD_DO_MOTOR_TEST, 0, motor, M.MOTOR_TEST_THROTTLE_PWM, pwm,
                                 timeout_s, count, order, 0)


def _output_rows(b: Bench) -> list[list[int]]:
    return [r["pwm_us"][:4] for r in b.rec.rows if r["kind"] == "outputs"]


@pytest.mark.parametrize("order", [M.MOTOR_TEST_ORDER_DEFAULT, M.MOTOR_TEST_ORDER_SEQUENCE,
                                   M.MOTOR_TEST_ORDER_BOARD])
def test_quad_x_test_order_whatever_param_6_says(order):
    """Quad X (the default frame): A-D = outputs 1, 4, 2, 3, as on ArduCopter, for every param 6."""
    for motor, output in ((1, 1), (2, 4), (3, 2), (4, 3)):
        b = Bench()
        host = gcs()
        b.send(1, host, _motor_test(host, motor, order=order))
        b.run_to(0.1)
        want = [1000] * 4
        want[output - 1] = 1400
        assert b.motor_outputs() == want, (motor, order)


def test_the_frame_type_sets_the_numbering():
    """FRAME_TYPE 14 (CW_X) numbers outputs in order; PLUS (0) has test motor A (front) on output 3."""
    for frame_type, motor, output in ((14, 2, 2), (0, 1, 3), (0, 2, 1), (13, 2, 4), (12, 1, 2)):
        b = Bench()
        b.board.params["FRAME_TYPE"] = float(frame_type)
        host = gcs()
        b.send(1, host, _motor_test(host, motor))
        b.run_to(0.1)
        assert b.motor_outputs()[output - 1] == 1400, (frame_type, motor)
        assert sorted(b.motor_outputs()) == [1000, 1000, 1000, 1400]
        assert motor_order.outputs_of_test(1, frame_type, motor) == (output,)


def test_switching_motors_leaves_the_previous_one_running_as_arducopter_does():
    """output_test_seq writes only the motor under test: a command for motor B while A runs leaves A where
    it was; a pulse outside 800-2200 us ends the test with every output at minimum."""
    b = Bench()
    host = gcs()
    b.send(1, host, _motor_test(host, 1, 1400))
    b.run_to(0.1)
    b.send(1, host, _motor_test(host, 2, 1300))
    b.run_to(0.2)
    assert b.motor_outputs() == [1400, 1000, 1000, 1300]
    b.send(1, host, _motor_test(host, 2, 1000))  # B to minimum: A still runs
    b.run_to(0.3)
    assert b.motor_outputs() == [1400, 1000, 1000, 1000]
    b.send(1, host, _motor_test(host, 1, 0))  # out of range: the test ends
    b.run_to(0.4)
    assert b.motor_outputs() == [1000] * 4 and b.board.motor_test is None


def test_a_multi_motor_test_walks_the_test_order():
    """p5 = 4 from A: A, pause, B, pause, C, pause, D (outputs 1, 4, 2, 3), half the timeout at minimum."""
    b = Bench()
    host = gcs()
    b.send(1, host, _motor_test(host, 1, 1250, timeout_s=1.0, count=4))
    b.run_to(6.0)
    driven = [next(i + 1 for i, p in enumerate(row) if p == 1250) for row in _output_rows(b) if 1250 in row]
    assert driven == [1, 4, 2, 3]
    assert b.motor_outputs() == [1000] * 4 and b.board.motor_test is None


def test_a_number_the_frame_lacks_is_accepted_and_spins_nothing():
    """As ArduCopter (seen on SITL: motor 9 of a quad is ACCEPTED): motor 5 of a quad spins nothing until
    its timeout, and the test then ends as any other."""
    b = Bench()
    host = gcs()
    b.send(1, host, _motor_test(host, 5, timeout_s=1.0))
    b.run_to(0.5)
    assert b.acks(M.MAV_CMD_DO_MOTOR_TEST) == [M.MAV_RESULT_ACCEPTED]
    assert b.motor_outputs() == [1000] * 4 and b.board.motor_test is not None
    b.run_to(1.5)
    assert b.motor_outputs() == [1000] * 4 and b.board.motor_test is None


def test_the_table_is_a_permutation_of_the_four_outputs_for_every_frame_type():
    for frame_type, (name, orders) in motor_order.QUAD_TEST_ORDER.items():
        assert sorted(orders) == [1, 2, 3, 4], name
        for output in range(1, 5):
            n = motor_order.order_of_output(1, frame_type, output)
            assert motor_order.outputs_of_test(1, frame_type, n) == (output,)
    target = motor_order.motor_test_target(1, 1, 2)
    assert (target.letter, target.frame, target.output) == ("B", "QUAD/X", 4)
    assert motor_order.motor_test_target(None, None, 2).output is None
    assert motor_order.motor_test_target(2, 1, 1).outputs == ()  # a hexa: not the stand's four outputs


def test_a_number_beyond_a_known_frame_is_named_and_an_unknown_frame_is_not_judged():
    assert motor_order.motor_test_target(1, 1, 5).missing() == (
        "motor 5: QUAD/X has motor-test numbers 1-4 (A-D), no motor 5")
    assert motor_order.motor_test_target(1, 1, 4).missing() is None
    assert motor_order.motor_test_target(1, 7, 5).missing() is None  # FRAME_TYPE 7: not in the table
    assert motor_order.motor_test_target(None, None, 5).missing() is None  # the board does not say
