"""Shared plumbing of the CLI verbs: one-line errors, exit codes, JSON output.

Exit codes: 0 success, 1 a run that failed (hardware, link, limit), 2 usage or configuration.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from benchtool.jsonsafe import finite_or_none, json_default
from benchtool.out_folder import make_out_folder

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad arguments, a bad configuration file or bad input data: exit 2."""


class RunFailed(Exception):
    """The run started but could not complete (no heartbeat, a limit, a fault): exit 1."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the problem (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def check_number(flag: str, value: float | None, *, gt: float | None = None, ge: float | None = None,
                 le: float | None = None, lt: float | None = None, unit: str = "") -> None:
    """A UsageError naming `flag` unless `value` is finite and within the bounds given (None passes)."""
    if value is None:
        return
    bounds = [(gt, "> {:g}", lambda b: value > b), (ge, ">= {:g}", lambda b: value >= b),
              (le, "<= {:g}", lambda b: value <= b), (lt, "< {:g}", lambda b: value < b)]
    wanted = [text.format(b) + unit for b, text, _ in bounds if b is not None]
    ok = isinstance(value, int | float) and math.isfinite(value) and all(
        holds(b) for b, _, holds in bounds if b is not None)
    if not ok:
        need = " ".join(["a finite number", " and ".join(wanted)]).strip()
        raise UsageError(f"{flag} must be {need}, got {value:g}" if isinstance(value, int | float)
                         else f"{flag} must be {need}, got {value!r}")


def ensure_out_dir(path: str | os.PathLike, flag: str = "--out") -> list[Path]:
    """Create an output folder, or a UsageError saying why it cannot be (a file there, no such place).
    Returns the folders it created, deepest last (for `remove_empty_outputs` after a failed run)."""
    return make_out_folder(path, flag=flag, error=UsageError)


def remove_empty_outputs(created: list[Path], empty_files: tuple[Path, ...] = ()) -> list[str]:
    """After a failed run: delete `empty_files` that are empty (a tlog opened before the board answered),
    then the folders of `created` that are left empty, deepest first. Returns what it removed."""
    removed = []
    for f in empty_files:
        with contextlib.suppress(OSError):
            if f.is_file() and f.stat().st_size == 0:
                f.unlink()
                removed.append(str(f))
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()  # only succeeds when empty
            removed.append(str(d))
    return removed


def make_parser(verb: str, description: str) -> ArgumentParser:
    return ArgumentParser(prog=f"benchtool {verb}", description=description)


def print_json(obj: Any) -> None:
    """One JSON object on stdout (numpy scalars and arrays converted; NaN and infinities as null, since
    strict JSON readers such as jq refuse the NaN that Python's json writes)."""
    text = json.dumps(obj, default=json_default, indent=None)
    if "NaN" in text or "Infinity" in text:  # maybe only inside a string: then the round trip changes nothing
        text = json.dumps(finite_or_none(json.loads(text)), indent=None, allow_nan=False)
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def run_verb(verb: str, body: Callable[[], int | None]) -> int:
    """Run a verb's body, turning the expected failures into one line and an exit code."""
    try:
        rc = body()
        return EXIT_OK if rc is None else rc
    except UsageError as exc:
        print(f"benchtool {verb}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RunFailed as exc:
        print(f"benchtool {verb}: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"benchtool {verb}: interrupted", file=sys.stderr)
        return 130
    except FileNotFoundError as exc:
        print(f"benchtool {verb}: error: no such file: {exc.filename}", file=sys.stderr)
        return EXIT_USAGE
    except (BrokenPipeError, ConnectionError) as exc:
        print(f"benchtool {verb}: failed: connection: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:
        if exc.filename is None:  # a disk, device or system failure during the run
            print(f"benchtool {verb}: failed: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_FAILED
        # a path the user gave: a folder where a file was wanted (or the reverse), no permission, exists
        print(f"benchtool {verb}: error: cannot use {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except UnicodeDecodeError:
        print(f"benchtool {verb}: error: an input file is not text (UTF-8): binary data where a text file "
              "was expected", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # noqa: BLE001 (the promise: one line, never a traceback)
        if os.environ.get("BENCHTOOL_TRACEBACK"):
            traceback.print_exc()
        text = " ".join(str(exc).split()) or "no message"
        print(f"benchtool {verb}: failed: internal error: {type(exc).__name__}: {text} "
              "(a bug: please report it; BENCHTOOL_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_FAILED
