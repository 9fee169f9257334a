"""`benchtool plant --onboard lua` over the wire: the shipped script answers a plain pymavlink client."""

from __future__ import annotations

import math

import pytest

from benchtool.plant.launcher import start_plant
from tests.plant.conftest import M, command, connect, euler_quat, wait_board


@pytest.mark.slow
def test_plant_with_lua_onboard_streams_the_scripts_events():
    with start_plant("--onboard", "lua", speed=4.0, record=False) as plant:
        conn = connect(plant.mavlink_url)
        try:
            ack = command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            events = []
            q = euler_quat(math.radians(20.0))
            for k in range(30):  # 3 s of board time, a reference and a heartbeat as a host sends them
                conn.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, 0.5)
                if k % 10 == 0:
                    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                events += wait_board(conn, 100 * (k + 1), collect={"DEBUG_FLOAT_ARRAY"})
            command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        finally:
            conn.close()
    etc = [e for e in events if e.name == "ETC"]
    assert len(etc) >= 50  # 50 Hz for most of 3 s, some lost to timing at most
    samples = [int(e.data[1]) for e in etc]
    assert samples == sorted(samples) and samples[-1] - samples[0] + 1 >= len(etc)
    assert any(e.data[0] == 1.0 for e in etc)  # the rule triggered updates


def test_an_unknown_onboard_is_a_config_error():
    from benchtool.plant.errors import PlantConfigError
    from benchtool.plant.server import make_onboard

    with pytest.raises(PlantConfigError, match="--onboard"):
        make_onboard("c++", object())
