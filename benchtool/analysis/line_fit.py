"""The least-squares line of thrust on pulse width, shared by the thrust fit, its window search and the ramp
analysis (its own module so that none of them imports another for it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats


class FitError(ValueError):
    """The data cannot give the fit asked for (no plateau, no window...)."""


@dataclass
class LineFit:
    c_T: float
    intercept_N: float
    se: float
    ci95: float
    r2: float
    rms_N: float
    n: int


def fit_line(u: np.ndarray, f: np.ndarray, through_origin: bool = True, w: np.ndarray | None = None
             ) -> LineFit:
    """Least squares of f on u, through the origin or affine; `w` weights the points (an averaged export's
    sample counts), normalised to a mean of 1 (None: all equal, the plain fit)."""
    n = len(u)
    w = np.ones(n) if w is None else np.asarray(w, float) / float(np.mean(w))
    if through_origin:
        if n < 1 or not np.any(u):
            raise FitError("no plateau inside the window")
        wuu = float((w * u) @ u)
        c = float((w * u) @ f / wuu)
        a = 0.0
        dof = n - 1
        r = f - c * u
        se = math.sqrt(((w * r) @ r) / dof / wuu) if dof > 0 else math.nan
    else:
        if n < 2 or np.ptp(u) == 0:
            raise FitError("an affine fit needs plateaus at two PWM levels inside the window")
        c, a = (float(x) for x in np.polyfit(u, f, 1, w=np.sqrt(w)))
        dof = n - 2
        r = f - (a + c * u)
        um = float(w @ u) / float(w.sum())
        sxx = float((w * (u - um)) @ (u - um))
        se = math.sqrt(((w * r) @ r) / dof / sxx) if dof > 0 else math.nan
    fm = float(w @ f) / float(w.sum())
    ss_tot = float((w * (f - fm)) @ (f - fm))
    ss_res = float((w * r) @ r)
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    ci = float(stats.t.ppf(0.975, dof)) * se if dof > 0 else math.nan
    return LineFit(c, a, se, ci, r2, math.sqrt(ss_res / float(w.sum())), n)
