"""A sweep's files: the tidy tables (CSV with '# key: <json>' provenance lines, Parquet with the same
provenance in its schema metadata), the Pareto tables and the two figures (fronts; update share against the
parameter with the inertia spread's 5-95 % band)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from benchtool.sim.pareto import OBJECTIVES

#: Parquet schema metadata key holding the provenance JSON.
PARQUET_PROVENANCE_KEY = b"benchtool_provenance"


def write_table(frame: Any, stem: Path, header: dict[str, Any]) -> dict[str, str | None]:
    """<stem>.csv (provenance lines, then the table) and <stem>.parquet when pyarrow is installed."""
    csv_path = stem.with_suffix(".csv")
    with csv_path.open("w", encoding="utf-8", newline="") as fh:
        for key, value in header.items():
            fh.write(f"# {key}: {json.dumps(value, default=str)}\n")
        frame.to_csv(fh, index=False, float_format="%.12g")
    files: dict[str, str | None] = {"csv": str(csv_path), "parquet": None}
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # the parquet extra is optional: the CSV says everything
        return files
    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[PARQUET_PROVENANCE_KEY] = json.dumps(header, default=str).encode()
    pq.write_table(table.replace_schema_metadata(meta), stem.with_suffix(".parquet"))
    files["parquet"] = str(stem.with_suffix(".parquet"))
    return files


def fronts_frame(all_fronts: list[dict[str, Any]]) -> Any:
    """The fronts as one tidy table: objective, scope, rate_hz, rank along the front, the point's numbers."""
    import pandas as pd

    rows = []
    for f in all_fronts:
        for rank, p in enumerate(f["points"]):
            rows.append({"objective": f["objective"], "scope": f["scope"], "rate_hz": f["rate_hz"],
                         "rank": rank, **p})
    return pd.DataFrame(rows)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


_LABELS = {"settling": "mean settling time (s)", "iae": "mean IAE (deg s)"}


def plot_fronts(rows: list[dict[str, Any]], all_fronts: list[dict[str, Any]], path: Path) -> Path:
    """One panel per (objective, rate): every point by rule, the per-rule fronts as thin lines, the
    all-rules front as a thick line, the thesis's choices circled."""
    plt = _pyplot()
    rates = sorted({r["rate_hz"] for r in rows})
    fig, axes = plt.subplots(len(rates), 2, figsize=(11.0, 4.2 * len(rates)), squeeze=False,
                             constrained_layout=True)
    rules = sorted({r["rule"] for r in rows})
    colours = {rule: f"C{i}" for i, rule in enumerate(rules)}
    for i, rate in enumerate(rates):
        for j, (objective, key) in enumerate(OBJECTIVES.items()):
            ax = axes[i][j]
            at_rate = [r for r in rows if r["rate_hz"] == rate and r.get(key) is not None]
            for rule in rules:
                pts = [r for r in at_rate if r["rule"] == rule]
                if pts:
                    ax.scatter([r["updates_mean"] for r in pts], [r[key] for r in pts], s=14,
                               color=colours[rule], alpha=0.6, label=rule)
            for f in all_fronts:
                if f["objective"] != objective or f["rate_hz"] != rate or not f["points"]:
                    continue
                xs = [p["updates_mean"] for p in f["points"]]
                ys = [p[key] for p in f["points"]]
                if f["scope"] == "all":
                    ax.plot(xs, ys, color="black", linewidth=2.0, label="front (all rules)", zorder=3)
                else:
                    ax.plot(xs, ys, color=colours.get(f["scope"], "grey"), linewidth=0.8)
            thesis = [r for r in at_rate if r["thesis_choice"]]
            if thesis:
                ax.scatter([r["updates_mean"] for r in thesis], [r[key] for r in thesis], s=110,
                           facecolors="none", edgecolors="red", linewidths=1.5, label="thesis's choice",
                           zorder=4)
            ax.set_xlabel("mean control updates per run")
            ax.set_ylabel(_LABELS[objective])
            ax.set_title(f"{rate:g} Hz: updates against {objective}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_update_share(rows: list[dict[str, Any]], path: Path) -> Path:
    """Update share (of the periodic baseline) against each rule's parameter, one panel per swept rule, a
    line per rate with the 5-95 % band over the inertia spread."""
    plt = _pyplot()
    swept = sorted({r["rule"] for r in rows if r.get("parameter")})
    fig, axes = plt.subplots(1, max(1, len(swept)), figsize=(5.5 * max(1, len(swept)), 4.0), squeeze=False,
                             constrained_layout=True)
    for j, rule in enumerate(swept):
        ax = axes[0][j]
        pts = [r for r in rows if r["rule"] == rule]
        param = pts[0]["parameter"]
        for k, rate in enumerate(sorted({r["rate_hz"] for r in pts})):
            line = sorted((r for r in pts if r["rate_hz"] == rate), key=lambda r: r[param])
            x = [r[param] for r in line]
            ax.plot(x, [100 * r["update_share_mean"] for r in line], color=f"C{k}", marker=".",
                    label=f"{rate:g} Hz, mean")
            ax.fill_between(x, [100 * r["update_share_p5"] for r in line],
                            [100 * r["update_share_p95"] for r in line], color=f"C{k}", alpha=0.25,
                            label=f"{rate:g} Hz, 5-95 %")
            for r in line:
                if r["thesis_choice"]:
                    ax.axvline(r[param], color="red", linestyle=":", linewidth=1.0)
        ax.set_xlabel(param)
        ax.set_ylabel("updates (% of periodic)")
        ax.set_title(f"rule ({rule}): update share (red: the thesis's choice)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
