"""Figures like the thesis's 3.1-3.5: angles with band limits, phi-dot against s_phi, torques against their
limits, V-dot with the update instants. matplotlib's Agg backend, no display needed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from benchtool.sim.core import SimResult


def plot_run(res: SimResult, path: str | Path, title: str) -> Path:
    """Write a four-panel PNG of a single run and return its path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if res.tau is None or res.phi.ndim != 1:
        raise ValueError("plot_run: needs a single run recorded with full=True")
    p = res.params
    t = res.t
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 10.0), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(t, np.degrees(res.phi), label="phi")
    ax.plot(t, np.degrees(res.theta), label="theta")
    for value, style, name in ((p.phi_l, "--", "phi_l"), (p.th_l, ":", "theta_l")):
        ax.axhline(math.degrees(value), color="grey", linestyle=style, linewidth=0.8, label=name)
    ax.set_ylabel("error angle (deg)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)

    ax = axes[1]
    ax.plot(t, res.phi_dot, label="phi_dot")
    ax.plot(t, res.s_phi, "--", label="s_phi(phi)")
    ax.plot(t, p.r_phi * res.s_phi, ":", label="r_phi s_phi(phi)")
    ax.set_ylabel("rate (rad/s)")
    ax.legend(loc="lower right", fontsize=8)

    ax = axes[2]
    ax.plot(t, np.hypot(res.tau[:, 0], res.tau[:, 1]), label="||tau_xy||")
    ax.plot(t, res.tau[:, 2], label="tau_z")
    ax.axhline(p.txy, color="C0", linestyle="--", linewidth=0.8, label="tau_xy_max")
    ax.axhline(p.tz, color="C1", linestyle="--", linewidth=0.8, label="+-tau_z_max")
    ax.axhline(-p.tz, color="C1", linestyle="--", linewidth=0.8)
    ax.set_ylabel("torque (N m)")
    ax.legend(loc="upper right", fontsize=8)

    ax = axes[3]
    ax.plot(t, res.Vdot, label="V-dot")
    upd = res.updated
    ax.plot(t[upd], res.Vdot[upd], "|", color="C3", markersize=6, label=f"updates ({int(upd.sum())})")
    ax.axhline(0.0, color="grey", linewidth=0.8)
    ax.set_ylabel("V-dot (W)")
    ax.set_xlabel("t (s)")
    ax.legend(loc="lower right", fontsize=8)

    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
