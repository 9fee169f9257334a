"""Plots of a thrust fit (matplotlib, Agg, no display): thrust against PWM per level with the fits and the
window, the residuals inside the window, and c_T against voltage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from benchtool.analysis.fit_result import FitResult


def plot_all(r: FitResult, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    lo, hi = r["window_us"]
    ps = r["plateaus"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.axvspan(lo, hi, color="0.92", label=f"window [{lo:g}, {hi:g}] us")
    for lv in r["levels"]:
        k = lv["level"]
        col = colours[k % len(colours)]
        mine = [p for p in ps if p["level"] == k]
        u = np.array([p["u_us"] for p in mine])
        f = np.array([p["thrust_N"] for p in mine])
        down = np.array([p["direction"] == "down" for p in mine], bool)
        ax.plot(u[~down], f[~down], "o", ms=4, color=col, label=f"{lv['voltage_V']:.2f} V")
        if down.any():  # a ramp's down leg (or a down step): open markers, so the hysteresis shows
            ax.plot(u[down], f[down], "o", ms=4, mfc="none", color=col, label="down")
        uu = np.linspace(lo, hi, 50)
        ax.plot(uu, lv["intercept_N"] + lv["c_T_N_per_us"] * uu, "-", color=col,
                label=f"c_T {lv['c_T_N_per_us']:.4g} N/us")
    ax.set_xlabel(f"u = PWM - {r['offset_us']:g} (us)")
    ax.set_ylabel("thrust (N)")
    names.append(_save(plt, fig, ax, out / "thrust_vs_pwm.png"))

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for lv in r["levels"]:
        k = lv["level"]
        mine = [p for p in ps if p["level"] == k and lo - 1 <= p["u_us"] <= hi + 1]
        u = np.array([p["u_us"] for p in mine])
        f = np.array([p["thrust_N"] for p in mine])
        ax.plot(u, f - (lv["intercept_N"] + lv["c_T_N_per_us"] * u), "o-", ms=4,
                color=colours[k % len(colours)], label=f"{lv['voltage_V']:.2f} V")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("u (us)")
    ax.set_ylabel("residual (N)")
    names.append(_save(plt, fig, ax, out / "residuals.png"))

    fig, ax = plt.subplots(figsize=(5, 3.5))
    v = [lv["voltage_V"] for lv in r["levels"]]
    c = [lv["c_T_N_per_us"] for lv in r["levels"]]
    e = [lv["ci95_N_per_us"] for lv in r["levels"]]
    ax.errorbar(v, c, yerr=e, fmt="o", capsize=3)
    vs = r.get("c_T_vs_voltage")
    if vs:
        vv = np.linspace(min(v), max(v), 20)
        ax.plot(vv, vs["intercept_N_per_us"] + vs["slope_N_per_us_per_V"] * vv, "-")
    ax.axhline(r["c_T_N_per_us"], ls="--", color="k", lw=0.8, label="recommended")
    ax.set_xlabel("resting voltage (V)")
    ax.set_ylabel("c_T (N/us)")
    names.append(_save(plt, fig, ax, out / "cT_vs_voltage.png"))
    return names


def _save(plt: Any, fig: Any, ax: Any, path: Path) -> str:
    """The finish every plot here shares: legend, light grid, tight layout, 110 dpi PNG; the file's name."""
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name
