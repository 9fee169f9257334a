"""How ArduCopter numbers the motors of MAV_CMD_DO_MOTOR_TEST: by *test order*, never by output.

ArduCopter's motor test (ArduCopter/motor_test.cpp) hands param 1 to `AP_Motors::output_test_seq`, which
spins every motor whose `testing_order` (the last argument of AP_MotorsMatrix's `add_motor`) equals it;
param 6 (MOTOR_TEST_ORDER) is never read. The test order runs clockwise from the front right on the
X-type frames, and it is what a ground station's motor test shows as the letters A, B, C, D (Mission
Planner's "Test motor A" is test number 1). A board output (servo N, SERVOn_FUNCTION = MotorN) is another
numbering: on a quad X test motor B (2) is output 4. Checked on ArduCopter SITL (V4.5.0-dev): motor 2 of
a quad X drove output 4 (tests/sitl/test_sitl_bench.py).

Both ends use this table: the plant numbers its motor test as the firmware does for its FRAME_CLASS and
FRAME_TYPE, and the host turns a test number into the output it then watches in SERVO_OUTPUT_RAW.
"""

from __future__ import annotations

from dataclasses import dataclass

#: FRAME_CLASS of a quadcopter (AP_Motors::motor_frame_class MOTOR_FRAME_QUAD); the only class with 4 outputs
FRAME_CLASS_QUAD = 1
#: FRAME_TYPE 1: MOTOR_FRAME_TYPE_X, the bench's frame (docs/sitl.md's parameter file)
FRAME_TYPE_X = 1

#: FRAME_TYPE -> (name, testing_order of outputs 1..4), copied from AP_MotorsMatrix::setup_quad_matrix
#: (the add_motor/MotorDef lines, motor_num 0..3 = outputs 1..4). Y4 and the no-yaw-torque types are left
#: out: Y4 came after the SITL build benchtool is checked against, NYT_* exist on ArduPlane only.
QUAD_TEST_ORDER: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    0: ("PLUS", (2, 4, 1, 3)),
    1: ("X", (1, 3, 4, 2)),
    2: ("V", (1, 3, 4, 2)),
    3: ("H", (1, 3, 4, 2)),
    4: ("VTAIL", (1, 3, 4, 2)),
    5: ("ATAIL", (1, 3, 4, 2)),
    6: ("PLUSREV", (2, 4, 1, 3)),
    12: ("BF_X", (2, 1, 3, 4)),
    13: ("DJI_X", (1, 4, 3, 2)),
    14: ("CW_X", (1, 2, 3, 4)),
    18: ("BF_X_REV", (2, 1, 3, 4)),
}


def frame_name(frame_class: int, frame_type: int) -> str:
    """ArduPilot's frame string ("QUAD/X"), or a plain description of a frame this table lacks."""
    if int(frame_class) == FRAME_CLASS_QUAD and int(frame_type) in QUAD_TEST_ORDER:
        return f"QUAD/{QUAD_TEST_ORDER[int(frame_type)][0]}"
    return f"FRAME_CLASS {frame_class:g} / FRAME_TYPE {frame_type:g}"


def _orders(frame_class: int, frame_type: int) -> tuple[int, ...] | None:
    if int(frame_class) != FRAME_CLASS_QUAD:
        return None
    entry = QUAD_TEST_ORDER.get(int(frame_type))
    return None if entry is None else entry[1]


def outputs_of_test(frame_class: int, frame_type: int, test_number: int) -> tuple[int, ...]:
    """The board outputs (1-based) that motor-test number `test_number` spins on this frame: as
    output_test_seq, every output whose testing order matches (none for a number beyond the frame, or a
    frame this table lacks)."""
    orders = _orders(frame_class, frame_type)
    if orders is None:
        return ()
    return tuple(i + 1 for i, order in enumerate(orders) if order == int(test_number))


def order_of_output(frame_class: int, frame_type: int, output: int) -> int | None:
    """The motor-test number of board output `output` (1-based), or None when the frame has no motor there."""
    orders = _orders(frame_class, frame_type)
    if orders is None or not 1 <= int(output) <= len(orders):
        return None
    return orders[int(output) - 1]


def letter_of_test(test_number: int) -> str:
    """A ground station's name for a test number: 1 -> "A" (Mission Planner's motor test buttons)."""
    n = int(test_number)
    return chr(ord("A") + n - 1) if 1 <= n <= 26 else str(n)


@dataclass(frozen=True)
class MotorTestTarget:
    """What one MAV_CMD_DO_MOTOR_TEST number means on a board: for the record and for the output to watch."""

    number: int  # param 1 of the command: the motor's test order
    letter: str  # the ground station's name for it ("A")
    frame: str | None  # "QUAD/X"; None when the board does not say (no FRAME_CLASS/FRAME_TYPE)
    outputs: tuple[int, ...]  # the board outputs it spins; empty: none on this frame, or the frame unknown
    frame_motors: int = 0  # how many motors the frame has (0: a frame this table does not know)

    @property
    def output(self) -> int | None:
        """The one output it spins (the one SERVO_OUTPUT_RAW echoes), None if not exactly one is known."""
        return self.outputs[0] if len(self.outputs) == 1 else None

    def missing(self) -> str | None:
        """One line when the frame is known and has no motor of this number (ArduCopter would accept the
        test and spin nothing), else None."""
        if self.frame_motors == 0 or self.outputs:
            return None
        last = self.frame_motors
        return (f"motor {self.number}: {self.frame} has motor-test numbers 1-{last} "
                f"(A-{letter_of_test(last)}), no motor {self.number}")


def motor_test_target(frame_class: float | None, frame_type: float | None, number: int) -> MotorTestTarget:
    """The target of motor-test number `number` on the frame a board reports (None: it does not say)."""
    if frame_class is None or frame_type is None:
        return MotorTestTarget(int(number), letter_of_test(number), None, ())
    fc, ft = int(frame_class), int(frame_type)
    orders = _orders(fc, ft)
    return MotorTestTarget(int(number), letter_of_test(number), frame_name(fc, ft),
                           outputs_of_test(fc, ft, number), 0 if orders is None else len(orders))
