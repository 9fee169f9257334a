"""The linear PWM window: how linear a set of plateaus is, the widest window within tolerance
(`--window auto`), and, when none is, the closest one and by how much.

A window passes when the fitted c_T is positive, every plateau is within `resid_tol` of its fitted thrust
(+3 standard errors + 1 mN), and every segment between neighbouring PWM levels has a slope within
`slope_tol` of c_T (+3 standard errors of the segment). `linearity` returns the smallest tolerances that
would pass (`needs_resid_tol`, `needs_slope_tol`), so the pass test and the report are one computation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from benchtool.analysis.line_fit import fit_line

if TYPE_CHECKING:
    from benchtool.analysis.thrust_plateaus import Plateau


def _arrays(ps: list[Plateau]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array([p.u_us for p in ps]), np.array([p.thrust_N for p in ps]),
            np.array([p.se_N for p in ps]))


def linearity(ps: list[Plateau], through_origin: bool) -> dict[str, Any]:
    """R², the largest residual (N and relative to the thrust there), the worst segment slope against c_T,
    and the tolerances the window would need to pass."""
    u, f, se = _arrays(ps)
    fit = fit_line(u, f, through_origin, np.array([p.weight for p in ps]))
    resid = f - (fit.intercept_N + fit.c_T * u)
    scale = np.maximum(np.abs(f), 1e-12)
    need_r = float(np.max((np.abs(resid) - 3 * se - 1e-3) / scale)) if len(f) else 0.0
    worst = int(np.argmax(np.abs(resid) / scale)) if len(f) else 0
    levels = sorted(set(np.round(u, 0)))
    means = []
    for lv in levels:
        m = np.abs(u - lv) < 1.0
        means.append((lv, f[m].mean(), math.sqrt((se[m] ** 2).mean() / max(1, int(m.sum())))))
    need_s, worst_seg = -math.inf, None
    for (u0, f0, s0), (u1, f1, s1) in zip(means, means[1:], strict=False):
        slope = (f1 - f0) / (u1 - u0)
        c = abs(fit.c_T) if fit.c_T else 1e-12
        need = (abs(slope - fit.c_T) - 3 * math.hypot(s0, s1) / (u1 - u0)) / c
        if need > need_s:
            need_s, worst_seg = need, (float(u0), float(u1), float(slope))
    return {"c_T_N_per_us": fit.c_T, "r2": fit.r2, "n": fit.n,
            "max_residual_N": float(np.max(np.abs(resid))) if len(f) else 0.0,
            "max_residual_rel": float(np.abs(resid[worst]) / scale[worst]) if len(f) else 0.0,
            "max_residual_at_us": float(u[worst]) if len(f) else math.nan,
            "worst_segment_us": list(worst_seg[:2]) if worst_seg else None,
            "worst_segment_slope_rel": (abs(worst_seg[2] - fit.c_T) / abs(fit.c_T)
                                        if worst_seg and fit.c_T else None),
            "needs_resid_tol": max(need_r, 0.0), "needs_slope_tol": max(need_s, 0.0),
            "positive": fit.c_T > 0}


def passes(lin: dict[str, Any], slope_tol: float, resid_tol: float) -> bool:
    return bool(lin["positive"] and lin["needs_resid_tol"] <= resid_tol
                and lin["needs_slope_tol"] <= slope_tol)


def window_ok(ps: list[Plateau], through_origin: bool, *, slope_tol: float = 0.04, resid_tol: float = 0.02
              ) -> bool:
    return passes(linearity(ps, through_origin), slope_tol, resid_tol)


def _inside(ps: list[Plateau], lo: float, hi: float) -> list[Plateau]:
    return [p for p in ps if lo - 1.0 <= p.u_us <= hi + 1.0]


def auto_window(ps: list[Plateau], through_origin: bool = True, *, min_levels: int = 4,
                slope_tol: float = 0.04, resid_tol: float = 0.02, min_width_us: float = 0.0
                ) -> tuple[float, float] | None:
    """The widest [u_lo, u_hi] (at plateau PWM levels, at least `min_levels` of them and `min_width_us`
    wide) that passes `window_ok`; None if there is none."""
    levels = sorted(set(np.round([p.u_us for p in ps], 0)))
    best: tuple[float, float] | None = None
    for i in range(len(levels)):
        for j in range(len(levels) - 1, i + min_levels - 2, -1):
            lo, hi = levels[i], levels[j]
            if hi - lo < min_width_us:
                break
            if best is not None and hi - lo <= best[1] - best[0]:
                break
            if window_ok(_inside(ps, lo, hi), through_origin, slope_tol=slope_tol, resid_tol=resid_tol):
                best = (float(lo), float(hi))
                break
    return best


def closest_window(ps: list[Plateau], through_origin: bool = True, *, min_levels: int = 4,
                   slope_tol: float = 0.04, resid_tol: float = 0.02, min_width_us: float = 0.0
                   ) -> dict[str, Any] | None:
    """The window (of at least `min_levels` levels and `min_width_us`) nearest to passing: the smallest
    max(needed residual tolerance / resid_tol, needed slope tolerance / slope_tol), the wider on a tie."""
    levels = sorted(set(np.round([p.u_us for p in ps], 0)))
    best: tuple[float, float, dict] | None = None
    for i in range(len(levels)):
        for j in range(i + min_levels - 1, len(levels)):
            lo, hi = levels[i], levels[j]
            if hi - lo < min_width_us:
                continue
            lin = linearity(_inside(ps, lo, hi), through_origin)
            if not lin["positive"]:
                continue
            score = max(lin["needs_resid_tol"] / resid_tol, lin["needs_slope_tol"] / slope_tol)
            if best is None or score < best[0] - 1e-12 or (abs(score - best[0]) <= 1e-12
                                                            and hi - lo > best[2]["width"]):
                best = (score, 0.0, {"window_us": [float(lo), float(hi)], "width": hi - lo, **lin})
    if best is None:
        return None
    out = best[2]
    out.pop("width")
    out["excess"] = best[0]
    return out


def describe_closest(c: dict[str, Any], resid_tol: float, slope_tol: float) -> str:
    lo, hi = c["window_us"]
    seg = c["worst_segment_us"]
    seg_text = (f", worst segment slope {100 * c['worst_segment_slope_rel']:.1f} % off c_T "
                f"({seg[0]:g}-{seg[1]:g} us)") if seg else ""
    return (f"closest: [{lo:g}, {hi:g}] us (c_T {c['c_T_N_per_us']:.4g} N/us, R² {c['r2']:.4f}, max "
            f"residual {100 * c['max_residual_rel']:.1f} % at {c['max_residual_at_us']:g} us{seg_text}); it "
            f"would pass "
            f"with --tolerance {max(c['needs_resid_tol'], resid_tol):.3g} --slope-tolerance "
            f"{max(c['needs_slope_tol'], slope_tol):.3g}, or fit it as is with --window {lo:g}:{hi:g}")
