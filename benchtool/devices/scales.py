"""Scale drivers: one small `Scale` Protocol, one driver (`SerialScale`) over any pyserial URL
(``/dev/ttyUSB0``, a pty path, ``loop://``, ``spy://...``, ``socket://host:port``, ``rfc2217://...``) speaking
one of the four protocols of `benchtool.protocols.scales` (the grammar shared with the emulators).

The transport (bytes: `benchtool.devices.transports`, pyserial unless one is passed) is separate from the
protocol (commands and parsing: the grammar module) and from the driver (a reader thread, samples, tare,
calibration):

- `start()` puts the scale in streaming mode: MT-SICS ``@`` (its answer carries the serial number), then
  ``SIR``; A&D ``?SN`` then ``SIR``; Sartorius ``ESC x2_`` and then one ``ESC P`` after every answer
  (pipelined, so the sample rate follows the scale, not a host timer); HX711 line streams just stream.
- A reader thread parses every line; a weight becomes a `Sample` stamped with `clock()` (pass the board's
  clock, `lambda: board.board_time_s`, so the samples and the motor commands share a time base). Lines that do
  not parse are counted (`bad_lines`), never turned into numbers.
- `age_s()` is the time since the last good sample on `clock` and on the host's monotonic clock (the larger
  counts): a silent scale, or one sending garbage, grows it.
- `tare()` is a software tare (the mean of the next samples becomes the offset), the same for every protocol;
  `hardware_tare()` sends the protocol's own tare command.
- Calibration with a known mass (`ScaleCalibration`, `CalibrationStore`): a factor from the scale's reported
  value to grams, stored under the scale's identity (protocol and serial number, or a given `scale_id`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from benchtool.devices.transports import SerialTransport, Transport, TransportError
from benchtool.protocols import scales as grammar

PROTOCOLS = grammar.PROTOCOLS


class ScaleError(Exception):
    """The scale could not be opened, did not answer, or answered nonsense."""


@dataclass(frozen=True)
class Sample:
    seq: int
    t_s: float  # on the driver's clock (board time when the caller gave the board's clock)
    raw: float  # the value as the scale reported it, in `unit`
    unit: str
    grams: float  # (raw in grams - tare offset) * calibration factor
    stable: bool
    text: str


@dataclass(frozen=True)
class ScaleCalibration:
    identity: str
    factor: float  # true grams per reported gram (or per count for a raw HX711 field)
    mass_g: float
    reading: float  # what the scale reported for mass_g after taring
    created_utc: str


@runtime_checkable
class Scale(Protocol):
    identity: str

    def start(self, timeout_s: float = 3.0) -> None: ...
    def latest(self) -> Sample | None: ...
    def wait_sample(self, after_seq: int = -1, timeout_s: float = 1.0) -> Sample: ...
    def age_s(self) -> float: ...
    def tare(self, samples: int = 10, timeout_s: float = 5.0) -> float: ...
    def close(self) -> None: ...


class SerialScale:
    """A scale on a byte transport: `url` opens a pyserial one (`SerialTransport`), or pass `transport`."""

    def __init__(
        self,
        url: str,
        protocol: str,
        *,
        transport: Transport | None = None,
        baud: int = 9600,
        field: int = -1,
        clock: Callable[[], float] | None = None,
        calibration: ScaleCalibration | None = None,
        scale_id: str | None = None,
        unit: str | None = None,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ScaleError(f"unknown scale protocol {protocol!r} (choose from {', '.join(PROTOCOLS)})")
        self.url = url
        self.protocol = protocol
        self.baud = baud
        self.field = field
        self.clock = clock or time.monotonic
        self.calibration = calibration
        self.unit_override = unit  # an HX711 sketch's unit ("g" unless told)
        self.serial_number: str | None = None
        self._scale_id = scale_id
        self.offset_g = 0.0
        self.bad_lines = 0
        self._port: Transport | None = transport
        self._cond = threading.Condition()
        self._latest: Sample | None = None
        self._seq = 0
        self._replies: list[grammar.Reply] = []
        self._last_wall: float | None = None
        self._started_wall = time.monotonic()
        self._running = False
        self._thread: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._last_poll_wall = 0.0

    @property
    def identity(self) -> str:
        ident = self._scale_id or self.serial_number or self.url
        return f"{self.protocol}:{ident}"

    # -- transport ------------------------------------------------------------------------------------
    def open(self) -> None:
        try:
            self._port = SerialTransport(self.url, self.baud)
        except TransportError as exc:
            raise ScaleError(f"scale: {exc}") from exc

    def write(self, data: bytes) -> None:
        if self._port is None:
            raise ScaleError("scale not open")
        with self._write_lock:
            self._port.write(data)

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._port is not None:
            try:
                if self.protocol in ("mt-sics",):
                    self._port.write(grammar.mtsics_command("@"))
                elif self.protocol == "a-and-d":
                    self._port.write(grammar.and_command("C"))
                self._port.close()
            except Exception:
                pass
            self._port = None

    def __enter__(self) -> SerialScale:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- protocol ----------------------------------------------------------------------------------------
    def start(self, timeout_s: float = 3.0) -> None:
        """Open the port if needed, learn the serial number, start streaming, wait for a first sample."""
        if self._port is None:
            self.open()
        self._running = True
        # the lost-answer re-poll (sartorius) counts from now: never a print request before the identity one
        self._last_poll_wall = time.monotonic()
        self._thread = threading.Thread(target=self._rx_loop, name=f"scale-{self.protocol}", daemon=True)
        self._thread.start()
        p = self.protocol
        # ask for the serial number (the identity the calibration is stored under), then start streaming
        ask_id = {"mt-sics": grammar.mtsics_command("@"), "a-and-d": grammar.and_command("?SN"),
                  "sartorius": grammar.ESC + b"x2_"}.get(p)
        if ask_id is not None:
            self.write(ask_id)
            reply = self._wait_reply(lambda r: r.kind == "id", min(1.0, timeout_s))
            if reply is not None:
                self.serial_number = reply.value
        if p == "mt-sics":
            self.write(grammar.mtsics_command("SIR"))
        elif p == "a-and-d":
            self.write(grammar.and_command("SIR"))
        elif p == "sartorius":  # no stream command: polled (see _rx_loop)
            self._poll_sartorius()
        try:
            self.wait_sample(-1, timeout_s)
        except ScaleError:
            why = f" ({self.bad_lines} unreadable lines)" if self.bad_lines else ""
            raise ScaleError(f"scale on {self.url} ({p}) sent no reading within {timeout_s:g} s{why}"
                             ) from None

    def _poll_sartorius(self) -> None:
        self._last_poll_wall = time.monotonic()
        self.write(grammar.sartorius_command("P"))

    def hardware_tare(self) -> None:
        cmd = {"mt-sics": grammar.mtsics_command("T"), "a-and-d": grammar.and_command("T"),
               "sartorius": grammar.sartorius_command("T"), "hx711-lines": b"t\r\n"}[self.protocol]
        self.write(cmd)

    def _rx_loop(self) -> None:
        buf = b""
        while self._running:
            try:
                data = self._port.read(4096) if self._port is not None else b""
            except Exception:
                time.sleep(0.02)
                continue
            if self.protocol == "sartorius" and not data and time.monotonic() - self._last_poll_wall > 0.25:
                with contextlib.suppress(Exception):
                    self._poll_sartorius()  # an answer was lost: ask again
            if not data:
                continue
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self._on_line(raw.rstrip(b"\r"))
            if len(buf) > 4096:  # no line ends at all: garbage
                self.bad_lines += 1
                buf = b""

    def _on_line(self, raw: bytes) -> None:
        try:
            line = raw.decode("ascii")
        except UnicodeDecodeError:
            self.bad_lines += 1
            return
        if not line.strip():
            return
        if self.protocol == "hx711-lines":
            parsed = grammar.parse_hx711(line, self.field)
        else:
            parsed = grammar.PARSERS[self.protocol](line)
        if isinstance(parsed, grammar.Reading):
            if parsed.unit not in grammar.UNIT_TO_G:
                self.bad_lines += 1
                return
            unit = self.unit_override or parsed.unit
            raw_g = parsed.value * grammar.UNIT_TO_G.get(unit, 1.0)
            factor = self.calibration.factor if self.calibration else 1.0
            with self._cond:
                self._seq += 1
                self._latest = Sample(self._seq, float(self.clock()), parsed.value, unit,
                                      (raw_g - self.offset_g) * factor, parsed.stable, line)
                self._last_wall = time.monotonic()
                self._cond.notify_all()
        else:
            if parsed.kind == "other":
                self.bad_lines += 1
            with self._cond:
                self._replies.append(parsed)
                del self._replies[:-50]
                self._cond.notify_all()
        if self.protocol == "sartorius" and self._running:
            with contextlib.suppress(Exception):
                self._poll_sartorius()

    def _wait_reply(self, pred: Callable[[grammar.Reply], bool], timeout_s: float) -> grammar.Reply | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for r in self._replies:
                    if pred(r):
                        self._replies.remove(r)
                        return r
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.05))

    # -- samples -------------------------------------------------------------------------------------------
    def latest(self) -> Sample | None:
        with self._cond:
            return self._latest

    def wait_sample(self, after_seq: int = -1, timeout_s: float = 1.0) -> Sample:
        """The first sample with seq > after_seq (wall timeout: a silent scale raises ScaleError)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest is None or self._latest.seq <= after_seq:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ScaleError(f"scale on {self.url} silent for {timeout_s:g} s")
                self._cond.wait(min(left, 0.05))
            return self._latest

    def age_s(self) -> float:
        """Seconds since the last good sample: the larger of the age on `clock` and on the wall clock."""
        with self._cond:
            s, wall = self._latest, self._last_wall
        if s is None or wall is None:
            return time.monotonic() - self._started_wall
        try:
            on_clock = float(self.clock()) - s.t_s
        except Exception:
            on_clock = math.inf
        return max(on_clock, time.monotonic() - wall)

    def _next_samples(self, samples: int, timeout_s: float) -> list[Sample]:
        """The next `samples` readings (ScaleError if they do not come within `timeout_s`)."""
        out: list[Sample] = []
        last = self.latest().seq if self.latest() else -1
        deadline = time.monotonic() + timeout_s
        while len(out) < samples:
            s = self.wait_sample(last, max(0.05, deadline - time.monotonic()))
            last = s.seq
            out.append(s)
        return out

    def tare(self, samples: int = 10, timeout_s: float = 5.0) -> float:
        """Software tare: the mean of the next `samples` readings becomes zero. Returns the offset (g)."""
        vals = [s.raw * grammar.UNIT_TO_G.get(s.unit, 1.0) for s in self._next_samples(samples, timeout_s)]
        self.offset_g = sum(vals) / len(vals)
        return self.offset_g

    def mean_grams(self, samples: int = 20, timeout_s: float = 10.0) -> tuple[float, float]:
        """Mean and standard deviation of the next `samples` readings, in grams (after tare/calibration)."""
        vals = [s.grams for s in self._next_samples(samples, timeout_s)]
        mean = sum(vals) / len(vals)
        sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / max(1, len(vals) - 1))
        return mean, sd


# --- calibration store ----------------------------------------------------------------------------------
class CalibrationStore:
    """A JSON file of scale calibrations keyed by the scale's identity (default ~/.config/benchtool)."""

    def __init__(self, path: str | os.PathLike | None = None) -> None:
        if path is None:
            base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
            path = os.path.join(base, "benchtool", "scale-calibrations.json")
        self.path = Path(path)

    def _load(self) -> dict[str, Any]:
        if not self.path.exists():
            return {"schema": "benchtool/scale-calibrations", "scales": {}}
        try:
            data = json.loads(self.path.read_text())
        except (ValueError, OSError) as exc:  # ValueError: bad JSON or not UTF-8 text at all
            raise ScaleError(f"unreadable calibration store {self.path}: {exc}") from exc
        if not isinstance(data, dict) or not isinstance(data.get("scales", {}), dict):
            raise ScaleError(f"unreadable calibration store {self.path}: not a benchtool calibration store")
        data.setdefault("scales", {})
        return data

    def get(self, identity: str) -> ScaleCalibration | None:
        entry = self._load()["scales"].get(identity)
        if entry is None:
            return None
        return ScaleCalibration(**{k: entry[k] for k in ScaleCalibration.__dataclass_fields__})

    def put(self, cal: ScaleCalibration, **extra: Any) -> None:
        from benchtool.provenance import provenance

        data = self._load()
        data.update({k: v for k, v in provenance("scale-calibrations").items() if k != "created_utc"})
        data["scales"][cal.identity] = {**asdict(cal), **extra}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
        os.replace(tmp, self.path)


def calibrate_with_mass(scale: SerialScale, mass_g: float, reading_g: float) -> ScaleCalibration:
    """The factor that makes `reading_g` (tared, uncalibrated) read `mass_g`."""
    if not math.isfinite(reading_g) or abs(reading_g) < 1e-9:
        raise ScaleError(f"the scale read {reading_g:g} g with the mass on: is it on the scale?")
    return ScaleCalibration(scale.identity, mass_g / reading_g, mass_g, reading_g,
                            _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
