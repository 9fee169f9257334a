"""Start the replay plant as a subprocess for tests and tools, and always stop it.

    from benchtool.plant.launcher import start_plant

    with start_plant("--fault", "heartbeat-stop@5", speed=10) as plant:
        conn = mavutil.mavlink_connection(plant.mavlink_url)
        ...
        records = plant.records()          # the --record JSON lines so far

The plant prints one JSON "ready" line on stdout (endpoints, pty paths, pid, truth); the context manager
kills the process on exit whatever happens (SIGTERM, then SIGKILL after a grace period).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any


class PlantStartError(RuntimeError):
    """The plant exited or said nothing before it was ready (its stderr is in the message)."""


class PlantProcess:
    """A running `benchtool plant --json`: its endpoints, its truth, and how to stop it."""

    def __init__(
        self,
        proc: subprocess.Popen,
        ready: dict[str, Any],
        workdir: Path,
        stderr_path: Path,
        record_path: Path | None,
    ):
        self.proc = proc
        self.ready = ready
        self.workdir = workdir
        self._stderr_path = stderr_path
        self.record_path: Path | None = record_path
        self.mavlink_url: str = ready["mavlink_url"]  # a pymavlink client URL: "tcp:127.0.0.1:PORT", ...
        self.mavlink_pty: str | None = ready.get("mavlink_pty")
        self.scale_port: str | None = ready.get("scale_pty")
        self.pid: int = int(ready["pid"])
        self.speed: float = float(ready["speed"])
        self.returncode: int | None = None

    def describe(self) -> dict[str, Any]:
        """The plant's true parameters (as `benchtool plant --describe --json` prints under "truth")."""
        return self.ready["truth"]

    def records(self) -> list[dict[str, Any]]:
        """The --record JSON lines written so far (empty without a record file)."""
        if self.record_path is None or not self.record_path.exists():
            return []
        out = []
        for line in self.record_path.read_text(encoding="utf-8").splitlines():
            if line.strip():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:  # a line being written right now
                    break
        return out

    def stderr_text(self) -> str:
        try:
            return self._stderr_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGTERM (the plant puts the motors to minimum and closes its ports), SIGKILL after grace_s."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    self.proc.kill()
                self.proc.wait(5.0)
        self.returncode = self.proc.returncode
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        return self.returncode


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: SIGTERM the plant when the process that started it dies (even by SIGKILL)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _read_ready(proc: subprocess.Popen, timeout_s: float, stderr_path: Path) -> dict[str, Any]:
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    deadline = time.monotonic() + timeout_s
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0:
            raise PlantStartError(f"plant not ready after {timeout_s:g} s: {_tail(stderr_path)}")
        r, _, _ = select.select([fd], [], [], min(left, 0.2))
        if r:
            chunk = os.read(fd, 65536)
            if not chunk:
                proc.wait(5)
                raise PlantStartError(f"plant exited with {proc.returncode}: {_tail(stderr_path)}")
            buf += chunk
    line = buf.split(b"\n", 1)[0]
    try:
        ready = json.loads(line)
    except json.JSONDecodeError:
        raise PlantStartError(f"plant printed {line[:200]!r} instead of its ready line") from None
    if not ready.get("ready"):
        raise PlantStartError(f"plant is not ready: {line[:200]!r}")
    return ready


def _tail(path: Path) -> str:
    try:
        text = path.read_text(errors="replace").strip()
    except OSError:
        return "(no stderr)"
    return text[-2000:] or "(no stderr)"


@contextlib.contextmanager
def start_plant(
    *extra_args: str,
    speed: float = 1.0,
    mavlink: str | None = "tcpin:127.0.0.1:0",
    scale_protocol: str | None = None,
    record: str | Path | bool = True,
    seed: int | None = None,
    attitude_rate: float | None = None,
    ready_timeout_s: float = 30.0,
    python: str | None = None,
    env: dict[str, str] | None = None,
) -> Iterator[PlantProcess]:
    """Run `python -m benchtool plant ... --json` until the with-block ends.

    mavlink: the --mavlink endpoint (default a free TCP port), or None when extra_args choose another
    (--mavlink-pty). scale_protocol: also serve the scale on a pty (PlantProcess.scale_port).
    record: True = a temporary record file (PlantProcess.record_path, removed on exit), a path = keep it
    there, False = none.
    """
    workdir = Path(tempfile.mkdtemp(prefix="benchtool-plant-"))
    args: list[str] = [python or sys.executable, "-m", "benchtool", "plant", "--json", "--speed", repr(speed)]
    if mavlink is not None and "--mavlink" not in extra_args and "--mavlink-pty" not in extra_args:
        args += ["--mavlink", mavlink]
    if scale_protocol is not None:
        args += ["--scale-pty", "--scale-protocol", scale_protocol]
    record_path: Path | None = None
    if record is True:
        record_path = workdir / "plant-record.jsonl"
    elif record:
        record_path = Path(record)
    if record_path is not None and "--record" not in extra_args:
        args += ["--record", str(record_path)]
    if seed is not None:
        args += ["--seed", str(seed)]
    if attitude_rate is not None:
        args += ["--attitude-rate", repr(attitude_rate)]
    args += list(extra_args)
    stderr_path = workdir / "plant-stderr.txt"
    plant: PlantProcess | None = None
    with stderr_path.open("wb") as err:
        proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=err,
            env={**os.environ, **(env or {})},
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
    try:
        ready = _read_ready(proc, ready_timeout_s, stderr_path)
        plant = PlantProcess(proc, ready, workdir, stderr_path, record_path)
        yield plant
    finally:
        if plant is not None:
            plant.stop()
        else:
            if proc.poll() is None:
                proc.kill()
            proc.wait(5)
            if proc.stdout is not None:
                proc.stdout.close()
        if record is True or record is False:
            shutil.rmtree(workdir, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                stderr_path.unlink()
                workdir.rmdir()
