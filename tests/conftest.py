"""Shared fixtures: where the project's shared data lives (../shared beside the checkout)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    return Path(os.environ.get("BENCHTOOL_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def shared() -> Path:
    path = shared_dir()
    if not path.is_dir():
        pytest.skip(f"shared data folder not found at {path}")
    return path


@pytest.fixture(scope="session")
def realdata(shared: Path) -> Path:
    path = shared / "realdata"
    if not path.is_dir():
        pytest.skip("shared/realdata not present")
    return path


@pytest.fixture(scope="session")
def controller_spec(shared: Path) -> Path:
    path = shared / "design"
    if not (path / "controller-vectors.json").is_file():
        pytest.skip("shared/design/controller-vectors.json not present")
    return path
