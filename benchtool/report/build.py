"""`build_report(paths, out_dir, window_s)`: analyse logs and write the report files (no argument parsing).

Each log is analysed by benchtool.report.analyse (summary, steps and metrics, trigger counts, J); this module
draws the figures, builds the campaign table shaped as the thesis's Table 5.2 for several logs, and writes
into out_dir: report.html (self-contained), report.md (+ plots/*.png), metrics.json (provenance), metrics.csv
(one row per step) and campaign.csv (one row per log). Returns the metrics.json content plus "outputs".
"""

from __future__ import annotations

import csv
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

from benchtool.analysis import response_estimate
from benchtool.analysis.step_metrics import StepMetrics
from benchtool.jsonsafe import finite_or_none
from benchtool.out_folder import check_out_folder
from benchtool.provenance import provenance
from benchtool.report.analyse import (  # noqa: F401 - re-exported: the report's analysis API
    HOLD_TOL_DEG,
    MIN_HOLD_S,
    MIN_STEP_DEG,
    WINDOW_FROM,
    ReportInputError,
    RunAnalysis,
    analyse_log,
    main_step,
    rule_label,
    window_start,
)
from benchtool.report.response import any_estimate
from benchtool.report.sidecars import load_sidecar, sidecar_summary

STEP_CSV_FIELDS = (
    "run",
    "rule",
    "step",
    "t0_s",
    "t_end_s",
    "ref_start_deg",
    "ref_end_deg",
    "y_init_deg",
    "step_size_deg",
    "rise_time_s",
    "settling_time_s",
    "overshoot_pct",
    "undershoot_pct",
    "peak_time_s",
    "peak_deg",
    "ss_error_deg",
    "iae_deg_s",
    "settled",
    "reasons",
)
CAMPAIGN_CSV_FIELDS = (
    "run",
    "rule",
    "parameters",
    "updates",
    "baseline_samples",
    "updates_pct",
    "source",
    "settling_time_s",
    "overshoot_pct",
    "rise_time_s",
    "steps",
    "outcome",
    "sidecar_parameters",
    "predicted_updates",
    "predicted_settling_time_s",
)



def step_dict(m: StepMetrics, index: int) -> dict[str, Any]:
    """A step's metrics with the units in the names (degrees, seconds)."""
    return {
        "step": index,
        "t0_s": m.t0_s,
        "t_end_s": m.t_end_s,
        "ref_start_deg": m.ref_start,
        "ref_end_deg": m.ref_end,
        "y_init_deg": m.y_init,
        "step_size_deg": m.step_size,
        "rise_time_s": m.rise_time_s,
        "settling_time_s": m.settling_time_s,
        "overshoot_pct": m.overshoot_pct,
        "undershoot_pct": m.undershoot_pct,
        "peak_time_s": m.peak_time_s,
        "peak_deg": m.peak,
        "ss_error_deg": m.ss_error,
        "iae_deg_s": m.iae,
        "settled": m.settled,
        "n_samples": m.n_samples,
        "reasons": dict(m.reasons),
    }


def campaign_row(a: RunAnalysis) -> dict[str, Any]:
    m = main_step(a.steps)
    tr = a.triggers
    rule, params = a.summary["rule"], a.summary["rule_parameters"]
    return {
        "run": a.name,
        "label": f"{rule}, {params}" if params else rule,
        "rule": rule,
        "parameters": params,
        "updates": tr.updates,
        "baseline_samples": tr.baseline_samples,
        "updates_pct": tr.percent,
        "source": tr.source,
        "settling_time_s": m.settling_time_s if m else None,
        "overshoot_pct": m.overshoot_pct if m else None,
        "rise_time_s": m.rise_time_s if m else None,
        "steps": len(a.steps),
        "outcome": a.summary["sidecar"].get("outcome"),
        "sidecar_parameters": a.summary["sidecar"].get("parameters", {}),
        "predicted_updates": a.summary["sidecar"].get("predicted", {}).get("updates_mean"),
        "predicted_settling_time_s": a.summary["sidecar"].get("predicted", {}).get("settling_time_s_mean"),
    }


def _unique_names(analyses: list[RunAnalysis]) -> None:
    seen: dict[str, int] = {}
    for a in analyses:
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", a.name) or "run"
        if base in seen:
            parent = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(a.summary["path"]).parent.name)
            cand = f"{parent}_{base}"
            while cand in seen:
                cand = f"{cand}_{seen[base] + 1}"
            seen[base] += 1
            base = cand
        seen.setdefault(base, 0)
        a.name = base


LOG_SUFFIXES = (".tlog", ".bin", ".ulg")


def _run_order(path: Path) -> tuple[str, float, str]:
    """Within a folder, the runner's order (its sidecar's run index), then the name."""
    index = sidecar_summary(load_sidecar(path)[0]).get("index")
    return (str(path.parent), float(index) if isinstance(index, int | float) else math.inf, path.name)


def expand_inputs(paths: list[str | Path]) -> list[tuple[Path, bool]]:
    """(log, named explicitly) for each path; a folder stands for the *.tlog, *.bin and *.ulg below it, sorted
    (the step runner's logs/<date>/<campaign>/<run>.tlog)."""
    out: list[tuple[Path, bool]] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                (f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in LOG_SUFFIXES), key=_run_order
            )
            if not found:
                raise ReportInputError(f"{p}: a folder with no .tlog, .bin or .ulg logs")
            out += [(f, False) for f in found]
        elif p.is_file():
            out.append((p, True))
        else:
            raise FileNotFoundError(2, "no such file", str(p))
    return out


def build_report(
    paths: list[str | Path],
    out_dir: str | Path,
    window_s: float = 5.0,
    progress: bool = False,
    window_from: str = "main-step",
    *,
    response: bool = False,
    infer_updates: bool = False,
) -> dict[str, Any]:
    """Analyse `paths` and write the report into `out_dir` (created). Returns the metrics.json content.

    `response`: estimate the step response of bench step logs too (every flight log gets it);
    `infer_updates`: count updates from servo output changes in logs without ETC event messages."""
    if not paths:
        raise ReportInputError("no logs given")
    if not (math.isfinite(window_s) and window_s > 0):
        raise ReportInputError(f"window must be a positive number of seconds, not {window_s!r}")
    out = check_out_folder(out_dir, error=ReportInputError)
    inputs = expand_inputs(paths)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    analyses, skipped = _analyse_all(inputs, progress, window_s, window_from, response=response,
                                     infer_updates=infer_updates)
    figures: dict[str, bytes] = {}
    runs_out = [_run_entry(a, out, figures) for a in analyses]
    rows = [campaign_row(a) for a in analyses]
    campaign_plot = None
    if len(analyses) > 1:
        from benchtool.report.plots import campaign_chart  # matplotlib on first use only

        campaign_plot = "plots/campaign.png"
        png = campaign_chart(rows)
        (out / campaign_plot).write_bytes(png)
        figures[campaign_plot] = png

    report: dict[str, Any] = {
        "provenance": _report_provenance(runs_out, window_s, window_from, response, infer_updates),
        "window_s": window_s,
        "window_from": window_from,
        "runs": runs_out,
        "campaign": rows,
        "campaign_plot": campaign_plot,
        "skipped": skipped,
    }
    report = finite_or_none(report)  # NaN/inf -> None (the reasons say why)
    outputs = {
        "html": str(out / "report.html"),
        "markdown": str(out / "report.md"),
        "json": str(out / "metrics.json"),
        "csv": str(out / "metrics.csv"),
        "campaign_csv": str(out / "campaign.csv"),
        "plots": [str(out / k) for k in figures],
    }
    _write_report_files(out, report, figures)
    return {**report, "outputs": outputs}


def _analyse_all(inputs: list[tuple[Path, bool]], progress: bool, window_s: float, window_from: str, *,
                 response: bool, infer_updates: bool) -> tuple[list[RunAnalysis], list[dict[str, str]]]:
    """Each input analysed (uniquely named), and the logs found in folders that could not be read."""
    iterator: Any = inputs
    if progress:
        from tqdm import tqdm

        iterator = tqdm(inputs, desc="report", unit="log", file=sys.stderr, disable=not sys.stderr.isatty())
    analyses: list[RunAnalysis] = []
    skipped: list[dict[str, str]] = []
    for p, explicit in iterator:
        try:
            analyses.append(analyse_log(p, window_s, window_from, response=response,
                                        infer_updates=infer_updates))
        except ReportInputError as exc:
            if explicit:  # a log named on the command line must be readable
                raise
            skipped.append({"path": str(p), "reason": str(exc)})  # e.g. a failed run's empty tlog
    if not analyses:
        raise ReportInputError(f"no readable logs ({len(skipped)} skipped: {skipped[0]['reason']})")
    _unique_names(analyses)
    return analyses, skipped


def _run_entry(a: RunAnalysis, out: Path, figures: dict[str, bytes]) -> dict[str, Any]:
    """One run's entry of metrics.json; its figures (the run's, and its response estimate's) drawn into
    out/plots and `figures`."""
    # matplotlib on first use only; from the module itself, not the package (whose __init__ re-exports
    # this module's build_report)
    from benchtool.report.plots import response_figure, run_figure

    title = f"{a.name}: {a.summary['rule']} {a.summary['rule_parameters']}".strip()
    png = (
        run_figure(a.run, a.axis, a.steps, a.triggers, title)
        if (a.run.attitude is not None or a.run.pwm is not None)
        else None
    )
    plot_name = None
    if png is not None:
        plot_name = f"plots/{a.name}.png"
        (out / plot_name).write_bytes(png)
        figures[plot_name] = png
    response_plot = None
    if any_estimate(a.responses):
        response_plot = f"plots/{a.name}-response.png"
        png = response_figure(a.responses, f"{a.name}: estimated step responses")
        (out / response_plot).write_bytes(png)
        figures[response_plot] = png
    return {
        "name": a.name,
        **a.summary,
        "steps": [step_dict(m, i) for i, m in enumerate(a.steps)],
        "triggers": a.triggers.to_dict(),
        "warnings": a.warnings,
        "plot": plot_name,
        "response_plot": response_plot,
    }


def _report_provenance(runs_out: list[dict[str, Any]], window_s: float, window_from: str, response: bool,
                       infer_updates: bool) -> dict[str, Any]:
    """metrics.json's provenance: the options, the inputs' hashes, the thresholds and the methods."""
    return provenance(
        "report",
        window_s=window_s,
        window_from=window_from,
        response_forced=response,
        infer_updates=infer_updates,
        inputs=[{"path": r["path"], "sha256": r["sha256"]} for r in runs_out],
        thresholds={
            "min_step_deg": MIN_STEP_DEG,
            "hold_tol_deg": HOLD_TOL_DEG,
            "min_hold_s": MIN_HOLD_S,
            "settling_band": 0.02,
            "rise": [0.1, 0.9],
        },
        definitions="MATLAB stepinfo with yinit = response at the step instant, yfinal = new reference",
        response_estimate={
            "method": "Wiener (Tikhonov) regularised deconvolution of the measured value by its target, "
                      "per window, with the target's history; mean of the windows' step responses",
            "window_s": response_estimate.WINDOW_S, "hop_fraction": response_estimate.HOP_FRACTION,
            "response_s": response_estimate.RESPONSE_S, "noise_to_signal": response_estimate.NSR,
            "settling_band": response_estimate.SETTLING_BAND, "rise": [0.1, 0.9],
            "delay": "time to 50 % of the final value",
            "min_excitation": {"angle_deg": 1.0, "rate_deg_s": 10.0},
            "nyquist_margin": response_estimate.NYQUIST_MARGIN,
        },
    )


def _write_report_files(out: Path, report: dict[str, Any], figures: dict[str, bytes]) -> None:
    """metrics.json, metrics.csv (one row per step), campaign.csv (one per log), report.html and report.md."""
    from benchtool.report.render import html, markdown

    (out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _write_csv(
        out / "metrics.csv",
        STEP_CSV_FIELDS,
        [
            {
                "run": r["name"],
                "rule": _rule_text(r),
                **s,
                "reasons": "; ".join(f"{k}: {v}" for k, v in s["reasons"].items()),
            }
            for r in report["runs"]
            for s in r["steps"]
        ],
    )
    _write_csv(
        out / "campaign.csv",
        CAMPAIGN_CSV_FIELDS,
        [
            {**row, "sidecar_parameters": json.dumps(row["sidecar_parameters"], sort_keys=True)}
            for row in report["campaign"]
        ],
    )
    (out / "report.html").write_text(html(report, figures), encoding="utf-8")
    (out / "report.md").write_text(markdown(report), encoding="utf-8")


def _rule_text(r: dict[str, Any]) -> str:
    return f"{r['rule']}, {r['rule_parameters']}" if r.get("rule_parameters") else str(r.get("rule"))


def _write_csv(path: Path, fields: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fields})
