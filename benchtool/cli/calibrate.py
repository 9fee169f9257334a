"""`benchtool calibrate`: sweep one motor's PWM through the board while reading the scale.

A thin layer: the options are parsed and checked here (the one validation, for the dry run and the real run
alike); the run itself, devices, guard and outputs, is `benchtool.procedures.calibration`; the plan and its
steps `benchtool.procedures.thrust_sweep`, the stop paths `benchtool.procedures.safety`.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from benchtool.cli.common import (
    RunFailed,
    UsageError,
    check_number,
    ensure_out_dir,
    make_parser,
    print_json,
    remove_empty_outputs,
    run_verb,
)
from benchtool.out_folder import check_out_folder
from benchtool.protocols.scales import PROTOCOLS as SCALE_PROTOCOLS
from benchtool.units import DURATION_TO_S, FORCE_TO_N, QuantityError, parse_quantity

#: the limit quantities a sweep feeds its guard: any other name would never be checked
LIMIT_NAMES = ("thrust_N", "current_A", "voltage_V")
#: steps a plan may hold (a 0.0001 us step would list 8 million)
MAX_PLAN_STEPS = 100_000
#: --motor-timeout: the board's own stop when this host stops re-sending (it dies, its link drops, its loop
#: hangs). ArduCopter suspends its ground-station failsafe during a motor test, so this is the only board-side
#: stop of a sweep: at most 1.25 s, so that with the keep-alive at a quarter of it motors reach minimum within
#: 1.5 s of board time of the fault whatever the host does
MOTOR_TIMEOUT_RANGE_S = (0.5, 1.25)

#: what the help and docs/calibrate.md promise, counted from the fault (board time): detection + reaction
STOP_BOUNDS = (
    "each bound counts board time from the fault itself (detection + reaction). Ctrl-C, SIGTERM, a crossed "
    "--limit: <= 0.5 s. Heartbeat lost (the board stops talking): 1 s of silence (2 s where the board cannot "
    "heartbeat at 4 Hz) + 0.5 s: <= 1.5 s (2.5 s). Scale silent: 1 s + 0.5 s: <= 1.5 s. This host killed "
    "(SIGKILL), the link lost for good, or this host's loop hung: the board's motor-test timeout, "
    "--motor-timeout after the last keep-alive (which came at or before the fault): <= --motor-timeout "
    "(1 s; at most 1.25 s). (ArduCopter suspends its ground-station failsafe during a motor test; the "
    "preflight enables it all the same, for the moments between tests.) A refused motor command: at its "
    "COMMAND_ACK (none: 1 s of wall time for a step's first command, 1.5 s for a keep-alive). No thrust: at "
    "the end of the second dead level."
)


def parse_duration(text: str, what: str, *, zero_ok: bool = False, min_s: float = 0.0) -> float:
    try:
        value = parse_quantity(text, DURATION_TO_S, default="s")
    except QuantityError:
        raise UsageError(f"{what}: {text!r} is not a duration (e.g. 2s, 500ms)") from None
    if not (value >= 0 if zero_ok else value > 0) or value == float("inf"):
        raise UsageError(f"{what}: {text!r} must be a {'finite' if zero_ok else 'positive, finite'} duration")
    if value < min_s:
        raise UsageError(f"{what}: {text!r} is shorter than {min_s:g} s (a scale reads ~10 times a second)")
    return value


def parse_settle(text: str) -> float | None:
    """'auto', or a spread threshold with a unit: 0.02N, 2g, 0.002kgf (as newtons)."""
    if text == "auto":
        return None
    try:
        value = parse_quantity(text, FORCE_TO_N, default="N")
    except QuantityError:
        raise UsageError(f"--settle: {text!r} is neither 'auto' nor a threshold like 0.02N or 2g") from None
    if not 0 < value < float("inf"):  # 0: nothing ever settles; inf: everything does at once
        raise UsageError(f"--settle: {text!r} must be a positive, finite threshold")
    return value


def parse_pwm(text: str) -> tuple[float, float, float]:
    parts = text.split(":")
    try:
        lo, hi, step = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--pwm: {text!r} is not LO:HI:STEP in us (e.g. 1100:1900:25)") from None
    if not (800 <= lo <= hi <= 2200) or not step > 0:
        raise UsageError(f"--pwm: {text!r} must satisfy 800 <= LO <= HI <= 2200 and STEP > 0")
    if not 1 <= step < float("inf"):  # PWM outputs resolve 1 us
        raise UsageError(f"--pwm: {text!r}: STEP must be a finite number of us, at least 1")
    return lo, hi, step


def _ramp_rate(text: str) -> float:
    try:
        value = float(text.removesuffix("us/s"))
    except ValueError:
        raise UsageError(f"--ramp-rate: {text!r} is not a rate in us/s (e.g. 20)") from None
    if not 0.1 <= value <= 10000:  # a rate of 0 never ends; an infinite one is a step
        raise UsageError(f"--ramp-rate: {text!r} must be 0.1-10000 us/s")
    return value


def build_parser():
    p = make_parser("calibrate", "Sweep a motor's PWM through the board while reading the scale; every "
                                 "raw sample goes to OUT/raw.csv as it is taken. Stops: " + STOP_BOUNDS)
    p.add_argument("--board", help="MAVLink URL of the board (tcp:, udpin:, a serial path...)")
    p.add_argument("--baud", type=int, default=115200, help="board serial baud rate")
    p.add_argument("--scale", help="pyserial URL of the scale (/dev/ttyUSB0, a pty, socket://...)")
    p.add_argument("--scale-protocol", choices=SCALE_PROTOCOLS)
    p.add_argument("--scale-baud", type=int, default=9600)
    p.add_argument("--scale-field", type=int, default=-1,
                   help="HX711 lines: which number on the line is the reading (default the last)")
    p.add_argument("--scale-id", help="identity under which the scale's calibration is stored (HX711)")
    p.add_argument("--scale-store", type=Path, help="scale calibration store (default ~/.config/benchtool)")
    p.add_argument("--motor", type=int, default=1,
                   help="the motor on the thrust stand, numbered as ArduCopter's motor test numbers it: its "
                        "test order, 1 = A, 2 = B, ... as in Mission Planner's motor test (quad X: A front "
                        "right = output 1, B rear right = output 4, C rear left = output 2, D front left = "
                        "output 3); with --servo, the board output (servo N)")
    p.add_argument("--servo", action="store_true", help="drive it with DO_SET_SERVO instead of a motor test")
    p.add_argument("--pwm", default="1100:1900:25", help="LO:HI:STEP in us (default 1100:1900:25)")
    p.add_argument("--sweep", default="up", choices=("up", "down", "updown", "random", "ramp"),
                   help="step order, or ramp: a step to LO, then a ramp to HI and back (STEP unused)")
    p.add_argument("--ramp-rate", default="20", metavar="US_PER_S",
                   help="--sweep ramp: the ramp's rate in us per second of board time (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sweep order")
    p.add_argument("--dwell", default="2s", help="averaging time per step after it settled (default 2s)")
    p.add_argument("--settle", default="auto", help="'auto' or a spread threshold (0.02N, 2g)")
    p.add_argument("--settle-window", default="0.6s", help="window of the settle test (default 0.6s)")
    p.add_argument("--settle-timeout", default="6s", help="give up waiting to settle after this")
    p.add_argument("--repeat", type=int, default=1, help="number of sweeps")
    p.add_argument("--cooldown", default="0s", help="idle time between sweeps")
    p.add_argument("--limit", action="append", default=[], metavar="EXPR",
                   help="stop when crossed: thrust_N<=8, current_A<=30, voltage_V>=19.8 (repeatable)")
    p.add_argument("--motor-timeout", default="1s",
                   help="motor-test timeout sent to the board (re-sent every quarter of it, at most every "
                        "0.25 s of board time); if the host stops re-sending, the board stops the motor "
                        "after this; 0.5s to 1.25s (default 1s)")
    p.add_argument("--allow-other-gcs", action="store_true",
                   help="start even while another ground station is on the link (recorded in the metadata); "
                        "by default calibrate refuses, naming it")
    p.add_argument("--lever-ratio", type=float, default=1.0, help="thrust per unit force on the scale")
    p.add_argument("--heartbeat-timeout", type=float, default=5.0, help="s to wait for the first heartbeat")
    p.add_argument("--scale-timeout", type=float, default=3.0, help="s to wait for the scale's first reading")
    p.add_argument("--scale-silence", type=float, default=1.0, metavar="S",
                   help="stop when the scale has said nothing for S s of board time (default 1; raise it for "
                        "a scale that prints slower than twice a second)")
    p.add_argument("--out", type=Path, help="output folder (raw.csv, run.json, steps.csv)")
    p.add_argument("--yes", action="store_true", help="skip the operator's confirmation")
    p.add_argument("--dry-run", action="store_true", help="print the planned steps and expected duration")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_verb("calibrate", lambda: _body(args))


def _plan(args):
    from benchtool.procedures.safety import Limit
    from benchtool.procedures.thrust_sweep import SettleSpec, plan_sweep

    lo, hi, step = parse_pwm(args.pwm)
    settle = SettleSpec(threshold_N=parse_settle(args.settle),
                        window_s=parse_duration(args.settle_window, "--settle-window", min_s=0.1),
                        timeout_s=parse_duration(args.settle_timeout, "--settle-timeout"))
    for text in args.limit:
        try:
            limit = Limit.parse(text)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        if limit.name not in LIMIT_NAMES:  # a typo would be a limit that is never checked
            raise UsageError(f"--limit {text!r}: a sweep can limit {', '.join(LIMIT_NAMES)}, "
                             f"not {limit.name!r}")
        check_number(f"--limit {text!r}: the bound", limit.bound)
    if args.repeat < 1:
        raise UsageError("--repeat must be at least 1")
    if not 1 <= args.motor <= 16:
        raise UsageError(f"--motor must be a motor-test number (--servo: an output) 1-16, got {args.motor}")
    check_number("--lever-ratio", args.lever_ratio, gt=0)
    check_number("--heartbeat-timeout", args.heartbeat_timeout, gt=0, unit=" s")
    check_number("--scale-timeout", args.scale_timeout, gt=0, unit=" s")
    check_number("--scale-silence", args.scale_silence, gt=0, unit=" s")
    for flag, baud in (("--baud", args.baud), ("--scale-baud", args.scale_baud)):
        if baud <= 0:
            raise UsageError(f"{flag} must be a positive baud rate, got {baud}")
    motor_timeout = parse_duration(args.motor_timeout, "--motor-timeout")
    lo_s, hi_s = MOTOR_TIMEOUT_RANGE_S
    if not lo_s <= motor_timeout <= hi_s:
        raise UsageError(f"--motor-timeout must be between {lo_s:g} s and {hi_s:g} s (the board's own stop "
                         f"if this host stops re-sending), got {args.motor_timeout!r}")
    n_levels = math.floor((hi - lo) / step) + 1
    if n_levels * args.repeat * (2 if args.sweep == "updown" else 1) > MAX_PLAN_STEPS:
        raise UsageError(f"--pwm {args.pwm} x --repeat {args.repeat}: more than {MAX_PLAN_STEPS:,} steps")
    try:
        plan = plan_sweep(lo, hi, step, mode=args.sweep, repeat=args.repeat,
                          dwell_s=parse_duration(args.dwell, "--dwell", min_s=0.1),
                          cooldown_s=parse_duration(args.cooldown, "--cooldown", zero_ok=True),
                          seed=args.seed, ramp_us_per_s=_ramp_rate(args.ramp_rate))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return plan, settle, motor_timeout


def _body(args) -> int:
    from benchtool.procedures.thrust_sweep import expected_duration_s

    plan, settle, motor_timeout = _plan(args)  # the one validation, for the dry run and the real run alike
    typical, worst = expected_duration_s(plan, settle)
    if args.dry_run:
        if args.json:
            print_json({"steps": [s.to_json() for s in plan], "expected_s": typical, "worst_case_s": worst,
                        "limits": args.limit})
        else:
            for s in plan:
                print(s.describe())
            print(f"{len(plan)} steps; expected {typical:.0f} s (worst case {worst:.0f} s) of board time")
        return 0
    missing = [o for o, v in (("--board", args.board), ("--scale", args.scale),
                              ("--scale-protocol", args.scale_protocol), ("--out", args.out)) if not v]
    if missing:
        raise UsageError(f"missing {', '.join(missing)}")
    check_out_folder(args.out, error=UsageError)
    if not args.yes:
        if not sys.stdin.isatty():
            raise UsageError("the stand must be confirmed clear: run on a terminal or pass --yes")
        answer = input(f"Motor {args.motor} will spin up to {max(s.pwm_us for s in plan):g} us. "
                       "Is the stand clear and the prop secured? [y/N] ")
        if answer.strip().lower() not in ("y", "yes"):
            raise UsageError("not confirmed by the operator")
    return _run(args, plan, settle, typical, motor_timeout)


def _run(args, plan, settle, typical_s: float, motor_timeout: float) -> int:
    out: Path = args.out
    created = ensure_out_dir(out)
    try:
        return _run_in(args, plan, settle, typical_s, motor_timeout)
    except BaseException:  # a failed run leaves no empty folder (nor an empty tlog) behind
        remove_empty_outputs(created, (out / "board.tlog",))
        raise


def _run_in(args, plan, settle, typical_s: float, motor_timeout: float) -> int:
    from benchtool.procedures.calibration import (
        CalibrationFailed,
        CalibrationSetup,
        CalibrationSetupError,
        run_calibration,
    )

    setup = CalibrationSetup(
        board_url=args.board, baud=args.baud, scale_url=args.scale, scale_protocol=args.scale_protocol,
        scale_baud=args.scale_baud, scale_field=args.scale_field, scale_id=args.scale_id,
        scale_store=args.scale_store, out=args.out, motor=args.motor, use_servo=args.servo,
        lever_ratio=args.lever_ratio, motor_timeout_s=motor_timeout, limits=tuple(args.limit),
        allow_other_gcs=args.allow_other_gcs, heartbeat_timeout_s=args.heartbeat_timeout,
        scale_timeout_s=args.scale_timeout, scale_silence_s=args.scale_silence,
        parameters={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()})

    def warn(line: str) -> None:
        print(f"benchtool calibrate: warning: {line}", file=sys.stderr)

    try:
        summary = run_calibration(setup, plan, settle, typical_s, make_progress=lambda: _progress(args, plan),
                                  warn=warn)
    except CalibrationFailed as exc:
        raise RunFailed(str(exc)) from None
    except CalibrationSetupError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print_json(summary)
    if summary["reason"] != "completed":
        raise RunFailed(f"stopped: {summary['reason']} (motor commanded to minimum; raw.csv kept)")
    if not args.json:
        print(f"{summary['steps']} steps recorded in {summary['raw_csv']}")
    return 0


def _progress(args, plan):
    """tqdm on stderr with live thrust, voltage and current (off with --json or without a terminal)."""
    if args.json or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    total = sum(1 for s in plan if s.direction != "cooldown")
    bar = tqdm(total=total, file=sys.stderr, unit="step", dynamic_ncols=True)

    def update(index, res, live):
        bar.set_postfix_str(f"{live['thrust_N']:.3f} N  {live['voltage_V']:.2f} V  {live['current_A']:.2f} A",
                            refresh=False)
        if res is not None:
            bar.update(1)
        else:
            bar.refresh()

    update.close = bar.close  # type: ignore[attr-defined]
    return update
