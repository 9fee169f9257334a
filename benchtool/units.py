"""Units and physical constants: one home, importable from every layer (model included: it imports no
benchtool module, only the standard library's `re`).

Column names carry their units (`thrust_N`, `pwm_us`); conversions to SI go through the factors here, so a
number like standard gravity is written once, and quantities typed by people ("500ms", "0.5 kg") are read
by `parse_quantity`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

__all__ = ["DURATION_TO_S", "FORCE_TO_N", "GRAM_FORCE_N", "KILOGRAM_FORCE_N", "MASS_TO_G", "POUND_FORCE_N",
           "STAND_FORCE_TO_N", "STANDARD_GRAVITY_M_S2", "QuantityError", "parse_quantity", "split_quantity"]

#: Standard gravity g0 (m/s^2), exact by definition (3rd CGPM, 1901): the factor between kgf and N, and
#: the value tools fall back to when no local gravity is given.
STANDARD_GRAVITY_M_S2 = 9.80665
#: One kilogram-force and one gram-force in newtons.
KILOGRAM_FORCE_N = STANDARD_GRAVITY_M_S2
GRAM_FORCE_N = STANDARD_GRAVITY_M_S2 / 1000.0
#: One pound-force in newtons (the avoirdupois pound times g0, exact by definition).
POUND_FORCE_N = 4.4482216152605
#: Newtons per unit of force, by the unit's name ("g" on a thrust stand's scale means gram-force).
FORCE_TO_N: dict[str, float] = {"N": 1.0, "kgf": KILOGRAM_FORCE_N, "gf": GRAM_FORCE_N, "g": GRAM_FORCE_N}
#: The units of another stand's thrust column (a Tyto export, a home-built stand's CSV), in the order its
#: messages list them: "kg" and "g" there mean kilogram- and gram-force, as on the scale.
STAND_FORCE_TO_N: dict[str, float] = {"N": 1.0, "kgf": KILOGRAM_FORCE_N, "kg": KILOGRAM_FORCE_N,
                                      "gf": GRAM_FORCE_N, "g": GRAM_FORCE_N, "lbf": POUND_FORCE_N, "mN": 1e-3}

#: Grams per unit of mass (the avoirdupois pound and ounce, exact by definition).
MASS_TO_G: dict[str, float] = {"g": 1.0, "kg": 1000.0, "mg": 1e-3, "lb": 453.59237, "oz": 28.349523125}
#: Seconds per unit of duration.
DURATION_TO_S: dict[str, float] = {"ms": 1e-3, "s": 1.0, "min": 60.0}


# --- quantities typed by people -----------------------------------------------------------------------------

#: The number of a command-line quantity: digits with an optional point inside or before them and an
#: exponent ("2", "0.5", ".5", "1e-3"); no sign (a duration or a mass is never negative: "-2s" is not one).
_UNSIGNED = r"[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?"
#: The number of a parts or pendulum file's quantity: as Python's float reads it, a sign and "5." too.
_SIGNED = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FORMS = {signed: re.compile(rf"\s*({number})\s*([a-zA-Z]*)\s*")
          for signed, number in ((False, _UNSIGNED), (True, _SIGNED))}


class QuantityError(ValueError):
    """`text` is not a number with one of the units asked for. `unit` names the unit written when the number
    was fine but the unit is not one of them (None: not a number and a unit at all, or the unit missing);
    each caller words its own message (which flag or field, which examples)."""

    def __init__(self, text: str, unit: str | None = None):
        super().__init__(f"{text!r}: unknown unit {unit!r}" if unit else f"{text!r} is not a quantity")
        self.text, self.unit = text, unit


def split_quantity(text: str, units: Mapping[str, float], *, default: str | None = None,
                   signed: bool = False) -> tuple[float, str]:
    """'500 ms' -> (500.0, 'ms'): the number as written and its unit, one of `units`' names (letters only);
    `default` when none is written (None: a unit is required). `signed`: the files' number grammar (a sign,
    "5.", any digit Python reads) instead of the command line's. Raises QuantityError."""
    m = _FORMS[signed].fullmatch(text)
    if not m:
        raise QuantityError(text)
    unit = m.group(2) or default
    if unit is None:
        raise QuantityError(text)
    if unit not in units:
        raise QuantityError(text, unit)
    return float(m.group(1)), unit


def parse_quantity(text: str, units: Mapping[str, float], *, default: str | None = None,
                   signed: bool = False) -> float:
    """'500 ms' with DURATION_TO_S -> 0.5: the number times its unit's factor (see `split_quantity`)."""
    value, unit = split_quantity(text, units, default=default, signed=signed)
    return value * units[unit]
