"""The step kinds of a step campaign's run (`campaign.build_plan` lists them; `plan.execute_plan` runs them).

A run is `SetParams` (every ETC_ parameter set and read back, before the guard is entered: a refused
parameter is a preflight failure, not a stop), then, under the guard, `Arm` (with --arm), one
`HoldReference` per reference step (sent at the campaign's rate of board time until it has been held),
`Level` (the reference back to level, and the controller's event count checked) and `Disarm` (with --arm).
Each says what it does (`describe()`, the dry run's lines) and does it against a `CampaignContext`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

from benchtool.devices.board import BoardError, CommandRejected
from benchtool.devices.ports import BenchBoard
from benchtool.procedures.plan import ExecutionContext
from benchtool.procedures.safety import SafetyStop
from benchtool.procedures.step_board import (
    ControllerWatch,
    EchoWatch,
    ReferenceSender,
    event_check,
    set_and_verify,
)
from benchtool.protocols.board_contract import EVENT_MESSAGE
from benchtool.records.sidecar_schema import ReferenceStep, Sidecar

__all__ = ["Arm", "CampaignContext", "CampaignStep", "Disarm", "HoldReference", "Level", "SetParams"]

#: Board time between two references: more than the 1 ms of a time_boot_ms stamp, so no two share one.
MIN_GAP_S = 1.5e-3
#: How long (wall s) a hold waits for the board's ATTITUDE_TARGET echo of a new reference before timing the
#: hold from the first send instead.
ECHO_WAIT_S = 1.0


class RunProgress(Protocol):
    """Where a run is (a progress bar): board seconds into the run, the roll and its reference."""

    def update(self, t_s: float, roll_deg: float, ref_deg: float) -> None: ...


@dataclass
class CampaignContext(ExecutionContext):
    """One run under way: the board (every port), the reference sender and its echo watch, the campaign's
    rate and link timeout, the run's sidecar (`write()` puts it on disk), the progress bar and the guard's
    controller watch (told when the run disarms, which is then no stop); `t0` and
    `events0` are the board time and event count at the first hold (the run's reference time zero)."""

    board: BenchBoard
    send: ReferenceSender
    echo: EchoWatch
    rate_hz: float
    stall_s: float
    loop_hz: float
    sidecar: Sidecar
    write: Callable[[], None]
    progress: RunProgress
    controller: ControllerWatch | None = None
    t0: float | None = None
    events0: int = 0


@dataclass(frozen=True)
class SetParams:
    """Set every parameter of the run and read each back (`apply`: before the guard is entered)."""

    action: ClassVar[str] = "set_params"
    parameters: dict[str, float] = field(default_factory=dict)

    def describe(self) -> str:
        return f"set and read back {len(self.parameters)} parameters"

    def apply(self, board: BenchBoard) -> dict[str, float]:
        """Set and read back; raises `PreflightError` naming the parameter that did not take."""
        return set_and_verify(board, self.parameters)

    def execute(self, ctx: CampaignContext) -> None:
        ctx.sidecar["parameters_read_back"] = self.apply(ctx.board)


@dataclass(frozen=True)
class Arm:
    action: ClassVar[str] = "arm"

    def describe(self) -> str:
        return "arm"

    def execute(self, ctx: CampaignContext) -> None:
        # marked before the command: from here on every stop path disarms. Not under the guard's lock
        # (arming waits for the heartbeat to say so, and a trip meanwhile must not wait for it).
        ctx.sidecar["armed_by_runner"] = True
        ctx.write()
        try:
            ctx.board.arm()
        except CommandRejected as exc:  # DENIED, FAILED, no answer: the cause is the refusal itself
            ctx.guard.trip(str(exc))
            raise SafetyStop(str(exc)) from None
        ctx.sidecar["armed_board_time_s"] = ctx.board.board_time_s


@dataclass(frozen=True)
class HoldReference:
    """Hold this attitude reference for `hold_s` seconds of board time; `start_s` is its place in the run."""

    action: ClassVar[str] = "hold_reference"
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    hold_s: float
    start_s: float

    def describe(self) -> str:
        return (f"reference roll {self.roll_deg:+.1f} pitch {self.pitch_deg:+.1f} "
                f"yaw {self.yaw_deg:+.1f} deg from t = {self.start_s:.2f} s for {self.hold_s:.2f} s")

    def execute(self, ctx: CampaignContext) -> None:
        if ctx.t0 is None:
            ctx.t0 = ctx.board.board_time_s
            ctx.events0 = ctx.board.message_count(EVENT_MESSAGE)
        self._hold(ctx, ctx.t0)

    def _hold(self, ctx: CampaignContext, t_run0: float) -> None:
        """Send the reference at `ctx.rate_hz` of board time until it has been held for `hold_s`.

        The hold is timed from the moment the board's ATTITUDE_TARGET echo shows the new reference (so every
        step lasts `hold_s` on the board, whatever the link's latency), or from the first send when no echo
        comes within ECHO_WAIT_S of wall time (a board that does not echo)."""
        board, guard, send, echo, sidecar = ctx.board, ctx.guard, ctx.send, ctx.echo, ctx.sidecar
        start = board.board_time_s
        end = start + self.hold_s
        entry: ReferenceStep = {"roll_deg": self.roll_deg, "pitch_deg": self.pitch_deg,
                                "yaw_deg": self.yaw_deg, "hold_s": self.hold_s, "start_s": self.start_s,
                                "board_start_s": start, "echo_board_start_s": None}
        sidecar["reference"]["steps"].append(entry)
        period = 1.0 / ctx.rate_hz
        next_send = start
        last_sent = send.last_board_s  # the previous step's last reference counts too
        echo.expect(self.roll_deg, self.pitch_deg, start)
        echo_deadline: float | None = time.monotonic() + ECHO_WAIT_S
        sent_before = sidecar["references_sent"]
        while True:
            now = board.board_time_s
            if echo_deadline is not None:
                if echo.first_s is not None:
                    entry["echo_board_start_s"] = echo.first_s
                    end = echo.first_s + self.hold_s
                    echo_deadline = None
                elif time.monotonic() > echo_deadline:
                    echo_deadline = None  # no echo: the hold stays timed from the first send
            if now >= end and echo_deadline is None:
                break
            # never twice at one board time, to the 1 ms of a time_boot_ms stamp (no catch-up bursts)
            if now >= next_send and now >= last_sent + MIN_GAP_S:
                # stamped with `now`, which is before `end`: a send that goes out as board time passes the end
                # still belongs to this hold (board_end_s is read later), never to the next interval
                guard.command(send, self.roll_deg, self.pitch_deg, self.yaw_deg, now)
                sidecar["references_sent"] += 1
                last_sent = now
                next_send += period
                if next_send <= now - period:  # board time jumped (a loaded host): resume the rate from now
                    next_send = now + period
            self._watch(ctx, now - t_run0)
            try:
                # short waits: the loop comes back to the echo and to guard.check() while the link watch
                # decides
                board.wait_board_time(min(next_send, end), stall_timeout_s=min(0.2, ctx.stall_s))
            except BoardError:
                guard.check()
        entry["board_end_s"] = board.board_time_s
        entry["sent"] = sent_here = sidecar["references_sent"] - sent_before
        entry["rate_hz"] = round(sent_here / max(entry["board_end_s"] - start, 1e-9), 2)

    def _watch(self, ctx: CampaignContext, t_run_s: float) -> None:
        """The attitude and battery to the guard's limits, the roll to the progress bar."""
        att = ctx.board.attitude()
        volts, _ = ctx.board.battery()
        if att is not None:
            ctx.guard.update(roll_deg=math.degrees(att.roll_rad), pitch_deg=math.degrees(att.pitch_rad),
                             voltage_V=volts)
            ctx.progress.update(t_run_s, math.degrees(att.roll_rad), self.roll_deg)
        else:
            ctx.guard.update(voltage_V=volts)


@dataclass(frozen=True)
class Level:
    action: ClassVar[str] = "level"

    def describe(self) -> str:
        return "reference back to level"

    def execute(self, ctx: CampaignContext) -> None:
        board, guard = ctx.board, ctx.guard
        # after the last hold's end on the board's clock (its references are counted up to there), and never
        # in the millisecond of the last reference sent
        steps = ctx.sidecar["reference"]["steps"]
        after = max(ctx.send.last_board_s, steps[-1]["board_end_s"] if steps else -math.inf) + MIN_GAP_S
        try:
            board.wait_board_time(after, stall_timeout_s=ctx.stall_s)
        except BoardError:
            guard.check()
        guard.command(ctx.send, 0.0, 0.0, 0.0)
        if ctx.t0 is not None:  # over the reference steps, while the controller ran
            ctx.sidecar["events"] = event_check(board, ctx.events0, ctx.t0, ctx.loop_hz)


@dataclass(frozen=True)
class Disarm:
    action: ClassVar[str] = "disarm"

    def describe(self) -> str:
        return "disarm (motors to minimum)"

    def execute(self, ctx: CampaignContext) -> None:
        if ctx.controller is not None:
            ctx.controller.disarming = True  # from here the disarm is the run's end, not a stop
        ctx.board.disarm()


CampaignStep = SetParams | Arm | HoldReference | Level | Disarm
