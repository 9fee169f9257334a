"""Start-up stays light: the CLI and a small export import none of the heavy libraries (matplotlib, scipy,
pandas, pyarrow); they are imported where they are used. Checked in fresh interpreters (no timing)."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("matplotlib", "scipy", "pandas", "pyarrow")


def _imported_after(code: str) -> list[str]:
    probe = code + f"\nimport sys, json\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_cli_and_every_verb_module_import_no_heavy_library():
    code = ("import importlib, benchtool.cli as cli\n"
            "for module, _ in cli.VERBS.values():\n"
            "    importlib.import_module('benchtool.cli.' + module)")
    assert _imported_after(code) == []


def test_help_imports_no_heavy_library():
    code = ("import contextlib, io, benchtool.cli as cli\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    cli.main(['--help'])")
    assert _imported_after(code) == []


def test_a_small_csv_export_imports_no_heavy_library(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    link = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(tmp_path / "small.tlog", "wb") as fh:
        for i in range(200):
            msg = mavlink.MAVLink_attitude_message(i * 20, 0.1 * i, -0.2, 0.3, 0.0, 0.0, 0.01)
            fh.write((1_700_000_000_000_000 + i * 20_000).to_bytes(8, "big") + msg.pack(link))
    code = ("import contextlib, io, benchtool.cli as cli\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            f"    assert cli.main(['export', {str(tmp_path / 'small.tlog')!r}, '--types', 'ATTITUDE',\n"
            f"                     '--out', {str(tmp_path / 'out')!r}]) == 0")
    assert _imported_after(code) == []
    assert (tmp_path / "out" / "ATTITUDE.csv").read_text().count("\n") == 201
