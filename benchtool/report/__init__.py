"""Plots, HTML and Markdown reports, campaign tables.

`build_report(paths, out_dir, window_s=5.0)` is the entry point the CLI and the demo call.
"""

from __future__ import annotations

from typing import Any


def build_report(
    paths: list[Any],
    out_dir: Any,
    window_s: float = 5.0,
    progress: bool = False,
    window_from: str = "main-step",
    *,
    response: bool = False,
    infer_updates: bool = False,
) -> dict:
    """Analyse the logs and write the report into out_dir: see benchtool.report.build.build_report."""
    from benchtool.report.build import build_report as _build

    return _build(paths, out_dir, window_s=window_s, progress=progress, window_from=window_from,
                  response=response, infer_updates=infer_updates)


__all__ = ["build_report"]
