"""The files a campaign takes constants from: c_T from a calibration, J from an inertia result or parts file.

Each value comes with the file's path and sha256, so a run's sidecar says exactly which file it used. Errors
are InputFileError (a ValueError) with `field` = "calibration" or "inertia" and a message naming the file.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class InputFileError(ValueError):
    """A calibration or inertia file that cannot be used; `field` is its role."""

    def __init__(self, field_name: str, problem: str) -> None:
        self.field = field_name
        self.problem = problem
        super().__init__(f"{field_name}: {problem}")


@dataclass(frozen=True)
class FileRef:
    """A calibration or inertia file the campaign took a value from, with its hash for the sidecar."""

    role: str
    path: str
    sha256: str
    values: dict[str, float]


def _read_json(path: Path, role: str) -> tuple[dict[str, Any], str]:
    raw = path.read_bytes()
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(role, f"{path} is not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise InputFileError(role, f"{path} must hold a JSON object")
    return data, hashlib.sha256(raw).hexdigest()


def _find_number(data: dict[str, Any], key: str) -> float | None:
    """`key` at the top level, or inside a `recommended`/`result`/`fit` object (calibration layouts vary)."""
    for holder in (data, data.get("recommended"), data.get("result"), data.get("fit")):
        if isinstance(holder, dict) and isinstance(holder.get(key), int | float) and \
                not isinstance(holder.get(key), bool):
            return float(holder[key])
    return None


def read_calibration_file(path: Path) -> FileRef:
    """c_T (N per us of pulse width) from a calibration JSON: `c_T_N_per_us`, top level or under
    `recommended`."""
    data, digest = _read_json(path, "calibration")
    c_T = _find_number(data, "c_T_N_per_us")
    if c_T is None or not c_T > 0:
        raise InputFileError("calibration", f"{path} has no positive c_T_N_per_us")
    return FileRef(role="calibration", path=str(path), sha256=digest, values={"c_T_N_per_us": c_T})


def read_inertia_file(path: Path) -> FileRef:
    """J1 (roll) and J2 (yaw) from an inertia JSON: `inertia_kg_m2` (3x3, diagonal list or {x,y,z}), or
    `J_roll_kg_m2` (the one-axis stand's identified value, with `J_yaw_kg_m2` if present), or `J_kg_m2` of an
    identification or pendulum about the roll (or pitch) axis; or from a parts file (TOML)."""
    if path.suffix == ".toml":
        return _inertia_from_parts(path)
    data, digest = _read_json(path, "inertia")
    values: dict[str, float] = {}
    J = data.get("inertia_kg_m2")
    if J is None and isinstance(data.get("result"), dict):
        J = data["result"].get("inertia_kg_m2")
    diag = _diagonal(J)
    if diag is not None:
        values = {"J1_kg_m2": diag[0], "J2_kg_m2": diag[2]}
    else:
        J_roll = _find_number(data, "J_roll_kg_m2")
        if J_roll is None and str(data.get("axis", "roll")).lower() in ("roll", "pitch", "x", "y"):
            J_roll = _find_number(data, "J_kg_m2")  # `benchtool inertia --identify` or `--pendulum`
        if J_roll is not None:
            values = {"J1_kg_m2": J_roll}
            J_yaw = _find_number(data, "J_yaw_kg_m2")
            if J_yaw is not None:
                values["J2_kg_m2"] = J_yaw
    if not values or not all(v > 0 for v in values.values()):
        raise InputFileError("inertia", f"{path} has no positive inertia_kg_m2 or J_roll_kg_m2")
    return FileRef(role="inertia", path=str(path), sha256=digest, values=values)


def _inertia_from_parts(path: Path) -> FileRef:
    """A parts file (TOML, benchtool.records.parts_file): the summed tensor's diagonal about the centre of
    mass."""
    from benchtool.model.inertia import mass_properties
    from benchtool.records.parts_file import PartsFileError, load_parts

    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        J = mass_properties(load_parts(path).parts).inertia_kg_m2
    except (PartsFileError, ValueError) as exc:
        raise InputFileError("inertia", str(exc)) from None
    return FileRef(role="inertia", path=str(path), sha256=digest,
                   values={"J1_kg_m2": float(J[0][0]), "J2_kg_m2": float(J[2][2])})


def _diagonal(J: Any) -> tuple[float, float, float] | None:
    try:
        if isinstance(J, dict):
            keys = [("x", "y", "z"), ("Jx", "Jy", "Jz"), ("xx", "yy", "zz"), ("Jxx", "Jyy", "Jzz")]
            for kx, ky, kz in keys:
                if kx in J:
                    return float(J[kx]), float(J[ky]), float(J[kz])
            return None
        if isinstance(J, list) and len(J) == 3:
            if all(isinstance(r, list) for r in J):
                return float(J[0][0]), float(J[1][1]), float(J[2][2])
            return float(J[0]), float(J[1]), float(J[2])
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    return None
