"""`build_report(paths, out_dir, window_s)`: analyse logs and write the report files (no argument parsing).

Per log: a summary (messages, duration, rates, parameters), the steps of the reference and their metrics
(benchtool.analysis.step_metrics, in degrees), the trigger counts in the first `window_s` seconds
(benchtool.analysis.triggers), J where the identification module and torque/PWM are available, and a figure.
For several logs, a campaign table shaped as the thesis's Table 5.2 and a bar chart.

Writes into out_dir: report.html (self-contained), report.md (+ plots/*.png), metrics.json (provenance),
metrics.csv (one row per step) and campaign.csv (one row per log). Returns the metrics.json content plus
"outputs" (the paths written).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchtool.analysis.runs import Run, run_from_log, step_axis
from benchtool.analysis.step_metrics import StepMetrics, metrics_for_steps, segment_steps
from benchtool.analysis.triggers import TriggerCounts, count_triggers
from benchtool.protocols.board_contract import RULE_NAMES, RuleCode
from benchtool.provenance import provenance
from benchtool.report.logread import load_log
from benchtool.report.sidecars import load_sidecar, sidecar_summary

#: Segmentation thresholds (degrees): a step moves the reference by at least MIN_STEP_DEG between holds
#: within HOLD_TOL_DEG of their value for at least MIN_HOLD_S.
MIN_STEP_DEG = 1.0
HOLD_TOL_DEG = 0.25
MIN_HOLD_S = 0.5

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
)


class ReportInputError(ValueError):
    """A log that cannot be read at all (the message names the file)."""


@dataclass
class RunAnalysis:
    name: str
    run: Run
    axis: str
    steps: list[StepMetrics]
    triggers: TriggerCounts
    summary: dict[str, Any]
    warnings: list[str] = field(default_factory=list)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def rule_label(params: dict[str, float], sidecar: dict[str, Any]) -> tuple[str, str]:
    """(rule as in Table 5.2, its parameters) from ETC_RULE and friends, else from the sidecar."""
    code = params.get("ETC_RULE")
    rule = None
    if code is not None and math.isfinite(code):
        try:
            rule = RuleCode(int(round(code)))
        except ValueError:
            return f"ETC_RULE={code:g}", ""
    elif sidecar.get("rule") is not None:
        name = str(sidecar["rule"])
        rule = RULE_NAMES.get(name.strip("()"))
        if rule is None:
            return name, ""
        sc = {k: v for k, v in sidecar.get("parameters", {}).items()}
        params = {**{k: float(v) for k, v in sc.items() if isinstance(v, int | float)}, **params}
    if rule is None:
        return "unknown (no ETC_RULE parameter, no sidecar)", ""

    def p(name: str, sym: str) -> str:
        v = params.get(name)
        return f"{sym} = {v:g}" if v is not None else f"{sym} = ?"

    if rule == RuleCode.PERIODIC:
        return "Baseline (periodic)", ""
    if rule == RuleCode.DIRECT:
        return "(3.8)", p("ETC_ALPHA", "alpha")
    if rule == RuleCode.GUARANTEED:
        return "(3.12)", ""
    if rule == RuleCode.LINEARISED:
        return "(3.17)", p("ETC_ALPHA", "alpha")
    if rule == RuleCode.HEURISTIC:
        return "(3.18)", p("ETC_DELTA_E", "delta_e")
    return "(3.18) relative", p("ETC_DELTA_E", "delta_e")


def _message_rates(log: Any) -> dict[str, float]:
    rates = {}
    for name, df in log.messages.items():
        if df is None or len(df) < 2 or "timestamp" not in df.columns:
            continue
        span = float(df["timestamp"].iloc[-1] - df["timestamp"].iloc[0])
        if span > 0:
            rates[name] = (len(df) - 1) / span
    return rates


def _degrees(x: np.ndarray, axis: str) -> np.ndarray:
    d = np.degrees(x)
    return np.unwrap(d, period=360.0) if axis == "yaw" else d


def _identify(run: Run, axis: str) -> dict[str, Any]:
    """J and bearing friction (benchtool.analysis.identify) where torque, or PWM with c_T and d, is logged."""
    if run.attitude is None or len(run.attitude) < 10:
        return {"status": "skipped", "reason": "too few attitude samples"}
    if run.torque is None and run.pwm is None:
        return {"status": "skipped", "reason": "neither torque nor PWM is logged"}
    if axis == "yaw":
        return {"status": "skipped", "reason": "identification is for the one-axis stand (roll or pitch)"}
    try:
        from benchtool.analysis.identify import identify_one_axis, torque_from_pwm
    except ImportError:
        return {"status": "skipped", "reason": "benchtool.analysis.identify is not available"}
    t, idx = np.unique(run.attitude["t_s"].to_numpy(float), return_index=True)
    ang = run.attitude[f"{axis}_rad"].to_numpy(float)[idx]
    rate = None
    if run.rates is not None and len(run.rates) == len(run.attitude):
        rate = run.rates[f"{axis}_rate_rad_s"].to_numpy(float)[idx]
    if run.torque is not None:
        col = "tau_x_Nm" if axis == "roll" else "tau_y_Nm"
        tau_t, tau = run.torque["t_s"].to_numpy(float), run.torque[col].to_numpy(float)
        source = f"held torque {col} of the event message"
    else:
        c_t, arm = run.params.get("ETC_CT"), run.params.get("ETC_ARM_D")
        pwm = run.pwm
        if (
            axis != "roll"
            or c_t is None
            or arm is None
            or not {"servo3_raw", "servo4_raw"} <= set(pwm.columns)
        ):
            return {
                "status": "skipped",
                "reason": "PWM logged, but no ETC_CT / ETC_ARM_D (or servo3/4 for roll) to make a torque",
            }
        tau_t = pwm["t_s"].to_numpy(float)
        tau = torque_from_pwm(pwm["servo3_raw"], pwm["servo4_raw"], c_t, arm)
        source = f"d c_T (servo3 - servo4) with ETC_CT={c_t:g} N/us, ETC_ARM_D={arm:g} m"
    order = np.argsort(tau_t, kind="stable")
    try:
        res = identify_one_axis(t, ang, tau[order], rate_rad_s=rate, tau_t_s=tau_t[order])
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return {"status": "failed", "reason": str(exc), "torque_source": source}
    return {"status": "ok", "torque_source": source, **res.to_dict()}


#: Where the trigger-count window opens: at the largest step (the thesis's 90 deg step, the default), the
#: first step, or the start of the log. Without steps it is always the start of the log.
WINDOW_FROM = ("main-step", "first-step", "log")
#: time_boot_ms has 1 ms resolution: a control sample stamped within half of it of the step counts as after
STEP_TIME_TOL_S = 0.0005


def window_start(steps: list[StepMetrics], window_from: str) -> tuple[float | None, str]:
    """(start time on the run's axis or None for the log's start, how it was chosen)."""
    if window_from not in WINDOW_FROM:
        raise ReportInputError(f"window start {window_from!r}: choose from {', '.join(WINDOW_FROM)}")
    if window_from == "log":
        return None, "the start of the log"
    if not steps:
        return None, "the start of the log (no steps)"
    m = main_step(steps) if window_from == "main-step" else steps[0]
    assert m is not None
    which = "the largest step" if window_from == "main-step" else "the first step"
    note = f"{which} ({m.ref_start:.3g} -> {m.ref_end:.3g} deg at t = {m.t0_s:.3f} s)"
    return m.t0_s - STEP_TIME_TOL_S, note


def analyse_log(path: str | Path, window_s: float = 5.0, window_from: str = "main-step") -> RunAnalysis:
    """Everything the report shows for one log (no files written)."""
    path = Path(path)
    try:
        log = load_log(path)
    except (ValueError, OSError, EOFError, IndexError, KeyError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise ReportInputError(f"{path}: cannot be read as a log ({exc})") from exc
    if not any(df is not None and len(df) for df in log.messages.values()):
        raise ReportInputError(f"{path}: no MAVLink or DataFlash messages found (not a log?)")
    warnings: list[str] = []
    side, warn = load_sidecar(path)
    if warn:
        warnings.append(warn)
    side_sum = sidecar_summary(side)
    run = run_from_log(log, str(path))
    axis = step_axis(run, math.radians(MIN_STEP_DEG))

    steps: list[StepMetrics] = []
    if run.attitude is None:
        step_status = "no step metrics: the log has no attitude (ATTITUDE or ATT)"
    elif run.reference is None:
        step_status = "no step metrics: the log has no reference (ATTITUDE_TARGET or ATT.DesRoll)"
    else:
        ref = _degrees(run.reference[f"{axis}_rad"].to_numpy(float), axis)
        segs, note = segment_steps(
            run.reference["t_s"].to_numpy(float),
            ref,
            min_step=MIN_STEP_DEG,
            tol=HOLD_TOL_DEG,
            min_hold_s=MIN_HOLD_S,
            unit=" deg",
        )
        if segs:
            y = _degrees(run.attitude[f"{axis}_rad"].to_numpy(float), axis)
            steps = metrics_for_steps(run.attitude["t_s"].to_numpy(float), y, segs)
            step_status = f"{axis}: {note}"
        else:
            step_status = f"no step metrics: {note}"

    start_s, window_note = window_start(steps, window_from)
    trig = count_triggers(
        run.events, run.pwm, window_s, run.loop_hz(), start_s=start_s, window_from=window_note
    )
    rule, rule_params = rule_label(run.params, side_sum)
    etc = {k: v for k, v in sorted(run.params.items()) if k.startswith("ETC_")}
    summary: dict[str, Any] = {
        "path": str(path),
        "sha256": _sha256(path),
        "kind": str(getattr(log, "kind", "") or path.suffix.lstrip(".")),
        "duration_s": run.duration_s,
        "time_base": run.time_base,
        "messages": dict(sorted(run.message_counts.items())),
        "message_rates_hz": {k: round(v, 3) for k, v in sorted(_message_rates(log).items())},
        "n_params": len(run.params),
        "etc_params": etc,
        "params": dict(sorted(run.params.items())),
        "reader_stats": _stats_dict(getattr(log, "stats", None)),
        "rule": rule,
        "rule_parameters": rule_params,
        "sidecar": side_sum,
        "axis": axis,
        "reference_source": run.reference_source,
        "step_status": step_status,
        "identification": _identify(run, axis),
        "notes": run.notes,
    }
    return RunAnalysis(path.stem, run, axis, steps, trig, summary, warnings)


def _stats_dict(stats: Any) -> dict[str, Any]:
    if stats is None:
        return {}
    if hasattr(stats, "as_dict"):
        return stats.as_dict()
    return dict(stats) if isinstance(stats, dict) else {}


def clean_json(obj: Any) -> Any:
    """JSON-safe: NaN/inf -> None (the reasons say why), numpy scalars/arrays -> Python."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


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


def main_step(steps: list[StepMetrics]) -> StepMetrics | None:
    """The step a campaign row shows: the largest (the thesis's -45 -> +45), the first of equals."""
    if not steps:
        return None
    return max(
        steps,
        key=lambda m: (
            round(abs(m.ref_end - m.ref_start), 6) if math.isfinite(m.ref_start) else abs(m.step_size)
        ),
    )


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


LOG_SUFFIXES = (".tlog", ".bin")


def _run_order(path: Path) -> tuple[str, float, str]:
    """Within a folder, the runner's order (its sidecar's run index), then the name."""
    index = sidecar_summary(load_sidecar(path)[0]).get("index")
    return (str(path.parent), float(index) if isinstance(index, int | float) else math.inf, path.name)


def expand_inputs(paths: list[str | Path]) -> list[tuple[Path, bool]]:
    """(log, named explicitly) for each path; a folder stands for the *.tlog and *.bin below it, sorted
    (the step runner's logs/<date>/<campaign>/<run>.tlog)."""
    out: list[tuple[Path, bool]] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                (f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in LOG_SUFFIXES), key=_run_order
            )
            if not found:
                raise ReportInputError(f"{p}: a folder with no .tlog or .bin logs")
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
) -> dict[str, Any]:
    """Analyse `paths` and write the report into `out_dir` (created). Returns the metrics.json content."""
    from benchtool.report import plots, render

    if not paths:
        raise ReportInputError("no logs given")
    if not (math.isfinite(window_s) and window_s > 0):
        raise ReportInputError(f"window must be a positive number of seconds, not {window_s!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ReportInputError(f"--out {out} exists and is not a directory")
    inputs = expand_inputs(paths)
    (out / "plots").mkdir(parents=True, exist_ok=True)

    iterator: Any = inputs
    if progress:
        from tqdm import tqdm

        iterator = tqdm(inputs, desc="report", unit="log", file=sys.stderr, disable=not sys.stderr.isatty())
    analyses: list[RunAnalysis] = []
    skipped: list[dict[str, str]] = []
    for p, explicit in iterator:
        try:
            analyses.append(analyse_log(p, window_s, window_from))
        except ReportInputError as exc:
            if explicit:  # a log named on the command line must be readable
                raise
            skipped.append({"path": str(p), "reason": str(exc)})  # e.g. a failed run's empty tlog
    if not analyses:
        raise ReportInputError(f"no readable logs ({len(skipped)} skipped: {skipped[0]['reason']})")
    _unique_names(analyses)

    runs_out: list[dict[str, Any]] = []
    figures: dict[str, bytes] = {}
    for a in analyses:
        title = f"{a.name}: {a.summary['rule']} {a.summary['rule_parameters']}".strip()
        png = (
            plots.run_figure(a.run, a.axis, a.steps, a.triggers, title)
            if (a.run.attitude is not None or a.run.pwm is not None)
            else None
        )
        plot_name = None
        if png is not None:
            plot_name = f"plots/{a.name}.png"
            (out / plot_name).write_bytes(png)
            figures[plot_name] = png
        runs_out.append(
            {
                "name": a.name,
                **a.summary,
                "steps": [step_dict(m, i) for i, m in enumerate(a.steps)],
                "triggers": a.triggers.to_dict(),
                "warnings": a.warnings,
                "plot": plot_name,
            }
        )
    rows = [campaign_row(a) for a in analyses]
    campaign_plot = None
    if len(analyses) > 1:
        campaign_plot = "plots/campaign.png"
        png = plots.campaign_chart(rows)
        (out / campaign_plot).write_bytes(png)
        figures[campaign_plot] = png

    report: dict[str, Any] = {
        "provenance": provenance(
            "report",
            window_s=window_s,
            inputs=[{"path": r["path"], "sha256": r["sha256"]} for r in runs_out],
            thresholds={
                "min_step_deg": MIN_STEP_DEG,
                "hold_tol_deg": HOLD_TOL_DEG,
                "min_hold_s": MIN_HOLD_S,
                "settling_band": 0.02,
                "rise": [0.1, 0.9],
            },
            definitions="MATLAB stepinfo with yinit = response at the step instant, yfinal = new reference",
        ),
        "window_s": window_s,
        "window_from": window_from,
        "runs": runs_out,
        "campaign": rows,
        "campaign_plot": campaign_plot,
        "skipped": skipped,
    }
    report = clean_json(report)
    outputs = {
        "html": str(out / "report.html"),
        "markdown": str(out / "report.md"),
        "json": str(out / "metrics.json"),
        "csv": str(out / "metrics.csv"),
        "campaign_csv": str(out / "campaign.csv"),
        "plots": [str(out / k) for k in figures],
    }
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
    (out / "report.html").write_text(render.html(report, figures), encoding="utf-8")
    (out / "report.md").write_text(render.markdown(report), encoding="utf-8")
    return {**report, "outputs": outputs}


def _rule_text(r: dict[str, Any]) -> str:
    return f"{r['rule']}, {r['rule_parameters']}" if r.get("rule_parameters") else str(r.get("rule"))


def _write_csv(path: Path, fields: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fields})
