"""`benchtool plant --firmware sitl`: real ArduCopter firmware (SITL) on benchtool's stand physics.

The firmware does everything a board does (MAVLink, parameters, arming, the motor test, RC override,
the AHRS, DataFlash logging, Lua); this process is its physics (the one-axis stand, the four motors with
their lag and thrust curve, the battery: benchtool.plant.physics) over SITL's JSON interface, and the
thrust stand's scale on a pseudo-terminal (benchtool.plant.scale_emulator), both on board time.

Order of things: claim an instance (its physics port bound), write bench.parm, start the firmware in
its folder, serve physics until it listens for its MAVLink client, print the ready line, serve until a
signal; then stop the firmware first (SIGTERM while still answering its physics, SIGKILL after a grace
period), and only then close the physics. atexit and the context manager do the same on other exits.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import select
import selectors
import shutil
import signal
import socket
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchtool.plant.errors import PlantConfigError
from benchtool.plant.link import Pty
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.server import PlantConfig, _jsonable_cfg, _make_scale, build_truth, scale_settings
from benchtool.plant.sitl.battery_link import BatteryLink
from benchtool.plant.sitl.bench_params import bench_params, write_param_file
from benchtool.plant.sitl.firmware import (
    Firmware,
    FirmwareOptions,
    claim_instance,
    find_binary,
    instance_ports,
)
from benchtool.plant.sitl.json_backend import JsonBackend

LISTEN_TIMEOUT_S = 30.0
#: the hot loop looks at its other inputs (scale pty, wake-up) every this many physics frames
AUX_EVERY = 8
#: SITL's physics frames per board second (SIM_RATE_HZ); benchtool's physics keeps its own fixed step
#: (--physics-hz, 1 kHz) and takes as many steps per frame as fit. 500 Hz: above ArduCopter's 400 Hz
#: loop, and on this 2-core host under load 5x real time where 1000 Hz gave 3.6x (benchmarks/bench_sitl.py)
FRAME_HZ = 500.0
#: board time the firmware boots for before the plant says it is ready: its sensors calibrated, the AHRS
#: on EKF3 and the EKF's tilt aligned (at about 5.5 s here). A powered board on a bench has booted before
#: the tools connect; and ArduCopter sends no HEARTBEAT for its first 2 s, which a tool's heartbeat
#: watchdog would take for a lost link.
BOOT_BOARD_S = 8.0
BOOT_TIMEOUT_S = 60.0
#: the firmware boots at least this fast (SIM_SPEEDUP), then runs at --speed
BOOT_SPEEDUP = 10.0
#: the boot watcher's MAVLink system id: not the GCS id (255) the firmware's GCS failsafe listens for
BOOT_SYSID = 253


@dataclass
class SitlOptions:
    binary: str | None = None  # PATH of --firmware sitl:PATH (else $BENCHTOOL_SITL, else the PATH)
    instance: int | None = None  # -I N; None = a free one
    workdir: str | None = None  # kept when given; a temporary folder removed at exit otherwise
    frame_hz: float = FRAME_HZ  # SIM_RATE_HZ: JSON exchanges per board second (the physics steps at 1 kHz)
    #: the firmware's battery monitor follows the physics' pack (battery_link); False: SITL's constant pack
    follow_battery: bool = True


class SitlPlant:
    def __init__(self, cfg: PlantConfig, opts: SitlOptions):
        self.cfg = cfg
        self.opts = opts
        self.closed = False
        self._stop = False
        self.exit_reason = "running"
        self.binary = find_binary(opts.binary)
        self.truth = build_truth(cfg)
        self.physics = Physics(self.truth, dt_s=1.0 / cfg.physics_hz, seed=cfg.seed, soc=cfg.soc)
        self.scale = _make_scale(cfg, self.physics) if cfg.scale_pty else None
        self.physics.keep_load_history = self.scale is not None
        self._temp_dir = opts.workdir is None
        self.workdir = Path(opts.workdir or tempfile.mkdtemp(prefix="benchtool-sitl-")).resolve()
        self.sel = selectors.DefaultSelector()
        self.sock: socket.socket | None = None
        self.scale_link: Pty | None = None
        self.firmware: Firmware | None = None
        self.battery: BatteryLink | None = None
        self.rec = Recorder(cfg.record)
        self._wake_r, self._wake_w = socket.socketpair()
        try:
            self.workdir.mkdir(parents=True, exist_ok=True)
            self.param_file = write_param_file(self.workdir / "bench.parm", self._params())
            self.instance, self.sock = claim_instance(opts.instance)
            if self.scale is not None:
                self.scale_link = Pty("scale")
            self.backend = JsonBackend(
                self.physics, self.rec, scale=self.scale,
                scale_send=self.scale_link.send if self.scale_link else None,
            )
            self.firmware = Firmware(FirmwareOptions(
                binary=self.binary, workdir=self.workdir, instance=self.instance,
                speedup=max(cfg.speed, BOOT_SPEEDUP), defaults=[self.param_file],
            ))
        except BaseException:
            self.close()
            raise
        from benchtool.provenance import provenance

        self.rec.write("header", 0.0, **provenance("plant-record"), options=_jsonable_cfg(cfg),
                       truth=self.describe(), firmware=self.firmware_info())

    def _params(self):
        ph, bat = self.physics, self.truth.airframe["battery"]
        return bench_params(frame_hz=self.opts.frame_hz, attitude_rate_hz=self.cfg.attitude_rate_hz,
                            battery_capacity_mAh=bat["capacity_mAh"], battery_voltage_V=ph.voltage_V,
                            sysid=self.cfg.sysid)

    # --- what the launcher reads -----------------------------------------------------------------
    @property
    def mavlink_port(self) -> int:
        return instance_ports(self.instance)["mavlink_tcp"]

    def firmware_info(self) -> dict[str, Any]:
        return {
            "kind": "sitl",
            "binary": str(self.binary),
            "instance": self.instance,
            "ports": instance_ports(self.instance),
            "dir": str(self.workdir),
            "logs_dir": str(self.workdir / "logs"),
            "scripts_dir": str(self.workdir / "scripts"),
            "param_file": str(self.param_file),
            "pid": self.firmware.pid if self.firmware else None,
            "kept": not self._temp_dir,
        }

    def describe(self) -> dict[str, Any]:
        out = self.truth.describe()
        if self.scale is not None:
            out["scale"] = {"protocol": self.cfg.scale_protocol, **scale_settings(self.scale)}
        return out

    def ready_info(self) -> dict[str, Any]:
        port = self.mavlink_port
        return {
            "ready": True,
            "pid": os.getpid(),
            # the firmware listens on every interface (SITL's TCP serial ports do); clients use loopback
            "mavlink": {"endpoint": f"tcpin:0.0.0.0:{port}", "mavlink_url": f"tcp:127.0.0.1:{port}"},
            "mavlink_url": f"tcp:127.0.0.1:{port}",
            "mavlink_pty": None,
            "scale_pty": self.scale_link.path if self.scale_link else None,
            "scale_protocol": self.cfg.scale_protocol if self.scale_link else None,
            "record": self.cfg.record,
            "speed": self.cfg.speed,
            "replay": None,
            "signing": False,
            "faults": [],
            "firmware": self.firmware_info(),
            "truth": self.describe(),
        }

    # --- serving ---------------------------------------------------------------------------------
    def start(self) -> None:
        assert self.sock is not None and self.firmware is not None
        self.sel.register(self.sock, selectors.EVENT_READ, self._on_physics)
        self._wake_r.setblocking(False)
        self.sel.register(self._wake_r, selectors.EVENT_READ, self._on_wake)
        if self.scale_link is not None:
            self.scale_link.register(self.sel, self._on_scale_data)
        atexit.register(self._atexit)
        self.firmware.start()
        self.firmware.wait_listening(LISTEN_TIMEOUT_S, self.pump)
        self._boot()
        if self.opts.follow_battery:
            self._connect_battery()

    def _connect_battery(self) -> None:
        """The link that makes the firmware's battery monitor read the physics' pack (battery_link)."""
        # the last TCP serial port (5763 + 10 N): SITL takes one client per port, and 5762 stays free for a
        # second tool (a ground station beside benchtool, tests/sitl's side link)
        link = BatteryLink(instance_ports(self.instance)["serial3_tcp"], self.physics, self.rec)
        try:
            link.connect()
        except OSError as exc:  # the board then reports SITL's constant pack, as without the link
            self.rec.write("event", self.physics.t_s, what="battery-link-failed", error=str(exc))
            return
        self.battery = link
        link.update()

    def _boot(self) -> None:
        """Be the firmware's first MAVLink client (it starts its main loop then) until it has booted.

        Only reads, sends nothing (no HEARTBEAT: the GCS failsafe must not count us as a ground
        station), and disconnects; the firmware then runs on, waiting for the tools."""
        from pymavlink import mavutil

        assert self.firmware is not None
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.mavlink_port}", source_system=BOOT_SYSID,
                                          autoreconnect=False)
        try:
            deadline = time.monotonic() + BOOT_TIMEOUT_S
            heartbeat = False
            board_s = 0.0
            while not (heartbeat and board_s >= BOOT_BOARD_S):
                if time.monotonic() > deadline or not self.firmware.alive():
                    raise PlantConfigError(f"SITL did not boot within {BOOT_TIMEOUT_S:g} s "
                                           f"(board time {board_s:.1f} s): {self.firmware.log_tail()}")
                self.pump(0.002)
                while (msg := conn.recv_msg()) is not None:
                    if msg.get_type() == "HEARTBEAT" and board_s > 2.0:
                        heartbeat = True
                    board_s = max(board_s, self.physics.t_s)
            if max(self.cfg.speed, BOOT_SPEEDUP) != self.cfg.speed:
                self._set_speedup(conn, deadline)
            self.rec.write("event", self.physics.t_s, what="booted", speed=self.cfg.speed)
        finally:
            conn.close()

    def _set_speedup(self, conn: Any, deadline: float) -> None:
        """SIM_SPEEDUP to --speed (the firmware's own pacing of its lockstep), read back."""
        from pymavlink.dialects.v20 import ardupilotmega as mav

        want = float(self.cfg.speed)
        conn.mav.param_set_send(1, 1, b"SIM_SPEEDUP", want, mav.MAV_PARAM_TYPE_REAL32)
        while time.monotonic() < deadline:
            self.pump(0.002)
            while (msg := conn.recv_msg()) is not None:
                if msg.get_type() == "PARAM_VALUE" and msg.param_id == "SIM_SPEEDUP":
                    if abs(msg.param_value - want) <= 1e-3 * want:
                        return
                    raise PlantConfigError(f"SITL refused SIM_SPEEDUP {want:g} (kept {msg.param_value:g})")
        raise PlantConfigError("SITL did not answer the SIM_SPEEDUP change")

    def _on_physics(self, mask: int) -> None:
        assert self.sock is not None
        self.backend.serve_socket(self.sock)

    def _on_wake(self, mask: int) -> None:
        with contextlib.suppress(OSError):
            while self._wake_r.recv(4096):
                pass

    def _on_scale_data(self, chan: int, data: bytes) -> None:
        assert self.scale is not None
        self.scale.handle_input(data, self.physics.t_s)

    def pump(self, timeout_s: float) -> None:
        """Answer whatever has arrived (waiting up to timeout_s wall seconds for something)."""
        for key, mask in self.sel.select(timeout_s):
            key.data(mask)
        if self.battery is not None:
            self.battery.update()

    def request_stop(self, *_: object) -> None:
        self._stop = True
        if self.exit_reason == "running":
            self.exit_reason = "signal"
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def run(self) -> dict[str, Any]:
        """Serve the physics until request_stop() or the firmware ends; then shut down in order.

        The lockstep's hot path is one datagram in, one out: poll() on the physics socket alone, and the
        other inputs (the scale's pty, the wake-up) looked at every AUX_EVERY frames or when the firmware
        pauses. A selector round per frame cost as much as the physics step."""
        assert self.firmware is not None and self.sock is not None
        sock, handle = self.sock, self.backend.handle
        poller = select.poll()
        poller.register(sock.fileno(), select.POLLIN)
        frames = 0
        next_check = time.monotonic()
        while not self._stop:
            if not poller.poll(50):
                self.pump(0.0)
            else:
                try:
                    data, addr = sock.recvfrom(256)
                except OSError:  # nothing after all (EAGAIN), or an ICMP error of a gone firmware
                    data = b""
                if data:
                    reply = handle(data)
                    if reply is not None:
                        with contextlib.suppress(OSError):
                            sock.sendto(reply, addr)
                    frames += 1
                    if frames % AUX_EVERY:
                        continue
                self.pump(0.0)
            now = time.monotonic()
            if now >= next_check:
                next_check = now + 0.2
                if not self.firmware.alive():
                    self.exit_reason = "firmware-exited"
                    break
        return self.shutdown()

    def shutdown(self) -> dict[str, Any]:
        """Firmware first (it needs its physics to act on SIGTERM), then the physics. Idempotent."""
        code = self.firmware.stop(self.pump) if self.firmware is not None else None
        summary = {"t_s": self.physics.t_s, "reason": self.exit_reason, "firmware_returncode": code,
                   "firmware_killed": bool(self.firmware and self.firmware.killed), **self.backend.summary(),
                   "battery_updates": self.battery.updates if self.battery else None}
        if not self.closed:
            self.rec.write("end", self.physics.t_s, **{k: v for k, v in summary.items() if k != "t_s"})
        self.close()
        return summary

    def _atexit(self) -> None:
        if self.firmware is not None and self.firmware.alive() and not self.closed:
            self.shutdown()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.firmware is not None:
            self.firmware.kill()  # only ever reached with the firmware stopped, or failing to start
        with contextlib.suppress(Exception):
            atexit.unregister(self._atexit)
        if self.scale_link is not None:
            self.scale_link.close()
        if self.battery is not None:
            self.battery.close()
        for s in (self.sock, self._wake_r, self._wake_w):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self.sel.close()
        self.rec.close()
        if self._temp_dir:
            shutil.rmtree(self.workdir, ignore_errors=True)


def install_signals(plant: SitlPlant) -> None:
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        with contextlib.suppress(AttributeError, ValueError):
            signal.signal(sig, plant.request_stop)


@contextlib.contextmanager
def sitl_plant(cfg: PlantConfig, opts: SitlOptions) -> Iterator[SitlPlant]:
    """In-process: a started SITL plant served on a thread of its own, stopped in order on exit."""
    import threading

    plant = SitlPlant(cfg, opts)
    try:
        plant.start()
        thread = threading.Thread(target=plant.run, name="sitl-physics", daemon=True)
        thread.start()
        try:
            yield plant
        finally:
            plant.request_stop()
            thread.join(10.0)
    finally:
        if not plant.closed:
            plant.shutdown()
