"""What travels with every log, calibration and report: schema version, package versions, platform.

No I/O at import time; call `provenance()` when writing an output.
"""

from __future__ import annotations

import datetime as _dt
import platform
import sys
from importlib import metadata

from benchtool import __version__

#: Bumped whenever the layout of a benchtool output (CSV header, JSON sidecar, calibration) changes.
SCHEMA_VERSION = 1

_PACKAGES = ("numpy", "scipy", "pandas", "matplotlib", "pymavlink", "pyserial", "numba")


def package_versions() -> dict[str, str]:
    """Installed versions of benchtool's dependencies ("missing" when not installed)."""
    out = {"benchtool": __version__, "python": sys.version.split()[0]}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def provenance(kind: str, **extra: object) -> dict[str, object]:
    """A self-describing header block for an output of `kind` (e.g. "calibration", "step-log")."""
    block: dict[str, object] = {
        "schema": f"benchtool/{kind}",
        "schema_version": SCHEMA_VERSION,
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "versions": package_versions(),
        "platform": platform.platform(),
    }
    block.update(extra)
    return block
