"""The report's figures (matplotlib, Agg backend, PNG bytes).

A run figure stacks, on one time axis: the angle against the reference with each step's metrics marked
(2 % band, 10-90 % rise, peak and overshoot, settling instant), the angular rate, the torques or PWM, the
update instants as a rug, and V-dot at the updates (positive values in red). The campaign chart shows the
update percentage per run (as Table 5.2) beside the settling time and overshoot of each run's largest step.
The response figure shows the step responses estimated from flight data, with their spread over the windows.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchtool.analysis.runs import Run
from benchtool.analysis.step_metrics import StepMetrics
from benchtool.analysis.triggers import TriggerCounts

DPI = 90
MAX_MARKED_STEPS = 12
MAX_POINTS = 5_000  # per line (5 per pixel): a 1000 s log at 400 Hz is 400,000 points


def _thin(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At most about MAX_POINTS points, keeping each stride's minimum and maximum (the envelope stays)."""
    n = len(t)
    if n <= MAX_POINTS:
        return t, y
    k = int(np.ceil(2 * n / MAX_POINTS))
    m = n // k
    ty, yy = t[: m * k].reshape(m, k), y[: m * k].reshape(m, k)
    lo, hi = np.argmin(yy, axis=1), np.argmax(yy, axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(m)
    t_out = np.column_stack([ty[rows, first], ty[rows, second]]).ravel()
    y_out = np.column_stack([yy[rows, first], yy[rows, second]]).ravel()
    return t_out, y_out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)  # no display: figures go to PNG only
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    _pyplot().close(fig)
    return buf.getvalue()


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def run_figure(
    run: Run, axis: str, steps: Sequence[StepMetrics], triggers: TriggerCounts, title: str
) -> bytes:
    """The stacked figure of one run (see the module docstring). `steps` are in degrees."""
    plt = _pyplot()
    has_rug = len(triggers.update_times_s) > 0
    has_vdot = len(triggers.vdot_at_updates) > 0
    act = run.torque if run.torque is not None else run.pwm
    panels = ["angle"]
    if run.rates is not None:
        panels.append("rate")
    if act is not None:
        panels.append("act")
    if has_rug:
        panels.append("rug")
    if has_vdot:
        panels.append("vdot")
    heights = {"angle": 3.0, "rate": 1.6, "act": 1.6, "rug": 0.6, "vdot": 1.4}
    fig, axes = plt.subplots(
        len(panels),
        1,
        sharex=True,
        figsize=(10, 1.2 + sum(heights[p] for p in panels)),
        gridspec_kw={"height_ratios": [heights[p] for p in panels]},
        squeeze=False,
    )
    ax_of = dict(zip(panels, axes[:, 0]))
    _angle_panel(ax_of["angle"], run, axis, steps)
    if len(steps) > MAX_MARKED_STEPS:
        title += f" (the first {MAX_MARKED_STEPS} of {len(steps)} steps marked)"
    if "rate" in ax_of:
        _rate_panel(ax_of["rate"], run, axis)
    if "act" in ax_of:
        _actuator_panel(ax_of["act"], act, torque=run.torque is not None)
    if "rug" in ax_of:
        _update_rug(ax_of["rug"], triggers)
    if "vdot" in ax_of:
        _vdot_panel(ax_of["vdot"], triggers)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title, fontsize=10)
    # fixed margins in inches (tight_layout costs as much as drawing the figure)
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.45 / height, bottom=0.5 / height, hspace=0.18)
    return _png(fig)


def _angle_panel(a, run: Run, axis: str, steps: Sequence[StepMetrics]) -> None:
    """The angle against the reference, the first MAX_MARKED_STEPS steps' metrics marked."""
    if run.attitude is not None:
        y = np.degrees(run.attitude[f"{axis}_rad"].to_numpy(float))
        a.plot(*_thin(run.attitude["t_s"].to_numpy(float), y), color="C0", lw=1.2, label=f"{axis} (deg)")
    if run.reference is not None:
        r = np.degrees(run.reference[f"{axis}_rad"].to_numpy(float))
        a.step(*_thin(run.reference["t_s"].to_numpy(float), r), where="post", color="k", lw=1.0, ls="--",
               label="reference")
    for m in steps[:MAX_MARKED_STEPS]:  # a flight's hundreds of stick steps would bury the plot (and time)
        _mark_step(a, m)
    a.set_ylabel("deg")
    a.legend(loc="upper right", fontsize=8)  # "best" searches every point: seconds on a long log
    a.grid(alpha=0.3)


def _rate_panel(ax, run: Run, axis: str) -> None:
    """The angular rate of the axis."""
    ax.plot(
        *_thin(run.rates["t_s"].to_numpy(float),
               np.degrees(run.rates[f"{axis}_rate_rad_s"].to_numpy(float))),
        color="C2", lw=1
    )
    ax.set_ylabel(f"{axis} rate\n(deg/s)")
    ax.grid(alpha=0.3)


def _actuator_panel(ax, act: Any, *, torque: bool) -> None:
    """The torques, or the PWM channels that move (at most 8), each held between its samples."""
    cols = [c for c in act.columns if c != "t_s"]
    if not torque:  # PWM: only the channels that move, at most 8
        cols = [c for c in cols if np.ptp(act[c].to_numpy(float)) > 0][:8] or cols[:4]
    for c in cols:  # both are held between samples
        ax.plot(*_thin(act["t_s"].to_numpy(float), act[c].to_numpy(float)), lw=0.9, label=c,
                drawstyle="steps-post")
    ax.set_ylabel("torque (N.m)" if torque else "PWM (us)")
    ax.legend(loc="upper right", fontsize=7, ncol=min(4, len(cols)))
    ax.grid(alpha=0.3)


def _update_rug(ax, triggers: TriggerCounts) -> None:
    """The update instants as a rug, the trigger-count window shaded."""
    ax.eventplot([triggers.update_times_s], colors="C3", lineoffsets=0.5, linelengths=0.9, linewidths=0.6)
    ax.set_yticks([])
    ax.set_ylabel("updates", rotation=0, ha="right", va="center")
    if triggers.window_s:
        ax.axvspan(
            triggers.window_start_s, triggers.window_start_s + triggers.window_s, color="C3", alpha=0.08
        )


def _vdot_panel(ax, triggers: TriggerCounts) -> None:
    """V-dot at the updates, the positive values in red."""
    tv = triggers.update_times_s[: len(triggers.vdot_at_updates)]
    v = triggers.vdot_at_updates
    pos = v > 0
    ax.plot(tv[~pos], v[~pos], ".", ms=3, color="C0", label="V-dot <= 0")
    if pos.any():
        ax.plot(tv[pos], v[pos], ".", ms=4, color="C3", label=f"V-dot > 0 ({int(pos.sum())})")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("V-dot at\nupdates (W)")
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3)


def _mark_step(a, m: StepMetrics) -> None:
    t0, r1, dy = m.t0_s, m.ref_end, m.step_size
    if not (_finite(t0) and _finite(dy)):
        return
    band = 0.02 * abs(dy)
    a.fill_between([t0, m.t_end_s], r1 - band, r1 + band, color="C1", alpha=0.15, lw=0)
    a.axvline(t0, color="0.5", lw=0.6)
    if _finite(m.rise_time_s) and _finite(m.rise_start_s):
        a.axvspan(t0 + m.rise_start_s, t0 + m.rise_start_s + m.rise_time_s, color="C4", alpha=0.12, lw=0)
    if _finite(m.peak_time_s) and _finite(m.overshoot_pct) and m.overshoot_pct > 0:
        a.plot([t0 + m.peak_time_s], [m.peak], "v" if dy > 0 else "^", color="C3", ms=6)
        a.annotate(
            f"OS {m.overshoot_pct:.1f} %",
            (t0 + m.peak_time_s, m.peak),
            fontsize=7,
            xytext=(4, 4 if dy > 0 else -10),
            textcoords="offset points",
        )
    if _finite(m.settling_time_s):
        a.axvline(t0 + m.settling_time_s, color="C1", ls=":", lw=1.2)
        a.annotate(
            f"ts {m.settling_time_s:.2f} s",
            (t0 + m.settling_time_s, r1),
            fontsize=7,
            xytext=(3, -12 if dy > 0 else 6),
            textcoords="offset points",
        )
    else:
        a.annotate(
            "not settled",
            (m.t_end_s, r1),
            fontsize=7,
            ha="right",
            xytext=(0, 6),
            textcoords="offset points",
            color="C3",
        )


def campaign_chart(rows: Sequence[dict[str, Any]]) -> bytes:
    """Bars per run: updates (% of the baseline), settling time and overshoot of the largest step."""
    plt = _pyplot()
    labels = [r["label"] for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 3, figsize=(max(8.0, 1.2 * len(rows) + 4), 3.6))
    series = (
        ("updates_pct", "updates (% of baseline)", "C3"),
        ("settling_time_s", "settling time (s)", "C1"),
        ("overshoot_pct", "overshoot (%)", "C0"),
    )
    for ax, (key, name, color) in zip(axes, series):
        vals = np.array([r.get(key) if _finite(r.get(key)) else np.nan for r in rows], dtype=float)
        ax.bar(x, np.nan_to_num(vals, nan=0.0), color=color)
        for xi, v in zip(x, vals):
            ax.annotate(
                "n/a" if not np.isfinite(v) else f"{v:.3g}",
                (xi, 0 if not np.isfinite(v) else v),
                ha="center",
                va="bottom",
                fontsize=7,
            )
        ax.set_xticks(x, labels, rotation=40, ha="right", fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def response_figure(estimates: dict[str, dict[str, Any]], title: str) -> bytes:
    """Estimated step responses: a row per loop (angle, rate), a column per axis; the mean with its band
    (+- one standard deviation over the windows), the numbers or the reason there are none."""
    plt = _pyplot()
    loops = [loop for loop, axes in estimates.items() if any(hasattr(e, "mean") for e in axes.values())]
    axes_names = ("roll", "pitch", "yaw")
    fig, axes = plt.subplots(len(loops), 3, figsize=(11, 0.8 + 2.6 * len(loops)), squeeze=False)
    for row, loop in enumerate(loops):
        for col, axis in enumerate(axes_names):
            ax = axes[row, col]
            est = estimates[loop].get(axis)
            ax.set_title(f"{loop} loop, {axis}", fontsize=9)
            ax.grid(alpha=0.3)
            if not hasattr(est, "mean") or len(est.mean) == 0:
                reason = est if isinstance(est, str) else getattr(est, "reason", "")
                ax.text(0.5, 0.5, _wrap(str(reason), 40), ha="center", va="center", fontsize=7,
                        transform=ax.transAxes, color="0.3")
                continue
            ax.fill_between(est.t_s, est.mean - est.spread, est.mean + est.spread, color="C0", alpha=0.2,
                            lw=0, label="± 1 std over windows")
            ax.plot(est.t_s, est.mean, color="C0", lw=1.4, label="mean")
            ax.axhline(1.0, color="k", lw=0.6, ls="--")
            if est.ok:
                text = (f"rise {est.rise_time_s:.3f} s, OS {est.overshoot_pct:.1f} %\n"
                        f"settle {est.settling_time_s:.3f} s, delay {est.delay_s:.3f} s\n"
                        f"{est.windows_used}/{est.windows_total} windows")
                color = "k"
            else:
                text, color = _wrap(str(est.reason), 40), "C3"
            ax.text(0.98, 0.04, text, ha="right", va="bottom", fontsize=7, transform=ax.transAxes,
                    color=color)
            if col == 0:
                ax.set_ylabel("step response")
            if row == len(loops) - 1:
                ax.set_xlabel("t (s)")
    axes[0, 0].legend(loc="upper left", fontsize=7)
    fig.suptitle(title, fontsize=10)
    height = fig.get_figheight()  # fixed margins: tight_layout costs as much as drawing
    fig.subplots_adjust(left=0.07, right=0.98, top=1 - 0.5 / height, bottom=0.5 / height, hspace=0.45,
                        wspace=0.2)
    return _png(fig)


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text
