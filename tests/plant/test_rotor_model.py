"""The plant's rotor thrust model ([rotor] model = "rotor" in the airframe file): selectable, the linear
curve still the default, the physics on the truth's curve, and the curve fitted to the shared Tyto data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchtool.plant.errors import PlantConfigError
from benchtool.plant.physics import Physics
from benchtool.plant.truth import DEFAULT_AIRFRAME, load_truth


def airframe(tmp_path, *replace: tuple[str, str]):
    text = DEFAULT_AIRFRAME.read_text()
    for old, new in replace:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "airframe.toml"
    path.write_text(text)
    return path


ROTOR = ('model = "linear"', 'model = "rotor"')


def test_linear_stays_the_default():
    truth = load_truth()
    assert truth.thrust_model == "linear"
    assert truth.thrust_N(300.0, 11.4) == pytest.approx(6.536e-3 * 300.0)
    assert truth.describe()["thrust_model"] == "linear"


def test_rotor_curve_and_the_physics_on_it(tmp_path):
    truth = load_truth(airframe(tmp_path, ROTOR))
    assert truth.thrust_model == "rotor"
    assert truth.thrust_N(50.0, 11.4) == 0.0  # below the start-up
    assert truth.thrust_N(62.0, 11.4) == pytest.approx(0.083, abs=1e-3)  # the jump at start-up
    # far from linear: the local slope grows several times from 100 to 600 us
    slope = [(truth.thrust_N(u + 1, 11.4) - truth.thrust_N(u - 1, 11.4)) / 2 for u in (100.0, 600.0)]
    assert slope[1] > 5 * slope[0]
    assert truth.thrust_N(400.0, 12.4) / truth.thrust_N(400.0, 11.4) == pytest.approx((12.4 / 11.4) ** 1.79)
    assert truth.c_T(11.4) == pytest.approx(truth.c_T_over(11.4, [100.0 + 50 * k for k in range(11)]))
    phys = Physics(truth, dt_s=0.001, seed=0)
    phys.set_pwm(0, 1400.0)
    for _ in range(500):  # 0.5 s: many lag time constants
        phys.step()
    assert phys.thrust[0] == pytest.approx(truth.motor_gain[0] * truth.thrust_N(400.0, phys.voltage_V),
                                           rel=1e-3)


@pytest.mark.parametrize("setting,value,needle", [
    ('model = "linear"', 'model = "quadratic"', "rotor.model"),
    ('lin_N_per_us = 9.63e-4', 'lin_N_per_us = "fast"', "rotor.lin_N_per_us"),
    ('ref_voltage_V = 11.4', 'ref_voltage_V = 0.0', "ref_voltage_V must be > 0"),
    ('voltage_exponent = 1.79', 'voltage_exponent = 1.79\nspin = 3', "unknown airframe setting rotor.spin"),
])
def test_bad_rotor_settings_are_named(tmp_path, setting, value, needle):
    path = airframe(tmp_path, (setting, value), ROTOR if "model" not in setting else (value, value))
    with pytest.raises(PlantConfigError, match=needle):
        load_truth(path)


def test_rotor_fits_the_shared_tyto_data(realdata, tmp_path):
    """The coefficients reproduce the xNova's plateaus and ramp bins (at its own 22.2 V reference)."""
    from benchtool.analysis.thrust_fit import FitOptions, apply_sign_and_zero, collect_plateaus
    from benchtool.analysis.thrust_input import load

    truth = load_truth(airframe(tmp_path, ROTOR, ("ref_voltage_V = 11.4", "ref_voltage_V = 22.2")))
    resid = []
    for name in ("xNova-SR-steps.csv", "xNova-SR-steps-up.csv", "xNova-SR-ramp.csv"):
        plateaus, _, _ = collect_plateaus(load(realdata / name, "tyto"), FitOptions())
        plateaus, _, _ = apply_sign_and_zero(plateaus, -1)
        resid += [p.thrust_N - truth.rotor_thrust_N(p.u_us, p.voltage_V) for p in plateaus]
    resid = np.array(resid)
    assert len(resid) >= 50
    assert math.sqrt(float(np.mean(resid ** 2))) < 0.07 and float(np.max(np.abs(resid))) < 0.2
