import numpy as np
import pytest

from benchtool.model import mixer

CT, CD, D = 6.536e-3, 6.536e-4, 0.31


def test_mix_hand_example():
    # tau_x = d c_T * 100 us: u3 - u4 = 100, all else symmetric around 350
    u = mixer.mix([D * CT * 100, 0, 0], 350, CT, CD, D)
    np.testing.assert_allclose(u, [350, 350, 400, 300])
    u = mixer.mix([0, 0, CD * 40], 350, CT, CD, D)  # (u3 + u4) - (u1 + u2) = 40
    np.testing.assert_allclose(u, [340, 340, 360, 360])


def test_unmix_inverts_mix():
    rng = np.random.default_rng(3)
    tau = rng.uniform(-0.2, 0.2, (100, 3)) * [1, 1, 0.1]
    U = rng.uniform(200, 400, 100)
    t, thrust = mixer.unmix(mixer.mix(tau, U, CT, CD, D), CT, CD, D)
    np.testing.assert_allclose(t, tau, atol=1e-15)
    np.testing.assert_allclose(thrust, 4 * CT * U)


def test_saturate_and_pwm():
    np.testing.assert_array_equal(mixer.saturate([50, 300, 700]), [100, 300, 600])
    np.testing.assert_array_equal(mixer.pwm_us([100, 600]), [1100, 1600])
    with pytest.raises(ValueError):
        mixer.saturate([1], 600, 100)


def test_roll_mix():
    u3, u4 = mixer.roll_mix(0.05, 350, CT, D)
    assert np.isclose(mixer.roll_unmix(u3, u4, CT, D), 0.05) and np.isclose(u3 + u4, 700)
    assert np.allclose(mixer.mix([0.05, 0, 0], 350, CT, CD, D)[2:], [u3, u4])


def test_bad_constants():
    with pytest.raises(ValueError, match="c_T"):
        mixer.mix([0, 0, 0], 350, 0.0, CD, D)
