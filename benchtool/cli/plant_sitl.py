"""`benchtool plant --firmware sitl[:PATH]`: the plant's physics under real ArduCopter firmware (SITL)."""

from __future__ import annotations

import sys

from benchtool.cli.common import UsageError, print_json

#: plant options that belong to the simulated board and have no meaning with real firmware
_BOARD_ONLY = {
    "mavlink_pty": "--mavlink-pty",
    "replay": "--replay",
    "signing_key": "--signing-key",
    "wait_client": "--wait-client",
}


def parse_firmware_spec(spec: str) -> str | None:
    """'sitl' -> None (find the binary), 'sitl:PATH' -> PATH."""
    kind, _, path = spec.partition(":")
    if kind != "sitl":
        raise UsageError(f"--firmware must be sitl or sitl:PATH, got {spec!r}")
    if _ and not path:
        raise UsageError("--firmware sitl: needs a PATH after the colon")
    return path or None


def _instance_from_mavlink(url: str | None) -> int | None:
    from benchtool.plant.errors import PlantConfigError
    from benchtool.plant.sitl.firmware import instance_for_port

    if url is None:
        return None
    kind, _, rest = url.partition(":")
    host, _, port_s = rest.rpartition(":")
    if kind != "tcpin" or host not in ("127.0.0.1", "localhost", "") or not port_s.isdigit():
        raise UsageError(f"with --firmware sitl, --mavlink is tcpin:127.0.0.1:PORT (SITL serves TCP), "
                         f"got {url!r}")
    port = int(port_s)
    if port == 0:
        return None
    try:
        return instance_for_port(port)
    except PlantConfigError as exc:
        raise UsageError(str(exc)) from None


def run_sitl(args, config_from_args) -> int:
    """`benchtool plant --firmware sitl`. `config_from_args` is the plant verb's own argument check, passed
    in so that this module and cli/plant.py do not import each other."""
    from benchtool.plant.sitl.plant import SitlOptions, SitlPlant, install_signals

    binary = parse_firmware_spec(args.firmware)
    for attr, flag in _BOARD_ONLY.items():
        if getattr(args, attr):
            raise UsageError(f"{flag} is an option of the simulated board, not of --firmware sitl")
    if args.fault:
        raise UsageError("--fault is an option of the simulated board, not of --firmware sitl "
                         "(stop the tools or the firmware to test the safety paths)")
    instance = _instance_from_mavlink(args.mavlink)
    args.mavlink = "tcpin:127.0.0.1:0"  # validated above; config_from_args checks the rest
    cfg = config_from_args(args)
    plant = SitlPlant(cfg, SitlOptions(binary=binary, instance=instance, workdir=args.firmware_dir))
    try:
        install_signals(plant)
        plant.start()
        info = plant.ready_info()
        fw = info["firmware"]
        if args.json:
            print_json(info)
        else:
            print(f"benchtool plant: ArduCopter SITL -I{fw['instance']} ({fw['binary']}), MAVLink on "
                  f"{info['mavlink']['endpoint']} (client {info['mavlink_url']})")
            if info["scale_pty"]:
                print(f"benchtool plant: scale ({info['scale_protocol']}) on {info['scale_pty']}")
            print(f"benchtool plant: firmware folder {fw['dir']} (DataFlash logs in logs/, Lua in scripts/"
                  f"{'' if fw['kept'] else '; removed at exit'})")
            print(f"benchtool plant: speed x{cfg.speed:g} (lockstep: board time waits for the physics); "
                  "Ctrl-C to stop", flush=True)
        summary = plant.run()
    finally:
        if not plant.closed:
            plant.shutdown()
    print(
        f"benchtool plant: stopped at board time {summary['t_s']:.3f} s ({summary['reason']}; "
        f"{summary['frames']} physics frames, firmware exit {summary['firmware_returncode']})",
        file=sys.stderr,
    )
    return 1 if summary["reason"] == "firmware-exited" else 0
