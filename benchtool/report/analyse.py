"""Analysis of one log for the report: summary, steps and their metrics, trigger counts, J. No files written.

Per log: a summary (messages, duration, rates, parameters), the steps of the reference and their metrics
(benchtool.analysis.step_metrics, in degrees), the trigger counts in a window (benchtool.analysis.triggers),
and J where the identification module and torque/PWM are available.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from benchtool.analysis.runs import FrameLog, Run, run_from_log, step_axis
from benchtool.analysis.step_metrics import StepMetrics, metrics_for_steps, segment_steps
from benchtool.analysis.triggers import TriggerCounts, count_triggers
from benchtool.protocols.board_contract import RULE_NAMES, RuleCode
from benchtool.records.sidecar_schema import Sidecar
from benchtool.report.logread import load_log
from benchtool.report.response import any_estimate, estimate_run, response_json
from benchtool.report.sidecars import load_sidecar, reference_from_sidecar, sidecar_summary

if TYPE_CHECKING:
    import pandas as pd

    from benchtool.records.logtypes import LogData

#: Segmentation thresholds (degrees): a step moves the reference by at least MIN_STEP_DEG between holds
#: within HOLD_TOL_DEG of their value for at least MIN_HOLD_S.
MIN_STEP_DEG = 1.0
HOLD_TOL_DEG = 0.25
MIN_HOLD_S = 0.5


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
    responses: dict[str, Any] = field(default_factory=dict)  # loop -> axis -> ResponseEstimate or reason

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


def _message_rates(log: FrameLog, clock_rate: float = 1.0) -> dict[str, float]:
    """Messages per second of board time (the log's timestamps scaled by the board clock's rate)."""
    rates = {}
    for name, df in log.messages.items():
        if df is None or len(df) < 2 or "timestamp" not in df.columns:
            continue
        span = float(df["timestamp"].iloc[-1] - df["timestamp"].iloc[0])
        if span > 0:
            rates[name] = (len(df) - 1) / (span * clock_rate)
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
        from benchtool.analysis.identify import torque_from_pwm

        tau_t = pwm["t_s"].to_numpy(float)
        tau = torque_from_pwm(pwm["servo3_raw"], pwm["servo4_raw"], c_t, arm)
        source = f"d c_T (servo3 - servo4) with ETC_CT={c_t:g} N/us, ETC_ARM_D={arm:g} m"
    from benchtool.analysis.identify import identify_one_axis  # scipy: only when it runs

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


#: the board contract's echo of the reference: ATTITUDE_TARGET with type_mask 7 (body rates ignored)
ECHO_TYPE_MASK = 7


def _reference_from_sidecar(run: Run, log: FrameLog, side: Sidecar | None) -> None:
    """A tlog whose ATTITUDE_TARGET is not the contract's echo (stock ArduCopter sends its own attitude
    controller's target, type_mask 0) takes the reference from the step runner's sidecar: what was sent,
    from the board time of each step's first send. Nothing changes for the contract's boards."""
    if not run.reference_source.startswith("ATTITUDE_TARGET") or run.attitude is None:
        return
    tgt, att = log.get("ATTITUDE_TARGET"), log.get("ATTITUDE")
    if tgt is None or "type_mask" not in tgt.columns or (tgt["type_mask"] == ECHO_TYPE_MASK).any():
        return
    if att is None or "time_boot_ms" not in att.columns or len(att) != len(run.attitude):
        return
    board_s = att["time_boot_ms"].to_numpy(float) / 1000.0
    shift = float(np.median(board_s - run.attitude["t_s"].to_numpy(float)))
    steps = reference_from_sidecar(side, shift)
    if not steps:
        return
    t = np.arange(steps[0][0], steps[-1][1], 0.02)
    ref = np.zeros((len(t), 3))
    for t0, t1, *angles in steps:
        ref[(t >= t0) & (t < t1)] = angles
    import pandas as pd

    run.reference = pd.DataFrame({"t_s": t, **{f"{a}_rad": ref[:, i] for i, a in enumerate(("roll", "pitch",
                                                                                            "yaw"))}})
    run.reference_source = ("the step runner's sidecar (the references sent, from each first send): the "
                            "board's ATTITUDE_TARGET is its own target, not an echo")


def _read(path: Path) -> LogData[pd.DataFrame]:
    """The log's frames; ReportInputError for a file that is not a log (FileNotFoundError as it is)."""
    try:
        log = load_log(path)
    except (ValueError, OSError, EOFError, IndexError, KeyError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise ReportInputError(f"{path}: cannot be read as a log ({exc})") from exc
    if not any(df is not None and len(df) for df in log.messages.values()):
        raise ReportInputError(f"{path}: no MAVLink or DataFlash messages found (not a log?)")
    return log


def _steps(run: Run, axis: str) -> tuple[list[StepMetrics], str]:
    """The reference's steps on `axis` with their metrics (degrees), and how they were found (or why not)."""
    if run.attitude is None:
        return [], "no step metrics: the log has no attitude (ATTITUDE or ATT)"
    if run.reference is None:
        return [], "no step metrics: the log has no reference (ATTITUDE_TARGET or ATT.DesRoll)"
    ref = _degrees(run.reference[f"{axis}_rad"].to_numpy(float), axis)
    segs, note = segment_steps(
        run.reference["t_s"].to_numpy(float),
        ref,
        min_step=MIN_STEP_DEG,
        tol=HOLD_TOL_DEG,
        min_hold_s=MIN_HOLD_S,
        unit=" deg",
    )
    if not segs:
        return [], f"no step metrics: {note}"
    y = _degrees(run.attitude[f"{axis}_rad"].to_numpy(float), axis)
    return metrics_for_steps(run.attitude["t_s"].to_numpy(float), y, segs), f"{axis}: {note}"


def analyse_log(path: str | Path, window_s: float = 5.0, window_from: str = "main-step", *,
                response: bool = False, infer_updates: bool = False) -> RunAnalysis:
    """Everything the report shows for one log (no files written). `response`: estimate the step response
    of a step log too; `infer_updates`: count updates from servo outputs where the log has no ETC events."""
    path = Path(path)
    log = _read(path)
    warnings: list[str] = []
    side, warn = load_sidecar(path)
    if warn:
        warnings.append(warn)
    side_sum = sidecar_summary(side)
    run = run_from_log(log, str(path))
    _reference_from_sidecar(run, log, side)
    axis = step_axis(run, math.radians(MIN_STEP_DEG))
    steps, step_status = _steps(run, axis)

    start_s, window_note = window_start(steps, window_from)
    trig = count_triggers(
        run.events, run.pwm, window_s, run.loop_hz(), start_s=start_s, window_from=window_note,
        infer_updates=infer_updates,
    )
    bench = bool(steps) and (run.events is not None or bool(side))
    responses = estimate_run(run, bench=bench, force=response)
    if not steps and run.attitude is not None and any_estimate(responses):
        step_status += "; the response is estimated from the flight instead (see the response estimate)"
    rule, rule_params = rule_label(run.params, side_sum)
    etc = {k: v for k, v in sorted(run.params.items()) if k.startswith("ETC_")}
    summary: dict[str, Any] = {
        "path": str(path),
        "sha256": _sha256(path),
        "kind": str(getattr(log, "kind", "") or path.suffix.lstrip(".")),
        "duration_s": run.duration_s,
        "time_base": run.time_base,
        "messages": dict(sorted(run.message_counts.items())),
        "message_rates_hz": {k: round(v, 3) for k, v in sorted(_message_rates(log, run.clock_rate).items())},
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
        "response_estimate": response_json(responses),
        "batteries": [
            {"source": b["source"], "samples": int(len(b["t_s"])),
             "voltage_V": [float(np.nanmin(b["voltage_V"])), float(np.nanmax(b["voltage_V"]))]
             if len(b["t_s"]) else None}
            for b in run.batteries
        ],
        "notes": run.notes,
    }
    return RunAnalysis(path.stem, run, axis, steps, trig, summary, warnings, responses)


def _stats_dict(stats: Any) -> dict[str, Any]:
    if stats is None:
        return {}
    if hasattr(stats, "as_dict"):
        return stats.as_dict()
    return dict(stats) if isinstance(stats, dict) else {}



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


