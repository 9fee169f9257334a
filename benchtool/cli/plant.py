"""`benchtool plant`: the replay plant, a simulated board, one-axis stand and thrust stand."""

from __future__ import annotations

import math
import sys

from benchtool.cli.common import UsageError, make_parser, print_json, run_verb

EPILOG = """\
fault specs (--fault, repeatable; times are board time in seconds):
  heartbeat-stop@T[+D]   HEARTBEAT stops at T (for D s, or for good)
  link-drop@T[+D]        nothing in or out on the MAVLink link from T (for D s, or for good)
  scale-silent@T[+D]     the scale stops answering and streaming
  scale-garbage@T[+D]    the scale sends garbage
  battery-collapse@T     the pack's charge nearly gone, its resistance eightfold
  motor-fail@T:N         motor N (1-4) gives no thrust from T on
examples:
  benchtool plant                                  # tcpin:127.0.0.1:5760, 50 Hz attitude
  benchtool plant --mavlink-pty --scale-pty --scale-protocol mt-sics
  benchtool plant --speed 20 --fault heartbeat-stop@5 --record run.jsonl
  benchtool plant --describe --json                # the plant's true parameters
  benchtool plant --firmware sitl --scale-pty --speed 5   # real ArduCopter SITL on the stand physics
  benchtool plant --stock-firmware                 # a stock ArduCopter: benchtool firmware install, then step
"""


def _parser():
    p = make_parser(
        "plant",
        "Run the replay plant: a simulated ArduPilot-class board (MAVLink 2), the one-axis "
        "roll stand, the battery and a thrust stand with a scale, on loopback sockets and ptys.",
    )
    p.epilog = EPILOG
    import argparse

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument(
        "--mavlink",
        default=None,
        help="MAVLink endpoint: tcpin:HOST:PORT (port 0 = a free one), udpin:HOST:PORT or "
        "udpout:HOST:PORT (default tcpin:127.0.0.1:5760; with --firmware sitl a free 5760 + 10 N)",
    )
    _add_firmware_args(p)
    p.add_argument("--mavlink-pty", action="store_true", help="serve MAVLink on a pseudo-terminal instead")
    p.add_argument("--speed", type=float, default=1.0, help="board time runs N times faster than wall time")
    p.add_argument(
        "--attitude-rate",
        type=float,
        default=50.0,
        help="ATTITUDE and ATTITUDE_QUATERNION rate in Hz (1-400, default 50)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (noise, biases, asymmetry)")
    p.add_argument("--airframe", help="airframe TOML (default calibrations/thesis-stand.toml)")
    p.add_argument("--stand-motor", type=int,
                   help="which board output (1-4, servo N) drives the motor on the thrust stand (not the "
                        "motor-test number: on quad X outputs 1-4 are test motors 1, 3, 4, 2)")
    p.add_argument("--com-offset", type=float, help="centre-of-mass offset below the roll axis (m)")
    p.add_argument("--soc", type=float, help="initial battery state of charge (0-1)")
    p.add_argument("--scale-pty", action="store_true", help="serve the thrust stand's scale on a pty")
    p.add_argument(
        "--scale-protocol",
        default="mt-sics",
        help="hx711-lines, mt-sics, a-and-d or sartorius (default %(default)s)",
    )
    p.add_argument("--scale-rate", type=float, metavar="HZ", help="the scale's streaming rate (10-80 Hz)")
    p.add_argument("--scale-noise", type=float, metavar="G", help="the scale's noise, 1 sigma (g)")
    p.add_argument("--scale-drift", type=float, metavar="G_PER_S", help="the scale's slow drift (g/s)")
    p.add_argument("--replay", metavar="LOG.tlog", help="stream a recorded tlog with its original timing")
    p.add_argument(
        "--fault", action="append", default=[], metavar="SPEC", help="a fault scenario (see below)"
    )
    p.add_argument("--record", metavar="PATH", help="JSON lines of every command received and output change")
    p.add_argument(
        "--signing-key",
        metavar="KEY",
        help="MAVLink 2 signing: 64 hex digits, or a passphrase (its SHA-256, as MAVProxy)",
    )
    p.add_argument("--physics-hz", type=float, default=1000.0, help="fixed physics step rate (default 1000)")
    p.add_argument(
        "--wait-client",
        action="store_true",
        help="hold board time at 0 until a MAVLink client connects (tcpin) or writes (udpin)",
    )
    p.add_argument("--stock-firmware", action="store_true",
                   help="the board is a stock ArduCopter: SCR_ENABLE/SCR_HEAP_SIZE, and no ETC_ parameters "
                        "or controller until benchtool's script is installed (benchtool firmware install)")
    p.add_argument("--no-scripting", action="store_true",
                   help="with --stock-firmware: a firmware built without Lua scripting (no SCR_ parameters)")
    p.add_argument("--firmware-version", default="4.5.0", metavar="X.Y.Z",
                   help="the ArduCopter version the board reports (default %(default)s)")
    p.add_argument("--sd-capacity", type=int, metavar="BYTES",
                   help="the SD card's size: MAVFTP writes past it fail (no space), as on a full card")
    p.add_argument(
        "--onboard",
        choices=("python", "lua"),
        default="python",
        help="the board's controller: the Python model (default) or the shipped on-board Lua script, run in "
        "a Lua 5.3 VM with emulated ArduPilot bindings (needs the 'lua' extra; docs/onboard-lua.md)",
    )
    p.add_argument("--describe", action="store_true", help="print the plant's true parameters and exit")
    p.add_argument("--json", action="store_true", help="one JSON line on stdout (the ready object)")
    return p


def _add_firmware_args(p) -> None:
    """--firmware and --firmware-dir: real ArduCopter SITL on the plant's physics (docs/sitl.md)."""
    p.add_argument(
        "--firmware",
        metavar="sitl[:PATH]",
        help="run real ArduCopter firmware (ArduPilot SITL) on the plant's physics instead of the "
        "simulated board: PATH, else $BENCHTOOL_SITL, else arducopter on the PATH (docs/sitl.md)",
    )
    p.add_argument(
        "--firmware-dir",
        metavar="DIR",
        help="the firmware's working folder (eeprom, logs/*.BIN, scripts/), kept; default a temporary "
        "one removed at exit",
    )


def signing_key_bytes(text: str) -> bytes:
    """`benchtool.protocols.signing.signing_key_bytes`, a bad key as a UsageError (exit 2)."""
    from benchtool.protocols.signing import signing_key_bytes as key_bytes

    try:
        return key_bytes(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def config_from_args(args):
    from benchtool.plant.faults import parse_fault
    from benchtool.plant.server import SCALE_PROTOCOLS, PlantConfig

    if args.mavlink is None and not args.mavlink_pty:
        args.mavlink = "tcpin:127.0.0.1:5760"
    if not args.speed > 0 or args.speed > 1000:
        raise UsageError(f"--speed must be in ]0, 1000], got {args.speed:g}")
    if not 1 <= args.attitude_rate <= 400:
        raise UsageError(f"--attitude-rate must be 1-400 Hz, got {args.attitude_rate:g}")
    if not 100 <= args.physics_hz <= 10000:
        raise UsageError(f"--physics-hz must be 100-10000, got {args.physics_hz:g}")
    if args.stand_motor is not None and not 1 <= args.stand_motor <= 4:
        raise UsageError(f"--stand-motor must be 1-4, got {args.stand_motor}")
    if args.com_offset is not None and not (math.isfinite(args.com_offset) and abs(args.com_offset) <= 1):
        raise UsageError(f"--com-offset must be a finite distance within 1 m of the roll axis, "
                         f"got {args.com_offset:g}")
    if args.soc is not None and not 0 <= args.soc <= 1:
        raise UsageError(f"--soc must be in [0, 1], got {args.soc:g}")
    if args.scale_protocol not in SCALE_PROTOCOLS:
        raise UsageError(
            f"unknown scale protocol {args.scale_protocol!r} (choose from {', '.join(SCALE_PROTOCOLS)})"
        )
    scale_options = {
        key: value
        for key, value in (
            ("rate_hz", args.scale_rate),
            ("noise_g", args.scale_noise),
            ("drift_g_per_s", args.scale_drift),
        )
        if value is not None
    }
    if any(not (v >= 0 and v < 1e6) for v in scale_options.values()):
        raise UsageError("--scale-rate/--scale-noise/--scale-drift must be non-negative numbers")
    if args.scale_rate is not None and not 1 <= args.scale_rate <= 200:  # 0: a scale that never streams
        raise UsageError(f"--scale-rate must be 1-200 Hz (real scales: 10-80), got {args.scale_rate:g}")
    return PlantConfig(
        mavlink=None if args.mavlink_pty else args.mavlink,
        mavlink_pty=args.mavlink_pty,
        speed=args.speed,
        attitude_rate_hz=args.attitude_rate,
        seed=args.seed,
        airframe=args.airframe,
        stand_motor=args.stand_motor,
        com_offset_m=args.com_offset,
        soc=args.soc,
        scale_pty=args.scale_pty,
        scale_protocol=args.scale_protocol,
        scale_options=scale_options,
        replay=args.replay,
        faults=[parse_fault(s) for s in args.fault],
        record=args.record,
        signing_key=signing_key_bytes(args.signing_key) if args.signing_key is not None else None,
        physics_hz=args.physics_hz,
        wait_client=args.wait_client,
        firmware=_firmware_options(args),
        onboard=args.onboard,
    )


def _firmware_options(args):
    from benchtool.plant.firmware import FirmwareOptions, parse_version

    if args.no_scripting and not args.stock_firmware:
        raise UsageError("--no-scripting needs --stock-firmware (the contract board has no scripting anyway)")
    if args.sd_capacity is not None and not 0 <= args.sd_capacity <= 1 << 40:
        raise UsageError(f"--sd-capacity must be 0 to 2^40 bytes, got {args.sd_capacity}")
    try:
        version = parse_version(args.firmware_version)
    except ValueError as exc:
        raise UsageError(f"--firmware-version: {exc}") from None
    return FirmwareOptions(stock=args.stock_firmware, scripting=not args.no_scripting, version=version,
                           sd_capacity_b=args.sd_capacity)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def body() -> int:
        from benchtool.plant.errors import PlantConfigError

        try:
            return _run(args)
        except PlantConfigError as exc:
            raise UsageError(str(exc)) from None

    return run_verb("plant", body)


def _run(args) -> int:
    from benchtool.plant.server import Plant, describe_config, install_signals
    from benchtool.provenance import provenance

    if args.firmware is not None and not args.describe:
        from benchtool.cli.plant_sitl import run_sitl

        return run_sitl(args, config_from_args)
    cfg = config_from_args(args)
    if args.describe:
        truth = describe_config(cfg)
        if args.json:
            print_json({**provenance("plant-truth"), "truth": truth})
        else:
            _print_truth(truth)
        return 0
    plant = Plant(cfg)
    try:
        install_signals(plant)
        plant.start()
        info = plant.ready_info()
        if args.json:
            print_json(info)
        else:
            print(f"benchtool plant: MAVLink on {info['mavlink']['endpoint']} (client {info['mavlink_url']})")
            if info["scale_pty"]:
                print(f"benchtool plant: scale ({info['scale_protocol']}) on {info['scale_pty']}")
            if cfg.replay:
                print(f"benchtool plant: replaying {cfg.replay}")
            print(f"benchtool plant: speed x{cfg.speed:g}; Ctrl-C to stop", flush=True)
        summary = plant.run()
    finally:
        plant.close()
    print(
        f"benchtool plant: stopped at board time {summary['t_s']:.3f} s "
        f"(rx {summary.get('rx', 0)}, unsigned ignored {summary.get('unsigned_ignored', 0)})",
        file=sys.stderr,
    )
    return 0


def _print_truth(truth: dict) -> None:
    print(f"airframe: {truth['airframe_source']} (seed {truth['seed']})")
    print(f"J_roll: {truth['J_roll_kgm2']} kg.m^2; friction: {truth['friction']}")
    print(f"linear window: {truth['linear_window_us']} us above 1000; motor lag {truth['motor_lag_s']} s")
    print(f"motor gains: {', '.join(f'{g:.4f}' for g in truth['motor_gain'])}")
    for row in truth["c_T_vs_voltage"]:
        print(f"  c_T at {row['voltage_V']:5.2f} V: {row['c_T_N_per_us']:.4e} N/us")
    print(f"noise: {truth['noise']}")
    print(f"battery: {truth['battery']}")
    print(f"thrust stand: {truth['thrust_stand']}")
