"""Thrust-stand data in: benchtool's raw.csv and Tyto Robotics RCbenchmark CSVs, as one `ThrustData`.

Tyto files are read as they come: a UTF-8 byte-order mark, a trailing comma on every line (an empty last
column), units in the column names (``ESC signal (µs)`` or ``ESC (µs)``, ``Thrust (N)`` / ``(kgf)`` /
``(gf)`` / ``(g)``, ``Voltage (V)``, ``Current (A)``). Thrust is converted to newtons from the header's unit;
an unknown unit is an error, never a guess.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchtool.records.rawcsv import RawCsvError, is_rawcsv, read_rawcsv

G0 = 9.80665
THRUST_UNITS_TO_N = {"N": 1.0, "kgf": G0, "kg": G0, "gf": G0 / 1000.0, "g": G0 / 1000.0,
                     "lbf": 4.4482216152605, "mN": 1e-3}
_COL = re.compile(r"^\s*(?P<name>[^()\[\]]+?)\s*[(\[](?P<unit>[^)\]]*)[)\]]\s*$")


class ThrustInputError(ValueError):
    """Bad input data: missing columns, unknown units, unreadable file."""


@dataclass
class ThrustData:
    source: str
    fmt: str
    t_s: np.ndarray
    pwm_us: np.ndarray
    thrust_N: np.ndarray
    voltage_V: np.ndarray
    current_A: np.ndarray
    settled: np.ndarray | None = None  # 1/0 per sample (benchtool), None when the file has no such flag
    step: np.ndarray | None = None
    sweep: np.ndarray | None = None
    direction: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    sha256: str = ""
    thrust_unit: str = "N"


def sniff_format(path: Path) -> str:
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        first = f.readline()
    return "benchtool" if is_rawcsv(first) else "tyto"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_benchtool(path: Path) -> ThrustData:
    try:
        raw = read_rawcsv(path)
    except RawCsvError as exc:
        raise ThrustInputError(f"{path}: {exc}") from None
    c = raw.columns
    n = len(raw)
    if n == 0:
        raise ThrustInputError(f"{path}: no samples")
    phase = c.get("phase")
    keep = np.ones(n, bool) if phase is None else np.array([p not in ("tare", "cooldown") for p in phase])

    def col(name: str, default: float = np.nan) -> np.ndarray:
        return (c[name] if name in c else np.full(n, default))[keep]

    return ThrustData(str(path), "benchtool", col("t_s"), col("pwm_us"), col("thrust_N"), col("voltage_V"),
                      col("current_A"), settled=col("settled", 1.0), step=col("step"),
                      sweep=col("sweep", 0.0),
                      direction=(c["direction"][keep] if "direction" in c else None),
                      meta={"meta": raw.meta, "stop": raw.stop}, sha256=_sha(path))


def _find(cols: dict[str, tuple[int, str]], *names: str) -> tuple[int, str] | None:
    for n in names:
        if n in cols:
            return cols[n]
    return None


def read_tyto(path: Path) -> ThrustData:
    text = path.read_bytes().decode("utf-8-sig", errors="replace")
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error:  # binary data (a log?), a stray carriage return: not a CSV
        raise ThrustInputError(f"{path}: not a CSV file (binary data or broken lines)") from None
    if not rows:
        raise ThrustInputError(f"{path}: empty file")
    header = rows[0]
    cols: dict[str, tuple[int, str]] = {}
    for i, h in enumerate(header):
        m = _COL.match(h)
        if m:
            cols[m.group("name").strip().lower()] = (i, m.group("unit").strip())
        elif h.strip():
            cols[h.strip().lower()] = (i, "")
    pwm = _find(cols, "esc signal", "esc")
    thrust = _find(cols, "thrust")
    time_c = _find(cols, "time")
    missing = [n for n, c in (("ESC signal (µs)", pwm), ("Thrust (N|kgf|gf|g)", thrust), ("Time (s)", time_c))
               if c is None]
    if missing:
        raise ThrustInputError(f"{path}: missing column(s) {', '.join(missing)} (is this a Tyto CSV?)")
    assert pwm is not None and thrust is not None and time_c is not None
    unit = thrust[1]
    if unit not in THRUST_UNITS_TO_N:
        raise ThrustInputError(f"{path}: unknown thrust unit {unit!r} in column {header[thrust[0]]!r}")
    if pwm[1] not in ("µs", "us", "μs"):
        raise ThrustInputError(f"{path}: ESC column unit {pwm[1]!r} is not microseconds")
    if time_c[1] not in ("s", ""):
        raise ThrustInputError(f"{path}: time unit {time_c[1]!r} is not seconds")
    volt, amp = _find(cols, "voltage"), _find(cols, "current")

    def num(row: list[str], c: tuple[int, str] | None) -> float:
        if c is None or c[0] >= len(row) or not row[c[0]].strip():
            return np.nan
        try:
            return float(row[c[0]])
        except ValueError:
            return np.nan

    data = [r for r in rows[1:] if r and any(x.strip() for x in r)]
    arr = {k: np.array([num(r, c) for r in data]) for k, c in
           (("t", time_c), ("pwm", pwm), ("f", thrust), ("v", volt), ("i", amp))}
    good = np.isfinite(arr["pwm"]) & np.isfinite(arr["f"]) & np.isfinite(arr["t"])
    if good.sum() == 0:
        raise ThrustInputError(f"{path}: no rows with time, ESC signal and thrust")
    thrust_n = arr["f"][good] * THRUST_UNITS_TO_N[unit]
    return ThrustData(str(path), "tyto", arr["t"][good], arr["pwm"][good], thrust_n, arr["v"][good],
                      arr["i"][good], sha256=_sha(path), thrust_unit=unit)


def load(path: str | Path, fmt: str | None = None) -> list[ThrustData]:
    """One file, or every raw*.csv (benchtool) / *.csv (tyto) in a folder, sweeps numbered across files."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.rglob("raw*.csv")) if fmt in (None, "benchtool") else []
        if not files:
            files = sorted(f for f in p.rglob("*.csv") if f.name != "steps.csv")
        if not files:
            raise ThrustInputError(f"{p}: no CSV files in the folder")
    elif p.exists():
        files = [p]
    else:
        raise ThrustInputError(f"no such file or folder: {p}")
    out = []
    for f in files:
        kind = fmt or sniff_format(f)
        if kind == "benchtool" and sniff_format(f) != "benchtool":
            raise ThrustInputError(f"{f}: not a benchtool raw.csv (try --format tyto)")
        out.append(read_benchtool(f) if kind == "benchtool" else read_tyto(f))
    offset = 0.0
    for d in out:  # keep sweeps distinct across files
        if d.sweep is None:
            d.sweep = np.zeros(len(d.t_s))
        d.sweep = d.sweep + offset
        offset = float(np.nanmax(d.sweep)) + 1 if len(d.sweep) else offset
    return out
