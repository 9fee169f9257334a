"""Step campaigns: the TOML file, its validation (every error names its field) and the plan it expands to.

A campaign file holds a reference sequence (roll/pitch/yaw steps, each held for a time), the runs (each a
triggering rule with its parameters), the controller parameters (a preset or explicit values, c_T from a
calibration file, J from an inertia file) and the safety limits. `build_plan` expands it into a list of
`PlannedRun`s, each a list of steps (`campaign_steps`: SetParams, Arm, HoldReference, Level, Disarm) that
the runner (`step_campaign`, through `plan.execute_plan`) executes one by one and that a dry run lists
without touching hardware.

Layout of a campaign file (see `campaigns/table5_2.toml`, the thesis's campaign):

    [campaign]   name, description, repeats (each run done this many times)
    [controller] preset ("table5_1", "table3_1" or "explicit"), c_T_N_per_us | calibration,
                 J1_kg_m2 [J2_kg_m2] | inertia, loop_hz, variant ("corrected" | "thesis"),
                 [controller.params] ETC_ overrides
    [reference]  via ("attitude_target" | "rc"), rate_hz (>= 10), repeat, [[reference.step]] roll_deg,
                 pitch_deg, yaw_deg, hold_s
    [safety]     angle_limit_deg, min_battery_V, heartbeat_timeout_s, link_timeout_s, min_attitude_rate_hz
    [[run]]      name, rule (a RULE_NAMES key), alpha | delta_e, notes, [run.params] ETC_ overrides,
                 [run.predicted] numbers a simulation predicts (e.g. updates_mean from `benchtool sweep
                 --suggest-campaign`), carried into the sidecar so `benchtool report` can show them

Relative file paths in a campaign resolve against the campaign file's folder.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from benchtool.procedures.campaign_inputs import (
    FileRef,
    InputFileError,
    read_calibration_file,
    read_inertia_file,
)
from benchtool.procedures.campaign_steps import Arm, CampaignStep, Disarm, HoldReference, Level, SetParams
from benchtool.protocols.board_contract import (
    ETC_PARAMS,
    PARAMS_BY_NAME,
    RULE_NAMES,
    VariantCode,
)


class CampaignError(ValueError):
    """A campaign file is malformed; the message starts with the offending field (e.g. `run[2].alpha`)."""

    def __init__(self, field_name: str, problem: str, source: str = "") -> None:
        self.field = field_name
        self.problem = problem
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field_name}: {problem}")


#: Rules that read ETC_ALPHA / ETC_DELTA_E.
ALPHA_RULES = frozenset({"3.8", "3.17"})
DELTA_RULES = frozenset({"3.18", "3.18-relative"})
PRESETS = ("table5_1", "table3_1", "explicit")
REFERENCE_VIA = ("attitude_target", "rc")
MIN_REFERENCE_RATE_HZ = 10.0
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class ReferenceStep:
    """Hold this attitude reference for `hold_s` seconds of board time."""

    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    hold_s: float


@dataclass(frozen=True)
class Reference:
    via: str
    rate_hz: float
    steps: tuple[ReferenceStep, ...]

    @property
    def duration_s(self) -> float:
        return sum(s.hold_s for s in self.steps)


@dataclass(frozen=True)
class SafetyLimits:
    angle_limit_deg: float = 75.0
    min_battery_V: float = 10.5
    heartbeat_timeout_s: float = 2.0
    link_timeout_s: float = 1.0
    min_attitude_rate_hz: float = 40.0


@dataclass(frozen=True)
class ControllerSpec:
    preset: str
    c_T_N_per_us: float
    J1_kg_m2: float
    J2_kg_m2: float | None
    loop_hz: int
    variant: str
    params: dict[str, float]
    files: tuple[FileRef, ...] = ()


@dataclass(frozen=True)
class RunSpec:
    name: str
    rule: str
    alpha: float | None
    delta_e: float | None
    params: dict[str, float]
    notes: str
    predicted: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    source: str  # path of the file, or "builtin:<name>"
    sha256: str  # of the file's bytes
    repeats: int
    controller: ControllerSpec
    reference: Reference
    safety: SafetyLimits
    runs: tuple[RunSpec, ...]


@dataclass(frozen=True)
class PlannedRun:
    index: int  # 1-based position in the campaign
    id: str  # file stem of the run's tlog and sidecar
    rule: str
    rule_code: int
    repeat: int  # 1-based
    parameters: dict[str, float]  # every ETC_ parameter the run sets, by name
    reference: tuple[ReferenceStep, ...]
    steps: tuple[CampaignStep, ...]  # SetParams first (`setup`), then what runs under the guard (`guarded`)
    notes: str
    predicted: dict[str, float] = field(default_factory=dict)

    @property
    def setup(self) -> SetParams:
        """The parameters, set and read back before the guard is entered."""
        return next(s for s in self.steps if isinstance(s, SetParams))

    @property
    def guarded(self) -> tuple[CampaignStep, ...]:
        """The steps the executor runs under the guard: everything after the parameters."""
        return tuple(s for s in self.steps if not isinstance(s, SetParams))

    @property
    def arms(self) -> bool:
        """The runner arms the board (--arm): it then checks the stand's attitude first."""
        return any(isinstance(s, Arm) for s in self.steps)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "index": self.index,
            "id": self.id,
            "rule": self.rule,
            "rule_code": self.rule_code,
            "repeat": self.repeat,
        }
        if self.rule in ALPHA_RULES:
            out["alpha"] = self.parameters["ETC_ALPHA"]
        if self.rule in DELTA_RULES:
            out["delta_e"] = self.parameters["ETC_DELTA_E"]
        out["parameters"] = dict(self.parameters)
        out["reference"] = [asdict(s) for s in self.reference]
        out["duration_s"] = sum(s.hold_s for s in self.reference)
        out["steps"] = [{"action": s.action, "description": s.describe()} for s in self.steps]
        out["notes"] = self.notes
        if self.predicted:
            out["predicted"] = dict(self.predicted)
        return out


@dataclass(frozen=True)
class Plan:
    campaign: Campaign
    runs: tuple[PlannedRun, ...]

    def to_json(self) -> dict[str, Any]:
        c = self.campaign
        return {
            "campaign": {"name": c.name, "description": c.description, "source": c.source, "sha256": c.sha256,
                         "repeats": c.repeats},
            "reference": {"via": c.reference.via, "rate_hz": c.reference.rate_hz,
                          "duration_s": c.reference.duration_s},
            "safety": asdict(c.safety),
            "files": [asdict(f) for f in c.controller.files],
            "runs": [r.to_json() for r in self.runs],
        }


# --- loading -----------------------------------------------------------------------------------------------

def builtin_names() -> list[str]:
    """Names of the campaigns shipped with benchtool (usable as `--campaign NAME`)."""
    folder = resources.files("benchtool.procedures") / "campaigns"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_campaign(name_or_path: str | Path, *, calibration: str | Path | None = None,
                  inertia: str | Path | None = None, check_ranges: bool = True) -> Campaign:
    """Load a campaign by built-in name or path; `calibration`/`inertia` override the file's c_T and J.

    Raises CampaignError naming the field for any malformed content, FileNotFoundError for a missing file.
    `check_ranges` rejects parameter values outside the board contract's min/max (a board would refuse them).
    """
    text, source, base = _read_source(name_or_path)
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CampaignError("toml", f"not valid TOML ({exc})", source) from exc
    try:
        return parse_campaign(data, source=source, sha256=hashlib.sha256(text).hexdigest(), base=base,
                              calibration=calibration, inertia=inertia, check_ranges=check_ranges)
    except CampaignError as exc:
        if exc.source:
            raise
        raise CampaignError(exc.field, exc.problem, source) from None


def _read_source(name_or_path: str | Path) -> tuple[bytes, str, Path]:
    text_name = str(name_or_path)
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists() or "/" in text_name:
        return path.read_bytes(), str(path), path.resolve().parent
    if text_name in builtin_names():
        res = resources.files("benchtool.procedures") / "campaigns" / f"{text_name}.toml"
        return res.read_bytes(), f"builtin:{text_name}", Path.cwd()
    raise CampaignError("campaign", f"no such file and no built-in named {text_name!r} "
                        f"(built-ins: {', '.join(builtin_names())})")


class _Table:
    """A TOML table being consumed: typed getters that name the field, and a check for unknown keys."""

    def __init__(self, data: Any, name: str) -> None:
        if not isinstance(data, dict):
            raise CampaignError(name, "must be a table")
        self.data = data
        self.name = name
        self.used: set[str] = set()

    def path(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = None, *,
            required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise CampaignError(self.path(key), "missing")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and bool not in kinds:
            raise CampaignError(self.path(key), f"must be {_kind_name(kinds)}, not a boolean")
        if not isinstance(value, kinds):
            raise CampaignError(self.path(key), f"must be {_kind_name(kinds)}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise CampaignError(self.path(key), f"must be finite, got {value!r}")
        return value

    def number(self, key: str, default: float | None = None, *, required: bool = False,
               positive: bool = False, minimum: float | None = None,
               maximum: float | None = None) -> float | None:
        value = self.get(key, float, default, required=required)
        if value is None:
            return None
        if not math.isfinite(value):
            raise CampaignError(self.path(key), f"must be a finite number, got {value!r}")
        if maximum is not None and value > maximum:
            raise CampaignError(self.path(key), f"must be <= {maximum:g}, got {value!r}")
        if positive and not value > 0:
            raise CampaignError(self.path(key), f"must be > 0, got {value!r}")
        if minimum is not None and value < minimum:
            raise CampaignError(self.path(key), f"must be >= {minimum:g}, got {value!r}")
        return value

    def table(self, key: str) -> _Table:
        self.used.add(key)
        return _Table(self.data.get(key, {}), self.path(key))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise CampaignError(self.path(unknown[0]), "unknown field")


def _kind_name(kinds: tuple[type, ...]) -> str:
    names = {float: "a number", int: "an integer", str: "a string", bool: "true or false", list: "a list",
             dict: "a table"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def parse_campaign(data: dict[str, Any], *, source: str = "", sha256: str = "", base: Path | None = None,
                   calibration: str | Path | None = None, inertia: str | Path | None = None,
                   check_ranges: bool = True) -> Campaign:
    """Validate the parsed TOML of a campaign. Every error is a CampaignError naming its field."""
    base = base or Path.cwd()
    top = _Table(data, "")
    head = top.table("campaign")
    name = head.get("name", str, required=True)
    if not _RUN_ID.match(name):
        raise CampaignError("campaign.name", f"must be letters, digits, '.', '_' or '-', got {name!r}")
    description = head.get("description", str, "")
    repeats = head.get("repeats", int, 1)
    if repeats < 1:
        raise CampaignError("campaign.repeats", f"must be >= 1, got {repeats}")
    head.finish()

    controller = _parse_controller(top.table("controller"), base, calibration, inertia, check_ranges)
    reference = _parse_reference(top.table("reference"))
    safety = _parse_safety(top.table("safety"))

    top.used.add("run")
    raw_runs = data.get("run")
    if not isinstance(raw_runs, list) or not raw_runs:
        raise CampaignError("run", "at least one [[run]] table is needed")
    runs = tuple(_parse_run(r, i, check_ranges) for i, r in enumerate(raw_runs))
    seen: dict[str, int] = {}
    for i, r in enumerate(runs):
        if r.name in seen:
            raise CampaignError(f"run[{i}].name", f"{r.name!r} repeats run[{seen[r.name]}]")
        seen[r.name] = i
    top.finish()
    return Campaign(name=name, description=description, source=source, sha256=sha256, repeats=repeats,
                    controller=controller, reference=reference, safety=safety, runs=runs)


def _parse_controller(t: _Table, base: Path, calibration: str | Path | None, inertia: str | Path | None,
                      check_ranges: bool) -> ControllerSpec:
    preset = t.get("preset", str, "table5_1")
    if preset not in PRESETS:
        raise CampaignError(t.path("preset"), f"unknown preset {preset!r} (choose from {', '.join(PRESETS)})")
    files: list[FileRef] = []

    cal_file = calibration if calibration is not None else t.get("calibration", str)
    t.used.add("calibration")
    c_T = t.number("c_T_N_per_us", positive=True)
    if cal_file is not None:
        ref = _input(read_calibration_file, _resolve(cal_file, base))
        files.append(ref)
        c_T = ref.values["c_T_N_per_us"]
    if c_T is None:
        raise CampaignError(t.path("c_T_N_per_us"), "missing (give c_T_N_per_us or calibration)")

    in_file = inertia if inertia is not None else t.get("inertia", str)
    t.used.add("inertia")
    J1 = t.number("J1_kg_m2", positive=True)
    J2 = t.number("J2_kg_m2", positive=True)
    if in_file is not None:
        ref = _input(read_inertia_file, _resolve(in_file, base))
        files.append(ref)
        J1 = ref.values["J1_kg_m2"]
        J2 = ref.values.get("J2_kg_m2", J2)
    if J1 is None:
        raise CampaignError(t.path("J1_kg_m2"), "missing (give J1_kg_m2 or inertia)")

    loop_hz = t.get("loop_hz", int, 50)
    variant = t.get("variant", str, "corrected")
    if variant.upper() not in VariantCode.__members__:
        raise CampaignError(t.path("variant"), f"must be 'corrected' or 'thesis', got {variant!r}")
    params = _parse_params(t.table("params"), check_ranges)
    t.finish()
    spec = ControllerSpec(preset=preset, c_T_N_per_us=c_T, J1_kg_m2=J1, J2_kg_m2=J2, loop_hz=loop_hz,
                          variant=variant, params=params, files=tuple(files))
    _validate_controller(spec)
    if check_ranges:
        for key, pname, value in (("c_T_N_per_us", "ETC_CT", c_T), ("J1_kg_m2", "ETC_J1", J1),
                                  ("J2_kg_m2", "ETC_J2", J2), ("loop_hz", "ETC_LOOP_HZ", loop_hz)):
            if value is not None:
                _check_range(t.path(key), pname, value)
    return spec


def _parse_params(t: _Table, check_ranges: bool) -> dict[str, float]:
    out: dict[str, float] = {}
    for key in t.data:
        if key not in PARAMS_BY_NAME:
            raise CampaignError(t.path(key), "not a board-contract parameter")
        value = t.get(key, (float, int))
        spec = PARAMS_BY_NAME[key]
        if spec.integer and float(value) != int(value):
            raise CampaignError(t.path(key), f"must be an integer, got {value!r}")
        if check_ranges:
            _check_range(t.path(key), key, value)
        out[key] = float(value)
    t.finish()
    return out


def _check_range(field_name: str, pname: str, value: float) -> None:
    p = PARAMS_BY_NAME[pname]
    if (p.minimum is not None and value < p.minimum) or (p.maximum is not None and value > p.maximum):
        raise CampaignError(field_name, f"{value!r} outside the board contract's range of {pname} "
                            f"[{p.minimum:g}, {p.maximum:g}] {p.units}")


#: One reference held longer than this is a typo, not an experiment (a battery lasts minutes).
MAX_HOLD_S = 3600.0


def _parse_reference(t: _Table) -> Reference:
    via = t.get("via", str, "attitude_target")
    if via not in REFERENCE_VIA:
        raise CampaignError(t.path("via"), f"must be one of {', '.join(REFERENCE_VIA)}, got {via!r}")
    # a board takes references at most at its loop rate (ETC_LOOP_HZ <= 1000)
    rate_hz = t.number("rate_hz", 20.0, maximum=1000.0)
    if rate_hz < MIN_REFERENCE_RATE_HZ:
        raise CampaignError(t.path("rate_hz"), f"must be >= {MIN_REFERENCE_RATE_HZ:g} Hz, got {rate_hz!r}")
    repeat = t.get("repeat", int, 1)
    if repeat < 1:
        raise CampaignError(t.path("repeat"), f"must be >= 1, got {repeat}")
    t.used.add("step")
    raw = t.data.get("step")
    if not isinstance(raw, list) or not raw:
        raise CampaignError(t.path("step"), "at least one [[reference.step]] is needed")
    steps = []
    for i, item in enumerate(raw):
        s = _Table(item, f"{t.path('step')}[{i}]")
        step = ReferenceStep(
            roll_deg=s.number("roll_deg", 0.0), pitch_deg=s.number("pitch_deg", 0.0),
            yaw_deg=s.number("yaw_deg", 0.0), hold_s=s.number("hold_s", required=True, positive=True,
                                                            maximum=MAX_HOLD_S))
        for key in ("roll_deg", "pitch_deg"):
            value = getattr(step, key)
            if abs(value) >= 90:
                raise CampaignError(s.path(key), f"must be within (-90, 90) degrees, got {value!r}")
        if abs(step.yaw_deg) > 180:
            raise CampaignError(s.path("yaw_deg"), f"must be within [-180, 180] degrees, "
                                f"got {step.yaw_deg!r}")
        s.finish()
        steps.append(step)
    t.finish()
    return Reference(via=via, rate_hz=rate_hz, steps=tuple(steps) * repeat)


def _parse_safety(t: _Table) -> SafetyLimits:
    d = SafetyLimits()
    limits = SafetyLimits(
        angle_limit_deg=t.number("angle_limit_deg", d.angle_limit_deg, positive=True),
        min_battery_V=t.number("min_battery_V", d.min_battery_V, minimum=0.0),
        heartbeat_timeout_s=t.number("heartbeat_timeout_s", d.heartbeat_timeout_s, positive=True),
        link_timeout_s=t.number("link_timeout_s", d.link_timeout_s, positive=True),
        min_attitude_rate_hz=t.number("min_attitude_rate_hz", d.min_attitude_rate_hz, minimum=0.0),
    )
    if limits.angle_limit_deg > 180:
        raise CampaignError(t.path("angle_limit_deg"), f"must be <= 180, got {limits.angle_limit_deg!r}")
    t.finish()
    return limits


def _parse_run(item: Any, i: int, check_ranges: bool) -> RunSpec:
    t = _Table(item, f"run[{i}]")
    rule = t.get("rule", str, required=True)
    if rule not in RULE_NAMES:
        raise CampaignError(t.path("rule"), f"unknown rule {rule!r} (choose from {', '.join(RULE_NAMES)})")
    alpha = t.number("alpha", minimum=0.0)
    delta_e = t.number("delta_e", minimum=0.0)
    if alpha is not None and rule not in ALPHA_RULES:
        raise CampaignError(t.path("alpha"),
                            f"rule {rule} does not use alpha (only {', '.join(sorted(ALPHA_RULES))})")
    if delta_e is not None and rule not in DELTA_RULES:
        raise CampaignError(t.path("delta_e"),
                            f"rule {rule} does not use delta_e (only {', '.join(sorted(DELTA_RULES))})")
    if check_ranges:
        if alpha is not None:
            _check_range(t.path("alpha"), "ETC_ALPHA", alpha)
        if delta_e is not None:
            _check_range(t.path("delta_e"), "ETC_DELTA_E", delta_e)
    default_name = rule + "".join(f"-{v:g}" for v in (alpha, delta_e) if v is not None)
    name = t.get("name", str, default_name)
    if not _RUN_ID.match(name):
        raise CampaignError(t.path("name"), f"must be letters, digits, '.', '_' or '-', got {name!r}")
    notes = t.get("notes", str, "")
    params = _parse_params(t.table("params"), check_ranges)
    if "ETC_RULE" in params:
        raise CampaignError(t.path("params.ETC_RULE"), "set the rule with run.rule")
    pred = t.table("predicted")
    predicted = {str(key): pred.number(key) for key in list(pred.data)}
    pred.finish()
    t.finish()
    return RunSpec(name=name, rule=rule, alpha=alpha, delta_e=delta_e, params=params, notes=notes,
                   predicted=predicted)


def _input(read: Any, path: Path) -> FileRef:
    try:
        return read(path)
    except InputFileError as exc:
        raise CampaignError(f"controller.{exc.field}", exc.problem) from None


def _resolve(path: str | Path, base: Path) -> Path:
    p = Path(path).expanduser()
    return p if p.is_absolute() or p.exists() else base / p


# --- the plan ---------------------------------------------------------------------------------------------

def controller_parameters(spec: ControllerSpec) -> dict[str, float]:
    """Every ETC_ parameter except the rule's, as the campaign's controller section defines them."""
    params: dict[str, float] = {p.name: float(p.default) for p in ETC_PARAMS}
    if spec.preset != "explicit":
        from benchtool.model import params as model_params  # the model owns the presets

        if spec.preset == "table5_1":
            preset = model_params.table_5_1(spec.J1_kg_m2, spec.J2_kg_m2, variant=spec.variant)
        else:
            preset = model_params.TABLE_3_1.replace(variant=spec.variant)
        params.update({k: float(v) for k, v in preset.to_board_params().items() if k in params})
    params["ETC_CT"] = spec.c_T_N_per_us
    params["ETC_J1"] = spec.J1_kg_m2
    if spec.J2_kg_m2 is not None:
        params["ETC_J2"] = spec.J2_kg_m2
    params["ETC_LOOP_HZ"] = float(spec.loop_hz)
    params["ETC_VARIANT"] = float(VariantCode[spec.variant.upper()])
    params.update(spec.params)
    return params


def _validate_controller(spec: ControllerSpec) -> None:
    """The model's own checks (r in ]0, 1[, phi_l + Delta <= phi_u - Delta, ...) on the final values."""
    from benchtool.model.params import BOARD_NAMES, ControllerParams

    try:
        ControllerParams.from_board_params(controller_parameters(spec))
    except ValueError as exc:
        field_name, _, problem = str(exc).partition(": ")
        board = BOARD_NAMES.get(field_name)
        where = f"controller.params.{board}" if board else "controller"
        raise CampaignError(where, problem or str(exc)) from None


def build_plan(campaign: Campaign, *, arm: bool = False) -> Plan:
    """Expand a campaign into its runs, each the list of steps the runner executes."""
    base = controller_parameters(campaign.controller)
    runs: list[PlannedRun] = []
    index = 0
    for repeat in range(1, campaign.repeats + 1):
        for spec in campaign.runs:
            index += 1
            params = dict(base)
            params["ETC_RULE"] = float(int(RULE_NAMES[spec.rule]))
            if spec.alpha is not None:
                params["ETC_ALPHA"] = spec.alpha
            if spec.delta_e is not None:
                params["ETC_DELTA_E"] = spec.delta_e
            params.update(spec.params)
            steps: list[CampaignStep] = [SetParams(params)]
            if arm:
                steps.append(Arm())
            start = 0.0
            for r in campaign.reference.steps:
                steps.append(HoldReference(r.roll_deg, r.pitch_deg, r.yaw_deg, r.hold_s, start_s=start))
                start += r.hold_s
            steps.append(Level())
            if arm:
                steps.append(Disarm())
            run_id = spec.name if campaign.repeats == 1 else f"{spec.name}-r{repeat}"
            runs.append(PlannedRun(index=index, id=run_id, rule=spec.rule,
                                   rule_code=int(RULE_NAMES[spec.rule]), repeat=repeat, parameters=params,
                                   reference=campaign.reference.steps,
                                   steps=tuple(steps), notes=spec.notes, predicted=dict(spec.predicted)))
    return Plan(campaign=campaign, runs=tuple(runs))
