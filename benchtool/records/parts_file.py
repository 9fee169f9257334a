"""Reading parts files (TOML) into `benchtool.model.inertia.Part`s, and pendulum files, with units explicit.

The unit scheme: every quantity's key ends in its unit, `<quantity>_<unit>`, exactly one unit per quantity:
mass `_kg` or `_g`; lengths `_m`, `_cm` or `_mm`; angles `_deg` or `_rad`; times `_s`. So `mass_g = 56` and
`mass_kg = 0.056` say the same, `mass = 56` is an error (no unit), and `mass_g` with `mass_kg` is an error
(two). Every error names the part (by name and 1-based number) and the field, and unknown keys are errors,
so a typo never silently drops a part's dimension. See docs/inertia.md for the whole format.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchtool.model.inertia import SHAPES, Part, Pattern, Tolerance
from benchtool.units import STANDARD_GRAVITY_M_S2, QuantityError
from benchtool.units import parse_quantity as units_parse_quantity

UNITS: dict[str, dict[str, float]] = {
    "mass": {"kg": 1.0, "g": 1e-3},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "angle": {"deg": math.pi / 180.0, "rad": 1.0},
    "time": {"s": 1.0, "ms": 1e-3},
}

#: shape -> (quantity name in the file, dims key(s) in Part.dims_m, required)
_SHAPE_FIELDS: dict[str, tuple[tuple[str, tuple[str, ...], bool], ...]] = {
    "box": (("size", ("size_x", "size_y", "size_z"), True),),
    "cylinder": (("radius", ("radius",), True), ("length", ("length",), True)),
    "disc": (("radius", ("radius",), True), ("thickness", ("thickness",), False)),
    "rod": (("length", ("length",), True),),
    "point": (),
}


class PartsFileError(ValueError):
    """A parts or pendulum file that cannot be used; the message names the file, part and field."""


@dataclass(frozen=True)
class PartsFile:
    path: str
    name: str
    description: str
    parts: list[Part]
    notes: dict[str, Any] = field(default_factory=dict)  # any [notes] table, passed through to outputs


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Table:
    """A TOML table being read: tracks which keys were used, and words its errors with `where`."""

    def __init__(self, data: dict[str, Any], where: str):
        self.data, self.where, self.used = data, where, set()

    def fail(self, key: str, problem: str) -> PartsFileError:
        return PartsFileError(f"{self.where}: field '{key}': {problem}")

    def raw(self, key: str, default: Any = None) -> Any:
        if key in self.data:
            self.used.add(key)
            return self.data[key]
        return default

    def quantity_key(self, base: str, dimension: str, required: bool) -> tuple[str, float] | None:
        keys = [f"{base}_{u}" for u in UNITS[dimension] if f"{base}_{u}" in self.data]
        if len(keys) > 1:
            raise self.fail(keys[1], f"give {base} once (found {', '.join(keys)})")
        if not keys:
            if base in self.data:
                units = ", ".join(f"{base}_{u}" for u in UNITS[dimension])
                raise self.fail(base, f"no unit: name the key with its unit ({units})")
            if required:
                units = " or ".join(f"{base}_{u}" for u in UNITS[dimension])
                raise self.fail(base, f"missing (give {units})")
            return None
        key = keys[0]
        self.used.add(key)
        return key, UNITS[dimension][key[len(base) + 1:]]

    def scalar(self, base: str, dimension: str, *, required: bool = True, minimum: float | None = 0.0,
               strict: bool = True, default: float | None = None) -> float | None:
        found = self.quantity_key(base, dimension, required)
        if found is None:
            return default
        key, scale = found
        value = self.data[key]
        if not _is_number(value):
            raise self.fail(key, f"must be a number, got {value!r}")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise self.fail(key, f"must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
        return float(value) * scale

    def vector(self, base: str, dimension: str, *, required: bool = True, positive: bool = False,
               n: int = 3) -> tuple[float, ...] | None:
        found = self.quantity_key(base, dimension, required)
        if found is None:
            return None
        key, scale = found
        return self._vec(key, self.data[key], scale, positive, n)

    def _vec(self, key: str, value: Any, scale: float, positive: bool, n: int) -> tuple[float, ...]:
        if not (isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value)):
            raise self.fail(key, f"must be a list of {n} numbers, got {value!r}")
        if positive and any(v <= 0 for v in value):
            raise self.fail(key, f"every entry must be > 0, got {value!r}")
        return tuple(float(v) * scale for v in value)

    def vectors(self, base: str, dimension: str) -> tuple[tuple[float, ...], ...] | None:
        found = self.quantity_key(base, dimension, False)
        if found is None:
            return None
        key, scale = found
        value = self.data[key]
        if not (isinstance(value, list) and value):
            raise self.fail(key, f"must be a non-empty list of [x, y, z] positions, got {value!r}")
        return tuple(self._vec(f"{key}[{i}]", v, scale, False, 3) for i, v in enumerate(value))

    def check_unknown(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.fail(extra[0], "unknown field (a typo, or a quantity without its unit?)")


def _read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise
    except tomllib.TOMLDecodeError as exc:
        raise PartsFileError(f"{path}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise PartsFileError(f"{path}: cannot read: {exc}") from exc


def _pattern(table: _Table, key: str) -> Pattern:
    value = table.raw(key)
    if not isinstance(value, dict):
        raise table.fail(key, "must be a table like { count = 4, radius_m = 0.31 }")
    pt = _Table(value, f"{table.where}: field '{key}'")
    count = pt.raw("count")
    if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
        raise pt.fail("count", f"must be a whole number >= 1, got {count!r}")
    radius = pt.scalar("radius", "length", minimum=0.0, strict=False)
    z = pt.scalar("z", "length", required=False, minimum=None, default=0.0)
    start = pt.scalar("start", "angle", required=False, minimum=None, default=0.0)
    rotate = pt.raw("rotate_copies", True)
    if not isinstance(rotate, bool):
        raise pt.fail("rotate_copies", f"must be true or false, got {rotate!r}")
    pt.check_unknown()
    return Pattern(count, radius, z, math.degrees(start), rotate)


def _tolerance(table: _Table, key: str, shape: str) -> Tolerance:
    value = table.raw(key)
    if not isinstance(value, dict):
        raise table.fail(key, "must be a table like { mass_g = 1, position_mm = 2 }")
    tt = _Table(value, f"{table.where}: field '{key}'")
    mass = tt.scalar("mass", "mass", required=False, strict=False, default=0.0)
    position = tt.scalar("position", "length", required=False, strict=False, default=0.0)
    dims: dict[str, float] = {}
    for qname, dkeys, _ in _SHAPE_FIELDS[shape]:
        sigma = tt.scalar(qname, "length", required=False, strict=False)
        if sigma is not None:
            dims.update({d: sigma for d in dkeys})
    tt.check_unknown()
    return Tolerance(mass, dims, position)


def parse_part(data: Any, index: int) -> Part:
    """One [[part]] table -> Part; `index` is 1-based, for the error messages."""
    if not isinstance(data, dict):
        raise PartsFileError(f"part #{index}: must be a table ([[part]]), got {data!r}")
    name = data.get("name")
    if not (isinstance(name, str) and name.strip()):
        raise PartsFileError(f"part #{index}: field 'name': missing or empty (every part needs a name)")
    t = _Table(data, f"part '{name}' (#{index})")
    t.raw("name")
    shape = t.raw("shape")
    if shape not in SHAPES:
        raise t.fail("shape", f"must be one of {', '.join(SHAPES)}, got {shape!r}")
    mass = t.scalar("mass", "mass")
    dims: dict[str, float] = {}
    for qname, dkeys, required in _SHAPE_FIELDS[shape]:
        if len(dkeys) == 3:
            vec = t.vector(qname, "length", positive=True)
            dims.update(dict(zip(dkeys, vec)))
        else:
            v = t.scalar(qname, "length", required=required, strict=required)
            dims[dkeys[0]] = 0.0 if v is None else v
    axis = t.raw("axis", "z")
    if axis not in ("x", "y", "z"):
        raise t.fail("axis", f"must be \"x\", \"y\" or \"z\", got {axis!r}")
    if axis != "z" and shape not in ("cylinder", "disc", "rod"):
        raise t.fail("axis", f"only cylinders, discs and rods have an axis (use rotation_deg for a {shape})")
    rot = t.vector("rotation", "angle", required=False)
    rotation_deg = (0.0, 0.0, 0.0) if rot is None else tuple(math.degrees(a) for a in rot)
    placements = [k for k in data if re.fullmatch(r"(position|positions)_(m|cm|mm)|pattern", k)]
    if len(placements) > 1:
        found = ", ".join(placements)
        raise t.fail(placements[1], f"give one of position, positions or pattern (found {found})")
    pattern = None
    positions: tuple[tuple[float, ...], ...] = ((0.0, 0.0, 0.0),)
    if placements and placements[0] == "pattern":
        pattern = _pattern(t, "pattern")
    elif placements and placements[0].startswith("positions"):
        positions = t.vectors("positions", "length")
    elif placements:
        positions = (t.vector("position", "length"),)
    tolerance = _tolerance(t, "tolerance", shape) if "tolerance" in data else Tolerance()
    t.check_unknown()
    return Part(name=name, shape=shape, mass_kg=mass, dims_m=dims, positions_m=positions, pattern=pattern,
                axis=axis, rotation_deg=rotation_deg, tolerance=tolerance)


def load_parts(path: str | Path) -> PartsFile:
    """Read a parts file; raises PartsFileError naming the part and field of the first problem."""
    data = _read_toml(path)
    top = _Table(data, str(path))
    name = top.raw("name", Path(path).stem)
    description = top.raw("description", "")
    top.raw("schema")
    notes = top.raw("notes", {})
    raw_parts = top.raw("part")
    if not isinstance(raw_parts, list) or not raw_parts:
        raise PartsFileError(f"{path}: no parts (add [[part]] tables)")
    top.check_unknown()
    parts = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_parts, start=1):
        try:
            part = parse_part(raw, i)
        except PartsFileError as exc:
            raise PartsFileError(f"{path}: {exc}") from None
        if part.name in seen:
            raise PartsFileError(f"{path}: part '{part.name}' (#{i}): field 'name': used twice")
        seen.add(part.name)
        parts.append(part)
    notes = dict(notes) if isinstance(notes, dict) else {}
    return PartsFile(str(path), str(name), str(description), parts, notes)


# --- quantities on the command line, and pendulum files ----------------------------------------------------

def parse_quantity(text: str, dimension: str) -> float:
    """'1.2kg', '400 mm', '2.01s' -> SI float. A unit is required."""
    units = UNITS[dimension]
    try:
        return units_parse_quantity(text, units, signed=True)
    except QuantityError as exc:
        if exc.unit is None:
            raise ValueError(f"{text!r} is not a number with a unit (e.g. 1.2{next(iter(units))})") from None
        known = ", ".join(units)
        raise ValueError(f"{text!r}: unit {exc.unit!r} is not a {dimension} (use {known})") from None


@dataclass(frozen=True)
class PendulumSpec:
    kind: str
    mass_kg: float
    length_m: float
    spacing_m: float
    times_s: tuple[float, ...]
    swings_per_timing: int = 1
    tare_kg_m2: float = 0.0
    g_m_s2: float = STANDARD_GRAVITY_M_S2


def load_pendulum(path: str | Path) -> PendulumSpec:
    """A pendulum file: kind, mass_*, length_*, spacing_*, timings_s = [...], optional swings_per_timing,
    tare_kg_m2, g_m_s2 (at the top level or in a [pendulum] table)."""
    data = _read_toml(path)
    if "pendulum" in data and isinstance(data["pendulum"], dict):
        data = data["pendulum"]
    t = _Table(data, f"{path}: pendulum")
    kind = t.raw("kind")
    if kind not in ("bifilar", "trifilar"):
        raise t.fail("kind", f"must be \"bifilar\" or \"trifilar\", got {kind!r}")
    mass = t.scalar("mass", "mass")
    length = t.scalar("length", "length")
    spacing = t.scalar("spacing", "length")
    found = t.quantity_key("timings", "time", True)
    key, scale = found
    times = t.raw(key)
    if not (isinstance(times, list) and times and all(_is_number(v) and v > 0 for v in times)):
        raise t.fail(key, f"must be a non-empty list of positive times, got {times!r}")
    swings = t.raw("swings_per_timing", 1)
    if not (isinstance(swings, int) and not isinstance(swings, bool) and swings >= 1):
        raise t.fail("swings_per_timing", f"must be a whole number >= 1, got {swings!r}")
    tare = t.raw("tare_kg_m2", 0.0)
    if not _is_number(tare):
        raise t.fail("tare_kg_m2", f"must be a number, got {tare!r}")
    g = t.raw("g_m_s2", STANDARD_GRAVITY_M_S2)
    if not (_is_number(g) and g > 0):
        raise t.fail("g_m_s2", f"must be a positive number, got {g!r}")
    t.raw("schema")
    t.raw("name")
    t.check_unknown()
    times_s = tuple(float(v) * scale for v in times)
    return PendulumSpec(kind, mass, length, spacing, times_s, swings, float(tare), float(g))
