"""The scale protocols' grammar: the exact bytes of commands and answers, shared by the host drivers
(`benchtool.devices.scales`) and the far-side emulators (`benchtool.plant.scale_emulator`).

Each byte-exact form below names what it is based on:

MT-SICS (Mettler Toledo Standard Interface Command Set; Reference Manual "MT-SICS" 11780711, section
"Format of responses with weight value"): commands are upper-case ASCII ended by CR LF. A weight answer is
``<ID> <Status> <WeightValue> <Unit>`` CR LF, where ID is the command's (``S``; ``T`` for a tare), Status
``S`` stable or ``D`` dynamic, WeightValue 10 characters right-aligned with the sign directly before the first
digit (no sign when positive), then one blank and the unit: ``S S     100.00 g\\r\\n``. Other answers:
``S I`` (not executable: busy or no stability in time), ``S +`` / ``S -`` (over/underload), ``Z A`` (zeroed),
``I4 A "serial"`` (serial number; also the answer to ``@``), ``ES`` syntax error (unknown command),
``ET`` transmission error, ``EL`` logical error. ``S`` waits for stability, ``SI`` answers at once
(``S D`` if moving), ``SIR`` repeats ``SI`` until ``@``.

A&D standard format (A&D EK-i/EW-i, GX/GF and FX-i manuals, "Data format"): ``<HH>,<data><unit>`` CR LF;
HH ``ST`` stable, ``US`` unstable, ``OL`` out of range, ``QT`` counting; data 9 characters including the
polarity sign and decimal point, zero-padded (``+00100.00``; ``+`` when zero); the unit 3 characters,
right-aligned with spaces (``  g``): ``ST,+00100.00  g\\r\\n`` (17 bytes). Commands CR LF terminated: ``Q``
(output at once), ``S`` (output once stable), ``SI``, ``SIR`` (stream), ``C`` (cancel S/SIR), ``Z`` and ``R``
(re-zero), ``T`` (tare), ``?ID`` / ``?SN`` (``ID,xxxx`` / ``SN,xxxxxxxx``). An unknown command answers
``EC,E1`` (E1 = undefined command); Z/R/T are silent unless the AK mode is on (then ASCII ACK, 06h).

Sartorius SBI (Cubis MSE and Signum operating instructions, "SBI commands" and "Data output format"):
commands are ESC + a letter, CR LF optional: ``ESC P`` print, ``ESC T`` tare/zero, ``ESC V`` zero, ``ESC S``
restart, format 2 ``ESC x2_`` (serial number). A 16-character line: sign (``+``/``-``/space), space, 8
characters of digits and decimal point right-aligned, space, 3 characters of unit left-aligned, CR LF:
``+  100.00 g  \\r\\n``. The unit is output only for a stable value (blank when moving). The 22-character form
prefixes a 6-character ID (``N     `` net, ``Stat  `` for the special outputs). Overload ``      H       ``,
underload ``      L       ``.

HX711 line streams (an Arduino/ESP sketch around the HX711 24-bit ADC; 10 or 80 samples/s with its RATE pin):
one reading per line, LF or CR LF ended; the number is a field of the line (comma, semicolon, tab or blank
separated, or ``name: value``), chosen by index. ``t`` CR LF asks the usual sketches to tare.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from benchtool.units import MASS_TO_G, STANDARD_GRAVITY_M_S2

PROTOCOLS = ("hx711-lines", "mt-sics", "a-and-d", "sartorius")

CRLF = b"\r\n"
ESC = b"\x1b"
ACK = b"\x06"

#: Unit factors to grams (the units the scales report thrust in).
UNIT_TO_G = {**MASS_TO_G, "N": 1000.0 / STANDARD_GRAVITY_M_S2}


@dataclass(frozen=True)
class Reading:
    """One weight reading as the scale reported it."""

    value: float  # in `unit`
    unit: str
    stable: bool
    text: str  # the line, without the terminator

    @property
    def grams(self) -> float:
        return self.value * UNIT_TO_G.get(self.unit, 1.0)


@dataclass(frozen=True)
class Reply:
    """A non-weight answer: `kind` ("ack", "error", "busy", "overload", "underload", "id", "tare"...)."""

    kind: str
    text: str
    value: str = ""


# --- MT-SICS --------------------------------------------------------------------------------------------
def mtsics_weight(value: float, unit: str = "g", *, decimals: int = 2, stable: bool = True, ident: str = "S"
                  ) -> bytes:
    num = f"{value:.{decimals}f}"
    if num.startswith("-") and float(num) == 0:
        num = num[1:]
    return f"{ident} {'S' if stable else 'D'} {num:>10} {unit}".encode("ascii") + CRLF


def mtsics_command(cmd: str) -> bytes:
    return cmd.encode("ascii") + CRLF


_MT_WEIGHT = re.compile(r"^(S|T|SI|SU|TA) ([SD]) +(-?[0-9.]+) (\S+)\s*$")


def parse_mtsics(line: str) -> Reading | Reply:
    m = _MT_WEIGHT.match(line)
    if m and m.group(1) in ("S", "SI", "SU"):
        return Reading(float(m.group(3)), m.group(4), m.group(2) == "S", line)
    if m:  # T S <tare weight> <unit>
        return Reply("tare", line, m.group(3))
    parts = line.split(" ", 2)
    if line in ("ES", "ET", "EL"):
        return Reply("error", line)
    if len(parts) >= 2:
        status = parts[1]
        kind = {"A": "ack", "I": "busy", "+": "overload", "-": "underload", "L": "error"}.get(status, "other")
        value = parts[2].strip('"') if len(parts) > 2 else ""
        if parts[0] in ("I4", "I2", "I3") and status == "A":
            kind = "id"
        return Reply(kind, line, value)
    return Reply("other", line)


# --- A&D ------------------------------------------------------------------------------------------------
def and_weight(value: float, unit: str = "g", *, decimals: int = 2, stable: bool = True,
               overload: bool = False) -> bytes:
    header = "OL" if overload else ("ST" if stable else "US")
    if overload:
        digits = 8 - (decimals + 1 if decimals else 0)
        num = ("9" * digits + ("." + "9" * decimals if decimals else ""))
        data = ("+" if value >= 0 else "-") + num
    else:
        body = f"{abs(value):0{8}.{decimals}f}"
        sign = "-" if value < 0 and float(body) != 0 else "+"
        data = sign + body
    return f"{header},{data}{unit:>3}".encode("ascii") + CRLF


def and_command(cmd: str) -> bytes:
    return cmd.encode("ascii") + CRLF


_AND_WEIGHT = re.compile(r"^(ST|US|QT|OL),(?:(?:LO|OK|HI|--),)?([-+][0-9. ]+?)\s*([A-Za-z%]+)\s*$")


def parse_and(line: str) -> Reading | Reply:
    m = _AND_WEIGHT.match(line)
    if m:
        if m.group(1) == "OL":
            return Reply("overload", line)
        return Reading(float(m.group(2).replace(" ", "")), m.group(3), m.group(1) in ("ST", "QT"), line)
    if line.startswith("EC,"):
        return Reply("error", line, line[3:])
    if line.startswith(("ID,", "SN,")):
        return Reply("id", line, line[3:].strip())
    if line == ACK.decode():
        return Reply("ack", line)
    return Reply("other", line)


# --- Sartorius SBI --------------------------------------------------------------------------------------
def sartorius_weight(value: float, unit: str = "g", *, decimals: int = 2, stable: bool = True,
                     header: bool = False) -> bytes:
    num = f"{abs(value):.{decimals}f}"
    sign = "-" if value < 0 and float(num) != 0 else "+"
    line = f"{sign} {num:>8} {(unit if stable else ''):<3}"
    if header:
        line = f"{'N':<6}" + line
    return line.encode("ascii") + CRLF


def sartorius_special(code: str, *, header: bool = False) -> bytes:
    """Overload "H", underload "L" (16-character form: the code at position 7)."""
    line = f"{'':6}{code:<8}"
    if header:
        line = f"{'Stat':<6}" + line
    return line.encode("ascii") + CRLF


def sartorius_command(letter: str) -> bytes:
    return ESC + letter.encode("ascii")


def parse_sartorius(line: str) -> Reading | Reply:
    body = line[6:] if len(line) >= 20 else line  # the 22-character form carries a 6-character ID first
    m = re.match(r"^([-+ ]) +([0-9.]+) ?(\S*)\s*$", body)
    if m:
        sign = -1.0 if m.group(1) == "-" else 1.0
        unit = m.group(3)
        return Reading(sign * float(m.group(2)), unit or "g", bool(unit), line)
    stripped = body.strip()
    if stripped in ("H", "HH"):
        return Reply("overload", line)
    if stripped in ("L", "LL"):
        return Reply("underload", line)
    if "Err" in stripped or "ERR" in stripped:
        return Reply("error", line, stripped)
    return Reply("id", line, stripped) if stripped else Reply("other", line)


# --- HX711 lines ----------------------------------------------------------------------------------------
_SPLIT = re.compile(r"[,;\t ]+")


def hx711_line(fields: list[str]) -> bytes:
    return ",".join(fields).encode("ascii") + CRLF


def parse_hx711(line: str, field: int = -1) -> Reading | Reply:
    """The number in `field` (index into the separated fields; a `name: value` pair counts as its value)."""
    text = line.replace(":", " ").strip()
    parts = [p for p in _SPLIT.split(text) if p]
    nums = []
    for p in parts:
        try:
            nums.append(float(p))
        except ValueError:
            continue
    try:
        # index into the numeric fields: sketches prefix labels ("reading: 12.3") that are not numbers
        return Reading(nums[field], "g", True, line)
    except IndexError:
        return Reply("other", line)


PARSERS = {"mt-sics": parse_mtsics, "a-and-d": parse_and, "sartorius": parse_sartorius,
           "hx711-lines": parse_hx711}
