"""`benchtool calibrate` without the argument parsing: a thrust sweep on a real board and scale, recorded.

`run_calibration(setup, plan, settle, typical_s)` does, in order:

1. connect to the board (its tlog `OUT/board.tlog`), refuse while another ground station drives it, set the
   sweep's stream rates (`thrust_sweep.SWEEP_STREAM_RATES`), read MOT_PWM_MIN;
2. start the scale on the board's clock, enable the board's GCS failsafe (the board-side stop for a lost
   host, before anything moves), load the scale's stored calibration;
3. open `OUT/raw.csv` (self-describing: board, scale, parameters, plan, units), build the `SafetyGuard`
   (heartbeat and scale watchdogs, the --limit expressions, the session's conditions) and run the sweep's
   plan through the one executor (`plan.execute_plan`, in `thrust_sweep.run_sweep`);
4. on every way out: motors to minimum, the streams and the failsafe put back, the link closed, then the
   stop row of raw.csv, `OUT/steps.csv` (one row per settled step) and `OUT/run.json` (how it ended).

It returns the summary the CLI prints. What stops it before the sweep raises `CalibrationFailed` (no board,
no scale, a failed preflight) or `CalibrationSetupError` (a bad scale store); the CLI turns them into one
line and exit 1 or 2.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from benchtool.devices.board import BoardError, MavlinkBoard
from benchtool.devices.scales import CalibrationStore, ScaleError, SerialScale
from benchtool.procedures.bench_session import BoardSession, PreflightError
from benchtool.procedures.safety import SafetyGuard, SafetyStop
from benchtool.procedures.thrust_sweep import (
    SWEEP_STREAM_RATES,
    Progress,
    SettleSpec,
    SweepConfig,
    SweepStep,
    run_sweep,
)
from benchtool.provenance import provenance
from benchtool.records.rawcsv import RawCsvWriter

__all__ = ["STEPS_COLUMNS", "CalibrationFailed", "CalibrationSetup", "CalibrationSetupError",
           "run_calibration", "write_outputs"]

#: the columns of steps.csv, one row per step of the plan that settled or timed out (not cooldowns, ramps)
STEPS_COLUMNS = ["index", "sweep", "direction", "pwm_us", "settled", "settle_s", "n", "thrust_N",
                 "thrust_sd_N", "voltage_V", "current_A"]
RAW_UNITS = {"t_s": "s (board time)", "pwm_us": "us", "raw": "the scale's unit (raw_unit)", "thrust_N": "N",
             "voltage_V": "V", "current_A": "A"}


class CalibrationFailed(RuntimeError):
    """The run could not start or go on (no board, no scale, a failed preflight): one line, exit 1."""


class CalibrationSetupError(ValueError):
    """The run's configuration is unusable (a bad scale calibration store): one line, exit 2."""


@dataclass(frozen=True)
class CalibrationSetup:
    """The devices, the sweep's settings and the output folder of one calibration run."""

    board_url: str
    scale_url: str
    scale_protocol: str
    out: Path
    baud: int = 115200
    scale_baud: int = 9600
    scale_field: int = -1
    scale_id: str | None = None
    scale_store: Path | None = None
    motor: int = 1
    use_servo: bool = False
    lever_ratio: float = 1.0
    motor_timeout_s: float = 1.0
    limits: tuple[str, ...] = ()
    allow_other_gcs: bool = False
    heartbeat_timeout_s: float = 5.0
    scale_timeout_s: float = 3.0
    scale_silence_s: float = 1.0  # the scale watch: no reading for this long (board time) stops the run
    #: the options as given (recorded in raw.csv's metadata)
    parameters: dict[str, Any] = field(default_factory=dict)


def run_calibration(setup: CalibrationSetup, plan: list[SweepStep], settle: SettleSpec, typical_s: float, *,
                    make_progress: Callable[[], Progress | None] | None = None,
                    warn: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the sweep and write its records (see the module's docstring); returns the summary:
    {"out", "raw_csv", "reason", "steps", "tare_g", "noise_N", "stream_rates_restored",
    "gcs_failsafe_restored"}. `make_progress()`, called as the sweep starts, gives the callable that gets
    the live readings (its `close()`, if any, runs after the sweep); `warn` gets the warnings (one line
    each)."""
    run = _Calibration(setup, plan, make_progress or (lambda: None), warn or (lambda _line: None))
    try:
        run.session.open()
    except BoardError as exc:
        raise CalibrationFailed(str(exc)) from None
    try:
        try:
            run.prepare(typical_s)
            run.sweep(settle)
        except SafetyStop as exc:  # SIGTERM before the guard was up (the motor never left minimum)
            run.reason = exc.reason
    finally:
        run.finish()
    return run.summary()


class _Calibration:
    """One run's devices and records, set up step by step so that `finish` closes whatever was opened."""

    def __init__(self, setup: CalibrationSetup, plan: list[SweepStep],
                 make_progress: Callable[[], Progress | None], warn: Callable[[str], None]) -> None:
        self.setup = setup
        self.plan = plan
        self.make_progress = make_progress
        self.warn = warn
        self.board = MavlinkBoard(setup.board_url, baud=setup.baud, tlog_path=setup.out / "board.tlog")
        # SIGTERM before the guard is up raises SafetyStop too, so the streams are put back on every path
        self.session = BoardSession(self.board, heartbeat_timeout_s=setup.heartbeat_timeout_s,
                                    handle_sigterm=True)
        self.scale: SerialScale | None = None
        self.writer: RawCsvWriter | None = None
        self.guard: SafetyGuard | None = None
        self.result: dict[str, Any] = {}
        self.reason = "not started"

    def prepare(self, typical_s: float) -> None:
        """The preflight, the scale, the failsafe, raw.csv and the guard: everything before a motor moves."""
        setup, board, session = self.setup, self.board, self.session
        try:  # before anything is sent: a second calibrate must not change the first one's streams either
            session.require_sole_controller(allow=setup.allow_other_gcs)
        except PreflightError as exc:
            raise CalibrationFailed(f"preflight: {exc}") from None
        rates = session.change_streams(SWEEP_STREAM_RATES)
        hb_fast = rates.get("HEARTBEAT") == "interval"
        pwm_min = board.pwm_min()
        self.scale = scale = SerialScale(setup.scale_url, setup.scale_protocol, baud=setup.scale_baud,
                                         field=setup.scale_field, clock=lambda: board.board_time_s,
                                         scale_id=setup.scale_id)
        try:
            scale.start(timeout_s=setup.scale_timeout_s)
        except ScaleError as exc:
            raise CalibrationFailed(str(exc)) from None
        try:  # the board-side stop for a lost host, before anything moves
            session.enable_gcs_failsafe()
        except PreflightError as exc:
            raise CalibrationFailed(f"preflight: {exc}") from None
        try:
            scale.calibration = CalibrationStore(setup.scale_store).get(scale.identity)
        except ScaleError as exc:
            raise CalibrationSetupError(str(exc)) from None
        if scale.calibration is None and setup.scale_protocol == "hx711-lines":
            # an HX711 line is whatever the sketch prints (often raw counts): say it is read as grams
            self.warn(f"no stored calibration for scale {scale.identity!r}: its numbers are taken as grams "
                      "(benchtool scale-cal stores one)")
        # which output the motor test drives (the number is the motor's test order; the frame maps it)
        target = None if setup.use_servo else asdict(board.motor_test_target(setup.motor))
        meta = provenance(
            "raw-thrust", board={"url": setup.board_url, "sysid": board.target_system, "MOT_PWM_MIN": pwm_min,
                                 "motor_test": target,
                                 "stream_rates": rates, "stream_rates_before": session.streams_before,
                                 "gcs_failsafe": session.failsafe,
                                 "other_ground_stations": session.other_gcs},
            scale={"url": setup.scale_url, "protocol": setup.scale_protocol, "identity": scale.identity,
                   "calibration": scale.calibration.__dict__ if scale.calibration else None},
            parameters=setup.parameters, plan={"steps": len(self.plan), "expected_s": typical_s},
            units=RAW_UNITS,
        )
        self.writer = RawCsvWriter(setup.out / "raw.csv", meta)
        self.guard = guard = SafetyGuard([board.stop_motors], clock=lambda: board.board_time_s)
        # ArduPilot heartbeats at 1 Hz: "lost for more than 1 s" then means no heartbeat for two periods
        guard.watch("heartbeat", lambda: max(board.heartbeat_age_s, board.heartbeat_age_wall_s),
                    1.0 if hb_fast else 2.0)
        guard.watch("scale", scale.age_s, setup.scale_silence_s)
        guard.add_limits(setup.limits)

    def sweep(self, settle: SettleSpec) -> None:
        """The plan, through the executor; an exception is the run's error (one line in run.json)."""
        setup, guard, scale, writer = self.setup, self.guard, self.scale, self.writer
        if guard is None or scale is None or writer is None:
            raise RuntimeError("sweep() before prepare()")
        config = SweepConfig(motor=setup.motor, lever_ratio=setup.lever_ratio,
                             motor_timeout_s=setup.motor_timeout_s, use_servo=setup.use_servo,
                             scale_silence_s=setup.scale_silence_s)
        progress = self.make_progress()
        try:
            self.result, outcome = run_sweep(
                self.board, scale, self.plan, writer, guard, settle, config, progress=progress,
                on_enter=lambda: self.session.guard_board(guard, allow_other_gcs=setup.allow_other_gcs))
        finally:
            close = getattr(progress, "close", None)
            if close is not None:
                close()
        if outcome.error is not None:  # a disk-full or a driver error: the guard stopped the motors already
            self.result.setdefault("error", f"{type(outcome.error).__name__}: {outcome.error}")
        lapses = self.result.get("motor_test_lapses")
        if lapses:
            self.warn(f"the board's motor test timed out {lapses} time(s) during the sweep (the host stalled "
                      "longer than --motor-timeout): the readings until the motor was back are in raw.csv as "
                      "phase 'lapsed', left out of the steps and the fit")
        self.reason = guard.reason or "unknown"
        if outcome.interrupted is not None:  # Ctrl-C: the records are still written on the way out
            raise outcome.interrupted

    def finish(self) -> None:
        """Motors to minimum once more (the guard stopped them already, if it ran), the streams back as they
        were, the link closed: before the outputs, so that run.json says how the streams were restored."""
        guard, session = self.guard, self.session
        if guard is not None and guard.reason:
            self.reason = guard.reason  # also when a KeyboardInterrupt is on its way out
        session.close()
        if self.writer is not None:
            info = {"reason": self.reason, "t_s": guard.tripped_at_s if guard else None,
                    "stop_times_s": guard.stop_times_s if guard else [],
                    "stop_errors": (guard.stop_errors if guard else []) + session.stop_problems}
            self.writer.stop(info)
            self.writer.close()
            write_outputs(self.setup.out, info, self.result, session.streams_restored, session.failsafe)
        if self.scale is not None:
            self.scale.close()

    def summary(self) -> dict[str, Any]:
        out, result, session = self.setup.out, self.result, self.session
        return {"out": str(out), "raw_csv": str(out / "raw.csv"), "reason": self.reason,
                "steps": len(result.get("steps", [])), "tare_g": result.get("tare_g"),
                "noise_N": result.get("noise_N"), "stream_rates_restored": session.streams_restored,
                "gcs_failsafe_restored": session.failsafe.get("restored")}


def write_outputs(out: Path, info: dict[str, Any], result: dict[str, Any], streams_restored: dict[str, str],
                  failsafe: dict[str, Any]) -> None:
    """steps.csv (a row per averaged step; NaN as an empty field) and run.json (how the run ended)."""
    steps = result.get("steps", [])
    with open(out / "steps.csv", "w", encoding="utf-8") as f:
        f.write(",".join(STEPS_COLUMNS) + "\n")
        for s in steps:
            f.write(",".join("" if isinstance(s[c], float) and math.isnan(s[c]) else str(s[c])
                             for c in STEPS_COLUMNS) + "\n")
    run = provenance("calibrate-run", stop=info, tare_g=result.get("tare_g"), noise_N=result.get("noise_N"),
                     error=result.get("error"), motor_test_lapses=result.get("motor_test_lapses"),
                     stream_rates_restored=streams_restored, gcs_failsafe=failsafe)
    (out / "run.json").write_text(json.dumps(run, indent=2, default=str))
