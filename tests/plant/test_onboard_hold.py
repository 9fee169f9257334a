"""The onboard controller's held PWM: mixed once per update, yet never stale (benchtool.plant.onboard).

Between updates the PWM must stay what the model's mixer gives for the held torque; a change of a mixer
constant or of MOT_PWM_MIN must show at the next sample even without an update.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchtool.model import mixer
from benchtool.plant.onboard import Onboard
from benchtool.protocols import board_contract as bc


def _expected_pwm(tau: np.ndarray, params: dict[str, float]) -> list[float]:
    u = mixer.mix(tau, params["ETC_U_HOVER"], params["ETC_CT"], params["ETC_CD"], params["ETC_ARM_D"])
    u = mixer.saturate(u, params["ETC_U_MIN"], params["ETC_U_MAX"])
    return [params["MOT_PWM_MIN"] + float(v) for v in u]


def test_held_pwm_follows_the_torque_and_the_mixer_constants() -> None:
    params = {p.name: float(p.default) for p in bc.ALL_PARAMS}
    params["ETC_RULE"] = float(bc.RULE_NAMES["3.18"])
    params["ETC_DELTA_E"] = 5.0  # a wide threshold: after the first update the torque is held
    ob = Onboard(params)
    ob.reset()
    ref = (math.radians(20.0), 0.0, 0.0)
    first = ob.sample((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), ref, params)
    assert first.updated and abs(ob.tau[0]) > 0.01
    assert first.pwm_us == pytest.approx(_expected_pwm(ob.tau, params), abs=1e-9)
    held = ob.sample((0.01, 0.0, 0.0, 0.1, 0.0, 0.0), ref, params)
    assert not held.updated and held.pwm_us == first.pwm_us
    params["MOT_PWM_MIN"] = 1100.0
    params["ETC_CT"] = 7.0e-3
    moved = ob.sample((0.02, 0.0, 0.0, 0.1, 0.0, 0.0), ref, params)
    assert not moved.updated
    assert moved.pwm_us == pytest.approx(_expected_pwm(ob.tau, params), abs=1e-9)
    assert moved.pwm_us != pytest.approx(first.pwm_us, abs=1.0)
    moved.pwm_us[0] += 1.0  # a caller changing its copy must not change what the next sample returns
    again = ob.sample((0.02, 0.0, 0.0, 0.1, 0.0, 0.0), ref, params)
    assert again.pwm_us == pytest.approx(_expected_pwm(ob.tau, params), abs=1e-9)
