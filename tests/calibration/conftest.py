"""Make the device-test helpers (pty scale, fake board) importable from the calibration tests."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "devices"))
