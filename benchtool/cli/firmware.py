"""`benchtool firmware`: benchtool's on-board Lua script for stock ArduPilot: write it out, or install it.

    benchtool firmware script --out DIR            # the .lua, a .parm of the ETC_ defaults, firmware.json
    benchtool firmware install --board URL         # MAVFTP upload, SCR_ENABLE, reboot, ETC_ parameters check
    benchtool firmware install --board URL --dry-run
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from typing import Any

from benchtool.cli.common import (
    RunFailed,
    UsageError,
    check_number,
    ensure_out_dir,
    make_parser,
    print_json,
    run_verb,
)
from benchtool.model.params import VARIANTS

EPILOG = """\
examples:
  benchtool firmware script --out firmware/ [--variant thesis] [--json]
  benchtool firmware install --board /dev/ttyACM0 --dry-run     # the steps; nothing is touched
  benchtool firmware install --board /dev/ttyACM0 [--scripts-dir /APM/scripts] [--json]
  options of install: --board, --variant, --scripts-dir, --dry-run, --baud, --signing-key,
  --heartbeat-timeout, --reboot-timeout, --json ('benchtool firmware install --help').
  Exit 2: the board cannot take the script (no scripting, ArduCopter older than 4.4, armed, no SD card) or
  the upload failed (nothing is left enabled); exit 1: the board did not come back after its reboot or shows
  no ETC_ parameters. See docs/firmware.md.
"""


def _parser():
    p = make_parser("firmware", "benchtool's on-board controller for stock ArduCopter (4.4+, Lua scripting): "
                                "write the script, or install it on a board over MAVFTP.")
    import argparse

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    sub = p.add_subparsers(dest="action", metavar="{script,install}")
    sub.required = True
    s = sub.add_parser("script", help="write the Lua script and a .parm file of the ETC_ defaults")
    s.add_argument("--out", type=Path, required=True, help="folder to write into (created if missing)")
    s.add_argument("--variant", choices=VARIANTS,
                   help="the controller variant the script defaults to (ETC_VARIANT; default corrected)")
    s.add_argument("--json", action="store_true", help="one JSON object on stdout")
    i = sub.add_parser("install", help="upload the script to the board's APM/scripts, enable scripting, "
                                       "reboot, and check that the ETC_ parameters appear")
    i.add_argument("--board", metavar="URL", help="board link, e.g. /dev/ttyACM0, tcp:127.0.0.1:5760, "
                                                  "udpin:0.0.0.0:14550 (not needed with --dry-run)")
    i.add_argument("--variant", choices=VARIANTS, help="as for 'script'")
    i.add_argument("--scripts-dir", metavar="PATH",
                   help="the board's scripts folder over MAVFTP (default: /APM/scripts on an SD card, "
                        "/scripts on SITL, found by listing the board)")
    i.add_argument("--dry-run", action="store_true", help="list the steps; touch nothing")
    i.add_argument("--baud", type=int, default=115200, help="board serial baud rate (default 115200; a "
                                                             "telemetry radio: 57600)")
    i.add_argument("--signing-key", metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (its SHA-256, as MAVProxy)")
    i.add_argument("--heartbeat-timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for a heartbeat (default 5)")
    i.add_argument("--reboot-timeout", type=float, default=90.0, metavar="S",
                   help="seconds to wait for the board to come back after the reboot (default 90)")
    i.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return p


def _bundle(variant: str | None) -> dict[str, Any]:
    """The script and what goes with it, from `benchtool.firmware.script` (one source of truth)."""
    from benchtool.firmware import script as fw

    variant = variant or "corrected"
    text = fw.render_script(variant)
    data = text.encode("utf-8")
    from benchtool.devices.board_ftp import ardupilot_crc32

    return {"name": fw.SCRIPT_NAME, "text": text, "parm": fw.etc_defaults_parm(variant),
            "heap_b": int(fw.SCR_HEAP_SIZE), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
            "crc32": f"{ardupilot_crc32(data):08x}"}


def contract_fingerprint() -> str:
    """A short hash of the board contract's parameter table and event layout: which contract a file is for."""
    from benchtool.protocols import board_contract as bc

    rows = [f"{p.name}|{p.default!r}|{p.minimum!r}|{p.maximum!r}|{p.integer}" for p in bc.ALL_PARAMS]
    rows += [f"{n}|{u}" for n, u in bc.EVENT_FIELDS]
    return hashlib.sha256("\n".join(rows).encode()).hexdigest()[:12]


def _contract_version() -> str:
    from benchtool.protocols import board_contract as bc

    version = getattr(bc, "CONTRACT_VERSION", None)
    return f"{version} (sha256 {contract_fingerprint()})" if version is not None else \
        f"sha256 {contract_fingerprint()}"


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return run_verb("firmware", lambda: _script(args) if args.action == "script" else _install(args))


def _script(args) -> int:
    import json

    from benchtool import __version__
    from benchtool.provenance import provenance

    ensure_out_dir(args.out)
    b = _bundle(args.variant)
    script_path = args.out / b["name"]
    parm_path = args.out / (Path(b["name"]).stem + "-defaults.parm")
    script_path.write_text(b["text"], encoding="utf-8")
    header = (f"# ETC_ defaults of benchtool's on-board script {b['name']}\n"
              f"# benchtool {__version__}; board contract {_contract_version()}\n"
              f"# script sha256 {b['sha256']}; load after the script has run once (the ETC_ parameters exist "
              "only then)\n")
    parm_path.write_text(header + b["parm"].rstrip("\n") + "\n", encoding="utf-8")
    doc = {**provenance("firmware-script"), "contract": _contract_version(), "script": str(script_path),
           "parm": str(parm_path), "variant": args.variant, "bytes": b["bytes"], "sha256": b["sha256"],
           "crc32_ardupilot": b["crc32"], "heap_bytes": b["heap_b"]}
    (args.out / "firmware.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print_json(doc)
    else:
        print(f"wrote {script_path} ({b['bytes']} bytes, needs SCR_HEAP_SIZE >= {b['heap_b']})")
        print(f"wrote {parm_path}")
        print("install it: benchtool firmware install --board URL (or copy it to APM/scripts on the SD card)")
    return 0


def _install(args) -> int:
    from benchtool.procedures.firmware_install import (
        InstallFailed,
        InstallRefused,
        install_plan,
        run_install,
    )

    check_number("--heartbeat-timeout", args.heartbeat_timeout, gt=0, unit=" s")
    check_number("--reboot-timeout", args.reboot_timeout, gt=0, unit=" s")
    if args.baud <= 0:
        raise UsageError(f"--baud must be a positive baud rate, got {args.baud}")
    key = None
    if args.signing_key is not None:
        from benchtool.protocols.signing import signing_key_bytes

        try:
            key = signing_key_bytes(args.signing_key)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    b = _bundle(args.variant)
    if args.dry_run:
        plan = install_plan(b["name"], b["bytes"], b["heap_b"], args.scripts_dir)
        doc = {"dry_run": True, "board": args.board, "script": b["name"], "bytes": b["bytes"],
               "sha256": b["sha256"], "heap_bytes": b["heap_b"],
               "steps": [{"index": n, "name": s.name, "description": s.description}
                         for n, s in enumerate(plan, 1)]}
        if args.json:
            print_json(doc)
        else:
            print(f"install {b['name']} ({b['bytes']} bytes) on {args.board or '<board>'}:")
            for st in doc["steps"]:
                print(f"  {st['index']}. {st['name']:<9} {st['description']}")
        return 0
    if not args.board:
        raise UsageError("--board URL is needed (or --dry-run)")

    def echo(line: str) -> None:
        if not args.json:
            print(line, file=sys.stderr)

    from benchtool.devices.board import MavlinkBoard

    def open_board() -> MavlinkBoard:  # a new link each time: the first, and after the reboot
        return MavlinkBoard(args.board, baud=args.baud, signing_key=key)

    try:
        res = run_install(args.board, b["text"], script_name=b["name"], heap_b=b["heap_b"],
                          open_board=open_board, scripts_dir=args.scripts_dir,
                          heartbeat_timeout_s=args.heartbeat_timeout, back_timeout_s=args.reboot_timeout,
                          echo=echo)
    except InstallRefused as exc:
        raise UsageError(str(exc)) from None
    except InstallFailed as exc:
        raise RunFailed(str(exc)) from None
    if args.json:
        print_json({**res.to_json(), "sha256": b["sha256"], "ok": True})
        return 0
    fw = res.firmware or {}
    gaps = res.etc_missing
    missing = f" ({len(gaps)} missing: {', '.join(gaps[:5])})" if gaps else ""
    print(f"installed {res.path} on {fw.get('text', 'the board')}; {res.etc_params} ETC_ parameters "
          f"present{missing}")
    for text in [t for t in res.statustext if t.startswith(("Lua", "ETC", "Scripting"))][:5]:
        print(f"  the board: {text}")
    print("next:")
    for line in res.next_steps:
        print(f"  - {line}")
    return 0
