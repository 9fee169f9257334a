"""A small, independent one-axis stand simulator for the identification tests.

Fixed-step explicit Euler at 0.5 ms (the dry friction makes higher-order methods pointless), a saturating PD
controller held at 50 Hz, a first-order motor lag and white noise on what is "measured". Deliberately not the
identification code's model: it integrates the ODE, where the fit integrates the measurements.
"""

from __future__ import annotations

import math

import numpy as np


def simulate_stand(*, J=0.0147, b=0.002, c=0.0, k=0.0, tau0=0.0, lag_s=0.0, loop_hz=50.0, duration_s=16.0,
                   step_period_s=4.0, amplitude_rad=0.7853981633974483, tau_max=0.15, kp=0.5, kd=0.15,
                   roll_noise=0.0, rate_noise=0.0, seed=0, dt=0.0005):
    """Returns dict(t_s, roll_rad, rate_rad_s, tau_Nm) sampled at loop_hz; tau is the commanded torque
    held from each sample to the next (what a board logs), not the lagged torque that acts."""
    rng = np.random.default_rng(seed)
    n_sub = int(round(1.0 / (loop_hz * dt)))
    th = w = 0.0
    act = 0.0  # lagged torque acting on the stand
    out_t, out_th, out_w, out_tau = [], [], [], []
    n_samples = int(duration_s * loop_hz)
    for i in range(n_samples):
        t = i / loop_hz
        ref = -amplitude_rad if int(t // step_period_s) % 2 == 0 else amplitude_rad
        th_m = th + rng.normal(0.0, roll_noise) if roll_noise else th
        w_m = w + rng.normal(0.0, rate_noise) if rate_noise else w
        tau = min(max(kp * (ref - th_m) - kd * w_m, -tau_max), tau_max)
        out_t.append(t)
        out_th.append(th_m)
        out_w.append(w_m)
        out_tau.append(tau)
        for _ in range(n_sub):
            act = tau if lag_s == 0 else act + (tau - act) * (1.0 - math.exp(-dt / lag_s))
            net = act + tau0 - b * w - k * math.sin(th)
            if c:
                if w == 0.0 and abs(net) <= c:
                    net = 0.0
                else:
                    net -= c * math.copysign(1.0, w if w != 0.0 else net)
            w_new = w + net / J * dt
            if c and w != 0.0 and (w_new > 0) != (w > 0):
                w_new = 0.0
            w = w_new
            th += w * dt
    return {"t_s": np.array(out_t), "roll_rad": np.array(out_th), "rate_rad_s": np.array(out_w),
            "tau_Nm": np.array(out_tau)}
