"""The plant's one error type: bad configuration or input (the CLI turns it into one line, exit 2)."""

from __future__ import annotations


class PlantConfigError(Exception):
    """Bad option, airframe file, replay log, fault spec or endpoint (port in use, unknown protocol)."""
