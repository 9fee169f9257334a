"""The step-run sidecar's schema as types: `Sidecar` and the records inside it.

The step runner writes a `Sidecar` (records.sidecar.new_sidecar / write_sidecar), `read_sidecar` checks one
and `benchtool report` reads one tolerantly (report/sidecars.py). TypedDicts, so a sidecar is the plain
dict that json writes, key order and all; each field's `Doc` is its documentation, rendered into docs/step.md
(benchtool.records.schema). Fields a run may not reach (a preflight failure, a stop before the first step)
are NotRequired.

No `from __future__ import annotations` here: TypedDict sees Required / NotRequired only in evaluated
annotations (Python 3.11).
"""

from typing import Annotated, Any, Literal, NotRequired, Required, TypedDict

from benchtool.records.schema import Doc

Outcome = Literal["running", "completed", "aborted", "failed"]


class Provenance(TypedDict):
    """benchtool.provenance.provenance("step-run"): what wrote the file."""

    schema: Annotated[str, Doc('"benchtool/step-run"')]
    schema_version: Annotated[int, Doc("benchtool.provenance.SCHEMA_VERSION when written; a reader refuses a "
                                       "newer one")]
    created_utc: Annotated[str, Doc("ISO 8601, seconds, UTC")]
    versions: Annotated[dict[str, str], Doc("benchtool, python and the packages that shape the outputs")]
    platform: Annotated[str, Doc("platform.platform() of the host")]


class CampaignRef(TypedDict):
    """The campaign the run belongs to."""

    name: Annotated[str, Doc("the campaign's name")]
    description: Annotated[str, Doc("its description")]
    source: Annotated[str, Doc('the campaign file\'s path, or "builtin:NAME"')]
    sha256: Annotated[str, Doc("sha256 of the campaign file's text")]
    dir: Annotated[str, Doc("the session folder the run's files are in")]


class RunRef(TypedDict):
    """Which run of the plan this is."""

    index: Annotated[int, Doc("1-based position in the plan")]
    of: Annotated[int, Doc("runs in the plan")]
    id: Annotated[str, Doc("file stem of the run's tlog and sidecar")]
    rule: Annotated[str, Doc("the triggering rule's name")]
    rule_code: Annotated[int, Doc("its ETC_RULE code")]
    repeat: Annotated[int, Doc("1-based repeat of this configuration")]
    notes: Annotated[str, Doc("the campaign's notes for this run")]
    predicted: NotRequired[Annotated[dict[str, Any], Doc("a simulation's prediction for this run (campaign "
                                                         "[run.predicted], e.g. from benchtool sweep)")]]


class BoardRef(TypedDict):
    """The board as the runner saw it."""

    url: Annotated[str, Doc("the connection URL")]
    system: NotRequired[Annotated[int, Doc("its MAVLink system id")]]
    component: NotRequired[Annotated[int, Doc("its MAVLink component id")]]


class ReferenceStep(TypedDict):
    """One reference step as sent."""

    roll_deg: Annotated[float, Doc("the reference (deg)")]
    pitch_deg: Annotated[float, Doc("the reference (deg)")]
    yaw_deg: Annotated[float, Doc("the reference (deg)")]
    hold_s: Annotated[float, Doc("how long it is held on the board")]
    start_s: Annotated[float, Doc("nominal start in the campaign's reference")]
    board_start_s: Annotated[float, Doc("board time of the first send")]
    echo_board_start_s: Annotated[float | None, Doc("board time the board's ATTITUDE_TARGET echo showed it "
                                                    "(the step instant to measure from); null without an "
                                                    "echo")]
    board_end_s: NotRequired[Annotated[float, Doc("board time the hold ended")]]
    sent: NotRequired[Annotated[int, Doc("references sent for this step")]]
    rate_hz: NotRequired[Annotated[float, Doc("their rate over the hold (board time)")]]


class ReferenceRecord(TypedDict):
    """How the references were sent."""

    via: Annotated[Literal["attitude_target", "rc"], Doc("SET_ATTITUDE_TARGET or RC override")]
    rate_hz: Annotated[float, Doc("the campaign's send rate (board time)")]
    steps: Annotated[list[ReferenceStep], Doc("each step, appended as it starts")]


class FileUsed(TypedDict):
    """A calibration or inertia file a value came from."""

    role: Annotated[Literal["calibration", "inertia"], Doc("what the file is")]
    path: Annotated[str, Doc("its path")]
    sha256: Annotated[str, Doc("sha256 of its bytes")]
    values: Annotated[dict[str, float], Doc("the values taken from it")]


class SafetyLimits(TypedDict):
    """The campaign's limits in force."""

    angle_limit_deg: Annotated[float, Doc("|roll| and |pitch| above this stop the run")]
    min_battery_V: Annotated[float, Doc("a battery below this stops the run")]
    heartbeat_timeout_s: Annotated[float, Doc("a heartbeat older than this stops the run")]
    link_timeout_s: Annotated[float, Doc("telemetry silent this long stops the run")]
    min_attitude_rate_hz: Annotated[float, Doc("preflight: ATTITUDE must arrive at least this fast")]


class Preflight(TypedDict, total=False):
    """What the preflight measured and set, once per campaign (empty when the preflight failed)."""

    heartbeat_age_s: Annotated[float, Doc("age of the board's last heartbeat")]
    params_offered: Annotated[int, Doc("parameters the board offers")]
    mot_pwm_min_us: Annotated[float, Doc("the board's MOT_PWM_MIN (the stop path's minimum)")]
    stock_params_missing: Annotated[list[str], Doc("stock ArduPilot parameters the board lacks")]
    onboard_switch: Annotated[str | None, Doc("ETC_ENABLE when the board runs benchtool's on-board script")]
    streams: Annotated[dict[str, str], Doc("how each stream of the board contract was set")]
    attitude_rate_hz: Annotated[float, Doc("ATTITUDE per second of board time")]
    event_rate_hz: Annotated[float, Doc("the event message per second of board time (disarmed)")]
    battery_V: Annotated[float, Doc("the battery voltage")]
    other_ground_stations: Annotated[dict[str, Any], Doc("{seen: [...], allowed}: other ground stations "
                                                         "heard on the link")]
    gcs_failsafe: Annotated[dict[str, Any], Doc("{before, set, read_back}: FS_GCS_ENABLE and FS_GCS_TIMEOUT")]
    onboard_enable: Annotated[dict[str, Any], Doc("{name, before, set, read_back}: the on-board script's "
                                                  "switch turned on")]
    rc_angle_max_deg: Annotated[float, Doc("the board's ANGLE_MAX, with references sent as RC sticks")]


class BoardMoment(TypedDict):
    """When something happened, on both clocks."""

    board_time_s: Annotated[float | None, Doc("board time (null when the board was never heard)")]
    wall_utc: Annotated[str, Doc("ISO 8601 wall time, UTC")]


class StopRecord(BoardMoment, total=False):
    """When and how the run stopped."""

    tripped_board_time_s: Annotated[float | None, Doc("board time the safety guard tripped")]
    stop_board_times_s: Annotated[list[float], Doc("board times of each stop command")]
    stop_errors: Annotated[list[str], Doc("what a stop action raised, if anything")]
    motors_min_confirmed: Annotated[bool, Doc("after a stop: the board's SERVO_OUTPUT_RAW showed every motor "
                                              "at MOT_PWM_MIN")]
    motors_min_after_wall_s: Annotated[float, Doc("wall seconds from the stop to that confirmation")]
    stop_resent: Annotated[int, Doc("stop commands re-sent while waiting for it")]
    note: Annotated[str, Doc("why the confirmation is missing")]


class EventCheck(TypedDict):
    """The event message's rate over the reference steps."""

    event_rate_hz: Annotated[float, Doc("per second of board time")]
    warning: NotRequired[Annotated[str, Doc("when it fell below the control loop's rate (the trigger counts "
                                            "are then inferred)")]]


class Sidecar(TypedDict, total=False):
    """The step-run sidecar `<run>.json` (schema `benchtool/step-run`), in the order written."""

    provenance: Required[Annotated[Provenance, Doc("what wrote the file")]]
    outcome: Required[Annotated[Outcome, Doc('"running" until the run ends')]]
    cause: Annotated[str | None, Doc("null, or why the run ended early (a limit, a fault, a signal, "
                                     '"preflight: ...")')]
    campaign: Required[Annotated[CampaignRef, Doc("the campaign")]]
    run: Required[Annotated[RunRef, Doc("the run")]]
    board: Annotated[BoardRef, Doc("the board")]
    parameters_requested: Annotated[dict[str, float], Doc("{ETC_name: value} the run set")]
    parameters_read_back: Annotated[dict[str, float], Doc("{ETC_name: value} the board answered after "
                                                          "setting them")]
    reference: Annotated[ReferenceRecord, Doc("the references sent")]
    references_sent: Annotated[int, Doc("references sent over the run")]
    files: Annotated[list[FileUsed], Doc("calibration and inertia files used")]
    safety: Annotated[SafetyLimits, Doc("the limits in force")]
    preflight: Annotated[Preflight, Doc("what the preflight measured")]
    start: Annotated[BoardMoment | None, Doc("when the run started (null until then)")]
    stop: Annotated[StopRecord | None, Doc("when it stopped (null until then)")]
    armed_by_runner: Annotated[bool, Doc("benchtool armed the board (and then disarms it)")]
    tlog: Required[Annotated[str, Doc("the tlog's file name, beside the sidecar")]]
    notes: Annotated[str, Doc("operator notes (--notes)")]
    armed_board_time_s: Annotated[float, Doc("board time the arm was confirmed")]
    events: Annotated[EventCheck, Doc("the event message's rate over the reference steps")]
    cause_detail: Annotated[str, Doc("the board's error behind a stop (an arm refused, ...)")]
