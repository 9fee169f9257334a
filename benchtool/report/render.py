"""HTML (self-contained, PNGs embedded as base64) and Markdown renderings of a report dict (build.py's)."""

from __future__ import annotations

import base64
import html as _html
from typing import Any

from benchtool.report.response import RESPONSE_COLUMNS, absent_notes, response_rows

STEP_COLUMNS = (
    ("step", "#", None),
    ("t0_s", "t0 (s)", 2),
    ("ref_start_deg", "from (deg)", 1),
    ("ref_end_deg", "to (deg)", 1),
    ("y_init_deg", "y(t0) (deg)", 1),
    ("rise_time_s", "rise (s)", 3),
    ("settling_time_s", "settling (s)", 3),
    ("overshoot_pct", "overshoot (%)", 1),
    ("peak_time_s", "peak time (s)", 3),
    ("peak_deg", "peak (deg)", 1),
    ("ss_error_deg", "ss error (deg)", 2),
    ("iae_deg_s", "IAE (deg.s)", 2),
)


def fmt(v: Any, digits: int | None = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if digits is not None else f"{v:g}"
    return str(v)


def _e(s: Any) -> str:
    return _html.escape(str(s))


def _params_text(d: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, int | float) else f"{k}={v}" for k, v in sorted(d.items()))


def _trigger_lines(tr: dict[str, Any], window_s: float) -> list[str]:
    if tr.get("source") == "none":
        return [f"No trigger counts: {tr.get('note') or 'nothing to count'}."]
    lines = [
        f"Source: **{tr['source']}**.",
        f"Control updates in the first {window_s:g} s from {tr.get('window_from')}: "
        f"**{fmt(tr.get('updates'))}** of "
        f"{fmt(tr.get('baseline_samples'))} baseline samples (**{fmt(tr.get('percent'), 1)} %**); "
        f"over the whole run {fmt(tr.get('total_updates'))} of {fmt(tr.get('total_samples'))}.",
        f"Loop rate: {fmt(tr.get('loop_hz'), 2)} Hz ({tr.get('loop_hz_source') or 'unknown'}).",
    ]
    if tr.get("vdot_at_updates_total") is not None:
        lines.append(
            f"V-dot at the updates: {fmt(tr.get('vdot_positive_window'))} of "
            f"{fmt(tr.get('vdot_at_updates_window'))} "
            f"positive in the window, {fmt(tr.get('vdot_positive_total'))} of "
            f"{fmt(tr.get('vdot_at_updates_total'))} over the run."
        )
    if tr.get("messages_missing"):
        lines.append(f"Event messages missing from the log in the window: {tr['messages_missing']}.")
    if tr.get("note"):
        lines.append(f"Note: {tr['note']}.")
    return lines


def _varying(report: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    """Sidecar parameters that differ between the rows (shown per row) and those common to all (once)."""
    dicts = [r.get("sidecar_parameters") or {} for r in report["campaign"]]
    keys = sorted({k for d in dicts for k in d})
    varying = [k for k in keys if len({repr(d.get(k)) for d in dicts}) > 1]
    common = {k: dicts[0][k] for k in keys if k not in varying and k in dicts[0]}
    if len(dicts) == 1:  # one run: nothing to compare, so show all of them once
        return [], common
    return varying, common


def _campaign_rows(report: dict[str, Any]) -> list[list[str]]:
    varying, _ = _varying(report)
    rows = []
    for r in report["campaign"]:
        pct = fmt(r.get("updates_pct"), 0)
        side = r.get("sidecar_parameters") or {}
        rows.append(
            [
                r["run"],
                r["rule"],
                r["parameters"] or "",
                f"{fmt(r.get('updates'))} ({pct} %)" + _predicted(r.get("predicted_updates"), 0),
                fmt(r.get("settling_time_s"), 2) + _predicted(r.get("predicted_settling_time_s"), 2),
                fmt(r.get("overshoot_pct"), 1),
                r["source"],
                r.get("outcome") or "",
                _params_text({k: side[k] for k in varying if k in side}),
            ]
        )
    return rows


def _predicted(value: Any, digits: int) -> str:
    """', predicted N' when the run's campaign carried a simulation's prediction ([run.predicted])."""
    return "" if value is None else f", predicted {fmt(value, digits)}"


def _common_text(report: dict[str, Any]) -> str:
    _, common = _varying(report)
    return f"Sidecar parameters common to every run: {_params_text(common)}." if common else ""


CAMPAIGN_HEAD = (
    "run",
    "rule",
    "parameters",
    "control updates",
    "settling time (s)",
    "overshoot (%)",
    "source",
    "outcome",
    "sidecar parameters (those that differ)",
)


def _md_table(head: tuple[str, ...] | list[str], rows: list[list[str]]) -> list[str]:
    esc = [[str(c).replace("|", "\\|") for c in row] for row in rows]
    return [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in esc),
    ]


def markdown(report: dict[str, Any]) -> str:
    prov = report["provenance"]
    w = report["window_s"]
    out = [
        "# benchtool report",
        "",
        f"Created {prov.get('created_utc')} by benchtool {prov.get('versions', {}).get('benchtool')}; "
        f"trigger window {w:g} s; step metrics: {prov.get('definitions')}.",
        "",
    ]
    for sk in report.get("skipped", []):
        out += [f"Skipped `{sk['path']}`: {sk['reason']}", ""]
    if len(report["runs"]) > 1:
        out += [
            f"## Campaign (control updates in the first {w:g} s; settling and overshoot of the largest step)",
            "",
            *_md_table(CAMPAIGN_HEAD, _campaign_rows(report)),
            "",
            _common_text(report),
            "",
        ]
        if report.get("campaign_plot"):
            out += [f"![campaign]({report['campaign_plot']})", ""]
    for r in report["runs"]:
        out += [
            f"## {r['name']}",
            "",
            f"- log: `{r['path']}` ({r['kind']}, sha256 {r['sha256'][:12]}...), {fmt(r['duration_s'], 2)} s, "
            f"time base: {r['time_base']}",
            f"- rule: {r['rule']} {r['rule_parameters']}".rstrip(),
            f"- reference: {r['reference_source']}; axis: {r['axis']}",
        ]
        if r["sidecar"]:
            sc = r["sidecar"]
            out.append(
                f"- sidecar: campaign {sc.get('campaign')}, run {sc.get('run_id')}, outcome "
                f"{sc.get('outcome')}; parameters ({sc.get('parameters_source')}): "
                f"{_params_text(sc.get('parameters', {}))}"
            )
        for wmsg in r.get("warnings", []):
            out.append(f"- warning: {wmsg}")
        out += ["", "### Trigger counts", "", *(f"- {x}" for x in _trigger_lines(r["triggers"], w)), ""]
        out += ["### Steps", "", r["step_status"], ""]
        if r["steps"]:
            out += _md_table(
                [h for _, h, _ in STEP_COLUMNS],
                [[fmt(s.get(k), d) for k, _, d in STEP_COLUMNS] for s in r["steps"]],
            )
            reasons = [f"- step {s['step']}: {k}: {v}" for s in r["steps"] for k, v in s["reasons"].items()]
            out += ["", *(["Why some values are n/a:", "", *reasons, ""] if reasons else [])]
        resp = r.get("response_estimate") or {}
        if resp:
            out += ["### Response estimate (from the flight, no step needed)", ""]
            rows = response_rows(resp, fmt)
            if rows:
                out += _md_table(RESPONSE_COLUMNS, rows)
            out += ["", *(f"- {x}" for x in absent_notes(resp)), ""]
            if r.get("response_plot"):
                out += [f"![{r['name']} response]({r['response_plot']})", ""]
        ident = r.get("identification") or {}
        out += ["### Identification of J", "", _ident_text(ident), ""]
        if r.get("plot"):
            out += [f"![{r['name']}]({r['plot']})", ""]
        out += [
            "### Messages",
            "",
            *_md_table(
                ("type", "count", "rate (Hz, board time)"),
                [[k, str(v), fmt(r["message_rates_hz"].get(k), 1)] for k, v in r["messages"].items()],
            ),
            "",
        ]
        out += [f"### Parameters ({r['n_params']})", ""]
        shown = r["etc_params"] or dict(list(r["params"].items())[:40])
        if shown:
            out += _md_table(("name", "value"), [[k, f"{v:g}"] for k, v in shown.items()])
            if len(shown) < r["n_params"]:
                out += ["", f"({r['n_params'] - len(shown)} more in metrics.json)"]
        out.append("")
    return "\n".join(out) + "\n"


def _ident_text(ident: dict[str, Any]) -> str:
    if ident.get("status") != "ok":
        return f"{ident.get('status', 'skipped')}: {ident.get('reason', '')}"
    ci = ident.get("ci95") or {}
    parts = []
    for key, unit in (
        ("J_kg_m2", "kg.m^2"),
        ("viscous_Nm_s_rad", "N.m.s/rad"),
        ("coulomb_Nm", "N.m"),
        ("gravity_Nm", "N.m"),
        ("bias_Nm", "N.m"),
    ):
        v = ident.get(key)
        if v is None:
            continue
        lo_hi = ci.get(key)
        band = f" (95 % CI {lo_hi[0]:.3g} .. {lo_hi[1]:.3g})" if lo_hi and None not in lo_hi else ""
        parts.append(f"{key.split('_')[0]} = {v:.4g} {unit}{band}")
    parts.append(
        f"residual RMS {fmt(ident.get('residual_rms_Nm'), 4)} N.m over {ident.get('n_windows')} windows"
    )
    parts.append(f"torque: {ident.get('torque_source')}")
    notes = ident.get("notes") or []
    return "; ".join(parts + [str(n) for n in notes])


CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left}
td.na{color:#a33} .note{color:#555;font-size:.9em} img{max-width:100%}
code{background:#f6f6f6;padding:0 .2em}
"""


def _html_table(
    head: list[str] | tuple[str, ...], rows: list[list[str]], titles: list[list[str]] | None = None
) -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in head)
    body = []
    for i, row in enumerate(rows):
        cells = []
        for j, c in enumerate(row):
            title = titles[i][j] if titles else ""
            cls = ' class="na"' if c == "n/a" else ""
            t = f' title="{_e(title)}"' if title else ""
            cells.append(f"<td{cls}{t}>{_e(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def _img(figures: dict[str, bytes], name: str | None, alt: str) -> str:
    if not name or name not in figures:
        return ""
    b64 = base64.b64encode(figures[name]).decode("ascii")
    return f'<p><img alt="{_e(alt)}" src="data:image/png;base64,{b64}"></p>'


def _md_inline(s: str) -> str:
    """The few Markdown marks the trigger lines use, as HTML."""
    import re

    return re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", _e(s))


def html(report: dict[str, Any], figures: dict[str, bytes]) -> str:
    prov = report["provenance"]
    w = report["window_s"]
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>benchtool report</title>",
        f"<style>{CSS}</style></head><body><h1>benchtool report</h1>",
        f"<p class='note'>Created {_e(prov.get('created_utc'))} by benchtool "
        f"{_e(prov.get('versions', {}).get('benchtool'))}; trigger window {w:g} s; step metrics: "
        f"{_e(prov.get('definitions'))}.</p>",
    ]
    for sk in report.get("skipped", []):
        parts.append(f"<p class='note'>Skipped {_e(sk['path'])}: {_e(sk['reason'])}</p>")
    if len(report["runs"]) > 1:
        parts.append(
            f"<h2>Campaign</h2><p class='note'>Control updates in the first {w:g} s (as Table 5.2); "
            "settling time and overshoot of each run's largest step.</p>"
        )
        parts.append(_html_table(CAMPAIGN_HEAD, _campaign_rows(report)))
        parts.append(f"<p class='note'>{_e(_common_text(report))}</p>")
        parts.append(_img(figures, report.get("campaign_plot"), "campaign"))
    for r in report["runs"]:
        parts += _html_run(r, figures, w)
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _html_run(r: dict[str, Any], figures: dict[str, bytes], w: float) -> list[str]:
    """One run's section of the HTML page: its facts, trigger counts, steps, response estimate,
    identification, figure, messages and parameters."""
    parts = [f"<h2 id='{_e(r['name'])}'>{_e(r['name'])}</h2>", _html_table(("", ""), _html_run_info(r))]
    parts.append(
        "<h3>Trigger counts</h3><ul>"
        + "".join(f"<li>{_md_inline(x)}</li>" for x in _trigger_lines(r["triggers"], w))
        + "</ul>"
    )
    parts += _html_steps(r)
    parts += _html_response(r, figures)
    parts.append(f"<h3>Identification of J</h3><p>{_e(_ident_text(r.get('identification') or {}))}</p>")
    parts.append(_img(figures, r.get("plot"), r["name"]))
    parts.append(
        "<details><summary>Messages</summary>"
        + _html_table(
            ("type", "count", "rate (Hz, board time)"),
            [[k, str(v), fmt(r["message_rates_hz"].get(k), 1)] for k, v in r["messages"].items()],
        )
        + "</details>"
    )
    parts.append(
        f"<details><summary>Parameters ({r['n_params']})</summary>"
        + _html_table(("name", "value"), [[k, f"{v:g}"] for k, v in r["params"].items()])
        + "</details>"
    )
    return parts


def _html_run_info(r: dict[str, Any]) -> list[list[str]]:
    """The run's facts table: log, hash, duration, time base, rule, reference, sidecar, warnings."""
    info = [
        ["log", f"{r['path']} ({r['kind']})"],
        ["sha256", r["sha256"]],
        ["duration (s)", fmt(r["duration_s"], 2)],
        ["time base", r["time_base"]],
        ["rule", f"{r['rule']} {r['rule_parameters']}".strip()],
        ["reference", f"{r['reference_source']}; axis {r['axis']}"],
    ]
    if r["sidecar"]:
        sc = r["sidecar"]
        info.append(
            [
                "sidecar",
                f"campaign {sc.get('campaign')}, run {sc.get('run_id')}, outcome {sc.get('outcome')}",
            ]
        )
        info.append(
            [f"parameters ({sc.get('parameters_source')})", _params_text(sc.get("parameters", {}))]
        )
    info += [["warning", x] for x in r.get("warnings", [])]
    return info


def _html_steps(r: dict[str, Any]) -> list[str]:
    """The run's steps: status, the metrics table (each n/a titled with its reason) and the reasons."""
    parts = [f"<h3>Steps</h3><p>{_e(r['step_status'])}</p>"]
    if r["steps"]:
        rows = [[fmt(s.get(k), d) for k, _, d in STEP_COLUMNS] for s in r["steps"]]
        titles = [[s["reasons"].get(k, "") for k, _, _ in STEP_COLUMNS] for s in r["steps"]]
        parts.append(_html_table([h for _, h, _ in STEP_COLUMNS], rows, titles))
        reasons = [f"step {s['step']}: {k}: {v}" for s in r["steps"] for k, v in s["reasons"].items()]
        if reasons:
            parts.append(
                "<p class='note'>Why some values are n/a:</p><ul class='note'>"
                + "".join(f"<li>{_e(x)}</li>" for x in reasons)
                + "</ul>"
            )
    return parts


def _html_response(r: dict[str, Any], figures: dict[str, bytes]) -> list[str]:
    """The run's response estimate (table, why some loops have none, figure); nothing when there is none."""
    resp = r.get("response_estimate") or {}
    if not resp:
        return []
    parts = ["<h3>Response estimate (from the flight, no step needed)</h3>"]
    rows = response_rows(resp, fmt)
    if rows:
        parts.append(_html_table(RESPONSE_COLUMNS, rows))
    notes = absent_notes(resp)
    if notes:
        parts.append("<ul class='note'>" + "".join(f"<li>{_e(x)}</li>" for x in notes) + "</ul>")
    if r.get("response_plot"):
        parts.append(_img(figures, r.get("response_plot"), f"{r['name']} response"))
    return parts
