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


@pytest.fixture(scope="session")
def rotor_airframe(tmp_path_factory) -> Path:
    """The default airframe with the rotor thrust model (fitted to the shared xNova data) and a pack ten
    times larger: battery drain over the minute-long sweeps (about 1 % of c_T between a 20 s step sweep and
    a 50 s ramp on the 2200 mAh pack) is left out, so that what is compared is the reading method."""
    from benchtool.plant.truth import DEFAULT_AIRFRAME

    text = DEFAULT_AIRFRAME.read_text()
    for old, new in (('model = "linear"', 'model = "rotor"'),
                     ("capacity_mAh = 2200.0", "capacity_mAh = 22000.0")):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("airframes") / "rotor.toml"
    path.write_text(text)
    return path
