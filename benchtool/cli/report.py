"""`benchtool report LOG... --out DIR [--window 5s] [--response] [--infer-updates] [--json]`: trigger counts,
step metrics and response estimates from logs."""

from __future__ import annotations

from benchtool.cli.common import UsageError, ensure_out_dir, make_parser, print_json, run_verb
from benchtool.units import DURATION_TO_S, QuantityError, parse_quantity


def parse_duration_s(text: str) -> float:
    """'5', '5s', '500ms', '0.5 min' -> seconds (positive)."""
    try:
        value = parse_quantity(text, DURATION_TO_S, default="s")
    except QuantityError:
        raise UsageError(f"--window {text!r}: expected a duration such as 5s or 500ms") from None
    if not value > 0:
        raise UsageError(f"--window {text!r}: must be positive")
    return value


def _response_lines(resp: dict) -> list[str]:
    """One line per estimated loop and axis: the numbers, or why not (absent loops are not listed)."""
    lines = []
    for loop, axes in resp.items():
        for axis, d in axes.items():
            if d.get("windows_total") is None:
                continue
            used = f"{d['windows_used']}/{d['windows_total']} windows"
            if d.get("windows_unsampled"):
                used += f", {d['windows_unsampled']} excited ones not sampled"
            if d.get("reason"):
                lines.append(f"{loop} {axis}: no estimate ({used}): {d['reason']}")
            else:
                lines.append(
                    f"{loop} {axis}: rise {_num(d['rise_time_s'])} s, "
                    f"overshoot {_num(d['overshoot_pct'])} %, settling {_num(d['settling_time_s'])} s, "
                    f"delay {_num(d['delay_s'])} s ({used})"
                )
    return lines


def _num(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def main(argv: list[str] | None = None) -> int:
    parser = make_parser(
        "report",
        "Trigger counts, step-response metrics and response estimates from tlogs, DataFlash logs or PX4 "
        "ULogs: "
        "HTML, Markdown, metrics.json and metrics.csv in --out.",
    )
    parser.add_argument(
        "logs", nargs="+", metavar="LOG", help="tlog, DataFlash .bin or PX4 .ulg (sidecar <run>.json read)"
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
    parser.add_argument(
        "--response", action="store_true",
        help="estimate the step response from the flight data of step logs too (every other log gets it)",
    )
    parser.add_argument(
        "--infer-updates", action="store_true",
        help="on logs without the ETC controller, infer control updates from servo output changes",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object (the metrics) on stdout")
    args = parser.parse_args(argv)

    def body() -> int:
        from benchtool.report.build import ReportInputError, build_report

        window_s = parse_duration_s(args.window)
        ensure_out_dir(args.out)  # before any log is read: an unwritable --out is the user's to fix
        try:
            report = build_report(
                args.logs, args.out, window_s=window_s, progress=not args.json, window_from=args.window_from,
                response=args.response, infer_updates=args.infer_updates,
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
                    else (tr.get("note") or "no trigger counts").split(" (")[0]
                )
                print(
                    f"{r['name']}: {r['rule']} {r['rule_parameters']}".rstrip()
                    + f": {upd}; {r['step_status']}"
                )
                for line in _response_lines(r.get("response_estimate") or {}):
                    print(f"  {line}")
            print(f"report: {report['outputs']['html']}")
        return 0

    return run_verb("report", body)
