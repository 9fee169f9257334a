"""`benchtool step`: run a scripted step campaign on the one-axis stand and record every run."""

from __future__ import annotations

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

#: what the help and docs/step.md promise, counted from the fault (board time): detection + reaction
STOP_BOUNDS = (
    "Stops, each counted in board time from the fault itself (detection + reaction): Ctrl-C, SIGTERM, an "
    "angle or battery limit crossed: <= 0.5 s. Heartbeat lost (the board stops heartbeating): the campaign's "
    "heartbeat_timeout_s (2 s) + 0.5 s: <= 2.5 s. This host killed (SIGKILL) or the link lost for good: the "
    "board's ground-station failsafe, enabled by the preflight (FS_GCS_TIMEOUT 1 s, checked at 3.3 Hz), "
    "disarms: <= 1.3 s (the host itself gives up after link_timeout_s, 1 s of wall time, of silence). Arming "
    "refused (DENIED, FAILED, no answer): at its COMMAND_ACK."
)


def _parser():
    p = make_parser("step", "Run a step campaign (reference sequence x triggering rules) on the one-axis "
                            "stand: preflight, references paced by board time, a tlog and a JSON sidecar "
                            "per run. " + STOP_BOUNDS)
    p.add_argument("--board", metavar="URL", help="board link, e.g. tcp:127.0.0.1:5760, udpin:0.0.0.0:14550, "
                                                  "/dev/ttyACM0 (not needed with --dry-run)")
    p.add_argument("--campaign", metavar="NAME|FILE", required=True,
                   help="a built-in campaign (table5_2) or a campaign TOML file")
    p.add_argument("--out", type=Path, default=Path("logs"),
                   help="logs folder; runs go to OUT/<UTC date>/<campaign>/<run>.tlog + .json "
                        "(default logs/)")
    p.add_argument("--arm", action="store_true",
                   help="arm the board before each run (and disarm after); without it, arm it by hand first")
    p.add_argument("--yes", action="store_true", help="do not ask for confirmation before arming")
    p.add_argument("--dry-run", action="store_true", help="print the plan; touch no hardware")
    p.add_argument("--resume", action="store_true",
                   help="continue the latest session of this campaign, skipping runs whose sidecar says "
                        "completed")
    p.add_argument("--runs", metavar="ID,ID", help="only these runs (comma-separated run ids)")
    p.add_argument("--reference-via", choices=("attitude_target", "rc"),
                   help="send references by SET_ATTITUDE_TARGET or RC_CHANNELS_OVERRIDE (default: the "
                        "campaign's, else attitude_target)")
    p.add_argument("--calibration", type=Path, metavar="JSON",
                   help="calibration file whose c_T_N_per_us replaces the campaign's c_T")
    p.add_argument("--inertia", type=Path, metavar="FILE",
                   help="inertia file (JSON with inertia_kg_m2 or J_roll_kg_m2, or a parts TOML) for J")
    p.add_argument("--notes", default="", help="operator notes, written into every run's sidecar")
    p.add_argument("--no-contract-ranges", action="store_true",
                   help="do not reject parameter values outside the board contract's ranges (for a board "
                        "whose limits differ; the read-back still checks what the board took)")
    p.add_argument("--signing-key", metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (its SHA-256, as MAVProxy)")
    p.add_argument("--allow-other-gcs", action="store_true",
                   help="start even while another ground station is on the link (recorded in the sidecars); "
                        "by default the preflight refuses, naming it")
    p.add_argument("--gcs-failsafe-timeout", type=float, default=1.0, metavar="S",
                   help="the FS_GCS_TIMEOUT the preflight sets, in seconds of board time (1-10, default 1): "
                        "the board disarms this long after this host's last heartbeat. Raise it only for a "
                        "simulated board running faster than real time on a busy machine (SITL at --speed "
                        "10: 1 s of board time is 0.1 s of this host's time); the lost-host bound grows too")
    p.add_argument("--heartbeat-timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the first heartbeat (default 5)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def body() -> int:
        from benchtool.procedures.campaign import CampaignError, build_plan, load_campaign

        key = _validate(args)  # the one validation, for the dry run and the real run alike
        try:
            campaign = load_campaign(args.campaign, calibration=args.calibration, inertia=args.inertia,
                                     check_ranges=not args.no_contract_ranges)
        except CampaignError as exc:
            raise UsageError(str(exc)) from None
        plan = build_plan(campaign, arm=args.arm)
        only = [r.strip() for r in args.runs.split(",") if r.strip()] if args.runs is not None else None
        if only == []:  # "--runs ''" or "--runs ,": not a request for every run
            raise UsageError(f"--runs {args.runs!r}: no run ids (comma-separated, e.g. periodic,3.12)")
        if only:
            ids = [r.id for r in plan.runs]
            bad = [r for r in only if r not in ids]
            if bad:
                raise UsageError(f"--runs: no run {bad[0]!r} in {campaign.name} (runs: {', '.join(ids)})")
        if args.dry_run:
            return _dry_run(plan, only, args)
        if not args.board:
            raise UsageError("--board URL is needed (or --dry-run)")
        if args.arm and not args.yes:
            _confirm_arming(campaign.name)
        from benchtool.procedures.step_campaign import campaign_dir

        created = ensure_out_dir(args.out)
        folder = campaign_dir(args.out, campaign.name, resume=args.resume)
        created += [p for p in (folder.parent, folder) if not p.exists()]
        try:
            return _run(plan, only, args, key)
        except BaseException:  # a failed run leaves no empty folder (nor an empty tlog) behind
            _remove_empty(created)
            raise

    return run_verb("step", body)


def _validate(args) -> bytes | None:
    """Every check of the options that the real run makes (the dry run makes the same); the signing key."""
    check_number("--heartbeat-timeout", args.heartbeat_timeout, gt=0, unit=" s")
    check_number("--gcs-failsafe-timeout", args.gcs_failsafe_timeout, ge=1, le=10, unit=" s")
    check_out_folder(args.out, error=UsageError)
    if args.signing_key is None:
        return None
    from benchtool.protocols.signing import signing_key_bytes  # the plant's key syntax

    try:
        return signing_key_bytes(args.signing_key)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _remove_empty(created: list[Path]) -> None:
    """After a failed run: in the folders it created, the empty tlogs (a link no board answered on), then the
    folders left empty."""
    for folder in created:
        for tlog in folder.glob("*.tlog") if folder.is_dir() else ():
            remove_empty_outputs([], (tlog,))
    remove_empty_outputs(created)


def _dry_run(plan, only, args) -> int:
    from benchtool.procedures.step_campaign import campaign_dir

    doc = plan.to_json()
    if only:
        doc["runs"] = [r for r in doc["runs"] if r["id"] in only]
    doc["dry_run"] = True
    doc["arm"] = args.arm
    doc["reference"]["via"] = args.reference_via or doc["reference"]["via"]
    doc["out"] = str(campaign_dir(args.out, plan.campaign.name, resume=args.resume))
    if args.json:
        print_json(doc)
        return 0
    c = plan.campaign
    print(f"campaign {c.name} ({c.source}): {len(doc['runs'])} runs, reference via {doc['reference']['via']} "
          f"at {c.reference.rate_hz:g} Hz, {c.reference.duration_s:g} s each -> {doc['out']}")
    for f in c.controller.files:
        print(f"  {f.role}: {f.path} (sha256 {f.sha256[:12]}) {f.values}")
    for r in doc["runs"]:
        extra = "".join(f" {k}={r[k]:g}" for k in ("alpha", "delta_e") if k in r)
        print(f"run {r['index']}: {r['id']}  rule {r['rule']} (ETC_RULE={r['rule_code']}){extra}")
        for s in r["steps"]:
            print(f"    {s['description']}")
    return 0


def _confirm_arming(name: str) -> None:
    if not sys.stdin.isatty():
        raise UsageError("--arm without --yes needs a terminal to confirm (pass --yes to arm unattended)")
    answer = input(f"Campaign {name}: the board will be ARMED and the motors will spin. Stand clear. "
                   "Type 'yes' to continue: ")
    if answer.strip().lower() != "yes":
        raise UsageError("not confirmed; nothing was armed")


def _run(plan, only, args, key: bytes | None) -> int:
    from benchtool.devices.board import BoardError
    from benchtool.procedures.step_campaign import CampaignExists, run_campaign

    def echo(line: str) -> None:
        print(line, file=sys.stderr)

    progress = not args.json and sys.stderr.isatty()
    try:
        summary = run_campaign(args.board, plan, args.out, arm=args.arm, resume=args.resume, notes=args.notes,
                               only=only, reference_via=args.reference_via, progress=progress, echo=echo,
                               heartbeat_timeout_s=args.heartbeat_timeout, signing_key=key,
                               allow_other_gcs=args.allow_other_gcs,
                               gcs_failsafe_timeout_s=args.gcs_failsafe_timeout)
    except CampaignExists as exc:
        raise UsageError(str(exc)) from None
    except BoardError as exc:
        raise RunFailed(str(exc)) from None
    if args.json:
        print_json(summary)
    else:
        for r in summary["runs"]:
            why = f": {r['cause']}" if r["cause"] else ""
            print(f"{r['index']:>3} {r['id']:<20} {r['outcome']}{why}")
        print(f"{summary['completed']} completed, {summary['skipped']} skipped -> {summary['dir']}")
    if not summary["ok"]:
        raise RunFailed(summary["cause"] or "not every run completed")
    return 0
