"""The fake board (tests/devices/fakeboard_mavlink.py), started and closed per test."""

from __future__ import annotations

import pytest
from fakeboard_mavlink import FakeBoard


@pytest.fixture
def fake():
    fb = FakeBoard()
    yield fb
    fb.close()
