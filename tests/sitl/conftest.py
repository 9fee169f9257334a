"""The SITL tests: real ArduCopter firmware, skipped with the reason when its binary is absent.

The binary: $BENCHTOOL_SITL, else ../shared/ardupilot-sitl/arducopter beside the checkout
($BENCHTOOL_SHARED moves ../shared).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def sitl_binary_path() -> Path:
    env = os.environ.get("BENCHTOOL_SITL")
    if env:
        return Path(env)
    shared = Path(os.environ.get("BENCHTOOL_SHARED", REPO.parent / "shared"))
    return shared / "ardupilot-sitl" / "arducopter"


@pytest.fixture(scope="session")
def sitl_binary() -> Path:
    path = sitl_binary_path()
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.skip(f"ArduCopter SITL binary not found at {path} (set BENCHTOOL_SITL)")
    return path


def holds_within(cond, timeout_s: float, poll_s: float = 0.02):
    """cond()'s first truthy value within timeout_s of wall time, polled; else its falsy last value (for a
    caller that says itself what it saw)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(poll_s)
    return cond()


def wait_for(cond, what: str, timeout_s: float = 60.0, poll_s: float = 0.02):
    """Poll cond() until truthy (a generous wall bound: board time, not wall time, is what is checked)."""
    value = holds_within(cond, timeout_s, poll_s)
    if not value:
        pytest.fail(f"timed out waiting for {what}")
    return value


@pytest.fixture(scope="module")
def sitl_dir():
    """A folder of the module's own (not pytest's tmp_path: its cleanup keeps only the three latest
    sessions of the user, and parallel pytest runs on this machine would delete a firmware's folder
    under it mid-test)."""
    import shutil
    import tempfile

    path = Path(tempfile.mkdtemp(prefix="benchtool-sitl-test-"))
    yield path
    if not os.environ.get("BENCHTOOL_SITL_KEEP"):  # set it to keep the firmware folders and records
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def work(sitl_dir, request) -> Path:
    path = sitl_dir / request.node.name.replace("/", "_").replace("[", "_").replace("]", "")
    path.mkdir()
    return path


PWM_MIN = 1000


def stopped_after(plant, t0: float) -> float:
    """Board time from t0 until the firmware's outputs 1-4 were all at minimum, from the servo frames the
    physics received (inf: not yet). The backend keeps the changes only: outputs already at minimum at t0
    (the last change before it) count as stopped at once."""
    changes = list(plant.backend.servo.changes)
    in_force = [pwm for t, pwm in changes if t < t0]
    if in_force and all(p <= PWM_MIN for p in in_force[-1][:4]):
        return 0.0
    for t, pwm in changes:
        if t >= t0 and all(p <= PWM_MIN for p in pwm[:4]):
            return t - t0
    return float("inf")


def hang_host(plant, proc, running) -> float:
    """Once running() holds, freeze the host tool (SIGSTOP: no heartbeat, no command) and return the board
    time the firmware took to bring its outputs to minimum by itself."""
    import signal

    try:
        wait_for(running, "the motors to run")
        proc.send_signal(signal.SIGSTOP)
        t_lost = plant.physics.t_s
        wait_for(lambda: stopped_after(plant, t_lost) < float("inf"), "the outputs to reach minimum", 30)
    finally:
        proc.kill()
        proc.wait(30)
    return stopped_after(plant, t_lost)
