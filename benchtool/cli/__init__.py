"""The `benchtool` command: one sub-command per verb, each a thin `main(argv)` in its own module.

Modules are imported only when their verb runs, so `benchtool --help` stays fast.
"""

from __future__ import annotations

import importlib
import sys

from benchtool import __version__

#: verb -> (module under benchtool.cli, one-line summary)
VERBS: dict[str, tuple[str, str]] = {
    "simulate": ("simulate", "simulate the controller and triggering rules offline (thesis ch. 3)"),
    "plant": ("plant", "run the replay plant: a simulated board, stands and scale on loopback/ptys"),
    "calibrate": ("calibrate", "sweep a motor's PWM through the board while reading the scale"),
    "fit": ("fit", "fit the thrust constant c_T over the linear PWM window, per battery level"),
    "scale-cal": ("scale_cal", "calibrate a scale with a known mass"),
    "inertia": ("inertia", "moments of inertia from parts, a pendulum, or step logs"),
    "step": ("step", "run a scripted step campaign on the one-axis stand"),
    "report": ("report", "trigger counts and step-response metrics from logs"),
    "export": ("export", "export message types of a tlog or DataFlash log to CSV/Parquet/JSON"),
    "demo": ("demo", "the whole bench on the replay plant, ending in a report"),
    "firmware": ("firmware", "benchtool's on-board Lua script for stock ArduCopter: write it or install it"),
}


def _usage() -> str:
    width = max(len(v) for v in VERBS)
    lines = [
        "usage: benchtool [--version] [--help] <verb> [options]",
        "",
        "verbs:",
        *(f"  {verb:<{width}}  {summary}" for verb, (_, summary) in VERBS.items()),
        "",
        "Run 'benchtool <verb> --help' for a verb's options.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else 2
    if args[0] in ("-V", "--version"):
        print(f"benchtool {__version__}")
        return 0
    verb = args[0]
    if verb not in VERBS:
        print(f"benchtool: error: unknown verb {verb!r} (choose from {', '.join(VERBS)})", file=sys.stderr)
        return 2
    module = importlib.import_module(f"benchtool.cli.{VERBS[verb][0]}")
    return int(module.main(args[1:]) or 0)
