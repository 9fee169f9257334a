"""Output folders: the one place that creates them and words why it cannot (every layer that writes one).

Importable from every layer (it imports no benchtool module); each caller passes its own error type (the
CLI's UsageError, records' ExportError, report's ReportInputError), so the message is the same wherever the
folder is made: "--out X exists and is not a folder", "cannot create --out X: <reason>".
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["check_out_folder", "make_out_folder"]

ErrorType = Callable[[str], Exception]


def _named(flag: str | None, out: Path) -> str:
    return f"{flag} {out}" if flag else str(out)


def check_out_folder(path: str | os.PathLike, *, flag: str | None = "--out", error: ErrorType = ValueError
                     ) -> Path:
    """`path` as a Path, or `error` when something that is not a folder is there (checked before a run that
    creates it later: a dry run, the options' validation)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise error(f"{_named(flag, out)} exists and is not a folder")
    return out


def make_out_folder(path: str | os.PathLike, *, flag: str | None = "--out", error: ErrorType = ValueError
                    ) -> list[Path]:
    """Create an output folder (and its parents), or raise `error` saying why it cannot be (a file there, no
    such place, no permission). Returns the folders it created, deepest last (so that a failed run can
    remove the ones it left empty)."""
    out = check_out_folder(path, flag=flag, error=error)
    created = [p for p in (out, *out.parents) if not p.exists()][::-1]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"cannot create {_named(flag, out)}: {exc.strerror or exc}") from None
    return created
