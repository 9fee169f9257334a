"""Running a step campaign's plan against a board: preflight, references paced by board time, safety, records.

`run_campaign(board_url, campaign, out_dir)` is the whole of `benchtool step` without the argument parsing:

1. the plan (`campaign.build_plan`) and the output folder `out_dir/<UTC date>/<campaign>/`; with `resume`, the
   latest existing date folder of that campaign, and runs whose sidecar says "completed" are skipped;
2. connect; preflight: heartbeat, every board-contract ETC_ parameter offered, the attitude stream rate
   achieved (board-time Hz), battery above the campaign's threshold;
3. per run: its own tlog (everything received), every run parameter set and read back and compared; a
   sidecar (outcome "running"); arm if asked; each reference step sent (SET_ATTITUDE_TARGET, or RC override)
   at `rate_hz` of board time until its hold ends; level; disarm if it armed; the sidecar rewritten;
4. under a `SafetyGuard`: heartbeat lost (board time), link silent (wall time), |roll| or |pitch| beyond the
   limit, battery below the threshold, Ctrl-C, SIGTERM -> reference level and motors to minimum (disarm) at
   once from whichever thread noticed; the cause goes into the sidecar and the campaign stops there.

It returns a summary dict (see `run_campaign`). A failed preflight raises `PreflightError` naming what is off.
"""

from __future__ import annotations

import datetime as _dt
import math
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchtool.devices.board import BoardError, MavlinkBoard
from benchtool.devices.ports import Clock, MotorBoard
from benchtool.procedures.bench_session import FS_GCS_TIMEOUT_S, BoardSession
from benchtool.procedures.campaign import Campaign, Plan, PlannedRun, build_plan, load_campaign
from benchtool.procedures.campaign_steps import CampaignContext
from benchtool.procedures.plan import execute_plan
from benchtool.procedures.safety import SafetyGuard
from benchtool.procedures.step_board import (
    ControllerWatch,
    EchoWatch,
    LinkWatch,
    PreflightError,
    ReferenceSender,
    attach_echo_watch,
    motors_at_minimum_since,
    preflight_board,
    rc_reference_check,
    stand_within_limit,
)
from benchtool.records.sidecar import is_finished, new_sidecar, read_sidecar, sidecar_path, write_sidecar
from benchtool.records.sidecar_schema import Preflight, Sidecar

#: After a safety stop, keep re-sending it this long (wall s) until the board reports its motors at minimum.
STOP_CONFIRM_TIMEOUT_S = 10.0


class CampaignExists(ValueError):
    """The output folder already holds runs of this campaign and --resume was not given."""


# --- output folders ---------------------------------------------------------------------------------------

def campaign_dir(out_dir: Path, name: str, *, resume: bool, today: str | None = None) -> Path:
    """out_dir/<date>/<name>: today's, or with `resume` the latest date folder that holds this campaign."""
    today = today or _dt.datetime.now(_dt.UTC).date().isoformat()
    if resume:
        existing = sorted(p.parent for p in Path(out_dir).glob(f"*/{name}") if p.is_dir())
        if existing:
            return existing[-1] / name
    return Path(out_dir) / today / name


def _archive_attempt(folder: Path, run_id: str) -> None:
    """Move an unfinished run's files to attempts/ before redoing it: the record of an abort is kept."""
    old = [p for p in (folder / f"{run_id}.tlog", folder / f"{run_id}.json") if p.exists()]
    if not old:
        return
    attempts = folder / "attempts"
    attempts.mkdir(exist_ok=True)
    n = 1
    while any((attempts / f"{run_id}.{n}{p.suffix}").exists() for p in old):
        n += 1
    for p in old:
        shutil.move(str(p), attempts / f"{run_id}.{n}{p.suffix}")


def _wall_utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


class _Progress:
    """tqdm on stderr: run k of N, board seconds through the run, roll against its reference."""

    def __init__(self, enabled: bool, total_runs: int) -> None:
        self.bar = None
        self.total_runs = total_runs
        self.last = 0.0
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=1.0, file=sys.stderr, unit="s", dynamic_ncols=True, leave=False,
                            bar_format="{desc} |{bar}| {n:.1f}/{total:.0f} s{postfix}")

    def wrap(self, echo: Callable[[str], None]) -> Callable[[str], None]:
        """Messages go above the bar (tqdm.write) while it is shown."""
        if self.bar is None:
            return echo
        from tqdm import tqdm

        return lambda line: tqdm.write(line, file=sys.stderr)

    def start(self, run: PlannedRun, k: int, duration_s: float) -> None:
        if self.bar is not None:
            self.bar.reset(total=round(duration_s, 2))
            self.bar.set_description_str(f"run {k} of {self.total_runs} {run.id}")

    def update(self, t_s: float, roll_deg: float, ref_deg: float) -> None:
        now = time.monotonic()
        if self.bar is None or now - self.last < 0.2:
            return
        self.last = now
        self.bar.n = round(t_s, 2)
        self.bar.set_postfix_str(f"roll {roll_deg:+6.1f} deg, reference {ref_deg:+6.1f} deg", refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# --- one run ----------------------------------------------------------------------------------------------

class _Stopper:
    """The guard's stop callback: reference to level at once, then motors to minimum and disarm on any stop
    other than a normal completion (after a completion only if benchtool armed and the board is still armed).
    Notes the wall time of the first call, so the sidecar can say how long the board took to confirm."""

    def __init__(self, board: MotorBoard, send: ReferenceSender) -> None:
        self.board = board
        self.send = send
        self.guard: SafetyGuard | None = None
        self.armed_by_runner = False
        self.first_wall: float | None = None

    def __call__(self) -> list[str]:
        if self.first_wall is None:
            self.first_wall = time.monotonic()
        problems: list[str] = []
        try:
            self.send(0.0, 0.0, 0.0)
        except Exception as exc:  # the link may be gone: keep going to the motor stop
            problems.append(f"level reference: {exc}")
        reason = self.guard.reason if self.guard is not None else None
        if reason != "completed" or (self.armed_by_runner and self.board.armed):
            problems.extend(self.board.stop_motors())
        return problems


def confirm_stopped(board: MotorBoard, stopper: _Stopper, since_board_s: float, timeout_s: float
                    ) -> dict[str, Any]:
    """After a stop: re-send it every 0.25 s (a lost datagram, a link that comes back) until the board's own
    SERVO_OUTPUT_RAW shows every motor at minimum, or `timeout_s` of wall time. Says what it saw."""
    start = time.monotonic()
    resent = 0
    while True:
        if motors_at_minimum_since(board, since_board_s):
            t0 = stopper.first_wall if stopper.first_wall is not None else start
            return {"motors_min_confirmed": True, "motors_min_after_wall_s": round(time.monotonic() - t0, 3),
                    "stop_resent": resent}
        if time.monotonic() - start > timeout_s:
            return {"motors_min_confirmed": False, "stop_resent": resent,
                    "note": f"the board did not report its motors at minimum within {timeout_s:g} s"}
        time.sleep(0.02)
        if time.monotonic() - start > 0.25 * (resent + 1):
            resent += 1
            stopper()


# --- the campaign -----------------------------------------------------------------------------------------

def run_campaign(
    board_url: str,
    campaign: str | Path | Campaign | Plan,
    out_dir: str | Path,
    *,
    arm: bool = False,
    resume: bool = False,
    notes: str = "",
    only: list[str] | None = None,
    reference_via: str | None = None,
    calibration: str | Path | None = None,
    inertia: str | Path | None = None,
    progress: bool = False,
    echo: Callable[[str], None] | None = None,
    signing_key: bytes | None = None,
    heartbeat_timeout_s: float = 5.0,
    allow_other_gcs: bool = False,
    gcs_failsafe_timeout_s: float = FS_GCS_TIMEOUT_S,
) -> dict[str, Any]:
    """Run a campaign (a built-in name, a path, a loaded Campaign or a Plan) against the board at `board_url`.

    Returns {"campaign", "source", "dir", "ok", "cause", "runs": [{index, id, rule, outcome, cause, tlog,
    sidecar}], "completed", "skipped", "aborted", "failed"}; `ok` is true when every selected run completed.
    Raises CampaignError (bad file), CampaignExists (runs exist, no `resume`), BoardError (no link).
    """
    echo = echo or (lambda _msg: None)
    plan = _as_plan(campaign, arm=arm, calibration=calibration, inertia=inertia)
    camp = plan.campaign
    runs = list(plan.runs)
    if only:
        unknown = [r for r in only if r not in {p.id for p in runs}]
        if unknown:
            raise ValueError(f"--runs: no run named {unknown[0]!r} in {camp.name} "
                             f"(runs: {', '.join(p.id for p in runs)})")
        runs = [r for r in runs if r.id in only]
    via = reference_via or camp.reference.via
    folder = campaign_dir(Path(out_dir), camp.name, resume=resume)
    if not resume:
        clash = [r.id for r in runs if sidecar_path(folder / f"{r.id}.tlog").exists()]
        if clash:
            raise CampaignExists(f"{folder} already holds run {clash[0]}: pass --resume to skip finished "
                                 "runs, or choose another --out")
    summary: dict[str, Any] = {"campaign": camp.name, "source": camp.source, "dir": str(folder), "ok": True,
                               "cause": None, "runs": []}
    todo = []
    for r in runs:
        sc = sidecar_path(folder / f"{r.id}.tlog")
        if resume and is_finished(sc):
            _check_same_run(sc, r)
            summary["runs"].append(_run_entry(r, "skipped", None, folder))
        else:
            todo.append(r)
    if todo:
        folder.mkdir(parents=True, exist_ok=True)
        _run_all(board_url, plan, todo, folder, via, summary, arm=arm, notes=notes, progress=progress,
                 echo=echo, signing_key=signing_key, heartbeat_timeout_s=heartbeat_timeout_s,
                 allow_other_gcs=allow_other_gcs, gcs_failsafe_timeout_s=gcs_failsafe_timeout_s)
    summary["runs"].sort(key=lambda e: e["index"])
    for outcome in ("completed", "skipped", "aborted", "failed"):
        summary[outcome] = sum(1 for e in summary["runs"] if e["outcome"] == outcome)
    summary["ok"] = summary["completed"] + summary["skipped"] == len(runs)
    return summary


def _check_same_run(sidecar: Path, run: PlannedRun) -> None:
    """A finished run may be skipped only if it ran what the plan asks now (same rule, same parameters, same
    reference): resuming must not mix two configurations in one campaign folder."""
    done = read_sidecar(sidecar)
    then = done.get("parameters_requested") or {}
    changed = [n for n, v in run.parameters.items()
               if n not in then or not math.isclose(float(then[n]), v, rel_tol=1e-6, abs_tol=1e-12)]
    steps_then = [(s.get("roll_deg"), s.get("pitch_deg"), s.get("yaw_deg"), s.get("hold_s"))
                  for s in (done.get("reference") or {}).get("steps", [])]
    steps_now = [(s.roll_deg, s.pitch_deg, s.yaw_deg, s.hold_s) for s in run.reference]
    if changed or steps_then != steps_now:
        what = (f"{changed[0]} was {then.get(changed[0])!r}, now {run.parameters[changed[0]]:g}" if changed
                else "the reference sequence differs")
        raise CampaignExists(f"{sidecar} finished with another configuration ({what}): resuming would mix "
                             "two configurations; choose another --out")


def _as_plan(campaign: str | Path | Campaign | Plan, *, arm: bool, calibration: str | Path | None,
             inertia: str | Path | None) -> Plan:
    if isinstance(campaign, Plan):
        return campaign
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign, calibration=calibration, inertia=inertia)
    return build_plan(campaign, arm=arm)


def _run_entry(run: PlannedRun, outcome: str, cause: str | None, folder: Path) -> dict[str, Any]:
    return {"index": run.index, "id": run.id, "rule": run.rule, "outcome": outcome, "cause": cause,
            "tlog": str(folder / f"{run.id}.tlog"), "sidecar": str(folder / f"{run.id}.json")}


def _run_all(board_url: str, plan: Plan, todo: list[PlannedRun], folder: Path, via: str,
             summary: dict[str, Any], *, arm: bool, notes: str, progress: bool, echo: Callable[[str], None],
             signing_key: bytes | None, heartbeat_timeout_s: float, allow_other_gcs: bool,
             gcs_failsafe_timeout_s: float = FS_GCS_TIMEOUT_S) -> None:
    camp = plan.campaign
    first = folder / f"{todo[0].id}.tlog"
    _archive_attempt(folder, todo[0].id)
    board = MavlinkBoard(board_url, signing_key=signing_key, tlog_path=first)
    # on the way out: motors to minimum if the board is still armed (never leave it armed behind), then close
    session = BoardSession(board, heartbeat_timeout_s=heartbeat_timeout_s, stop_on_close=lambda b: b.armed)
    bar = _Progress(progress, len(plan.runs))
    echo = bar.wrap(echo)
    try:
        session.open()  # inside the try: whatever fails from here on, the bar and the link are closed
        try:
            # first, before anything is sent: the board may be another ground station's to drive
            others = session.require_sole_controller(allow=allow_other_gcs)
            board_checks = preflight_board(board, camp, echo)
            board_checks["other_ground_stations"] = others
            board_checks["gcs_failsafe"] = session.enable_gcs_failsafe(
                failsafe_timeout_s=gcs_failsafe_timeout_s)
            switch = board_checks.get("onboard_switch")  # stock ArduPilot with benchtool's script: it drives
            if switch:
                board_checks["onboard_enable"] = session.enable_onboard_controller(switch)
            send = ReferenceSender(board, via)
            send.echo = attach_echo_watch(board)
            if via == "rc":
                send.rc_angle_max_deg = board_checks["rc_angle_max_deg"] = rc_reference_check(board, plan)
        except PreflightError as exc:
            _record_failure(todo[0], plan, folder, board_url, via, notes, str(exc), summary, board)
            echo(f"preflight failed: {exc}")
            return
        for k, run in enumerate(todo):
            if k > 0:
                _archive_attempt(folder, run.id)
                board.start_tlog(folder / f"{run.id}.tlog")  # the same link, a tlog per run
            entry = _one_run(session, run, plan, folder, send, notes, board_checks, bar, echo,
                             allow_other_gcs=allow_other_gcs)
            summary["runs"].append(entry)
            if entry["outcome"] != "completed":
                summary["cause"] = f"run {run.id}: {entry['cause']}"
                break
    finally:
        bar.close()
        session.close()
        summary["gcs_failsafe"] = session.failsafe
        summary["other_ground_stations"] = session.other_gcs


def _base_sidecar(run: PlannedRun, plan: Plan, folder: Path, board_url: str, via: str, notes: str
                  ) -> Sidecar:
    camp = plan.campaign
    return new_sidecar(
        campaign={"name": camp.name, "description": camp.description, "source": camp.source,
                  "sha256": camp.sha256, "dir": str(folder)},
        run={"index": run.index, "of": len(plan.runs), "id": run.id, "rule": run.rule,
             "rule_code": run.rule_code, "repeat": run.repeat, "notes": run.notes,
             **({"predicted": dict(run.predicted)} if run.predicted else {})},
        board={"url": board_url},
        parameters_requested=dict(run.parameters),
        parameters_read_back={},
        reference={"via": via, "rate_hz": camp.reference.rate_hz, "steps": []},
        references_sent=0,
        files=[{"role": f.role, "path": f.path, "sha256": f.sha256, "values": f.values}
               for f in camp.controller.files],
        safety={"angle_limit_deg": camp.safety.angle_limit_deg, "min_battery_V": camp.safety.min_battery_V,
                "heartbeat_timeout_s": camp.safety.heartbeat_timeout_s,
                "link_timeout_s": camp.safety.link_timeout_s,
                "min_attitude_rate_hz": camp.safety.min_attitude_rate_hz},
        preflight={},
        start=None,
        stop=None,
        armed_by_runner=False,
        tlog=f"{run.id}.tlog",
        notes=notes,
    )


def _record_failure(run: PlannedRun, plan: Plan, folder: Path, board_url: str, via: str, notes: str,
                    cause: str, summary: dict[str, Any], board: Clock | None) -> None:
    data = _base_sidecar(run, plan, folder, board_url, via, notes)
    data["outcome"], data["cause"] = "failed", f"preflight: {cause}"
    now = {"board_time_s": board.board_time_s if board else None, "wall_utc": _wall_utc()}
    data["start"] = data["stop"] = now
    write_sidecar(folder / f"{run.id}.json", data)
    summary["runs"].append(_run_entry(run, "failed", data["cause"], folder))
    summary["cause"] = f"run {run.id}: {data['cause']}"


def _one_run(session: BoardSession, run: PlannedRun, plan: Plan, folder: Path, send: ReferenceSender,
             notes: str, board_checks: Preflight, bar: _Progress,
             echo: Callable[[str], None], *, allow_other_gcs: bool) -> dict[str, Any]:
    board = session.board
    camp = plan.campaign
    path = folder / f"{run.id}.json"
    data = _base_sidecar(run, plan, folder, board_url=board.url, via=send.via, notes=notes)
    data["board"].update({"system": board.target_system, "component": board.target_component})
    data["preflight"] = dict(board_checks)
    data["start"] = {"board_time_s": board.board_time_s, "wall_utc": _wall_utc()}
    echo(f"run {run.index} of {len(plan.runs)}: {run.id} (rule {run.rule})")
    try:
        data["parameters_read_back"] = run.setup.apply(board)
        if run.arms and not board.armed:  # a user who armed by hand has the guard's limit watch
            stand_within_limit(board, camp.safety.angle_limit_deg)
        elif not run.arms and not board.armed:  # its references would reach no controller
            raise PreflightError("the board is disarmed and --arm was not given: arm it by hand first, or "
                                 "pass --arm")
    except PreflightError as exc:
        data["outcome"], data["cause"] = "failed", f"preflight: {exc}"
        data["stop"] = {"board_time_s": board.board_time_s, "wall_utc": _wall_utc()}
        write_sidecar(path, data)
        echo(f"  failed: {data['cause']}")
        return _run_entry(run, "failed", data["cause"], folder)
    write_sidecar(path, data)

    stopper = _Stopper(board, send)
    guard = SafetyGuard(stops=[stopper], clock=lambda: board.board_time_s)
    stopper.guard = guard
    link = LinkWatch(board)
    guard.watch("heartbeat", lambda: board.heartbeat_age_s, camp.safety.heartbeat_timeout_s)
    guard.watch("link", link.age_s, camp.safety.link_timeout_s)
    lim = camp.safety.angle_limit_deg
    guard.add_limits([f"|roll_deg|<={lim:g}", f"|pitch_deg|<={lim:g}",
                      f"voltage_V>={camp.safety.min_battery_V:g}"])
    controller = ControllerWatch(board, session.board.watch, loop_hz=run.parameters["ETC_LOOP_HZ"],
                                 attitude_rate_hz=board_checks.get("attitude_rate_hz", 50.0))
    guard.watch_condition(controller)
    bar.start(run, run.index, sum(s.hold_s for s in run.reference))

    def write() -> None:
        stopper.armed_by_runner = bool(data["armed_by_runner"])
        write_sidecar(path, data)

    ctx = CampaignContext(board=board, guard=guard, send=send,
                          echo=send.echo if send.echo is not None else EchoWatch(),  # unattached: no echo
                          rate_hz=camp.reference.rate_hz, stall_s=camp.safety.link_timeout_s,
                          loop_hz=run.parameters["ETC_LOOP_HZ"], sidecar=data, write=write, progress=bar,
                          controller=controller)
    outcome = execute_plan(run.guarded, ctx,
                           on_enter=lambda: session.guard_board(guard, allow_other_gcs=allow_other_gcs))
    interrupted = outcome.interrupted  # Ctrl-C: the guard has stopped the motors; record, then re-raise
    if isinstance(outcome.error, BoardError):  # arm refused, and the like: the guard stopped everything
        data["cause_detail"] = str(outcome.error)
    elif outcome.error is not None:  # a bug: recorded as the cause, then re-raised
        interrupted = outcome.error
    reason = guard.reason or "stopped"
    data["outcome"] = "completed" if reason == "completed" else "aborted"
    data["cause"] = None if reason == "completed" else reason
    data["stop"] = {"board_time_s": board.board_time_s, "wall_utc": _wall_utc(),
                    "tripped_board_time_s": guard.tripped_at_s, "stop_board_times_s": guard.stop_times_s,
                    "stop_errors": guard.stop_errors}
    write_sidecar(path, data)  # the cause is on disk before anything else can go wrong
    if data["outcome"] != "completed":
        echo(f"  stopping: {reason}")
        try:
            data["stop"].update(confirm_stopped(board, stopper, guard.tripped_at_s or 0.0,
                                                timeout_s=STOP_CONFIRM_TIMEOUT_S))
        except KeyboardInterrupt as exc:  # a second Ctrl-C: stop waiting for the confirmation
            data["stop"]["motors_min_confirmed"] = False
            interrupted = interrupted or exc
        data["stop"]["board_time_s"] = board.board_time_s
        write_sidecar(path, data)
    if "warning" in data.get("events", {}):
        echo(f"  warning: {data['events']['warning']}")
    echo(f"  {data['outcome']}" + (f": {data['cause']}" if data["cause"] else ""))
    if interrupted is not None:
        raise interrupted
    return _run_entry(run, data["outcome"], data["cause"], folder)
