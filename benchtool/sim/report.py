"""Outputs of the simulator: the time-series CSV with its provenance header, and the simulation report of
the thesis's section 3.3 (figures 3.1-3.5 and Table 3.2) that `benchtool demo` shows."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchtool.jsonsafe import lenient_json_default
from benchtool.provenance import provenance
from benchtool.sim.core import SimResult, summary
from benchtool.sim.figures import plot_run
from benchtool.sim.scenarios import RunSpec, format_table, run, table_3_2


def run_provenance(spec: RunSpec, res: SimResult, **extra: Any) -> dict[str, Any]:
    """The self-describing header of a simulation output: versions, the run spec, the controller params."""
    return provenance(
        "simulation",
        spec=asdict(spec),
        params=res.params.to_dict(),
        substeps=res.substeps,
        rk4_step_s=1.0 / res.rate_hz / res.substeps,
        **extra,
    )


def write_timeseries_csv(frame: pd.DataFrame, path: str | Path, header: dict[str, Any]) -> Path:
    """CSV with '# key: <json>' header lines (pandas: read_csv(path, comment='#'))."""
    path = Path(path)
    with path.open("w", encoding="utf-8", newline="") as fh:
        for key, value in header.items():
            fh.write(f"# {key}: {json.dumps(value, default=lenient_json_default)}\n")
        frame.to_csv(fh, index=False, float_format="%.12g")
    return path


def read_timeseries_csv(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read back what write_timeseries_csv wrote: (frame, header)."""
    header: dict[str, Any] = {}
    with Path(path).open(encoding="utf-8") as fh:
        for line in fh:
            if not line.startswith("# "):
                break
            key, _, value = line[2:].partition(": ")
            header[key] = json.loads(value)
    return pd.read_csv(path, comment="#"), header


#: The thesis's figures of section 3.3: (name, caption, run spec at full resolution).
FIGURES: tuple[tuple[str, str, RunSpec], ...] = (
    ("fig3_1", "continuous case (periodic, 1 kHz)", RunSpec(rule="periodic", rate_hz=1000.0)),
    ("fig3_2", "rule (3.8), alpha = 0, 1 kHz", RunSpec(rule="3.8", alpha=0.0, rate_hz=1000.0)),
    ("fig3_3", "rule (3.12), 100 Hz", RunSpec(rule="3.12", rate_hz=100.0)),
    ("fig3_4", "rule (3.17), alpha = 0.1, 100 Hz", RunSpec(rule="3.17", alpha=0.1, rate_hz=100.0)),
    ("fig3_5", "rule (3.18), delta_e = 0.1, 100 Hz", RunSpec(rule="3.18", delta_e=0.1, rate_hz=100.0)),
)


def simulation_report(
    out_dir: str | Path,
    fast: bool = False,
    *,
    variant: str = "corrected",
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Write the section-3.3 report into out_dir and return its summary.

    Files: fig3_1.png .. fig3_5.png (and fig3_N.csv time series, provenance header), table-3-2.md and
    table-3-2.json (Table 3.2 recomputed in both variants beside the thesis's and the independent check's
    numbers), summary.json. fast=True runs figures 3.1/3.2 at 100 Hz instead of 1 kHz, the table's 100 Hz
    column only, and RK4 with one step per sample instead of 1 ms steps (the counts do not change: the held
    torque makes the right-hand side smooth; final states differ by ~1e-9). A few seconds instead of ~30 s.
    Returns {"out_dir", "figures": {name: {png, csv, caption, summary}}, "table": rows, "table_markdown",
    "fast", "variant", "elapsed_s"}.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {}
    for name, caption, spec in FIGURES:
        spec = replace(spec, variant=variant)
        if fast:
            spec = replace(spec, rate_hz=100.0, substeps=1)
            caption = caption.replace("1 kHz", "100 Hz") + ", fast"
        res = run(spec, progress=progress)
        png = plot_run(
            res, out / f"{name}.png", f"Figure {name[3:].replace('_', '.')}: {caption} ({variant})"
        )
        csv = write_timeseries_csv(
            res.to_frame(), out / f"{name}.csv", run_provenance(spec, res, figure=name)
        )
        figures[name] = {"png": str(png), "csv": str(csv), "caption": caption, "summary": summary(res)}
    rates = (100,) if fast else (100, 1000)
    rows = table_3_2(("thesis", "corrected"), rates, substeps=1 if fast else None, progress=progress)
    md = format_table(rows)
    (out / "table-3-2.md").write_text(
        "# Table 3.2 recomputed (updates in the first 2.5 s)\n\n" + md + "\n", encoding="utf-8"
    )
    (out / "table-3-2.json").write_text(
        json.dumps({"provenance": provenance("table-3-2", rates_hz=list(rates)), "rows": rows}, indent=1),
        encoding="utf-8",
    )
    result = {
        "out_dir": str(out),
        "figures": figures,
        "table": rows,
        "table_markdown": md,
        "fast": fast,
        "variant": variant,
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }
    (out / "summary.json").write_text(json.dumps(result, indent=1, default=lenient_json_default),
                                      encoding="utf-8")
    return result


def batch_statistics(per_run: dict[str, list[Any]]) -> dict[str, dict[str, float | None]]:
    """mean, std, min, max of each per-run list (None entries, e.g. never settled, are left out)."""
    stats: dict[str, dict[str, float | None]] = {}
    for key, values in per_run.items():
        if not isinstance(values, list):
            continue
        vals = np.array([v for v in values if v is not None], dtype=float)
        if vals.size == 0:
            stats[key] = {"mean": None, "std": None, "min": None, "max": None, "n": 0}
            continue
        stats[key] = {
            "mean": float(vals.mean()),
            "std": float(vals.std(ddof=1)) if vals.size > 1 else 0.0,
            "min": float(vals.min()),
            "max": float(vals.max()),
            "n": int(vals.size),
        }
        if any(math.isnan(v) for v in stats[key].values() if isinstance(v, float)):
            stats[key] = {k: None for k in stats[key]}
    return stats
