import subprocess
import sys

from benchtool import __version__
from benchtool.cli import VERBS, main


def test_version(capsys):
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out


def test_help_lists_every_verb(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in VERBS:
        assert verb in out


def test_unknown_verb_is_one_line_exit_2():
    proc = subprocess.run([sys.executable, "-m", "benchtool", "frobnicate"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "frobnicate" in proc.stderr


def test_every_verb_has_help():
    for verb in VERBS:
        proc = subprocess.run([sys.executable, "-m", "benchtool", verb, "--help"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, (verb, proc.stderr)
        assert "usage" in proc.stdout.lower()
