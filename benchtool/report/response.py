"""The report's response estimates: every loop of every axis of a run, or the reason there is none.

`estimate_run` runs benchtool.analysis.response_estimate on the run's loops (angle: attitude target to
attitude; rate: rate target to measured rate, where the log has both), for every flight log; a bench step
log (the board contract's event messages, or a step runner's sidecar) with steps is measured from its steps,
unless the estimate is forced (`--response`). The JSON shape is
`response_estimate.<angle|rate>.<roll|pitch|yaw>` with the numbers, or `reason`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchtool.analysis.response_estimate import METRICS, ResponseEstimate, estimate_response
from benchtool.analysis.runs import AXES, Run

LOOPS = ("angle", "rate")
_ABSENT = {
    "angle": "the log has no attitude target with its attitude (ATT DesRoll/Roll, ATTITUDE_TARGET, "
             "vehicle_attitude_setpoint)",
    "rate": "the log has no rate target with its measured rate (RATE RDes/R, PIDx Tar/Act, "
            "vehicle_rates_setpoint)",
}
BENCH_LOG = "a bench step log: its flown steps are measured directly (--response estimates it as well)"


def estimate_run(run: Run, bench: bool, force: bool = False) -> dict[str, dict[str, ResponseEstimate | str]]:
    """loop -> axis -> the estimate, or the reason (a string) it was not made. `bench`: a log of the
    bench's step runner (its steps are measured instead, unless `force`)."""
    out: dict[str, dict[str, ResponseEstimate | str]] = {}
    for loop in LOOPS:
        pairs = run.loops.get(loop, {})
        out[loop] = {}
        for axis in AXES:
            pair = pairs.get(axis)
            if pair is None:
                out[loop][axis] = _ABSENT[loop]
            elif bench and not force:
                out[loop][axis] = BENCH_LOG
            else:
                target, actual = pair.target, pair.actual
                if loop == "angle" and axis == "yaw":
                    target, actual = unwrap_heading(pair.t_target, target, pair.t_actual, actual)
                out[loop][axis] = estimate_response(
                    pair.t_target, target, pair.t_actual, actual, loop=loop, axis=axis,
                    source=pair.source, unit=pair.unit,
                )
    return out


def unwrap_heading(t_target: np.ndarray, target: np.ndarray, t_actual: np.ndarray, actual: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Yaw target and yaw (rad) without the jumps at +-180 / 0-360 deg: the measured heading unwrapped, the
    target placed within half a turn of it (a flight crossing north would otherwise step by a full turn)."""
    if actual.size < 2 or target.size == 0:
        return target, actual
    order = np.argsort(t_actual, kind="stable")
    smooth = np.empty_like(actual)
    smooth[order] = np.unwrap(actual[order])
    near = np.interp(t_target, t_actual[order], smooth[order])
    return near + (target - near + np.pi) % (2 * np.pi) - np.pi, smooth


def response_json(estimates: dict[str, dict[str, ResponseEstimate | str]]) -> dict[str, Any]:
    return {
        loop: {axis: (e.to_dict() if isinstance(e, ResponseEstimate) else {"reason": e})
               for axis, e in axes.items()}
        for loop, axes in estimates.items()
    }


def any_estimate(estimates: dict[str, dict[str, ResponseEstimate | str]]) -> bool:
    return any(isinstance(e, ResponseEstimate) and e.ok for axes in estimates.values() for e in axes.values())


RESPONSE_COLUMNS = ("loop", "axis", "rise time (s)", "overshoot (%)", "settling (s, 5 %)", "delay (s)",
                    "windows used / total", "source or reason")


def response_rows(resp: dict[str, Any], fmt) -> list[list[str]]:
    """One table row per loop and axis (from the JSON shape): the numbers +- their spread over the windows."""
    rows = []
    for loop, axes in resp.items():
        for axis, d in axes.items():
            if "reason" in d and d.get("windows_total") is None:
                continue  # no such loop in the log: said once below the table
            cells = []
            for name in METRICS:
                spread = (d.get("spread") or {}).get(name, {})
                value = d.get(name)
                text = fmt(value)
                if value is not None and spread.get("std") is not None:
                    text += f" ± {spread['std']:.2g}"
                cells.append(text)
            used = f"{d.get('windows_used', 0)} / {d.get('windows_total', 0)}"
            rows.append([loop, axis, *cells, used, d.get("reason") or str(d.get("source", ""))])
    return rows


def absent_notes(resp: dict[str, Any]) -> list[str]:
    notes = []
    for loop, axes in resp.items():
        reasons = {d["reason"] for d in axes.values() if "reason" in d and d.get("windows_total") is None}
        notes += [f"{loop} loop: {r}" for r in sorted(reasons)]
    return notes
