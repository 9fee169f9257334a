"""The README teaches the bench: every `benchtool` command it shows must use a real verb and real options."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from benchtool.cli import VERBS

README = Path(__file__).resolve().parents[1] / "README.md"


def _commands() -> list[list[str]]:
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    joined = "\n".join(b.replace("\\\n", " ") for b in blocks)
    out = []
    for line in joined.splitlines():
        line = line.split("#", 1)[0].strip()
        if line.startswith("benchtool "):
            out.append(line.split()[1:])
    return out


def test_readme_starts_with_the_two_commands():
    text = README.read_text(encoding="utf-8")
    first_block = re.search(r"```sh\n(.*?)```", text, flags=re.S).group(1)
    assert "make demo" in first_block and "make test" in first_block


@pytest.mark.parametrize("argv", _commands(), ids=lambda a: " ".join(a[:2]))
def test_readme_command_uses_real_options(argv):
    verb = argv[0]
    assert verb in VERBS, f"README shows an unknown verb {verb!r}"
    help_text = subprocess.run([sys.executable, "-m", "benchtool", verb, "--help"],
                               capture_output=True, text=True, check=True).stdout
    for opt in (a.split("=", 1)[0] for a in argv[1:] if a.startswith("--")):
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", help_text), f"{verb} has no option {opt}"
