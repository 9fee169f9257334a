"""The exact bytes each scale driver sends, over an in-memory transport wired to the emulator."""

from __future__ import annotations

import threading
import time

import pytest

from benchtool.devices.scales import SerialScale
from benchtool.devices.transports import Transport
from benchtool.plant.scale_emulator import ScaleEmulator


class EmulatorTransport:
    """Bytes in go to the emulator at the current time; bytes out are what it has due."""

    def __init__(self, emulator: ScaleEmulator) -> None:
        self.emulator = emulator
        self.t0 = time.monotonic()
        self.written: list[bytes] = []
        self.lock = threading.Lock()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def read(self, max_bytes: int) -> bytes:
        time.sleep(0.002)
        with self.lock:
            return self.emulator.poll(self.now())[:max_bytes]

    def write(self, data: bytes) -> None:
        with self.lock:
            self.written.append(bytes(data))
            self.emulator.handle_input(data, self.now())

    def close(self) -> None:
        pass


@pytest.mark.parametrize("protocol,opening,tare,closing", [
    ("mt-sics", [b"@\r\n", b"SIR\r\n"], b"T\r\n", b"@\r\n"),
    ("a-and-d", [b"?SN\r\n", b"SIR\r\n"], b"T\r\n", b"C\r\n"),
    ("sartorius", [b"\x1bx2_", b"\x1bP"], b"\x1bT", None),
    ("hx711-lines", [], b"t\r\n", None),
])
def test_driver_bytes(protocol, opening, tare, closing):
    emu = ScaleEmulator(protocol, lambda t: 42.0, noise_g=0.0, latency_s=0.001,
                        rate_hz=None if protocol == "sartorius" else 50, serial="X1")
    tr = EmulatorTransport(emu)
    assert isinstance(tr, Transport)
    sc = SerialScale("mem://", protocol, transport=tr)
    sc.start(timeout_s=2)
    s = sc.wait_sample(sc.latest().seq, 2)
    assert s.raw == 42.0
    assert tr.written[:len(opening)] == opening
    if protocol == "sartorius":  # one print request per answer: the sample rate follows the scale
        assert set(tr.written[1:]) == {b"\x1bP"} and len(tr.written) > 3
    else:
        assert len(tr.written) == len(opening)
    n = len(tr.written)
    sc.hardware_tare()
    assert tare in tr.written[n:]
    n = len(tr.written)
    sc.close()
    if closing is not None:
        assert tr.written[n:] == [closing]
