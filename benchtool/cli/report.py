"""`benchtool report LOG... --out DIR [--window 5s] [--json]`: trigger counts and step metrics from logs."""

from __future__ import annotations

import re

from benchtool.cli.common import UsageError, ensure_out_dir, make_parser, print_json, run_verb
from benchtool.units import DURATION_TO_S

_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|s|min)?\s*$")


def parse_duration_s(text: str) -> float:
    """'5', '5s', '500ms', '0.5 min' -> seconds (positive)."""
    m = _DURATION.match(text)
    if not m:
        raise UsageError(f"--window {text!r}: expected a duration such as 5s or 500ms")
    value = float(m.group(1)) * {None: 1.0, **DURATION_TO_S}[m.group(2)]
    if not value > 0:
        raise UsageError(f"--window {text!r}: must be positive")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = make_parser(
        "report",
        "Trigger counts and step-response metrics from tlogs or DataFlash logs: "
        "HTML, Markdown, metrics.json and metrics.csv in --out.",
    )
    parser.add_argument(
        "logs", nargs="+", metavar="LOG", help="tlog or DataFlash .bin (sidecar <run>.json read)"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the report (created)")
    parser.add_argument(
        "--window",
        default="5s",
        metavar="DURATION",
        help="count control updates in the first DURATION of each run (default 5s)",
    )
    parser.add_argument(
        "--window-from",
        default="main-step",
        choices=("main-step", "first-step", "log"),
        help="where the window opens: the largest reference step (default), the first step, or the log start",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object (the metrics) on stdout")
    args = parser.parse_args(argv)

    def body() -> int:
        from benchtool.report.build import ReportInputError, build_report

        window_s = parse_duration_s(args.window)
        ensure_out_dir(args.out)  # before any log is read: an unwritable --out is the user's to fix
        try:
            report = build_report(
                args.logs, args.out, window_s=window_s, progress=not args.json, window_from=args.window_from
            )
        except ReportInputError as exc:
            raise UsageError(str(exc)) from None
        if args.json:
            print_json(report)
        else:
            for r in report["runs"]:
                tr = r["triggers"]
                upd = (
                    f"{tr['updates']} updates / {tr['baseline_samples']} "
                    f"({tr['percent']:.0f} %, {tr['source']})"
                    if tr.get("updates") is not None and tr.get("percent") is not None
                    else "no trigger counts"
                )
                print(
                    f"{r['name']}: {r['rule']} {r['rule_parameters']}".rstrip()
                    + f": {upd}; {r['step_status']}"
                )
            print(f"report: {report['outputs']['html']}")
        return 0

    return run_verb("report", body)
