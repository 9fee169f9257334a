"""`benchtool step`'s procedure (`run_campaign`) end to end on a SimBench: the board it would open over
MAVLink is the bench's, its guard watches on the bench's clock, and its wall-clock waits (the link watch,
the echo wait, the stop confirmation) run on the bench's clock too."""

from __future__ import annotations

import dataclasses
import functools
import types
from pathlib import Path
from typing import Any

import pytest

from benchtool.procedures import bench_session, campaign_steps, step_board, step_campaign
from benchtool.procedures.campaign import ReferenceStep, load_campaign
from benchtool.simboard import SimBench, SimGuard

#: a short version of Table 5.2's reference: level, -45 deg, +45 deg, level
SHORT_REFERENCE = (ReferenceStep(0.0, 0.0, 0.0, 0.5), ReferenceStep(-45.0, 0.0, 0.0, 2.0),
                   ReferenceStep(45.0, 0.0, 0.0, 2.0), ReferenceStep(0.0, 0.0, 0.0, 1.0))


def short_campaign(runs: int = 1, **safety: Any):
    camp = load_campaign("table5_2")
    return dataclasses.replace(
        camp, runs=camp.runs[:runs], reference=dataclasses.replace(camp.reference, steps=SHORT_REFERENCE),
        safety=dataclasses.replace(camp.safety, **safety))


def run_sim_campaign(monkeypatch: pytest.MonkeyPatch, bench: SimBench, campaign: Any, out: Path,
                     **kw: Any) -> dict[str, Any]:
    board = bench.board

    def open_board(url: str, *, signing_key: bytes | None = None, tlog_path: Any = None) -> Any:
        board.tlog_path = tlog_path
        return board

    clock = types.SimpleNamespace(monotonic=bench.monotonic, sleep=bench.sleep)
    monkeypatch.setattr(step_campaign, "MavlinkBoard", open_board)
    monkeypatch.setattr(step_campaign, "SafetyGuard", functools.partial(SimGuard, bench))
    monkeypatch.setattr(step_campaign, "time", clock)
    monkeypatch.setattr(step_board, "time", clock)
    monkeypatch.setattr(campaign_steps, "time", clock)
    monkeypatch.setattr(bench_session, "time", clock)
    return step_campaign.run_campaign(board.url, campaign, out, arm=kw.pop("arm", True), **kw)
