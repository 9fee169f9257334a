"""The thrust sweep as `benchtool calibrate` runs it (session, guard, watches, limits, raw.csv), simulated
(a module of its own, not conftest.py: two conftest modules in one run shadow each other by name)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchtool.procedures.bench_session import BoardSession
from benchtool.procedures.thrust_sweep import (
    SWEEP_STREAM_RATES,
    SettleSpec,
    SweepConfig,
    SweepStep,
    run_sweep,
)
from benchtool.records.rawcsv import RawCsv, RawCsvWriter, read_rawcsv
from benchtool.simboard import SimBench, SimGuard


@dataclass
class SweepRun:
    bench: SimBench
    guard: SimGuard
    result: dict[str, Any]
    error: str | None
    raw: RawCsv
    #: (board time, plant motor outputs) right after each stop the guard ran: what the board drove then
    at_stops: list[tuple[float, list[int]]] = field(default_factory=list)


def run_sim_sweep(bench: SimBench, plan: list[SweepStep], tmp_path: Path, *, limits: tuple[str, ...] = (),
                  heartbeat_limit_s: float = 2.0, progress: Any = None,
                  settle: SettleSpec | None = None, config: SweepConfig | None = None,
                  scale_silence_s: float = 1.0) -> SweepRun:
    board, scale = bench.board, bench.scale
    session = BoardSession(board, heartbeat_timeout_s=5.0)
    session.open()
    session.change_streams(SWEEP_STREAM_RATES)
    scale.start()
    writer = RawCsvWriter(tmp_path / "raw.csv", {"bench": "sim"})
    at_stops: list[tuple[float, list[int]]] = []

    def note_outputs() -> None:
        at_stops.append((board.board_time_s, bench.plant.outputs[:4]))

    guard = SimGuard(bench, [board.stop_motors, note_outputs], clock=lambda: board.board_time_s)
    guard.watch("heartbeat", lambda: max(board.heartbeat_age_s, board.heartbeat_age_wall_s),
                heartbeat_limit_s)
    guard.watch("scale", scale.age_s, scale_silence_s)
    guard.add_limits(limits)
    result, outcome = run_sweep(board, scale, plan, writer, guard, settle or SettleSpec(),
                                config or SweepConfig(), progress=progress)
    # as calibrate does: an exception is the run's error (the guard has stopped the motors, kept the reason)
    error = f"{type(outcome.error).__name__}: {outcome.error}" if outcome.error is not None else None
    if outcome.interrupted is not None:
        raise outcome.interrupted
    session.close()
    writer.stop({"reason": guard.reason, "t_s": guard.tripped_at_s})
    writer.close()
    return SweepRun(bench, guard, result, error, read_rawcsv(tmp_path / "raw.csv"), at_stops)
