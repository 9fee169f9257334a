"""The far side of a scale's serial line: byte-exact emulators of the four scale protocols.

Pure: no I/O, no clocks of its own. The plant feeds the bytes the host wrote (`handle_input(data, t)`) and
collects what the scale says (`poll(t)`), both on board time `t` (seconds), so an accelerated plant gets an
accelerated scale. Noise is seeded (`random.Random(seed)`), so a run is reproducible.

The byte-exact forms (and what they are based on) are in `benchtool.protocols.scales`; this module uses those
formatters, and the host drivers use the matching parsers, so both ends share one grammar.

Behaviour per protocol:
- "hx711-lines": streams always, at `rate_hz` (10 Hz default, the HX711's RATE-low rate; 80 with RATE high).
  `hx711_format` "grams" sends ``123.45`` per line; "csv" sends ``t_ms,raw_counts,grams``. ``t`` tares.
- "mt-sics": answers ``S`` (waits for stability, ``S I`` after `stable_timeout_s`), ``SI``, ``SIR`` (repeats
  at `rate_hz` until ``@``), ``Z``, ``T``, ``@`` (cancels repetition, answers ``I4 A "serial"``), ``I2``,
  ``I4``; anything else ``ES``.
- "a-and-d": ``Q``, ``S``, ``SI``, ``SIR`` (stream), ``C``, ``Z``/``R``, ``T``, ``?ID``, ``?SN``;
  anything else ``EC,E1``.
- "sartorius": ``ESC P`` prints one 16-character line (22 with `sartorius_header`), ``ESC T``/``ESC V`` tare
  and zero, ``ESC x2_`` the serial number; with `rate_hz` given it also auto-prints at that rate.
Faults (`set_fault`): "silent" (nothing is answered or streamed), "garbage" (seeded random bytes instead of
lines), None (back to normal).
"""

from __future__ import annotations

import random
from collections.abc import Callable

from benchtool.protocols import scales as grammar

PROTOCOLS = grammar.PROTOCOLS
FAULTS = ("silent", "garbage")
_DEFAULT_RATE_HZ = {"hx711-lines": 10.0, "mt-sics": 10.0, "a-and-d": 10.0, "sartorius": None}
#: HX711 counts per gram of the emulated load cell and its offset (a 1 kg cell at gain 128, roughly).
HX711_COUNTS_PER_G = 420.0
HX711_OFFSET_COUNTS = 8_388_608 // 64


class ScaleEmulator:
    PROTOCOLS = PROTOCOLS
    FAULTS = FAULTS

    def __init__(
        self,
        protocol: str,
        load_g: Callable[[float], float],
        *,
        seed: int = 0,
        rate_hz: float | None = None,
        noise_g: float = 0.05,
        drift_g_per_s: float = 0.0,
        latency_s: float = 0.02,
        decimals: int = 2,
        unit: str = "g",
        serial: str = "B123456789",
        model: str = "EMU-5000",
        stable_band_g: float = 0.5,
        stable_window_s: float = 0.3,
        stable_timeout_s: float = 2.0,
        hx711_format: str = "grams",
        sartorius_header: bool = False,
        capacity_g: float = 5000.0,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown scale protocol {protocol!r} (choose from {', '.join(PROTOCOLS)})")
        self.protocol = protocol
        self.load_g = load_g
        self.rng = random.Random(seed)
        self.rate_hz = rate_hz if rate_hz is not None else _DEFAULT_RATE_HZ[protocol]
        self.noise_g = noise_g
        self.drift_g_per_s = drift_g_per_s
        self.latency_s = latency_s
        self.decimals = decimals
        self.unit = unit
        self.serial = serial
        self.model = model
        self.stable_band_g = stable_band_g
        self.stable_window_s = stable_window_s
        self.stable_timeout_s = stable_timeout_s
        self.hx711_format = hx711_format
        self.sartorius_header = sartorius_header
        self.capacity_g = capacity_g
        self.fault: str | None = None
        self.tare_g = 0.0
        self.zero_g = 0.0
        self.streaming = protocol == "hx711-lines" or (protocol == "sartorius" and rate_hz is not None)
        self._next_stream_t: float | None = None
        self._inbuf = b""
        self._out: list[tuple[float, bytes]] = []  # (due board time, bytes), kept in order
        self._waiting_stable: float | None = None  # MT-SICS/A&D "S": board time the request came
        self._t0: float | None = None
        self.commands: list[tuple[float, bytes]] = []  # what the host sent, for tests

    # -- the physics of the reading -----------------------------------------------------------------------
    def gross_g(self, t: float) -> float:
        if self._t0 is None:
            self._t0 = t
        return self.load_g(t) + self.drift_g_per_s * (t - self._t0) + self.rng.gauss(0.0, self.noise_g)

    def stable(self, t: float) -> bool:
        """Stable when the load moved less than `stable_band_g` over the last `stable_window_s`."""
        lo, hi = min_max(self.load_g, t - self.stable_window_s, t)
        return hi - lo < self.stable_band_g

    # -- I/O ------------------------------------------------------------------------------------------------
    def set_fault(self, mode: str | None) -> None:
        if mode is not None and mode not in FAULTS:
            raise ValueError(f"unknown scale fault {mode!r} (choose from {', '.join(FAULTS)} or None)")
        self.fault = mode

    def handle_input(self, data: bytes, t: float) -> None:
        if self.fault == "silent":
            return
        self._inbuf += data
        if self.protocol == "sartorius":
            self._sartorius_input(t)
            return
        while True:
            idx = self._inbuf.find(b"\n")
            if idx < 0:
                if len(self._inbuf) > 256:  # no terminator ever: a transmission error
                    self._inbuf = b""
                    self._emit(t, b"ET\r\n" if self.protocol == "mt-sics" else b"EC,E4\r\n")
                return
            line, self._inbuf = self._inbuf[:idx].rstrip(b"\r"), self._inbuf[idx + 1:]
            self.commands.append((t, line))
            self._command(line.decode("ascii", "replace").strip(), t)

    def poll(self, t: float) -> bytes:
        if self.fault == "silent":
            self._out.clear()
            return b""
        self._stream(t)
        self._resolve_stable_wait(t)
        out = b""
        while self._out and self._out[0][0] <= t:
            out += self._out.pop(0)[1]
        if self.fault == "garbage" and out:
            out = bytes(self.rng.randrange(256) for _ in range(len(out)))
        return out

    def _emit(self, t: float, data: bytes) -> None:
        self._out.append((t + self.latency_s, data))
        self._out.sort(key=lambda e: e[0])

    # -- what a reading looks like -----------------------------------------------------------------------
    def _weight_bytes(self, t: float, *, ident: str = "S") -> bytes:
        gross = self.gross_g(t)
        net = gross - self.zero_g - self.tare_g
        over = gross > self.capacity_g
        stable = self.stable(t)
        value = net / grammar.UNIT_TO_G[self.unit]
        if self.protocol == "mt-sics":
            if over:
                return f"{ident} +".encode() + grammar.CRLF
            return grammar.mtsics_weight(value, self.unit, decimals=self.decimals, stable=stable, ident=ident)
        if self.protocol == "a-and-d":
            return grammar.and_weight(value, self.unit, decimals=self.decimals, stable=stable,
                                      overload=over)
        if self.protocol == "sartorius":
            if over:
                return grammar.sartorius_special("H", header=self.sartorius_header)
            return grammar.sartorius_weight(value, self.unit, decimals=self.decimals, stable=stable,
                                            header=self.sartorius_header)
        # HX711: the sketch prints grams (after its own calibration) or raw counts
        if self.hx711_format == "csv":
            counts = round(HX711_OFFSET_COUNTS + (gross - self.zero_g) * HX711_COUNTS_PER_G)
            return grammar.hx711_line([str(round(t * 1000)), str(counts), f"{net:.{self.decimals}f}"])
        return grammar.hx711_line([f"{net:.{self.decimals}f}"])

    def _stream(self, t: float) -> None:
        if not self.streaming or not self.rate_hz:
            return
        period = 1.0 / self.rate_hz
        if self._next_stream_t is None:
            self._next_stream_t = t
        # a real scale keeps sending between polls: emit every period missed (bounded after a long gap)
        if t - self._next_stream_t > 1000 * period:
            self._next_stream_t = t - 1000 * period
        while self._next_stream_t <= t:
            ts = self._next_stream_t
            self._out.append((ts + self.latency_s, self._weight_bytes(ts)))
            self._next_stream_t += period

    def _resolve_stable_wait(self, t: float) -> None:
        if self._waiting_stable is None:
            return
        if self.stable(t):
            self._waiting_stable = None
            self._emit(t, self._weight_bytes(t))
        elif t - self._waiting_stable > self.stable_timeout_s:
            self._waiting_stable = None
            self._emit(t, b"S I\r\n" if self.protocol == "mt-sics" else b"EC,E3\r\n")  # E3: time-out

    # -- commands -------------------------------------------------------------------------------------------
    def _tare(self, t: float) -> None:
        self.tare_g = self.gross_g(t) - self.zero_g

    def _zero(self, t: float) -> None:
        self.zero_g = self.gross_g(t)
        self.tare_g = 0.0

    def _command(self, cmd: str, t: float) -> None:
        if self.protocol == "mt-sics":
            self._mtsics(cmd, t)
        elif self.protocol == "a-and-d":
            self._and(cmd, t)
        elif cmd.lower() == "t":  # hx711-lines
            self._tare(t)

    def _mtsics(self, cmd: str, t: float) -> None:
        if cmd == "S":
            self._waiting_stable = t
        elif cmd == "SI":
            self._emit(t, self._weight_bytes(t))
        elif cmd == "SIR":
            self.streaming = True
            self._next_stream_t = t + self.latency_s
        elif cmd == "Z":
            self._zero(t)
            self._emit(t, b"Z A\r\n")
        elif cmd == "T":
            self._tare(t)
            value = self.tare_g / grammar.UNIT_TO_G[self.unit]
            self._emit(t, grammar.mtsics_weight(value, self.unit, decimals=self.decimals, ident="T"))
        elif cmd == "@":
            self.streaming = False
            self._waiting_stable = None
            self._emit(t, f'I4 A "{self.serial}"'.encode() + grammar.CRLF)
        elif cmd == "I4":
            self._emit(t, f'I4 A "{self.serial}"'.encode() + grammar.CRLF)
        elif cmd == "I2":
            cap = f"{self.capacity_g:.{self.decimals}f}"
            self._emit(t, f'I2 A "{self.model} {cap} g"'.encode() + grammar.CRLF)
        elif cmd:
            self._emit(t, b"ES\r\n")

    def _and(self, cmd: str, t: float) -> None:
        if cmd in ("Q", "SI"):
            self._emit(t, self._weight_bytes(t))
        elif cmd == "S":
            self._waiting_stable = t
        elif cmd == "SIR":
            self.streaming = True
            self._next_stream_t = t + self.latency_s
        elif cmd == "C":
            self.streaming = False
            self._waiting_stable = None
        elif cmd in ("Z", "R"):
            self._zero(t)
        elif cmd == "T":
            self._tare(t)
        elif cmd == "?ID":
            self._emit(t, f"ID,{self.model}".encode() + grammar.CRLF)
        elif cmd == "?SN":
            self._emit(t, f"SN,{self.serial}".encode() + grammar.CRLF)
        elif cmd:
            self._emit(t, b"EC,E1\r\n")

    def _sartorius_input(self, t: float) -> None:
        buf = self._inbuf.lstrip(b"\r\n")
        while buf.startswith(grammar.ESC) and len(buf) >= 2:
            letter = buf[1:2]
            if letter in (b"x", b"f", b"p", b"s", b"m"):  # format 2: ESC ! # _
                end = buf.find(b"_")
                if end < 0:
                    break
                cmd, buf = buf[1:end + 1], buf[end + 1:]
            else:
                cmd, buf = letter, buf[2:]
            buf = buf.lstrip(b"\r\n")
            self.commands.append((t, grammar.ESC + cmd))
            if cmd == b"P":
                self._emit(t, self._weight_bytes(t))
            elif cmd in (b"T", b"U"):
                self._tare(t)
            elif cmd == b"V":
                self._zero(t)
            elif cmd == b"x2_":
                self._emit(t, f"{self.serial:<14}".encode() + grammar.CRLF)
            elif cmd == b"x1_":
                self._emit(t, f"{self.model:<14}".encode() + grammar.CRLF)
        if buf and not buf.startswith(grammar.ESC):
            buf = buf[buf.find(grammar.ESC):] if grammar.ESC in buf else b""  # noise on the line
        self._inbuf = buf


def min_max(fn: Callable[[float], float], t0: float, t1: float, n: int = 7) -> tuple[float, float]:
    """Min and max of fn sampled over [t0, t1] (the stability test samples the noiseless load)."""
    vals = [fn(t0 + (t1 - t0) * i / (n - 1)) for i in range(n)]
    return min(vals), max(vals)
