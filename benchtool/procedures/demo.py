"""The whole bench on the replay plant, as a plan of benchtool commands.

The demo is a list of steps, each an ordinary `benchtool` command line, so that `benchtool demo --dry-run`
shows a new user exactly what to type on a real bench (with the plant's URLs replaced by the hardware's).
Each step runs as its own process, as a user would run it; the plant is started first and stopped last,
whatever fails.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

#: Simulated time runs this many times faster than real time in the demo (clients pace by board time).
DEMO_SPEED = 20.0


@dataclass(frozen=True)
class DemoStep:
    """One command of the demo; `{board}`, `{scale}` and `{out}` are filled in when it runs."""

    name: str
    argv: tuple[str, ...]
    needs_plant: bool = False
    produces: str = ""  # what a user should look at afterwards (relative to the demo's output folder)
    #: not a benchtool command but a parameter a user sets by hand in a ground station (name, value)
    param_set: tuple[str, float] | None = None

    def command(self, **subst: str) -> list[str]:
        return [a.format(**subst) for a in self.argv]


@dataclass
class DemoResult:
    out_dir: Path
    report_html: Path | None
    plant_pid: int | None = None
    steps: list[dict[str, object]] = field(default_factory=list)
    ok: bool = True


def demo_plan(quick: bool = False, repo_root: Path | None = None,
              firmware: str | None = None) -> list[DemoStep]:
    """The demo's steps. `quick` is CI's shortened demo: fewer PWM steps and campaign runs. `firmware`
    ("sitl[:PATH]"): against real ArduCopter SITL, with benchtool's Lua controller installed on it."""
    plan = _plan(quick, repo_root)
    if firmware is None:
        return plan
    # the controller goes onto the stock firmware after the fit (ArduCopter's own motor test calibrates),
    # and is enabled by hand as on a real board; the report counts triggers from the first sample, the
    # window the board's own .bin allows too (docs/sitl.md)
    out: list[DemoStep] = []
    for step in plan:
        if step.name == "report":
            step = DemoStep(step.name, (*step.argv[:-1], "--window-from", "log", step.argv[-1]),
                            produces=step.produces)
        out.append(step)
        if step.name == "fit":
            out.append(DemoStep("firmware install", ("firmware", "install", "--board", "{board}", "--json"),
                                needs_plant=True, produces="(the board's scripts/)"))
            out.append(DemoStep("enable", ("param", "set", "ETC_ENABLE", "1"), needs_plant=True,
                                param_set=("ETC_ENABLE", 1.0)))
    return out


def _plan(quick: bool, repo_root: Path | None) -> list[DemoStep]:
    root = repo_root or Path(__file__).resolve().parents[2]
    parts = root / "calibrations" / "thesis-quad.toml"
    pwm = "1100:1700:100" if quick else "1100:1800:50"
    repeat = "1" if quick else "2"
    campaign = "table5_2"
    step_extra: tuple[str, ...] = ("--runs", "periodic,3.18-0.1") if quick else ()
    return [
        DemoStep(
            "simulate",
            ("simulate", "--scenario", "table3.2", "--rule", "3.12", "--rate", "100", "--figures",
             *(("--fast",) if quick else ()), "--out", "{out}/simulation", "--json"),
            produces="simulation/table-3-2.md",
        ),
        DemoStep(
            "calibrate",
            ("calibrate", "--board", "{board}", "--scale", "{scale}", "--scale-protocol", "mt-sics",
             "--motor", "1", "--pwm", pwm, "--sweep", "updown", "--dwell", "1.5s", "--repeat", repeat,
             "--limit", "thrust_N<=12", "--limit", "current_A<=30", "--yes", "--json",
             "--out", "{out}/calibration"),
            needs_plant=True,
            produces="calibration/raw.csv",
        ),
        DemoStep(
            "fit",
            ("fit", "{out}/calibration", "--window", "auto", "--battery-bins", "2",
             "--out", "{out}/calibration", "--json"),
            produces="calibration/calibration.json",
        ),
        DemoStep(
            "inertia",
            ("inertia", str(parts), "--out", "{out}/inertia.json", "--json"),
            produces="inertia.json",
        ),
        DemoStep(
            "step",
            ("step", "--board", "{board}", "--campaign", campaign, "--out", "{out}/logs",
             "--calibration", "{out}/calibration/calibration.json", "--inertia", "{out}/inertia.json",
             "--arm", "--yes", "--json", *step_extra),
            needs_plant=True,
            produces="logs/",
        ),
        DemoStep(
            "report",
            ("report", "{out}/logs", "--out", "{out}/report", "--json"),
            produces="report/report.html",
        ),
    ]


def run_demo(
    out_dir: Path,
    *,
    quick: bool = False,
    speed: float = DEMO_SPEED,
    echo: Callable[[str], None] = print,
    plan: Sequence[DemoStep] | None = None,
    firmware: str | None = None,
) -> DemoResult:
    """Start the plant (`firmware`: real ArduCopter SITL on the plant's physics), run every step of the plan,
    stop the plant. Stops at the first failing step."""
    from benchtool.plant.launcher import start_plant  # the demo is the one procedure that owns a plant

    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    steps = list(plan if plan is not None else demo_plan(quick, firmware=firmware))
    result = DemoResult(out_dir=out_dir, report_html=None)
    fw_args = ("--firmware", firmware, "--firmware-dir", str(out_dir / "firmware")) if firmware else ()
    with start_plant(*fw_args, "--scale-pty", "--scale-protocol", "mt-sics", "--record",
                     str(out_dir / "plant-record.jsonl"), speed=speed) as plant:
        result.plant_pid = plant.pid
        subst = {"board": plant.mavlink_url, "scale": plant.scale_port or "", "out": str(out_dir)}
        for step in steps:
            argv = step.command(**subst)
            t0 = time.monotonic()
            if step.param_set is not None:
                echo(f"$ {' '.join(argv)}   # by hand, in a ground station (MAVProxy, Mission Planner)")
                proc = _set_param(plant.mavlink_url, *step.param_set)
            else:
                echo(f"$ benchtool {' '.join(argv)}")
                proc = subprocess.run([sys.executable, "-m", "benchtool", *argv], capture_output=True,
                                      text=True)
            entry: dict[str, object] = {
                "step": step.name, "argv": argv, "returncode": proc.returncode,
                "seconds": round(time.monotonic() - t0, 2),
            }
            summary = _last_json_line(proc.stdout)
            if summary is not None:
                entry["summary"] = summary
            result.steps.append(entry)
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
                echo(f"  step {step.name!r} failed (exit {proc.returncode}): {tail}")
                result.ok = False
                break
            echo(f"  ok in {entry['seconds']} s -> {out_dir / step.produces}")
    report = out_dir / "report" / "report.html"
    result.report_html = report if report.is_file() else None
    (out_dir / "demo.json").write_text(json.dumps({"ok": result.ok, "plant_pid": result.plant_pid,
                                                      "steps": result.steps}, indent=2))
    return result


def _set_param(url: str, name: str, value: float) -> subprocess.CompletedProcess:
    """What a user does in a ground station, done for the demo: one parameter set and read back."""
    from benchtool.devices.board import MavlinkBoard
    from benchtool.devices.board_params import BoardError

    board = MavlinkBoard(url)
    try:
        board.connect(heartbeat_timeout_s=10)
        got = board.set_param(name, value)
        return subprocess.CompletedProcess([name, str(value)], 0, f"{name} = {got:g}\n", "")
    except BoardError as exc:
        return subprocess.CompletedProcess([name, str(value)], 1, "", f"{name}: {exc}")
    finally:
        board.close()


def summary_lines(result: DemoResult) -> list[str]:
    """What the bench measured, in a few lines a person reads at the end of the demo."""
    by_step = {s["step"]: s.get("summary") or {} for s in result.steps}
    lines: list[str] = []
    fit = by_step.get("fit", {})
    if "c_T_N_per_us" in fit:
        lo, hi = fit.get("window_us", [float("nan")] * 2)
        lines.append(f"thrust constant  c_T = {fit['c_T_N_per_us']:.4e} N/us "
                     f"({fit.get('c_T_kgf_per_us', float('nan')):.4e} kgf/us) over [{lo:g}, {hi:g}] us")
    inertia = by_step.get("inertia", {})
    if "principal_kg_m2" in inertia:
        j = inertia["principal_kg_m2"]
        lines.append(f"inertia          J = diag({j[0]:.4g}, {j[1]:.4g}, {j[2]:.4g}) kg m^2 "
                     f"(mass {inertia.get('mass_kg', float('nan')):.3f} kg)")
    rows = by_step.get("report", {}).get("campaign") or []
    if rows:
        lines.append("")
        lines.append(f"{'rule':<24} {'updates in 5 s':>16} {'settling (s)':>13} {'overshoot (%)':>14}")
        for r in rows:
            label = f"{r.get('rule', '')} {r.get('parameters', '')}".strip()
            upd = f"{r.get('updates')} ({r.get('updates_pct', float('nan')):.0f} %)"
            lines.append(f"{label:<24} {upd:>16} {_num(r.get('settling_time_s')):>13} "
                         f"{_num(r.get('overshoot_pct')):>14}")
    return lines


def _num(v: object) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) and v == v else "-"


def _last_json_line(stdout: str) -> object | None:
    for line in reversed(stdout.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None
