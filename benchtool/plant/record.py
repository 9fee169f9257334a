"""--record PATH: JSON lines of every message the board received and every change of its outputs.

Line kinds (every line has "kind" and "t_s", the board time in seconds):
- "header": the first line; provenance, the plant's options and its truth.
- "rx": a message received: "msg" (MAVLink type), "fields" (pymavlink's to_dict() without mavpackettype),
  "src" [system, component], "signed" (bool), and "ignored" (a reason) when the board did not act on it.
- "outputs": the PWM the board drives on servo1..8, "pwm_us" (list of 8), with "reason"
  ("armed", "disarmed", "motor-test", "motor-test-timeout", "control", "servo", ...).
- "event": anything else the board did: "what" ("arm", "disarm", "fault", "param", "reference", ...).
- "end": the last line, with counters ("unsigned_ignored", ...).
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any, TextIO

from benchtool.jsonsafe import json_default
from benchtool.plant.errors import PlantConfigError

#: MAVLink char arrays (bytes) as text; numpy, array.array and the like as lists; anything else as its text
_json_default = partial(json_default, text_bytes=True, duck=True, otherwise="str")


class Recorder:
    """Writes one JSON object per line and flushes each, so a reader sees lines as they happen."""

    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path is not None else None
        self._f: TextIO | None = None
        if self.path is not None:
            try:
                self._f = self.path.open("w", encoding="utf-8")
            except OSError as exc:
                raise PlantConfigError(f"cannot write --record file {self.path}: {exc.strerror}") from None

    @property
    def enabled(self) -> bool:
        return self._f is not None

    def write(self, kind: str, t_s: float, **fields: Any) -> None:
        if self._f is None:
            return
        obj = {"kind": kind, "t_s": round(t_s, 6), **fields}
        self._f.write(json.dumps(obj, default=_json_default, separators=(",", ":")) + "\n")
        self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
