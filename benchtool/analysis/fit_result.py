"""The thrust fit's result as types: `FitResult` (what `fit_thrust` returns, the body of calibration.json) and
`FitSummary` (what `benchtool fit --json` prints).

TypedDicts: the result is the plain dict json writes, key order and all, and each field's `Doc` is its
documentation, rendered into docs/fit.md by benchtool.records.schema. No `from __future__ import
annotations` here: TypedDict sees NotRequired only in evaluated annotations (Python 3.11).
"""

from typing import Annotated, Any, Literal, NotRequired, TypedDict, cast

from benchtool.records.schema import Doc

TestKind = Literal["steps", "averaged-steps", "ramp"]


class FitLevel(TypedDict):
    """One battery level's fit over the window."""

    level: Annotated[int, Doc("0 = the fullest battery")]
    voltage_V: Annotated[float, Doc("mean resting voltage of the level's plateaus (V + I R)")]
    loaded_voltage_V: Annotated[float, Doc("u²-weighted mean terminal voltage over the window (the voltage "
                                           "the through-origin slope is c_T at)")]
    c_T_N_per_us: Annotated[float, Doc("the slope")]
    ci95_N_per_us: Annotated[float, Doc("its 95 % interval half-width (Student t on the plateau means)")]
    c_T_kgf_per_us: Annotated[float, Doc("the slope in kgf/us (the thesis's Table 4.1 unit)")]
    intercept_N: Annotated[float, Doc("0 through the origin")]
    r2: Annotated[float, Doc("centred R²")]
    residual_rms_N: Annotated[float, Doc("residual RMS")]
    n: Annotated[int, Doc("plateaus in the window")]
    n_samples: Annotated[int, Doc("samples in those plateaus")]
    tau_max_N_m: Annotated[float, Doc("d c_T (u_max - u_min)")]
    max_residual_N: Annotated[float, Doc("the largest plateau residual")]
    max_residual_rel: Annotated[float, Doc("the same, relative to the thrust there")]
    worst_segment_slope_rel: Annotated[float, Doc("the worst slope between neighbouring PWM levels, relative "
                                                  "to c_T")]
    linear_within_tolerance: Annotated[bool, Doc("both within the tolerance")]


class VoltageTrend(TypedDict):
    """c_T against resting voltage, a line across the levels."""

    slope_N_per_us_per_V: Annotated[float, Doc("the line's slope")]
    intercept_N_per_us: Annotated[float, Doc("its value at 0 V")]
    relative_per_V: Annotated[float, Doc("slope / mean c_T")]


class Hysteresis(TypedDict):
    """Down minus up thrust at the same PWM inside the window."""

    pairs: Annotated[int, Doc("up/down pairs found (0: the other fields are absent)")]
    mean_down_minus_up_N: NotRequired[Annotated[float, Doc("mean difference")]]
    max_abs_N: NotRequired[Annotated[float, Doc("largest absolute difference")]]
    mean_relative: NotRequired[Annotated[float, Doc("mean difference relative to the up thrust")]]


class Tolerance(TypedDict):
    """The linearity tolerance the window is judged by."""

    resid_rel: Annotated[float, Doc("plateau residuals (--tolerance)")]
    segment_slope_rel: Annotated[float, Doc("segment slopes (--slope-tolerance)")]


class PlateauRecord(TypedDict):
    """One settled plateau (benchtool.analysis.thrust_plateaus.Plateau), signed and tared."""

    pwm_us: Annotated[float, Doc("mean command")]
    u_us: Annotated[float, Doc("pwm_us - offset_us")]
    thrust_N: Annotated[float, Doc("mean thrust")]
    sd_N: Annotated[float, Doc("its standard deviation")]
    se_N: Annotated[float, Doc("its standard error")]
    n: Annotated[int, Doc("samples")]
    t_s: Annotated[float, Doc("mean time")]
    voltage_V: Annotated[float, Doc("mean terminal voltage")]
    current_A: Annotated[float, Doc("mean current")]
    sweep: Annotated[int, Doc("the sweep it belongs to")]
    direction: Annotated[str, Doc('"up", "down" or another phase name')]
    source: Annotated[str, Doc("the file")]
    resting_V: Annotated[float, Doc("voltage_V + current_A R")]
    level: Annotated[int, Doc("its battery level")]
    weight: Annotated[float, Doc("its weight in the fits (an averaged export's relative sample count, "
                                 "else 1)")]


class TestRead(TypedDict):
    """How one file was read as a test."""

    source: Annotated[str, Doc("the file")]
    kind: Annotated[TestKind, Doc("the kind of test")]
    why: Annotated[str, Doc('why (or "given (--test)")')]
    bin_us: NotRequired[Annotated[float, Doc("a ramp's PWM bin")]]
    plateaus: Annotated[int, Doc("plateaus found in it")]


class Tare(TypedDict):
    """The scale's zero."""

    thrust_at_min_N: Annotated[float, Doc("the thrust at the lowest command, after the sign")]
    at_u_us: Annotated[float, Doc("that command, above the offset")]
    motor_stopped_at_min: Annotated[bool, Doc("the data has readings with the motor stopped (u <= 0)")]
    mode: Annotated[str, Doc('--tare: "auto", "none" or newtons')]
    windmilling: Annotated[bool, Doc("the thrust at the lowest command is below zero")]
    subtracted_N: Annotated[float, Doc("the zero subtracted")]
    note: Annotated[str, Doc("how, in words")]
    speed_at_min_rpm: NotRequired[Annotated[float, Doc("the motor's speed there, when windmilling and "
                                                       "logged")]]


class ReadRecord(TypedDict, total=False):
    """What the reader did with every row of one file (counts of zero included)."""

    path: Annotated[str, Doc("the file")]
    format: Annotated[str, Doc('"benchtool", "tyto", "csv", ...')]
    esc: Annotated[str | None, Doc("the ESC signal column's unit or protocol")]
    data_rows: Annotated[int, Doc("lines that are neither blank nor a comment")]
    used_rows: Annotated[int, Doc("rows used")]
    blank_lines: Annotated[int, Doc("blank lines")]
    comment_lines: Annotated[int, Doc("comment lines")]
    short_rows: Annotated[int, Doc("fewer cells than the header (the missing cells read as empty)")]
    long_rows: Annotated[int, Doc("more cells than the header")]
    message_commas_repaired: Annotated[int, Doc("an unquoted comma in the message column, joined back")]
    skipped_empty: Annotated[dict[str, int], Doc("rows skipped, per needed column found empty")]
    skipped_not_a_number: Annotated[dict[str, int], Doc("rows skipped, per needed column not a number")]
    empty_optional: Annotated[dict[str, int], Doc("rows kept with this optional cell unknown")]
    out_of_time_order: Annotated[int, Doc("rows earlier than the row before (kept, in file order)")]
    esc_above_2000_us: Annotated[int, Doc("ESC commands above 2000 us (kept)")]
    dshot_special_commands: Annotated[int, Doc("DShot 1-47 (not throttle): skipped")]
    skipped_rows: Annotated[int, Doc("all rows skipped")]
    malformed_rows: Annotated[int, Doc("benchtool raw.csv: rows cut short or of the wrong length, not read")]
    left_out_tare_and_cooldown: Annotated[int, Doc("benchtool raw.csv: tare and cool-down rows left out")]
    left_out_lapsed: Annotated[int, Doc("benchtool raw.csv: rows after the board's motor test timed out "
                                        "(phase 'lapsed'), left out")]


class RampFit(TypedDict):
    """One ramp direction's fit at the fullest level."""

    c_T_N_per_us: Annotated[float, Doc("the slope")]
    ci95_N_per_us: Annotated[float, Doc("its 95 % interval half-width")]
    r2: Annotated[float, Doc("centred R²")]
    n: Annotated[int, Doc("PWM bins")]


class MotorTau(TypedDict, total=False):
    """The motor's time constant: given, estimated from step transitions, or only bounded."""

    tau_s: Annotated[float | None, Doc("the time constant, when known")]
    how: Annotated[str, Doc("where it comes from")]
    tau_upper_s: Annotated[float | None, Doc("an upper bound, when only that is known")]


class RampReport(TypedDict, total=False):
    """A ramp test's numbers (docs/fit.md, "Ramps")."""

    rate_us_per_s: Annotated[dict[str, float], Doc("ramp rate per direction")]
    bin_us: Annotated[float | None, Doc("the PWM bin")]
    samples_per_s: Annotated[float | None, Doc("the sampling rate")]
    us_per_sample: Annotated[float | None, Doc("PWM travelled between samples")]
    up: Annotated[RampFit | None, Doc("the up ramp's fit")]
    down: Annotated[RampFit | None, Doc("the down ramp's fit")]
    c_T_hysteresis_N_per_us: Annotated[float, Doc("the most the hysteresis can move c_T")]
    c_T_down_minus_up_N_per_us: Annotated[float, Doc("down ramp's c_T minus the up ramp's")]
    c_T_down_minus_up_rel: Annotated[float, Doc("the same, relative to their mean")]
    motor_tau: Annotated[MotorTau, Doc("the motor's time constant")]
    lag_us: Annotated[float | None, Doc("rate x tau: the command's lead over the thrust")]
    c_T_bias_rel_per_direction: Annotated[float, Doc("the bias that lag puts on each direction's c_T")]
    lag_is: Annotated[Literal["known", "an upper bound"], Doc("whether tau was known")]
    quasi_static: Annotated[bool | None, Doc("the bias is within the tolerance (null: unknown)")]


class FitResult(TypedDict):
    """What `fit_thrust` returns, and calibration.json holds after its provenance block, in the order
    written."""

    c_T_N_per_us: Annotated[float, Doc("the recommended c_T")]
    c_T_kgf_per_us: Annotated[float, Doc("the same in kgf/us")]
    recommendation_reason: Annotated[str, Doc("why this value (the thesis's section 4.3 argument)")]
    window_us: Annotated[list[float], Doc("[lo, hi], us above the offset")]
    window_how: Annotated[Literal["auto", "given"], Doc("--window auto or given")]
    window_note: Annotated[str, Doc("what the window's numbers are")]
    offset_us: Annotated[float, Doc("the PWM offset (u = PWM - offset)")]
    model: Annotated[Literal["through-origin", "affine"], Doc("T = c_T u, or T = a + c_T u")]
    levels: Annotated[list[FitLevel], Doc("per battery level")]
    c_T_vs_voltage: Annotated[VoltageTrend | None, Doc("null with one level")]
    sign: Annotated[int, Doc("+1, or -1 when the scale read thrust as negative")]
    zero_offset_N: Annotated[float, Doc("the zero subtracted")]
    R_ohm: Annotated[float, Doc("the battery's fitted internal resistance")]
    R_note: Annotated[str, Doc("how R was found")]
    battery_by: Annotated[str, Doc('--battery-by: "resting-voltage" or "sweep"')]
    hysteresis: Annotated[Hysteresis, Doc("up/down hysteresis")]
    tau_max_N_m: Annotated[float, Doc("d c_T (u_max - u_min) with the recommended c_T")]
    arm_d_m: Annotated[float, Doc("d, the arm (--arm-d)")]
    tolerance: Annotated[Tolerance, Doc("the linearity tolerance")]
    plateaus: Annotated[list[PlateauRecord], Doc("every plateau used")]
    test: Annotated[list[TestRead], Doc("per file: how it was read")]
    tare: Annotated[Tare, Doc("the zero")]
    read: Annotated[list[ReadRecord], Doc("per file: every row not used, counted")]
    ramp: NotRequired[Annotated[RampReport, Doc("only when a file is a ramp")]]
    ardupilot: Annotated[dict[str, float], Doc("MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX, MOT_THST_EXPO, "
                                               "MOT_BAT_VOLT_MAX/MIN (calibration.parm)")]


class SummaryLevel(TypedDict):
    """One battery level, as --json prints it."""

    voltage_V: Annotated[float, Doc("mean resting voltage")]
    loaded_voltage_V: Annotated[float, Doc("u²-weighted mean terminal voltage over the window")]
    c_T_N_per_us: Annotated[float, Doc("the slope")]
    ci95_N_per_us: Annotated[float, Doc("its 95 % interval half-width")]
    c_T_kgf_per_us: Annotated[float, Doc("the slope in kgf/us")]
    r2: Annotated[float, Doc("centred R²")]
    residual_rms_N: Annotated[float, Doc("residual RMS")]
    n: Annotated[int, Doc("plateaus in the window")]
    n_samples: Annotated[int, Doc("samples in those plateaus")]
    tau_max_N_m: Annotated[float, Doc("d c_T (u_max - u_min)")]
    max_residual_N: Annotated[float, Doc("the largest plateau residual")]
    max_residual_rel: Annotated[float, Doc("the same, relative")]
    worst_segment_slope_rel: Annotated[float, Doc("the worst segment slope, relative to c_T")]
    linear_within_tolerance: Annotated[bool, Doc("both within the tolerance")]


class FitSummary(TypedDict):
    """What `benchtool fit --json` prints (FitResult's fields as there, unless said), in the order
    printed."""

    c_T_N_per_us: Annotated[float, Doc("the recommended c_T")]
    c_T_kgf_per_us: Annotated[float, Doc("the same in kgf/us")]
    recommendation_reason: Annotated[str, Doc("why this value")]
    window_us: Annotated[list[float], Doc("[lo, hi], us above the offset")]
    window_how: Annotated[Literal["auto", "given"], Doc("--window auto or given")]
    model: Annotated[Literal["through-origin", "affine"], Doc("T = c_T u, or T = a + c_T u")]
    c_T_vs_voltage: Annotated[VoltageTrend | None, Doc("null with one level")]
    sign: Annotated[int, Doc("+1, or -1 when the scale read thrust as negative")]
    zero_offset_N: Annotated[float, Doc("the zero subtracted")]
    R_ohm: Annotated[float, Doc("the battery's fitted internal resistance")]
    hysteresis: Annotated[Hysteresis, Doc("up/down hysteresis")]
    tau_max_N_m: Annotated[float, Doc("d c_T (u_max - u_min)")]
    ardupilot: Annotated[dict[str, float], Doc("the ArduPilot motor parameters")]
    test: Annotated[list[TestRead], Doc("per file: how it was read")]
    tare: Annotated[Tare, Doc("the zero")]
    read: Annotated[list[ReadRecord], Doc("per file: every row not used, counted")]
    ramp: Annotated[RampReport | None, Doc("null unless a file is a ramp")]
    levels: Annotated[list[SummaryLevel], Doc("per battery level")]
    plateaus: Annotated[int, Doc("how many plateaus (calibration.json has them all)")]
    out: NotRequired[Annotated[str, Doc("the --out folder, when given")]]


#: the summary's fields that are FitResult's as they are (the rest are made below)
_AS_IN_RESULT = tuple(k for k in FitSummary.__annotations__ if k not in ("ramp", "levels", "plateaus", "out"))


def fit_summary(r: FitResult) -> FitSummary:
    """The --json summary of a fit: FitResult's headline fields, the levels without their fit internals,
    the plateaus counted."""
    out: dict[str, Any] = {k: r[k] for k in _AS_IN_RESULT}
    out["ramp"] = r.get("ramp")
    out["levels"] = [{k: lv[k] for k in SummaryLevel.__annotations__} for lv in r["levels"]]
    out["plateaus"] = len(r["plateaus"])
    return cast(FitSummary, out)
