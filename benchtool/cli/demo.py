"""`benchtool demo`: the whole bench on the replay plant, ending in a report."""

from __future__ import annotations

import sys
from pathlib import Path

from benchtool.cli.common import RunFailed, check_number, ensure_out_dir, make_parser, print_json, run_verb


def main(argv: list[str] | None = None) -> int:
    parser = make_parser("demo", "Run the whole bench on the replay plant: calibration, fit, inertia, "
                                 "the table5_2 step campaign and its report.")
    parser.add_argument("--out", type=Path, default=Path("demo-out"),
                        help="output folder (default demo-out/)")
    parser.add_argument("--quick", action="store_true",
                        help="a shortened demo (fewer steps and runs), as CI runs")
    parser.add_argument("--speed", type=float, default=None,
                        help="plant speed-up over real time (default 20)")
    parser.add_argument("--firmware", metavar="sitl[:PATH]",
                        help="run it against real ArduCopter firmware (SITL) on the plant's physics, "
                             "with the Lua controller installed on it (docs/sitl.md)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands the demo would run")
    parser.add_argument("--json", action="store_true", help="one JSON summary on stdout")
    args = parser.parse_args(argv)

    def body() -> int:
        from benchtool.procedures.demo import DEMO_SPEED, demo_plan, run_demo, summary_lines

        # the plant's own bounds (benchtool plant --speed)
        check_number("--speed", args.speed, gt=0, le=1000)
        if not args.dry_run:
            ensure_out_dir(args.out)
        if args.dry_run:
            plan = demo_plan(args.quick, firmware=args.firmware)
            subst = {"board": "tcp:127.0.0.1:5760", "scale": "/dev/pts/N", "out": str(args.out)}
            if args.json:
                print_json({"steps": [{"name": s.name, "argv": s.command(**subst)} for s in plan]})
            else:
                for s in plan:
                    prefix = "" if s.param_set is not None else "benchtool "
                    print(f"{prefix}{' '.join(s.command(**subst))}")
            return 0
        echo = (lambda s: print(s, file=sys.stderr)) if args.json else print
        if args.firmware is not None:
            from benchtool.cli.plant_sitl import parse_firmware_spec

            parse_firmware_spec(args.firmware)  # a bad spec is a usage error before anything starts
        result = run_demo(args.out, quick=args.quick, speed=args.speed or DEMO_SPEED, echo=echo,
                          firmware=args.firmware)
        if args.json:
            print_json({"ok": result.ok, "out": str(result.out_dir), "report_html": result.report_html,
                        "plant_pid": result.plant_pid,
                        "steps": result.steps})
        if not result.ok:
            raise RunFailed(f"the demo stopped early; see {result.out_dir / 'demo.json'}")
        if not args.json:
            where = "ArduCopter SITL on the plant's physics" if args.firmware else "the replay plant"
            print(f"\nWhat the bench measured (on {where}):")
            for line in summary_lines(result):
                print(f"  {line}")
            print(f"\nThe report is at {result.report_html}")
        return 0

    return run_verb("demo", body)
