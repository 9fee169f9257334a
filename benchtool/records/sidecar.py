"""The JSON sidecar written beside each step run's tlog: what was run, with what, and how it ended.

A sidecar is written when a run starts (outcome "running") and rewritten when it ends, each time atomically
(temporary file then rename), so a crash leaves either the previous state or the new one, never half a file.
A run is finished when its sidecar's outcome is "completed"; `benchtool step --resume` skips those.

Fields (schema "benchtool/step-run", version benchtool.provenance.SCHEMA_VERSION): the `Sidecar` type of
benchtool.records.sidecar_schema, each field documented there and rendered from it into docs/step.md
(tests/test_schema_docs.py keeps the page equal to the render).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, cast, get_args

from benchtool.jsonsafe import json_default
from benchtool.provenance import SCHEMA_VERSION, provenance
from benchtool.records.sidecar_schema import Outcome, Sidecar

SIDECAR_KIND = "step-run"
SIDECAR_SCHEMA = f"benchtool/{SIDECAR_KIND}"
OUTCOMES: tuple[Outcome, ...] = get_args(Outcome)
#: the fields a reader can count on (Sidecar's Required ones), in the order a missing one is named
REQUIRED_FIELDS = ("provenance", "campaign", "run", "outcome", "tlog")


class SidecarError(ValueError):
    """A sidecar file that is not one, or is malformed; the message names the field."""


def sidecar_path(tlog_path: str | Path) -> Path:
    """The sidecar beside a tlog: <run>.tlog -> <run>.json."""
    return Path(tlog_path).with_suffix(".json")


def new_sidecar(**fields: Any) -> Sidecar:
    """A sidecar with a fresh provenance block and outcome "running", updated with `fields` (the other
    fields of `Sidecar`, in the order they are to be written)."""
    data = cast(Sidecar, {"provenance": provenance(SIDECAR_KIND), "outcome": "running", "cause": None})
    data.update(fields)
    return data


def write_sidecar(path: str | Path, data: Sidecar) -> Path:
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


def read_sidecar(path: str | Path) -> Sidecar:
    """Read and check a sidecar (its required fields, schema and outcome); SidecarError names what is
    wrong."""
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
    return cast(Sidecar, data)


def is_finished(path: str | Path) -> bool:
    """True when the sidecar exists, reads, and says the run completed."""
    try:
        return read_sidecar(path)["outcome"] == "completed"
    except (OSError, SidecarError):
        return False
