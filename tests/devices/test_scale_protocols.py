"""Exact bytes of the scale protocols (the manuals' examples) and the emulator's answers."""

from __future__ import annotations

import pytest

from benchtool.plant.scale_emulator import PROTOCOLS, ScaleEmulator
from benchtool.protocols import scales as g


def test_formatters_match_the_manuals_examples():
    # MT-SICS manual: "S S     100.00 g" (ID, status, 10-character right-aligned value, unit)
    assert g.mtsics_weight(100.0) == b"S S     100.00 g\r\n"
    assert g.mtsics_weight(-12.5, stable=False) == b"S D     -12.50 g\r\n"
    # A&D: ST,+00123.45  g / US for moving; 17 bytes
    assert g.and_weight(100.0) == b"ST,+00100.00  g\r\n" and len(g.and_weight(1.0)) == 17
    assert g.and_weight(-0.5, stable=False) == b"US,-00000.50  g\r\n"
    assert g.and_weight(0.0, unit="kg", decimals=3) == b"ST,+0000.000 kg\r\n"
    # Sartorius 16 characters: sign, blank, 8 digits, blank, 3 unit characters, CR LF
    line = g.sartorius_weight(1255.7, decimals=1)
    assert line == b"+   1255.7 g  \r\n" and len(line) == 16
    assert len(g.sartorius_weight(1.0, header=True)) == 22
    assert g.sartorius_weight(5.0, stable=False) == b"+     5.00    \r\n"


@pytest.mark.parametrize("line,value,stable", [
    ("S S     100.00 g", 100.0, True), ("S D     -12.50 g", -12.5, False),
    ("ST,+00100.00  g", 100.0, True), ("US,-00000.50  g", -0.5, False),
    ("+   1255.7 g  ", 1255.7, True), ("-     5.00    ", -5.0, False),
    ("N     +   1255.7 g  ", 1255.7, True),
])
def test_parsers_roundtrip(line, value, stable):
    proto = "mt-sics" if line.startswith("S ") else "a-and-d" if "," in line else "sartorius"
    r = g.PARSERS[proto](line)
    assert isinstance(r, g.Reading) and r.value == value and r.stable is stable


def test_hx711_field():
    assert g.parse_hx711("1234,8400000,12.50", field=2).value == 12.5
    assert g.parse_hx711("reading: 7.25").value == 7.25
    assert isinstance(g.parse_hx711("HX711 ready"), g.Reply)


def const(v):
    return lambda t: v


def test_mtsics_emulator_session():
    e = ScaleEmulator("mt-sics", const(100.0), noise_g=0.0, latency_s=0.01)
    e.handle_input(b"SI\r\n", 1.0)
    assert e.poll(1.005) == b""  # latency
    assert e.poll(1.02) == b"S S     100.00 g\r\n"
    e.handle_input(b"T\r\n", 1.1)
    assert e.poll(1.2) == b"T S     100.00 g\r\n"
    e.handle_input(b"SI\r\nXYZ\r\n@\r\n", 1.3)
    assert e.poll(1.4) == b'S S       0.00 g\r\nES\r\nI4 A "B123456789"\r\n'


def test_mtsics_S_waits_for_stability():
    e = ScaleEmulator("mt-sics", lambda t: 0.0 if t < 1.0 else 50.0, noise_g=0.0, latency_s=0.0)
    e.handle_input(b"S\r\n", 1.1)
    assert e.poll(1.2) == b""  # still moving (the step at 1.0 s is inside the 0.3 s window)
    assert e.poll(1.35) == b"S S      50.00 g\r\n"


def test_streams_rates_and_faults():
    e = ScaleEmulator("hx711-lines", const(3.0), noise_g=0.0, latency_s=0.0, rate_hz=80)
    out = e.poll(0.0) + e.poll(1.0 - 1e-9)
    assert out.count(b"\r\n") == 80 and out.startswith(b"3.00\r\n")
    e.set_fault("silent")
    assert e.poll(2.0) == b""
    e.set_fault("garbage")
    assert e.poll(2.05) != b"3.00\r\n"
    a = ScaleEmulator("a-and-d", const(-2.0), noise_g=0.0, latency_s=0.0)
    a.handle_input(b"SIR\r\n", 0.0)
    assert a.poll(0.55).split(b"\r\n")[0] == b"ST,-00002.00  g"
    s = ScaleEmulator("sartorius", const(20.0), noise_g=0.0, latency_s=0.0)
    s.handle_input(b"\x1bP\r\n\x1bx2_", 0.0)
    assert s.poll(0.1) == b"+    20.00 g  \r\nB123456789    \r\n"
    with pytest.raises(ValueError):
        ScaleEmulator("nope", const(0))
    assert len(PROTOCOLS) == 4


def test_seeded_noise_is_reproducible():
    def lines(seed: int) -> list[bytes]:  # 2 s of output, polled every 10 ms as the plant does
        em = ScaleEmulator("hx711-lines", const(10.0), seed=seed, noise_g=0.2)
        return b"".join(em.poll(k * 0.01) for k in range(1, 201)).splitlines()

    a, b, other = lines(3), lines(3), lines(4)
    assert len(a) > 10 and a == b  # readings came, the same ones for the same seed
    assert other != a  # and the noise is the seed's (a noiseless or unseeded emulator fails one of these)
    values = [float(v) for v in a]
    assert 0.1 < max(values) - min(values) < 2.0  # noise of the declared 0.2 g size on a 10 g load
