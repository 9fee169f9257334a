"""The plan model as data (bluesky-style: build a plan, compare its list of steps) and its one executor."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from benchtool.procedures.campaign import build_plan, controller_parameters, parse_campaign
from benchtool.procedures.campaign_steps import Arm, Disarm, HoldReference, Level, SetParams
from benchtool.procedures.plan import ExecutionContext, PlanStep, execute_plan
from benchtool.procedures.safety import SafetyGuard, SafetyStop
from benchtool.procedures.thrust_sweep import (
    BackToIdle,
    CooldownStep,
    LevelStep,
    RampStep,
    SweepStep,
    Tare,
    plan_sweep,
    sweep_steps,
)
from benchtool.protocols.board_contract import RULE_NAMES

MINI = {
    "campaign": {"name": "mini"},
    "controller": {"c_T_N_per_us": 0.0065, "J1_kg_m2": 0.015},
    "reference": {"step": [{"roll_deg": -45.0, "hold_s": 1.0}, {"roll_deg": 45.0, "hold_s": 1.5}]},
    "run": [{"rule": "3.17", "alpha": 0.05}],
}


# --- the step campaign's plan -----------------------------------------------------------------------------

def test_a_campaign_run_is_a_list_of_steps():
    campaign = parse_campaign(MINI)
    params = {**controller_parameters(campaign.controller), "ETC_RULE": float(RULE_NAMES["3.17"]),
              "ETC_ALPHA": 0.05}
    (run,) = build_plan(campaign, arm=True).runs
    assert run.steps == (SetParams(params), Arm(), HoldReference(-45.0, 0.0, 0.0, 1.0, start_s=0.0),
                         HoldReference(45.0, 0.0, 0.0, 1.5, start_s=1.0), Level(), Disarm())
    assert run.setup == SetParams(params)
    assert run.guarded == run.steps[1:]
    (unarmed,) = build_plan(campaign, arm=False).runs
    assert unarmed.steps == (SetParams(params), HoldReference(-45.0, 0.0, 0.0, 1.0, start_s=0.0),
                             HoldReference(45.0, 0.0, 0.0, 1.5, start_s=1.0), Level())


def test_a_campaign_run_describes_itself_as_the_dry_run_lists_it():
    (run,) = build_plan(parse_campaign(MINI), arm=True).runs
    assert all(isinstance(s, PlanStep) for s in run.steps)
    n = len(run.setup.parameters)
    assert [s.describe() for s in run.steps] == [
        f"set and read back {n} parameters",
        "arm",
        "reference roll -45.0 pitch +0.0 yaw +0.0 deg from t = 0.00 s for 1.00 s",
        "reference roll +45.0 pitch +0.0 yaw +0.0 deg from t = 1.00 s for 1.50 s",
        "reference back to level",
        "disarm (motors to minimum)",
    ]
    assert [s["action"] for s in run.to_json()["steps"]] == [
        "set_params", "arm", "hold_reference", "hold_reference", "level", "disarm"]


# --- the thrust sweep's plan -----------------------------------------------------------------------------

def test_an_updown_sweep_is_a_list_of_levels():
    assert plan_sweep(1100, 1300, 100, mode="updown", dwell_s=1.5) == [
        LevelStep(0, 0, "up", 1100, 1.5), LevelStep(1, 0, "up", 1200, 1.5), LevelStep(2, 0, "up", 1300, 1.5),
        LevelStep(3, 0, "down", 1200, 1.5), LevelStep(4, 0, "down", 1100, 1.5)]


def test_repetitions_are_separated_by_a_cooldown_at_idle():
    assert plan_sweep(1100, 1200, 100, mode="down", repeat=2, dwell_s=1.0, cooldown_s=4.0) == [
        LevelStep(0, 0, "down", 1200, 1.0), LevelStep(1, 0, "down", 1100, 1.0),
        CooldownStep(2, 1, "cooldown", 1000, 4.0),
        LevelStep(3, 1, "down", 1200, 1.0), LevelStep(4, 1, "down", 1100, 1.0)]


def test_a_ramp_sweep_is_a_level_then_a_ramp_up_and_down():
    assert plan_sweep(1100, 1400, 25, mode="ramp", dwell_s=2.0, ramp_us_per_s=50.0) == [
        LevelStep(0, 0, "up", 1100, 2.0), RampStep(1, 0, "up", 1400, 6.0, 50.0),
        RampStep(2, 0, "down", 1100, 6.0, 50.0)]


def test_the_step_kinds_are_told_apart():
    # the same numbers make a different step when the kind differs (dataclass equality compares the class)
    assert LevelStep(0, 0, "up", 1100, 2.0) != RampStep(0, 0, "up", 1100, 2.0)
    with pytest.raises(NotImplementedError, match="not a step kind"):
        SweepStep(0, 0, "up", 1100, 2.0).run(None)  # type: ignore[arg-type]


def test_the_sweep_runs_as_tare_plan_back_to_idle():
    plan = plan_sweep(1100, 1200, 100)
    program = sweep_steps(plan)
    assert program == [Tare(), *plan, BackToIdle()]
    assert all(isinstance(s, PlanStep) for s in program)


def test_sweep_steps_describe_themselves_as_the_dry_run_lists_them():
    plan = plan_sweep(1100, 1200, 100, mode="ramp", repeat=2, dwell_s=1.0, cooldown_s=2.0, ramp_us_per_s=20)
    assert [s.describe() for s in plan] == [
        "step   0  sweep 0  up        1100.0 us  dwell 1 s",
        "step   1  sweep 0  up        1200.0 us  ramp 20 us/s, 5 s",
        "step   2  sweep 0  down      1100.0 us  ramp 20 us/s, 5 s",
        "step   3  sweep 1  cooldown  1000.0 us  dwell 2 s",
        "step   4  sweep 1  up        1100.0 us  dwell 1 s",
        "step   5  sweep 1  up        1200.0 us  ramp 20 us/s, 5 s",
        "step   6  sweep 1  down      1100.0 us  ramp 20 us/s, 5 s",
    ]
    assert plan[1].to_json() == {"index": 1, "sweep": 0, "direction": "up", "pwm_us": 1200, "dwell_s": 5.0,
                                 "ramp_us_per_s": 20}


# --- the executor ---------------------------------------------------------------------------------------

class _Clock:
    board_time_s = 0.0

    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float:
        self.board_time_s = max(self.board_time_s, t_s)
        return self.board_time_s


@dataclass
class _Ctx(ExecutionContext):
    done: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Note:
    name: str
    then: BaseException | None = None  # raised after noting
    trip: str | None = None  # the guard tripped (as a watchdog would) after noting

    def describe(self) -> str:
        return self.name

    def execute(self, ctx: _Ctx) -> None:
        ctx.done.append(self.name)
        if self.trip:
            ctx.guard.trip(self.trip)
        if self.then is not None:
            raise self.then


def _run(steps: list[_Note]) -> tuple[_Ctx, list[int], object]:
    stops: list[int] = []
    guard = SafetyGuard([lambda: stops.append(1)], install_signals=False)
    ctx = _Ctx(board=_Clock(), guard=guard)
    return ctx, stops, execute_plan(steps, ctx)


def test_the_executor_runs_every_step_and_stops_the_motors_on_completion():
    ctx, stops, outcome = _run([_Note("a"), _Note("b")])
    assert ctx.done == ["a", "b"]
    assert outcome.reason == "completed" and outcome.completed and outcome.error is None
    assert stops  # the guard's exit stopped the motors


def test_a_trip_between_steps_stops_the_plan_before_the_next_step():
    ctx, stops, outcome = _run([_Note("a", trip="heartbeat lost: 2.10 s > 2 s"), _Note("b")])
    assert ctx.done == ["a"]
    assert outcome.reason == "heartbeat lost: 2.10 s > 2 s" and not outcome.completed
    assert outcome.error is None and outcome.interrupted is None and stops


def test_a_safety_stop_ends_the_plan_quietly():
    ctx, stops, outcome = _run([_Note("a", then=SafetyStop("no thrust")), _Note("b")])
    assert ctx.done == ["a"] and outcome.reason == "no thrust" and outcome.error is None and stops


def test_an_exception_is_returned_with_the_guards_reason():
    ctx, stops, outcome = _run([_Note("a", then=OSError("disk full")), _Note("b")])
    assert ctx.done == ["a"] and isinstance(outcome.error, OSError)
    assert outcome.reason == "exception: OSError: disk full" and stops


def test_ctrl_c_is_returned_for_the_caller_to_re_raise():
    ctx, stops, outcome = _run([_Note("a", then=KeyboardInterrupt()), _Note("b")])
    assert ctx.done == ["a"] and isinstance(outcome.interrupted, KeyboardInterrupt)
    assert outcome.reason == "SIGINT" and outcome.error is None and stops


def test_on_enter_runs_inside_the_guard_before_the_first_step():
    order: list[str] = []
    guard = SafetyGuard(install_signals=False)
    ctx = _Ctx(board=_Clock(), guard=guard)

    @dataclass(frozen=True)
    class Step:
        def describe(self) -> str:
            return "step"

        def execute(self, ctx: _Ctx) -> None:
            order.append("step")

    outcome = execute_plan([Step()], ctx, on_enter=lambda: order.append(f"enter tripped={guard.tripped}"))
    assert order == ["enter tripped=False", "step"] and outcome.completed
