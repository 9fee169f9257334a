"""One plan model for the bench procedures: a plan is a list of steps, and one executor runs it.

Each step kind is a small frozen dataclass that says what it will do (`describe()`, what a dry run prints)
and does it (`execute(ctx)`), so a plan is data: a test builds one and compares its list of steps, as
bluesky's tests compare plans, and a dry run lists it without touching hardware. The step kinds of the thrust
sweep (`procedures.thrust_sweep`: tare, level, ramp, cooldown, back to idle) and of the step campaign
(`procedures.campaign_steps`: set parameters, arm, hold a reference, level, disarm) share this protocol and
this executor.

`execute_plan(steps, ctx)` is the one place a plan meets the `SafetyGuard`:

    outcome = execute_plan(steps, ctx, on_enter=lambda: session.guard_board(ctx.guard))
    outcome.reason       # "completed", "SIGINT", "limit thrust_N<=8 crossed: 8.31", ...

It enters the context's guard (whose exit stops the motors on every path: completion, a trip, an exception,
Ctrl-C, SIGTERM), checks it before each step (a watchdog that tripped between two steps stops the plan
there), runs the steps in order, and says how it ended. A step writes its record (the raw samples, the
sidecar) through its context as it goes, so whatever ends the run, what was measured is already on disk.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from benchtool.devices.ports import Clock
from benchtool.procedures.safety import SafetyGuard, SafetyStop

__all__ = ["ExecutionContext", "Outcome", "PlanStep", "execute_plan"]


@runtime_checkable
class PlanStep(Protocol):
    """One step of a plan: what it will do, in one line, and doing it (motor commands through `ctx.guard`)."""

    def describe(self) -> str: ...
    def execute(self, ctx: Any) -> None: ...


@dataclass
class ExecutionContext:
    """What every step runs against: the board (its clock at least) and the entered guard. A procedure's
    context adds its devices, its record and the state its steps share."""

    board: Clock
    guard: SafetyGuard


@dataclass
class Outcome:
    """How a plan ended. `reason` is the guard's ("completed" when every step ran); `error` an exception a
    step raised (the guard stopped the motors and recorded "exception: ..."); `interrupted` a Ctrl-C or other
    BaseException, which the caller re-raises once its records are written. The lists are the guard's own
    (a stop run after the plan, by the guard, shows in them too)."""

    reason: str
    tripped_at_s: float | None
    stop_times_s: list[float] = field(default_factory=list)
    stop_errors: list[str] = field(default_factory=list)
    error: Exception | None = None
    interrupted: BaseException | None = None

    @property
    def completed(self) -> bool:
        return self.reason == "completed"


def execute_plan(steps: Iterable[PlanStep], ctx: ExecutionContext, *,
                 on_enter: Callable[[], None] | None = None) -> Outcome:
    """Run `steps` in order inside `ctx.guard` (entered here; its exit stops the motors whatever happens).

    `on_enter` runs first inside the guard (a session hooks its watches to it there). A `SafetyStop` (a trip)
    ends the plan quietly; any other exception or interruption is returned in the `Outcome`, never lost."""
    guard = ctx.guard
    error: Exception | None = None
    interrupted: BaseException | None = None
    try:
        with guard:
            if on_enter is not None:
                on_enter()
            for step in steps:
                guard.check()
                step.execute(ctx)
    except SafetyStop:
        pass
    except Exception as exc:  # noqa: BLE001 (the guard has stopped the motors and recorded "exception: ...")
        error = exc
    except BaseException as exc:  # Ctrl-C and the like: the guard recorded it; the caller re-raises it
        interrupted = exc
    return Outcome(reason=guard.reason or "stopped", tripped_at_s=guard.tripped_at_s,
                   stop_times_s=guard.stop_times_s, stop_errors=guard.stop_errors, error=error,
                   interrupted=interrupted)
