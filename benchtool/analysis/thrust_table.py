"""Reading a thrust-stand table as it comes from another stand: a Tyto Robotics RCbenchmark export, or a
home-built stand's CSV (an HX711 on an Arduino) with the columns named on the command line.

What real exports look like (each from a user's file): a UTF-8 byte-order mark, or Windows-1252 bytes (µ as
0xB5); a trailing comma on every line; units in the column names (``ESC signal (µs)``, ``ESC (µs)``, or
``ESC signal`` with no unit holding DShot commands; ``Thrust (gf)``/``(kgf)``/``(N)``; ``(RPM)`` or
``(rad/s)``); 16 to 36 columns; rows shorter or longer than the header; an ``App message`` cell with an
unquoted comma in it; empty cells; blank lines and ``#`` comment lines at the end; time that runs backwards.

Every row is either read or counted in `ReadCounts` (never dropped without a count); every refusal is one
`ThrustInputError` line naming the column, the row and the problem.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from benchtool.units import STAND_FORCE_TO_N, STANDARD_GRAVITY_M_S2

G0 = STANDARD_GRAVITY_M_S2
THRUST_UNITS_TO_N = STAND_FORCE_TO_N
MICROSECONDS = ("µs", "us", "μs", "usec")
TIME_UNITS_TO_S = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "min": 60.0}
SPEED_UNITS_TO_RAD_S = {"rpm": 2 * np.pi / 60.0, "rad/s": 1.0, "hz": 2 * np.pi}
#: DShot: 0 disarmed (motor stopped), 1-47 special commands, 48-2047 throttle
DSHOT_MIN, DSHOT_MAX = 48, 2047
_COL = re.compile(r"^\s*(?P<name>[^()\[\]]+?)\s*[(\[](?P<unit>[^)\]]*)[)\]]\s*$")
_MESSAGE_COLUMNS = ("app message", "message", "messages", "comment", "note", "notes")


class ThrustInputError(ValueError):
    """Bad input data: missing columns, unknown units, unreadable file."""


@dataclass
class ReadCounts:
    """What the reader did with every line of the file (all of it goes in the summary and --json)."""

    data_rows: int = 0  # lines that are neither blank nor a comment
    used_rows: int = 0
    blank_lines: int = 0
    comment_lines: int = 0
    short_rows: int = 0  # fewer cells than the header: the missing cells read as empty
    long_rows: int = 0  # more cells than the header
    message_commas_repaired: int = 0  # an unquoted comma in the message column, joined back
    skipped_empty: dict[str, int] = field(default_factory=dict)  # rows skipped: this needed cell empty
    skipped_not_a_number: dict[str, int] = field(default_factory=dict)
    empty_optional: dict[str, int] = field(default_factory=dict)  # kept, the value unknown (NaN)
    out_of_time_order: int = 0  # rows earlier than the row before (kept, in file order)
    esc_above_2000_us: int = 0  # kept as they are
    dshot_special_commands: int = 0  # DShot 1-47: not throttle, skipped

    @property
    def skipped_rows(self) -> int:
        return (sum(self.skipped_empty.values()) + sum(self.skipped_not_a_number.values())
                + self.dshot_special_commands)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["skipped_rows"] = self.skipped_rows
        return out


@dataclass
class Column:
    index: int
    header: str
    name: str  # lower case, without the unit
    unit: str


@dataclass
class TableOptions:
    """How to read a table: which columns (generic CSV) and what the ESC values are."""

    esc_unit: str | None = None  # None: from the header; "us"; "dshot"
    pwm_column: str | None = None
    thrust_column: str | None = None
    thrust_unit: str | None = None
    voltage_column: str | None = None
    current_column: str | None = None
    time_column: str | None = None
    time_unit: str | None = None


def decode(raw: bytes) -> str:
    """UTF-8 (a byte-order mark dropped), else Windows-1252: older exports write µ as the single byte 0xB5."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def parse_header(cells: list[str]) -> list[Column]:
    cols = []
    for i, h in enumerate(cells):
        m = _COL.match(h)
        if m:
            name = " ".join(m.group("name").lower().split())
            cols.append(Column(i, h.strip(), name, m.group("unit").strip()))
        elif h.strip():
            cols.append(Column(i, h.strip(), " ".join(h.lower().split()), ""))
    return cols


def find_column(cols: list[Column], *names: str) -> Column | None:
    """The first column whose name (or whole header) is one of `names`, case and unit aside."""
    for n in names:
        key = " ".join(n.lower().split())
        for c in cols:
            if c.name == key or c.header.lower() == key:
                return c
    return None


def _rows(text: str, path: str) -> tuple[list[str], list[list[str]], ReadCounts, str]:
    counts = ReadCounts()
    lines = text.splitlines()
    body, first = [], None
    for line in lines:
        s = line.strip()
        if first is None:
            if not s:
                counts.blank_lines += 1
            elif s.startswith("#"):
                counts.comment_lines += 1  # a title or a comment above the header
            else:
                first = line
            continue
        if not s.strip(",;\t "):
            counts.blank_lines += 1
        elif s.startswith("#"):
            counts.comment_lines += 1
        else:
            body.append(line)
    if first is None:
        raise ThrustInputError(f"{path}: empty file")
    delim = max((",", ";", "\t"), key=first.count)
    if first.count(delim) == 0:
        raise ThrustInputError(f"{path}: the first line has no column separator (is this a CSV file?)")
    try:
        header = next(csv.reader([first], delimiter=delim))
        rows = list(csv.reader(io.StringIO("\n".join(body)), delimiter=delim))
    except csv.Error:  # a stray carriage return, binary data: not a CSV
        raise ThrustInputError(f"{path}: not a CSV file (binary data or broken lines)") from None
    counts.data_rows = len(rows)
    return header, rows, counts, delim


def _repair(row: list[str], width: int, message: Column | None, counts: ReadCounts) -> list[str]:
    """Rows longer than the header: an unquoted comma in the message column is joined back; other extra
    cells (empty ones, from a trailing comma) are dropped. Shorter rows are padded with empty cells."""
    if len(row) > width:
        k = len(row) - width
        m = message.index if message is not None else -1
        if m >= 0 and row[m].strip() and any(x.strip() for x in row[m + 1:m + 1 + k]):
            joined = ",".join(row[message.index:message.index + k + 1])
            row = row[:message.index] + [joined] + row[message.index + k + 1:]
            counts.message_commas_repaired += 1
        else:
            counts.long_rows += 1
        row = row[:width]
    elif len(row) < width:
        counts.short_rows += 1
        row = row + [""] * (width - len(row))
    return row


def read_table(raw: bytes, path: str, fmt: str, opt: TableOptions) -> dict[str, Any]:
    """The columns as arrays (t_s, pwm_us, thrust_N, voltage_V, current_A, speed_rad_s, weight), the rows
    used, and how every other row was counted. `fmt` "tyto" finds the columns by Tyto's names; "csv" by
    the names in `opt`."""
    text = decode(raw)
    if "\x00" in text[:4096]:
        raise ThrustInputError(f"{path}: not a CSV file (binary data)")
    header_cells, rows, counts, delim = _rows(text, path)
    cols = parse_header(header_cells)
    width = max(len(header_cells), 1)
    # the trailing comma of every line makes an unnamed last column: the width is the header's
    message = find_column(cols, *_MESSAGE_COLUMNS)
    pick = _pick_columns(cols, path, fmt, opt)
    units = _units(pick, path, fmt, opt)
    decimal_comma = delim == ";"
    needed = [k for k in ("pwm", "thrust", "time") if pick.get(k) is not None]
    values: dict[str, list[float]] = {k: [] for k in pick}
    for row in rows:
        row = _repair(row, width, message, counts)
        got: dict[str, float] = {}
        skip = False
        for key, col in pick.items():
            if col is None:
                continue
            cell = row[col.index].strip() if col.index < len(row) else ""
            if decimal_comma:
                cell = cell.replace(",", ".")
            if not cell:
                if key in needed:
                    counts.skipped_empty[col.header] = counts.skipped_empty.get(col.header, 0) + 1
                    skip = True
                    break
                counts.empty_optional[col.header] = counts.empty_optional.get(col.header, 0) + 1
                got[key] = np.nan
                continue
            try:
                x = float(cell)
            except ValueError:
                x = np.nan
            if not np.isfinite(x):
                if key in needed:
                    bad = counts.skipped_not_a_number
                    bad[col.header] = bad.get(col.header, 0) + 1
                    skip = True
                    break
                counts.empty_optional[col.header] = counts.empty_optional.get(col.header, 0) + 1
            got[key] = x
        if skip:
            continue
        for key in values:
            values[key].append(got.get(key, np.nan))
    arr = {k: np.array(v, float) for k, v in values.items()}
    n = len(arr["pwm"])
    if n == 0:
        what = ", ".join(c.header for c in (pick["pwm"], pick["thrust"], pick.get("time")) if c is not None)
        raise ThrustInputError(f"{path}: no row has numbers in all of {what} "
                               f"({counts.data_rows} data rows read)")
    pwm, esc_label = _esc_values(arr["pwm"], pick["pwm"], units["esc"], opt.esc_unit, fmt, path, counts)
    keep = np.isfinite(pwm)
    t = arr["time"] * units["time"] if pick.get("time") is not None else np.full(n, np.nan)
    if np.isfinite(t).all() and n > 1:
        counts.out_of_time_order = int(np.sum(np.diff(t[keep]) < 0))
    counts.esc_above_2000_us = int(np.sum(pwm[keep] > 2000.0 + 1e-6))
    counts.used_rows = int(keep.sum())
    if counts.used_rows == 0:
        raise ThrustInputError(f"{path}: no row with an ESC throttle value (all {n} are DShot commands 1-47)")

    def opt_col(key: str, factor: float = 1.0) -> np.ndarray:
        return arr[key][keep] * factor if key in arr else np.full(int(keep.sum()), np.nan)

    return {"t_s": t[keep], "pwm_us": pwm[keep], "thrust_N": arr["thrust"][keep] * units["thrust"],
            "voltage_V": opt_col("voltage"), "current_A": opt_col("current"),
            "speed_rad_s": _speed(opt_col, units), "weight": opt_col("weight"),
            "counts": counts, "thrust_unit": pick["thrust"].unit or opt.thrust_unit or "",
            "esc": esc_label, "columns": {k: c.header for k, c in pick.items() if c is not None},
            "n_columns": len(cols)}


def _speed(opt_col, units: dict[str, Any]) -> np.ndarray:
    """rad/s: the optical speed if it reads anything, else the electrical one (NaN without either)."""
    optical = opt_col("speed_optical", units.get("speed_optical", 1.0))
    if np.nan_to_num(optical).any():
        return optical
    return opt_col("speed_electrical", units.get("speed_electrical", 1.0))


def _pick_columns(cols: list[Column], path: str, fmt: str, opt: TableOptions) -> dict[str, Column | None]:
    def named(flag: str, name: str | None) -> Column | None:
        if name is None:
            return None
        c = find_column(cols, name)
        if c is None:
            raise ThrustInputError(f"{path}: {flag} {name!r} is not a column of the header "
                                   f"(columns: {', '.join(c.header for c in cols)})")
        return c

    if fmt == "csv":
        pick = {"pwm": named("--pwm-column", opt.pwm_column),
                "thrust": named("--thrust-column", opt.thrust_column),
                "time": named("--time-column", opt.time_column) or find_column(
                    cols, "time", "t", "t_s", "time_s", "timestamp", "millis", "ms", "time_ms"),
                "voltage": named("--voltage-column", opt.voltage_column),
                "current": named("--current-column", opt.current_column)}
        missing = [f for f, k in (("--pwm-column", "pwm"), ("--thrust-column", "thrust")) if pick[k] is None]
        if missing:
            raise ThrustInputError(f"{path}: --format csv needs {' and '.join(missing)} "
                                   f"(columns: {', '.join(c.header for c in cols)})")
    else:
        pick = {"pwm": find_column(cols, "esc signal", "esc", "esc command", "throttle"),
                "thrust": find_column(cols, "thrust", "load cell", "force"),
                "time": find_column(cols, "time"),
                "voltage": find_column(cols, "voltage"), "current": find_column(cols, "current")}
        missing = [n for n, k in (("ESC signal (µs)", "pwm"), ("Thrust (N|kgf|gf|g)", "thrust"),
                                  ("Time (s)", "time")) if pick[k] is None]
        if missing:
            raise ThrustInputError(f"{path}: missing column(s) {', '.join(missing)} (is this a Tyto CSV? "
                                   "other stands: --format csv --pwm-column NAME --thrust-column NAME)")
    # optical only, electrical only, or both (one of them all zeros when its sensor is not fitted)
    pick["speed_optical"] = find_column(cols, "motor optical speed", "optical speed")
    pick["speed_electrical"] = find_column(cols, "motor electrical speed", "electrical speed", "motor speed",
                                           "rpm", "speed")
    pick["weight"] = find_column(cols, "samples", "sample count", "number of samples", "n samples",
                                 "averaged samples")
    return pick


def _units(pick: dict[str, Column | None], path: str, fmt: str, opt: TableOptions) -> dict[str, Any]:
    thrust = pick["thrust"]
    assert thrust is not None and pick["pwm"] is not None
    unit = thrust.unit
    if fmt == "csv" and opt.thrust_unit:
        if unit and unit != opt.thrust_unit:
            raise ThrustInputError(f"{path}: column {thrust.header!r} says {unit!r}, --thrust-unit says "
                                   f"{opt.thrust_unit!r}")
        unit = opt.thrust_unit
    if not unit:
        raise ThrustInputError(f"{path}: column {thrust.header!r} has no unit: say which with --thrust-unit "
                               f"({'|'.join(THRUST_UNITS_TO_N)}) and --format csv")
    if unit not in THRUST_UNITS_TO_N:
        raise ThrustInputError(f"{path}: unknown thrust unit {unit!r} in column {thrust.header!r} "
                               f"(known: {', '.join(THRUST_UNITS_TO_N)})")
    out: dict[str, Any] = {"thrust": THRUST_UNITS_TO_N[unit], "esc": pick["pwm"].unit}
    t = pick.get("time")
    if t is not None:
        tu = opt.time_unit or t.unit or ("ms" if t.name in ("millis", "ms", "time_ms") else "s")
        if tu not in TIME_UNITS_TO_S:
            raise ThrustInputError(f"{path}: time unit {tu!r} of column {t.header!r} is not s, ms or us")
        out["time"] = TIME_UNITS_TO_S[tu]
    for key in ("speed_optical", "speed_electrical"):
        sp = pick.get(key)
        if sp is not None:
            if sp.unit.lower() in SPEED_UNITS_TO_RAD_S:
                out[key] = SPEED_UNITS_TO_RAD_S[sp.unit.lower()]
            else:
                pick[key] = None  # a speed in an unknown unit is only not used (it names windmilling only)
    return out


def _esc_values(v: np.ndarray, col: Column, unit: str, forced: str | None, fmt: str, path: str,
                counts: ReadCounts) -> tuple[np.ndarray, str]:
    """The ESC column in us. A header unit of us is read as is; no unit (or 'DShot') with values 0-2047
    below 700 is DShot: refused unless --esc-unit dshot, which maps throttle 48-2047 back onto 1000-1999.5 us
    as ArduPilot maps its outputs onto DShot (0 = stopped = 1000 us; 1-47, special commands, skipped and
    counted)."""
    esc_unit = (unit or "").lower()
    if forced is None and esc_unit in (u.lower() for u in MICROSECONDS):
        return v, "us"
    if esc_unit and esc_unit not in ("dshot", "") and forced is None:
        raise ThrustInputError(f"{path}: column {col.header!r}: ESC unit {unit!r} is not microseconds "
                               "(--esc-unit us or dshot says what the values are)")
    lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
    looks_dshot = esc_unit == "dshot" or (lo >= 0 and hi <= DSHOT_MAX and lo < 700)
    if forced == "us":
        return v, "us (--esc-unit us)"
    if forced == "dshot":
        if lo < 0 or hi > DSHOT_MAX:
            raise ThrustInputError(f"{path}: column {col.header!r}: values {lo:g} to {hi:g} are not DShot "
                                   f"commands (0-{DSHOT_MAX})")
        special = (v >= 1) & (v < DSHOT_MIN)
        counts.dshot_special_commands = int(special.sum())
        # ArduPilot's RCOutput sends min(2 (pwm - 1000), 1999) + 48 (0 for 1000 us): the inverse
        pwm = np.where(v < 1, 1000.0, 1000.0 + (v - DSHOT_MIN) / 2.0)
        pwm[special] = np.nan
        return pwm, "DShot commands as ArduPilot's equivalent us: 1000 + (value - 48) / 2"
    if looks_dshot:
        raise ThrustInputError(
            f"{path}: column {col.header!r} (no unit) holds {lo:g} to {hi:g}: DShot commands (0 stopped, "
            f"1-47 special, 48-2047 throttle), not microseconds; c_T is per us of pulse width: pass "
            f"--esc-unit dshot to read them as ArduPilot's equivalent 1000-2000 us, or export in us")
    if fmt == "csv":  # --pwm-column says it is a pulse width
        return v, "us (--pwm-column)"
    raise ThrustInputError(f"{path}: column {col.header!r} has no unit and holds {lo:g} to {hi:g}: say what "
                           "they are with --esc-unit us or --esc-unit dshot")
