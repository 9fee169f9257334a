"""Fixtures of the log-reader tests: generated logs (pymavlink-written tlog, synthetic DataFlash) and the
real DataFlash log."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from records_ref import make_bin, make_tlog  # noqa: E402


@pytest.fixture(scope="session")
def real_bin(realdata: Path) -> Path:
    path = realdata / "ardupilot-test.BIN"
    if not path.is_file():
        pytest.skip("ardupilot-test.BIN not present")
    return path


@pytest.fixture(scope="session")
def all_types_tlog(tmp_path_factory) -> Path:
    """Every message of the dialect, MAVLink 1 and 2, some signed, two systems."""
    path = tmp_path_factory.mktemp("tlog") / "all.tlog"
    make_tlog(path, n=2500, seed=11)
    return path


@pytest.fixture(scope="session")
def synth_bin(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bin") / "synth.bin"
    make_bin(path, n=1500, seed=5)
    return path


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """The dialect cache of these tests in a temporary folder, not the user's."""
    from benchtool.records import mavdialect

    old = os.environ.get("BENCHTOOL_CACHE_DIR")
    os.environ["BENCHTOOL_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    mavdialect.messages.cache_clear()
    yield
    mavdialect.messages.cache_clear()
    if old is None:
        os.environ.pop("BENCHTOOL_CACHE_DIR", None)
    else:
        os.environ["BENCHTOOL_CACHE_DIR"] = old
