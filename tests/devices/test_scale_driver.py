"""SerialScale over a pty against the emulator, for every protocol; tare, calibration store, silence."""

from __future__ import annotations

import time

import pytest
from ptyscale import PtyScale

from benchtool.devices.scales import CalibrationStore, ScaleError, SerialScale, calibrate_with_mass
from benchtool.plant.scale_emulator import PROTOCOLS, ScaleEmulator


@pytest.fixture(params=PROTOCOLS)
def served(request):
    load = {"v": 250.0}
    emu = ScaleEmulator(request.param, lambda t: load["v"], noise_g=0.0, latency_s=0.001, rate_hz=50
                        if request.param != "sartorius" else None, serial="SN42")
    pty = PtyScale(emu)
    yield request.param, pty, load
    pty.close()


def test_every_protocol_reads_tares_and_identifies(served, tmp_path):
    proto, pty, load = served
    sc = SerialScale(pty.path, proto)
    try:
        sc.start(timeout_s=3)
        s = sc.wait_sample(sc.latest().seq, 2)
        assert s.grams == pytest.approx(250.0, abs=0.01)
        if proto != "hx711-lines":
            assert sc.identity == f"{proto}:SN42"
        sc.tare(samples=5)
        load["v"] = 250.0 + 100.0
        deadline = time.monotonic() + 3
        while abs(sc.latest().grams - 100.0) > 0.01 and time.monotonic() < deadline:
            sc.wait_sample(sc.latest().seq, 2)
        assert sc.latest().grams == pytest.approx(100.0, abs=0.01)
        # a mass of 500 g that the scale reads as 100 g: factor 5, stored under its identity
        cal = calibrate_with_mass(sc, 500.0, sc.mean_grams(5)[0])
        store = CalibrationStore(tmp_path / "cal.json")
        store.put(cal)
        assert store.get(sc.identity).factor == pytest.approx(5.0, rel=1e-4)
        assert sc.age_s() < 1.0
    finally:
        sc.close()


def test_silent_scale_is_an_error():
    emu = ScaleEmulator("mt-sics", lambda t: 1.0)
    emu.set_fault("silent")
    pty = PtyScale(emu)
    try:
        sc = SerialScale(pty.path, "mt-sics")
        with pytest.raises(ScaleError, match="no reading"):
            sc.start(timeout_s=0.5)
        sc.close()
    finally:
        pty.close()


def test_bad_url():
    with pytest.raises(ScaleError, match="cannot open"):
        SerialScale("/dev/does-not-exist", "a-and-d").open()
