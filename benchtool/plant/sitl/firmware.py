"""Find, start and always stop the ArduCopter SITL binary, in a private working folder.

The firmware keeps its parameters (`eeprom.bin`), its DataFlash logs (`logs/`) and its Lua scripts
(`scripts/`) in its working directory, so each plant gets a folder of its own. `-I N` moves every port by
10 N (MAVLink TCP 5760 + 10 N, JSON physics UDP 9002 + 10 N, RC input UDP 5501 + 10 N, two more serial
ports on TCP 5762/5763 + 10 N); `claim_instance` picks an N whose ports are free on loopback, since
tests and other users run plants side by side.

Stopping (README beside the binary): the firmware handles SIGTERM in its main loop, and that loop only
turns while its physics answers. So it is stopped *before* its physics: SIGTERM while the physics goes on
answering, SIGKILL after a grace period. If our own process dies without cleaning up, the kernel kills
the firmware too (PR_SET_PDEATHSIG = SIGKILL on Linux).
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from benchtool.plant.errors import PlantConfigError

ENV_BINARY = "BENCHTOOL_SITL"
DEFAULT_BINARY = "arducopter"
MAVLINK_BASE_PORT = 5760
JSON_BASE_PORT = 9002
#: TCP ports of serial 0, 2 and 3 and the RC-input UDP port, relative to -I 0
_TCP_PORTS = (5760, 5762, 5763)
_UDP_PORTS = (5501,)
INSTANCE_RANGE = (10, 256)  # SITL reads -I as 8 bits; never 0: 5760 is the replay plant's default port
DEFAULT_HOME = "-35.363261,149.165230,584,0"  # ArduPilot's test field (CMAC); any location does
STOP_GRACE_S = 2.0
_LISTENING = b"Waiting for connection"


def find_binary(path: str | None = None) -> Path:
    """`path`, else $BENCHTOOL_SITL, else `arducopter` on the PATH; a clear error when none is usable."""
    if path:
        source = "--firmware sitl:PATH"
    elif os.environ.get(ENV_BINARY):
        path, source = os.environ[ENV_BINARY], f"${ENV_BINARY}"
    else:
        found = shutil.which(DEFAULT_BINARY)
        if found is None:
            raise PlantConfigError(
                f"no SITL binary: give --firmware sitl:PATH, set ${ENV_BINARY}, or put {DEFAULT_BINARY} on "
                "the PATH (docs/sitl.md says how to build one)"
            )
        path, source = found, "PATH"
    binary = Path(path).expanduser()
    if not binary.is_file():
        raise PlantConfigError(f"SITL binary not found: {binary} (from {source})")
    if not os.access(binary, os.X_OK):
        raise PlantConfigError(f"SITL binary is not executable: {binary} (from {source})")
    return binary.resolve()


def instance_ports(instance: int) -> dict[str, int]:
    off = 10 * instance
    return {"mavlink_tcp": MAVLINK_BASE_PORT + off, "json_udp": JSON_BASE_PORT + off,
            "serial2_tcp": 5762 + off, "serial3_tcp": 5763 + off, "rc_in_udp": 5501 + off}


def _port_free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def instance_for_port(port: int) -> int:
    """The -I N that puts the firmware's MAVLink on TCP `port` (5760 + 10 N)."""
    n, rem = divmod(port - MAVLINK_BASE_PORT, 10)
    if rem or not 0 <= n < INSTANCE_RANGE[1]:
        raise PlantConfigError(f"SITL serves MAVLink on 5760 + 10 N only (-I N, N 0-255); "
                               f"port {port} is not one")
    return n


def claim_instance(instance: int | None = None, *, tries: int = 40,
                   rng: random.Random | None = None) -> tuple[int, socket.socket]:
    """An instance number whose ports are free on 127.0.0.1, and the physics' UDP socket bound on its
    9002 + 10 N (kept: the one port we serve ourselves cannot be taken between the probe and the start).

    `instance` given: that one or a PlantConfigError. Otherwise random picks in INSTANCE_RANGE."""
    rng = rng or random.Random()
    if instance is not None:
        candidates = [instance]
    else:
        candidates = [rng.randrange(*INSTANCE_RANGE) for _ in range(tries)]
    for n in candidates:
        off = 10 * n
        if not all(_port_free(socket.SOCK_STREAM, p + off) for p in _TCP_PORTS):
            continue
        if not all(_port_free(socket.SOCK_DGRAM, p + off) for p in _UDP_PORTS):
            continue
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", JSON_BASE_PORT + off))
        except OSError:
            sock.close()
            continue
        sock.setblocking(False)
        return n, sock
    if instance is not None:
        raise PlantConfigError(f"SITL instance {instance}: a port of it is in use "
                               f"({', '.join(str(p) for p in instance_ports(instance).values())})")
    raise PlantConfigError(f"no free SITL instance found in {tries} tries (ports 5760 + 10 N in use)")


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: SIGKILL the firmware when the process that started it dies (SIGTERM would not end it
    once its physics is gone)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


@dataclass
class FirmwareOptions:
    binary: Path
    workdir: Path
    instance: int
    speedup: float
    defaults: list[Path]
    home: str = DEFAULT_HOME


class Firmware:
    """The SITL process: started in its folder, its output in `firmware.log` there."""

    def __init__(self, opts: FirmwareOptions):
        self.opts = opts
        self.log_path = opts.workdir / "firmware.log"
        self.proc: subprocess.Popen | None = None
        self.killed = False

    def argv(self) -> list[str]:
        o = self.opts
        return [
            str(o.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{o.speedup:g}",
            "--defaults", ",".join(str(p) for p in o.defaults), f"-I{o.instance}", "--home", o.home,
        ]

    def start(self) -> None:
        (self.opts.workdir / "scripts").mkdir(parents=True, exist_ok=True)
        with self.log_path.open("wb") as log:
            try:
                self.proc = subprocess.Popen(
                    self.argv(), cwd=self.opts.workdir, stdin=subprocess.DEVNULL, stdout=log,
                    stderr=subprocess.STDOUT, start_new_session=True,
                    preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
                )
            except OSError as exc:
                raise PlantConfigError(f"cannot start SITL {self.opts.binary}: {exc.strerror}") from None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def wait_listening(self, timeout_s: float, pump: Callable[[float], None]) -> None:
        """Until the firmware listens for its MAVLink client (it starts its main loop once one connects).
        `pump(timeout)` serves the physics meanwhile."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if _LISTENING in self.log_path.read_bytes():
                    return
            except OSError:
                pass
            if not self.alive():
                raise PlantConfigError(f"SITL exited with {self.proc.returncode if self.proc else '?'} "
                                       f"before it listened: {self.log_tail()}")
            if time.monotonic() > deadline:
                raise PlantConfigError(f"SITL did not listen within {timeout_s:g} s: {self.log_tail()}")
            pump(0.02)

    def log_tail(self, n: int = 6) -> str:
        lines = [ln for ln in self.log_text().splitlines() if ln.strip()]
        return " | ".join(lines[-n:]) or "(no output)"

    def stop(self, pump: Callable[[float], None], grace_s: float = STOP_GRACE_S) -> int | None:
        """SIGTERM while `pump` keeps the physics answering, SIGKILL after grace_s. Idempotent."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + grace_s
            while proc.poll() is None and time.monotonic() < deadline:
                pump(0.01)
            if proc.poll() is None:
                self.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5.0)
        return proc.returncode

    def kill(self) -> None:
        """SIGKILL now (the last resort, and what atexit does)."""
        if self.proc is not None and self.proc.poll() is None:
            self.killed = True
            with contextlib.suppress(ProcessLookupError):
                self.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(5.0)
