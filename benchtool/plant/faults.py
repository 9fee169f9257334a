"""--fault scenarios: a small spec syntax, NAME@T[+D][:ARG], board time in seconds.

- heartbeat-stop@T          HEARTBEAT stops at T (everything else keeps flowing)
- heartbeat-stop@T+D        ... and resumes after D seconds
- link-drop@T+D             nothing in or out on the MAVLink link from T for D s (no +D: for good)
- scale-silent@T[+D]        the scale stops answering and streaming
- scale-garbage@T[+D]       the scale sends garbage bytes
- battery-collapse@T        the pack's charge is nearly gone and its resistance rises eightfold
- motor-fail@T:N            motor N (1-4) produces no thrust from T on (its PWM is still commanded)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from benchtool.plant.errors import PlantConfigError

FAULT_NAMES = (
    "heartbeat-stop",
    "link-drop",
    "scale-silent",
    "scale-garbage",
    "battery-collapse",
    "motor-fail",
)

_SPEC = re.compile(r"^(?P<name>[a-z-]+)@(?P<t>[0-9.]+)(?:\+(?P<d>[0-9.]+))?(?::(?P<arg>[0-9]+))?$")


@dataclass(frozen=True)
class Fault:
    name: str
    at_s: float
    duration_s: float | None = None  # None: until the end
    arg: int | None = None

    def spec(self) -> str:
        s = f"{self.name}@{self.at_s:g}"
        if self.duration_s is not None:
            s += f"+{self.duration_s:g}"
        if self.arg is not None:
            s += f":{self.arg}"
        return s


def parse_fault(spec: str) -> Fault:
    m = _SPEC.match(spec.strip())
    if not m:
        raise PlantConfigError(
            f"bad --fault {spec!r} (use NAME@T[+D][:N], e.g. heartbeat-stop@5, link-drop@3+2)"
        )
    name = m["name"]
    if name not in FAULT_NAMES:
        raise PlantConfigError(f"unknown fault {name!r} (choose from {', '.join(FAULT_NAMES)})")
    try:
        at = float(m["t"])
        dur = float(m["d"]) if m["d"] is not None else None
    except ValueError:
        raise PlantConfigError(f"bad time in --fault {spec!r}") from None
    arg = int(m["arg"]) if m["arg"] is not None else None
    if name == "motor-fail":
        if arg is None or not 1 <= arg <= 4:
            raise PlantConfigError(
                f"--fault {spec!r}: motor-fail needs a motor number 1-4, e.g. motor-fail@5:3"
            )
    elif arg is not None:
        raise PlantConfigError(f"--fault {spec!r}: {name} takes no :N argument")
    if name in ("battery-collapse", "motor-fail") and dur is not None:
        raise PlantConfigError(f"--fault {spec!r}: {name} is permanent (no +D)")
    return Fault(name, at, dur, arg)
