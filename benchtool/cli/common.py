"""Shared plumbing of the CLI verbs: one-line errors, exit codes, JSON output.

Exit codes: 0 success, 1 a run that failed (hardware, link, limit), 2 usage or configuration.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, NoReturn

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


def make_parser(verb: str, description: str) -> ArgumentParser:
    return ArgumentParser(prog=f"benchtool {verb}", description=description)


def print_json(obj: Any) -> None:
    """One JSON object on stdout (numpy scalars and arrays converted)."""
    json.dump(obj, sys.stdout, default=_json_default, indent=None)
    sys.stdout.write("\n")
    sys.stdout.flush()


def _json_default(o: Any) -> Any:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if np is not None:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    if hasattr(o, "__fspath__"):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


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
