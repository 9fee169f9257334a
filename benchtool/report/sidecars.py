"""Reading the step runner's JSON sidecars tolerantly: any missing key is allowed, a bad file is a warning.

The runner (records/sidecar.py) writes <run>.json beside <run>.tlog, a
`benchtool.records.sidecar_schema.Sidecar` (campaign, run {id, rule, ...}, parameters_requested /
parameters_read_back, files, start/stop, outcome, ...).
A report must still work on a log with no sidecar, an old one, or a half-written one, so nothing here raises,
and every field is read as possibly missing or malformed (what `load_sidecar` returns is the file's JSON
object, unchecked: a Sidecar by intent only).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

from benchtool.records.sidecar_schema import Sidecar


def load_sidecar(log_path: str | Path) -> tuple[Sidecar | None, str | None]:
    """(sidecar dict or None, warning or None) for the <run>.json beside `log_path`."""
    path = Path(log_path).with_suffix(".json")
    if not path.is_file():
        return None, None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"sidecar {path.name} unreadable ({type(exc).__name__}): ignored"
    if not isinstance(data, dict):
        return None, f"sidecar {path.name} is not a JSON object: ignored"
    return cast(Sidecar, data), None


def _dict(v: Any) -> dict[str, Any]:
    return v if isinstance(v, dict) else {}


def sidecar_summary(data: Sidecar | None) -> dict[str, Any]:
    """The few things a report row shows: campaign, run id, rule, parameters (read back, else requested)."""
    if not data:
        return {}
    run = _dict(data.get("run"))
    campaign = data.get("campaign")
    campaign_name = _dict(campaign).get("name") if isinstance(campaign, dict) else campaign
    params = _dict(data.get("parameters_read_back")) or _dict(data.get("parameters_requested"))
    out: dict[str, Any] = {
        "campaign": campaign_name,
        "run_id": run.get("id", data.get("run_name")),
        "index": run.get("index"),
        "rule": run.get("rule", data.get("rule")),
        "repeat": run.get("repeat"),
        "outcome": data.get("outcome"),
        "cause": data.get("cause"),
        "parameters": {str(k): v for k, v in params.items()},
        # a simulation's prediction for this run (campaign [run.predicted], e.g. from benchtool sweep)
        "predicted": {
            str(k): v for k, v in _dict(run.get("predicted")).items() if isinstance(v, int | float)
        },
        "parameters_source": "read back"
        if _dict(data.get("parameters_read_back"))
        else ("requested" if params else None),
        "files": [
            {k: f.get(k) for k in ("role", "path", "sha256") if k in f}
            for f in data.get("files", [])
            if isinstance(f, dict)
        ]
        if isinstance(data.get("files"), list)
        else [],
    }
    return {k: v for k, v in out.items() if v not in (None, {}, [])}


def reference_from_sidecar(data: Sidecar | None,
                           board_to_run_s: float) -> list[tuple[float, float, float, float, float]]:
    """The references the step runner sent, as (start, end, roll, pitch, yaw) on the run's time axis (s, rad):
    each step from the board time of its first send (`board_start_s`) to `board_end_s`, shifted by
    `board_to_run_s` (run time = board time - shift). Empty when the sidecar has no such steps."""
    import math

    steps = _dict(_dict(data).get("reference")).get("steps") if data else None
    out: list[tuple[float, float, float, float, float]] = []
    for s in steps if isinstance(steps, list) else []:
        try:
            t0, t1 = float(s["board_start_s"]), float(s["board_end_s"])
            angles = [math.radians(float(s.get(k, 0.0))) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
        except (KeyError, TypeError, ValueError):
            return []
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            return []
        out.append((t0 - board_to_run_s, t1 - board_to_run_s, *angles))
    return out
