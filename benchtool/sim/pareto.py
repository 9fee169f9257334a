"""What a sweep's points table says: Pareto fronts, what the thesis's choices cost, a campaign to fly.

Fronts: at each sampling rate, the points that no other point beats on both the mean update count and the
mean settling time (objective "settling"), or the mean update count and the mean IAE (objective "iae"),
over all rules (scope "all") and within each rule (scope = the rule). Lower is better on both axes. The
settling objective only admits points where every run settles (settled_share = 1): a mean over the runs
that settle would flatter a point where some never do.
"""

from __future__ import annotations

import math
from typing import Any

OBJECTIVES: dict[str, str] = {"settling": "settling_time_s_mean", "iae": "iae_deg_s_mean"}


def _admitted(row: dict[str, Any], objective: str) -> bool:
    value = row.get(OBJECTIVES[objective])
    if value is None or not math.isfinite(value) or row.get("updates_mean") is None:
        return False
    return objective != "settling" or row.get("settled_share") == 1.0


def front(rows: list[dict[str, Any]], objective: str) -> list[dict[str, Any]]:
    """The non-dominated rows (fewer updates, lower objective), sorted by updates."""
    key = OBJECTIVES[objective]
    cand = sorted((r for r in rows if _admitted(r, objective)), key=lambda r: (r["updates_mean"], r[key]))
    out: list[dict[str, Any]] = []
    best = math.inf
    for r in cand:
        if r[key] < best:  # strictly better than every row with fewer (or as few) updates
            out.append(r)
            best = r[key]
    return out


def fronts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every front of a points table: [{objective, scope, rate_hz, points: [...]}] (see module doc)."""
    result = []
    for rate in sorted({r["rate_hz"] for r in rows}):
        at_rate = [r for r in rows if r["rate_hz"] == rate]
        scopes = ["all", *sorted({r["rule"] for r in at_rate})]
        for objective, key in OBJECTIVES.items():
            for scope in scopes:
                members = at_rate if scope == "all" else [r for r in at_rate if r["rule"] == scope]
                pts = front(members, objective)
                result.append({
                    "objective": objective,
                    "scope": scope,
                    "rate_hz": rate,
                    "points": [_brief(r, key) for r in pts],
                })
    return result


def _brief(r: dict[str, Any], key: str) -> dict[str, Any]:
    out = {"point_id": r["point_id"], "rule": r["rule"]}
    if r.get("parameter"):
        out[r["parameter"]] = r[r["parameter"]]
    out.update({"updates_mean": r["updates_mean"], key: r[key], "thesis_choice": r["thesis_choice"]})
    return out


def mark_fronts(rows: list[dict[str, Any]], all_fronts: list[dict[str, Any]]) -> None:
    """Add pareto_<objective>_all and pareto_<objective>_rule (bool) columns to the rows."""
    on: set[tuple[str, str, str]] = set()
    for f in all_fronts:
        for p in f["points"]:
            on.add((f["objective"], "all" if f["scope"] == "all" else "rule", p["point_id"]))
    for r in rows:
        for objective in OBJECTIVES:
            for scope in ("all", "rule"):
                r[f"pareto_{objective}_{scope}"] = (objective, scope, r["point_id"]) in on


def thesis_cost(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each of the thesis's choices: its numbers, and what the all-rules front offers instead at its rate:
    the fewest updates at a settling time (IAE) no worse than the thesis's, and the best settling time (IAE)
    at no more updates."""
    out = []
    for t in (r for r in rows if r["thesis_choice"]):
        at_rate = [r for r in rows if r["rate_hz"] == t["rate_hz"]]
        entry: dict[str, Any] = {
            "rule": t["rule"],
            t["parameter"]: t[t["parameter"]],
            "rate_hz": t["rate_hz"],
            "point_id": t["point_id"],
            "updates_mean": t["updates_mean"],
            "settling_time_s_mean": t["settling_time_s_mean"],
            "iae_deg_s_mean": t["iae_deg_s_mean"],
            "settled_share": t["settled_share"],
        }
        for objective, key in OBJECTIVES.items():
            f = front(at_rate, objective)
            mine = t.get(key)
            entry[f"on_{objective}_front"] = any(p["point_id"] == t["point_id"] for p in f)
            own = front([r for r in at_rate if r["rule"] == t["rule"]], objective)
            entry[f"on_rule_{objective}_front"] = any(p["point_id"] == t["point_id"] for p in own)
            if mine is None or not math.isfinite(mine):
                continue
            same_quality = [p for p in f if p[key] <= mine]
            same_cost = [p for p in f if p["updates_mean"] <= t["updates_mean"]]
            if same_quality:
                best = min(same_quality, key=lambda p: p["updates_mean"])
                entry[f"fewest_updates_at_{objective}"] = _brief(best, key)
                entry[f"updates_saved_at_{objective}"] = t["updates_mean"] - best["updates_mean"]
            if same_cost:
                best = min(same_cost, key=lambda p: p[key])
                entry[f"best_{objective}_at_updates"] = _brief(best, key)
                entry[f"{objective}_gained_at_updates"] = mine - best[key]
        out.append(entry)
    return out


# --- a campaign to fly ------------------------------------------------------------------------------------
#: Keys of a point copied into a campaign run's [run.predicted] table (what `benchtool report` compares).
PREDICTED_KEYS: tuple[str, ...] = (
    "updates_mean",
    "updates_p5",
    "updates_p95",
    "update_share_mean",
    "settling_time_s_mean",
    "settling_time_s_p95",
    "overshoot_pct_mean",
    "settled_share",
)


def _spread(front_rows: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """n rows spread evenly along a front by update count, both ends included (all when it is shorter)."""
    if n >= len(front_rows):
        return list(front_rows)
    if n == 1:
        return [front_rows[len(front_rows) // 2]]
    return [front_rows[i] for i in sorted({round(i * (len(front_rows) - 1) / (n - 1)) for i in range(n)})]


def pick_campaign_points(rows: list[dict[str, Any]], n: int, rate_hz: float) -> list[dict[str, Any]]:
    """n points for the stand at rate_hz (periodic left out): spread along the all-rules settling front;
    when it holds fewer than n, the rest spread along each rule's own front in turn. Sorted by updates."""
    at_rate = [r for r in rows if r["rate_hz"] == rate_hz and r["rule"] != "periodic"]
    picked = _spread(front(at_rate, "settling") or front(at_rate, "iae"), n)
    ids = {r["point_id"] for r in picked}
    rules = sorted({r["rule"] for r in at_rate})
    per_rule = {rule: [r for r in front([x for x in at_rate if x["rule"] == rule], "settling")
                       if r["point_id"] not in ids] for rule in rules}
    while len(picked) < n and any(per_rule.values()):
        for rule in rules:
            if len(picked) >= n or not per_rule[rule]:
                continue
            left = n - len(picked)
            take = _spread(per_rule[rule], max(1, left // max(1, sum(1 for v in per_rule.values() if v))))
            for r in take:
                if len(picked) < n and r["point_id"] not in ids:
                    picked.append(r)
                    ids.add(r["point_id"])
            per_rule[rule] = [r for r in per_rule[rule] if r["point_id"] not in ids]
    return sorted(picked, key=lambda r: r["updates_mean"])


def campaign_toml(rows: list[dict[str, Any]], picks: list[dict[str, Any]], *, name: str, rate_hz: float,
                  sweep_dir: str, J1: float, J2: float) -> str:
    """A campaign file (procedures/campaign.py's schema, the thesis's table5_2 reference) that flies the
    periodic baseline and the picked points on the stand, each run with the sweep's prediction."""
    baseline = next((r for r in rows if r["rule"] == "periodic" and r["rate_hz"] == rate_hz), None)
    lines = [
        f"# Suggested by `benchtool sweep --suggest-campaign {len(picks)}` from {sweep_dir}: points of the",
        "# Pareto front (mean updates against mean settling time over the inertia spread) for the one-axis",
        "# stand, each run with the sweep's prediction in [run.predicted] (the 5 s after the +45 deg step).",
        "# Check c_T and J before flying: pass --calibration and --inertia to `benchtool step`.",
        "",
        "[campaign]",
        f'name = "{name}"',
        f'description = "Sweep-picked Pareto points at {rate_hz:g} Hz, with the periodic baseline"',
        "repeats = 1",
        "",
        "[controller]",
        'preset = "table5_1"',
        "c_T_N_per_us = 6.536e-3",
        f"J1_kg_m2 = {J1:g}",
        f"J2_kg_m2 = {J2:g}",
        f"loop_hz = {int(round(rate_hz))}",
        "",
        "[reference]",
        'via = "attitude_target"',
        "rate_hz = 20",
        "",
    ]
    for roll, hold in ((0.0, 2.0), (-45.0, 5.0), (45.0, 5.0), (0.0, 3.0)):
        lines += ["[[reference.step]]", f"roll_deg = {roll:.1f}", f"hold_s = {hold:.1f}", ""]
    lines += ["[safety]", "angle_limit_deg = 75.0", "min_battery_V = 10.5", ""]
    for r in ([baseline] if baseline else []) + picks:
        param = r.get("parameter") or ""
        label = r["rule"] + (f"-{r[param]:g}" if param else "")
        lines += ["[[run]]", f'name = "{label}"', f'rule = "{r["rule"]}"']
        if param:
            lines.append(f"{param} = {r[param]:.12g}")
        lines.append(f'notes = "sweep point {r["point_id"]}: {r["simulate_command"]}"')
        lines.append("[run.predicted]")
        for key in PREDICTED_KEYS:
            v = r.get(key)
            if v is not None and math.isfinite(v):
                lines.append(f"{key} = {v:.6g}")
        lines.append("")
    return "\n".join(lines)
