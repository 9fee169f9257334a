"""A command is acted on at the board's next loop tick, in BOARD time, at any --speed.

The client reads the TCP socket dry before each command, so the board time it has seen is (to a tick or
two) the board time the plant has reached; then it times, in board time, until the effect shows in a
stream: the new reference in ATTITUDE_TARGET, the motor-test PWM in SERVO_OUTPUT_RAW. Both streams run at
50 Hz, so the effect is due within one stream period (20 ms) of the control tick that follows the command.
The bounds are generous (a loaded host may deschedule the client between reading and sending, and at
speed 20 a millisecond of wall time is 20 ms of board time), but a plant that handled input only after a
batch of simulated time fails them: the loop before this one measured 0.06-0.44 s at speed 20 (median 0.2)
and, at speed 400 where no host keeps up, 1.5-2.8 s for references and 9-11 s for motor tests. At speed 400
board time must slow down instead (to ~27x here) with commands still acted on at the next tick.
"""

from __future__ import annotations

import statistics

import pytest

from benchtool.plant.latency import STREAM_PERIOD_S, measure

MEDIAN_BOUND_S = 5 * STREAM_PERIOD_S
MAX_BOUND_S = 0.5


@pytest.mark.parametrize(
    ("speed", "n_refs", "hold_s"), [(1.0, 3, 0.15), (10.0, 10, 0.5), (20.0, 12, 0.5), (400.0, 10, 0.5)]
)
def test_commands_take_effect_at_the_next_tick_in_board_time(speed: float, n_refs: int, hold_s: float):
    lat = measure(speed, n_refs, hold_s)
    if speed == 400.0:
        # no host keeps up (armed, 20 000 control samples a wall second): board time slows down instead,
        # and the commands below must still be acted on at the next tick
        assert lat["board_per_wall"][0] < 0.5 * speed, lat
    every = lat["motor"] + lat["reference"]
    # an effect can never show before the command was sent (a stamp from the future would be a bug too)
    assert min(every) >= -1e-9, lat
    assert statistics.median(lat["reference"]) <= MEDIAN_BOUND_S, lat
    assert max(every) <= MAX_BOUND_S, lat
