"""The JSON sidecar written beside each step run's tlog: what was run, with what, and how it ended.

A sidecar is written when a run starts (outcome "running") and rewritten when it ends, each time atomically
(temporary file then rename), so a crash leaves either the previous state or the new one, never half a file.
A run is finished when its sidecar's outcome is "completed"; `benchtool step --resume` skips those.

Fields (schema "benchtool/step-run", version benchtool.provenance.SCHEMA_VERSION):
    provenance            provenance("step-run"): schema, versions, platform, created_utc
    campaign              {name, source, sha256}
    run                   {index, of, id, rule, rule_code, repeat}
    board                 {url, ...} as the runner saw it
    parameters_requested  {ETC_name: value} the run set
    parameters_read_back  {ETC_name: value} the board answered after setting them
    reference             {via, rate_hz, steps: [{roll_deg, pitch_deg, yaw_deg, hold_s, start_s,
                          board_start_s}]}
    files                 [{role, path, sha256, values}] calibration and inertia files used
    safety                the limits in force
    preflight             {heartbeat_age_s, battery_V, attitude_rate_hz, ...}
    start, stop           {board_time_s, wall_utc}
    outcome               "running" | "completed" | "aborted" | "failed"
    cause                 null, or why the run ended early (limit, fault, signal)
    armed_by_runner       whether benchtool armed the board (then it disarmed it)
    tlog                  the tlog's file name, beside the sidecar
    notes                 operator notes
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from benchtool.jsonsafe import json_default
from benchtool.provenance import SCHEMA_VERSION, provenance

SIDECAR_KIND = "step-run"
SIDECAR_SCHEMA = f"benchtool/{SIDECAR_KIND}"
OUTCOMES = ("running", "completed", "aborted", "failed")
REQUIRED_FIELDS = ("provenance", "campaign", "run", "outcome", "tlog")


class SidecarError(ValueError):
    """A sidecar file that is not one, or is malformed; the message names the field."""


def sidecar_path(tlog_path: str | Path) -> Path:
    """The sidecar beside a tlog: <run>.tlog -> <run>.json."""
    return Path(tlog_path).with_suffix(".json")


def new_sidecar(**fields: Any) -> dict[str, Any]:
    """A sidecar dict with a fresh provenance block and outcome "running", updated with `fields`."""
    data: dict[str, Any] = {"provenance": provenance(SIDECAR_KIND), "outcome": "running", "cause": None}
    data.update(fields)
    return data


def write_sidecar(path: str | Path, data: dict[str, Any]) -> Path:
    """Write atomically (same-folder temporary file, fsync, rename)."""
    path = Path(path)
    missing = [k for k in REQUIRED_FIELDS if k not in data]
    if missing:
        raise SidecarError(f"sidecar lacks {missing[0]}")
    if data["outcome"] not in OUTCOMES:
        raise SidecarError(f"outcome: {data['outcome']!r} is not one of {', '.join(OUTCOMES)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2, sort_keys=False, default=json_default)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a log is for sharing
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """Read and check a sidecar; SidecarError names what is wrong."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SidecarError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise SidecarError(f"{path}: not a JSON object")
    for key in REQUIRED_FIELDS:
        if key not in data:
            raise SidecarError(f"{path}: {key}: missing")
    prov = data["provenance"]
    if not isinstance(prov, dict) or prov.get("schema") != SIDECAR_SCHEMA:
        raise SidecarError(f"{path}: provenance.schema: not {SIDECAR_SCHEMA}")
    if not isinstance(prov.get("schema_version"), int) or prov["schema_version"] > SCHEMA_VERSION:
        raise SidecarError(f"{path}: provenance.schema_version: {prov.get('schema_version')!r} is newer than "
                           f"this benchtool reads ({SCHEMA_VERSION})")
    if data["outcome"] not in OUTCOMES:
        raise SidecarError(f"{path}: outcome: {data['outcome']!r} is not one of {', '.join(OUTCOMES)}")
    return data


def is_finished(path: str | Path) -> bool:
    """True when the sidecar exists, reads, and says the run completed."""
    try:
        return read_sidecar(path)["outcome"] == "completed"
    except (OSError, SidecarError):
        return False
