"""`benchtool scale-cal`: calibrate a scale with a known mass; the factor is stored under the scale's identity
(protocol and serial number, or --scale-id) and applied by `benchtool calibrate` to that scale from then on.

On a terminal it asks for the empty pan and then the mass; with --yes (or without a terminal) it tares at
once and waits for a stable reading above a fifth of the mass (someone put it on), up to --wait.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from benchtool.cli.common import RunFailed, UsageError, check_number, make_parser, print_json, run_verb
from benchtool.protocols.scales import PROTOCOLS as SCALE_PROTOCOLS
from benchtool.units import MASS_TO_G, QuantityError, split_quantity


def parse_mass_g(text: str) -> float:
    try:
        value, unit = split_quantity(text, MASS_TO_G, default="g")
    except QuantityError:
        value, unit = math.nan, "g"
    if not 0 < value < math.inf:  # the number as written (a product may underflow: 1e-322 mg is not zero)
        raise UsageError(f"--mass: {text!r} is not a positive mass (e.g. 500g, 0.5kg)")
    return value * MASS_TO_G[unit]


def build_parser():
    p = make_parser("scale-cal", "Calibrate a scale with a known mass, stored with the scale's identity.")
    p.add_argument("--scale", required=True, help="pyserial URL of the scale")
    p.add_argument("--scale-protocol", required=True,
                   choices=SCALE_PROTOCOLS)
    p.add_argument("--scale-baud", type=int, default=9600)
    p.add_argument("--scale-field", type=int, default=-1, help="HX711 lines: which number is the reading")
    p.add_argument("--scale-id", help="identity to store the calibration under (default: its serial number)")
    p.add_argument("--mass", required=True, help="the known mass, e.g. 500g or 0.5kg")
    p.add_argument("--samples", type=int, default=20, help="readings averaged for the tare and the mass")
    p.add_argument("--wait", type=float, default=60.0,
                   help="s to wait for the mass to be put on (with --yes)")
    p.add_argument("--store", type=Path, help="calibration store (default ~/.config/benchtool/...)")
    p.add_argument("--yes", action="store_true", help="no prompts: tare now, detect the mass when it lands")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_verb("scale-cal", lambda: _body(args))


def _body(args) -> int:
    from benchtool.devices.scales import CalibrationStore, ScaleError, SerialScale, calibrate_with_mass

    mass_g = parse_mass_g(args.mass)
    if args.samples < 3:
        raise UsageError("--samples must be at least 3")
    check_number("--wait", args.wait, gt=0, unit=" s")
    if args.scale_baud <= 0:
        raise UsageError(f"--scale-baud must be a positive baud rate, got {args.scale_baud}")
    store = CalibrationStore(args.store)
    # before anyone handles a mass: the store must be readable now and writable at the end
    if store.path.is_dir():
        raise UsageError(f"--store {store.path} is a folder, not a calibration file")
    try:
        store.get("")
    except ScaleError as exc:
        raise UsageError(str(exc)) from None
    try:  # a probe file, since permission bits say nothing for root (or for /proc)
        store.path.parent.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=store.path.parent).close()
    except OSError as exc:
        raise UsageError(f"--store {store.path}: cannot write there ({exc.strerror or exc})") from None
    interactive = sys.stdin.isatty() and not args.yes
    scale = SerialScale(args.scale, args.scale_protocol, baud=args.scale_baud, field=args.scale_field,
                        scale_id=args.scale_id)
    try:
        scale.start(timeout_s=3.0)
        if interactive:
            input("Empty the pan and press Enter to tare... ")
        scale.tare(samples=args.samples)
        _, noise = scale.mean_grams(args.samples)
        if interactive:
            input(f"Put the {mass_g:g} g mass on the pan and press Enter... ")
        else:
            _wait_for_mass(scale, mass_g, noise, args.wait)
        reading, sd = scale.mean_grams(args.samples)
        cal = calibrate_with_mass(scale, mass_g, reading)
        store.put(cal, noise_g=noise, reading_sd_g=sd, url=args.scale)
    except ScaleError as exc:
        raise RunFailed(str(exc)) from None
    except OSError as exc:
        raise RunFailed(f"cannot write the calibration store {store.path}: {exc.strerror or exc}") from None
    finally:
        scale.close()
    summary = {"identity": cal.identity, "factor": cal.factor, "mass_g": mass_g, "reading": reading,
               "noise_g": noise, "store": str(store.path)}
    if args.json:
        print_json(summary)
    else:
        print(f"{cal.identity}: factor {cal.factor:.6g} ({reading:.4g} read for {mass_g:g} g), "
              f"stored in {store.path}")
    return 0


def _wait_for_mass(scale, mass_g: float, noise_g: float, wait_s: float) -> None:
    """Until 5 readings in a row stand clear of zero (20 times the tare noise, or 1 % of the mass: the reading
    is not calibrated yet, so the mass is only a rough scale) and agree within the noise + 0.1 %."""
    deadline = time.monotonic() + wait_s
    recent: list[float] = []
    last = scale.latest().seq if scale.latest() else -1
    while time.monotonic() < deadline:
        s = scale.wait_sample(last, timeout_s=max(0.1, deadline - time.monotonic()))
        last = s.seq
        recent = (recent + [s.grams])[-5:]
        level = sum(recent) / len(recent)
        if len(recent) == 5 and abs(level) > max(20 * noise_g, 0.01 * mass_g) and \
                max(recent) - min(recent) <= 6 * noise_g + 1e-3 * abs(level):
            return
    raise RunFailed(f"no stable load on the scale within {wait_s:g} s: was the mass put on?")
