"""The firmware tests' fixture: the stand-in script (standin.py) in place of `benchtool.firmware.script`
for one test, so the install is tested on its own."""

from __future__ import annotations

import importlib
import sys
import types

import pytest
from standin import standin_module


@pytest.fixture
def standin_script(monkeypatch):
    """`benchtool.firmware.script` replaced by the stand-in for this test (whether the real one exists or
    not)."""
    fake = standin_module()
    try:
        pkg = importlib.import_module("benchtool.firmware")
    except ImportError:
        pkg = types.ModuleType("benchtool.firmware")
        pkg.__path__ = []  # a package, so that "from benchtool.firmware import script" works
        monkeypatch.setitem(sys.modules, "benchtool.firmware", pkg)
    monkeypatch.setattr(pkg, "script", fake, raising=False)
    monkeypatch.setitem(sys.modules, "benchtool.firmware.script", fake)
    return fake
