"""`SimScale`: a scale (the `benchtool.devices.scales.Scale` Protocol) on a `SimBench`'s clock.

It reads the plant's thrust stand through the plant's scale model (`ScaleEmulator`: the load on the pan
plus its seeded noise and drift, its stability test, its faults: "scale-silent" makes it say nothing and
"scale-garbage" send nothing a driver could parse), one reading every 1/rate_hz of board time, stamped with
board time as `SerialScale` stamps readings with the board's clock. Tare and grams as `SerialScale` does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from benchtool.devices.scales import Sample, ScaleCalibration, ScaleError

if TYPE_CHECKING:
    from benchtool.simboard.bench import SimBench

__all__ = ["SimScale"]


class SimScale:
    def __init__(self, bench: SimBench, *, rate_hz: float = 80.0, decimals: int = 2) -> None:
        self.bench = bench
        self.rate_hz = rate_hz
        self.decimals = decimals
        self.identity = f"sim:{bench.scale_emulator.model}:{bench.scale_emulator.serial}"
        self.url = "sim:scale"
        self.offset_g = 0.0
        self.calibration: ScaleCalibration | None = None
        self._latest: Sample | None = None
        self._seq = -1
        self._started_s: float | None = None

    def start(self, timeout_s: float = 3.0) -> None:
        if self._started_s is not None:
            return
        self.bench.start()
        self._started_s = self.bench.t
        self.bench.physics.keep_load_history = True  # the stability test looks back over a window
        period = 1.0 / self.rate_hz
        first = (math.floor(self.bench.t / period + 1e-9) + 1) * period
        self.bench.sched.every(period, self._read, ("scale", id(self)), first)
        self.wait_sample(-1, timeout_s)

    def _read(self, t: float) -> None:
        emu = self.bench.scale_emulator
        if emu.fault is not None:  # silent, or garbage a driver drops
            return
        raw = round(emu.gross_g(t), self.decimals)
        factor = self.calibration.factor if self.calibration else 1.0
        self._seq += 1
        self._latest = Sample(self._seq, t, raw, "g", (raw - self.offset_g) * factor, emu.stable(t),
                              f"{raw:.{self.decimals}f}")

    def latest(self) -> Sample | None:
        return self._latest

    def wait_sample(self, after_seq: int = -1, timeout_s: float = 1.0) -> Sample:
        """The first sample with seq > after_seq; ScaleError when none comes within `timeout_s` (board s)."""
        def newer() -> bool:
            return self._latest is not None and self._latest.seq > after_seq

        if not self.bench.advance_to(self.bench.t + timeout_s, until=newer):
            raise ScaleError(f"scale on {self.url} silent for {timeout_s:g} s")
        assert self._latest is not None
        return self._latest

    def age_s(self) -> float:
        """Board seconds since the last good sample (since start before the first)."""
        if self._latest is None:
            return self.bench.t - (self._started_s if self._started_s is not None else 0.0)
        return self.bench.t - self._latest.t_s

    def tare(self, samples: int = 10, timeout_s: float = 5.0) -> float:
        """Software tare: the mean of the next `samples` readings becomes zero. Returns the offset (g)."""
        vals: list[float] = []
        last = self._latest.seq if self._latest else -1
        while len(vals) < samples:
            s = self.wait_sample(last, timeout_s)
            last = s.seq
            vals.append(s.raw)
        self.offset_g = sum(vals) / len(vals)
        return self.offset_g

    def close(self) -> None:
        self.bench.sched.cancel(("scale", id(self)))
