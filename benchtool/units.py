"""Units and physical constants: one home, importable from every layer (model included: it imports nothing).

Column names carry their units (`thrust_N`, `pwm_us`); conversions to SI go through the factors here, so a
number like standard gravity is written once.
"""

from __future__ import annotations

__all__ = ["DURATION_TO_S", "FORCE_TO_N", "GRAM_FORCE_N", "KILOGRAM_FORCE_N", "MASS_TO_G",
           "STANDARD_GRAVITY_M_S2"]

#: Standard gravity g0 (m/s^2), exact by definition (3rd CGPM, 1901): the factor between kgf and N, and
#: the value tools fall back to when no local gravity is given.
STANDARD_GRAVITY_M_S2 = 9.80665
#: One kilogram-force and one gram-force in newtons.
KILOGRAM_FORCE_N = STANDARD_GRAVITY_M_S2
GRAM_FORCE_N = STANDARD_GRAVITY_M_S2 / 1000.0
#: Newtons per unit of force, by the unit's name ("g" on a thrust stand's scale means gram-force).
FORCE_TO_N: dict[str, float] = {"N": 1.0, "kgf": KILOGRAM_FORCE_N, "gf": GRAM_FORCE_N, "g": GRAM_FORCE_N}

#: Grams per unit of mass (the avoirdupois pound and ounce, exact by definition).
MASS_TO_G: dict[str, float] = {"g": 1.0, "kg": 1000.0, "mg": 1e-3, "lb": 453.59237, "oz": 28.349523125}
#: Seconds per unit of duration.
DURATION_TO_S: dict[str, float] = {"ms": 1e-3, "s": 1.0, "min": 60.0}
