"""Thrust-stand data in: benchtool's raw.csv, Tyto Robotics RCbenchmark CSVs and home-built stands' CSVs,
as one `ThrustData`.

Tyto and generic files are read by `benchtool.analysis.thrust_table` (units from the header or the command
line, every quirk of real exports read or refused in one line, every row not used counted). Thrust is
converted to newtons from the header's unit; an unknown unit is an error, never a guess.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchtool.analysis.thrust_table import (  # noqa: F401 (re-exported: the fit's units)
    G0,
    THRUST_UNITS_TO_N,
    TableOptions,
    ThrustInputError,
    read_table,
)
from benchtool.records.rawcsv import RawCsvError, is_rawcsv, read_rawcsv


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
    speed_rad_s: np.ndarray | None = None  # the motor's speed, when the file has it (windmilling evidence)
    weight: np.ndarray | None = None  # samples each row averaged (an averaged step export that says so)
    phase: np.ndarray | None = None  # benchtool: tare / settle / dwell / ramp / cooldown per sample
    read: dict[str, Any] = field(default_factory=dict)  # what the reader counted (ReadCounts.as_dict())
    esc: str = "us"  # what the ESC column held and how it was read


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
    # the rows the raw.csv reader could not use (cut short by a kill, or of the wrong length): counted
    text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    lines = max(sum(1 for ln in text if ln.strip() and not ln.startswith("#")) - 1, n)
    if n == 0:
        raise ThrustInputError(f"{path}: no samples")
    phase = c.get("phase")
    keep = np.ones(n, bool) if phase is None else np.array([p not in ("tare", "cooldown") for p in phase])
    if phase is not None and "ramp" in set(phase):
        # a ramp sweep: its idle (tare) samples stay, never a plateau (settled 0), for the step from idle
        # to the first level that shows the motor's time constant
        keep = np.array([p != "cooldown" for p in phase])
    # readings taken after the board's motor test timed out (a stalled host): not of the PWM recorded
    lapsed = np.zeros(n, bool) if phase is None else np.array([p == "lapsed" for p in phase])
    keep &= ~lapsed

    def col(name: str, default: float = np.nan) -> np.ndarray:
        return (c[name] if name in c else np.full(n, default))[keep]

    return ThrustData(str(path), "benchtool", col("t_s"), col("pwm_us"), col("thrust_N"), col("voltage_V"),
                      col("current_A"), settled=col("settled", 1.0), step=col("step"),
                      sweep=col("sweep", 0.0),
                      direction=(c["direction"][keep] if "direction" in c else None),
                      meta={"meta": raw.meta, "stop": raw.stop}, sha256=_sha(path),
                      phase=(phase[keep] if phase is not None else None),
                      read={"data_rows": lines, "used_rows": int(keep.sum()), "skipped_rows": lines - n,
                            "malformed_rows": lines - n,
                            "left_out_tare_and_cooldown": int(n - keep.sum() - lapsed.sum()),
                            "left_out_lapsed": int(lapsed.sum())})


def read_tyto(path: Path, options: TableOptions | None = None) -> ThrustData:
    return _read_other(path, "tyto", options or TableOptions())


def read_csv(path: Path, options: TableOptions) -> ThrustData:
    """A home-built stand's CSV: the columns named in `options` (--pwm-column, --thrust-column...)."""
    return _read_other(path, "csv", options)


def _read_other(path: Path, fmt: str, options: TableOptions) -> ThrustData:
    raw = path.read_bytes()
    t = read_table(raw, str(path), fmt, options)
    return ThrustData(str(path), fmt, t["t_s"], t["pwm_us"], t["thrust_N"], t["voltage_V"], t["current_A"],
                      sha256=hashlib.sha256(raw).hexdigest(), thrust_unit=t["thrust_unit"],
                      speed_rad_s=t["speed_rad_s"], weight=t["weight"], read=t["counts"].as_dict(),
                      esc=t["esc"], meta={"columns": t["columns"], "n_columns": t["n_columns"]})


def load(path: str | Path, fmt: str | None = None, options: TableOptions | None = None) -> list[ThrustData]:
    """One file, or every raw*.csv (benchtool) / *.csv (tyto, csv) in a folder, sweeps numbered across
    files. `options` names the columns of a generic CSV and says what unit-less ESC values are."""
    options = options or TableOptions()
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
        if kind == "benchtool":
            out.append(read_benchtool(f))
        else:
            out.append(_read_other(f, "csv" if kind == "csv" else "tyto", options))
    offset = 0.0
    for d in out:  # keep sweeps distinct across files
        if d.sweep is None:
            d.sweep = np.zeros(len(d.t_s))
        d.sweep = d.sweep + offset
        offset = float(np.nanmax(d.sweep)) + 1 if len(d.sweep) else offset
    return out
