"""The sidecars the step runner writes keep to the `Sidecar` type (benchtool.records.sidecar_schema): every
key written is declared (and so documented in docs/step.md), every required one there, on a completed run and
on a stopped one."""

from __future__ import annotations

import json
from pathlib import Path

from step_harness import run_sim_campaign, short_campaign

from benchtool.records.schema import problems
from benchtool.records.sidecar_schema import Sidecar
from benchtool.simboard import SimBench


def _sidecar(summary):
    return json.loads(Path(summary["runs"][0]["sidecar"]).read_text(encoding="utf-8"))


def test_a_completed_run_and_a_limit_stop_write_only_declared_fields(monkeypatch, tmp_path):
    done = _sidecar(run_sim_campaign(monkeypatch, SimBench(seed=1), short_campaign(), tmp_path / "a"))
    assert done["outcome"] == "completed" and "events" in done
    assert problems(Sidecar, done) == []
    stopped = _sidecar(run_sim_campaign(monkeypatch, SimBench(seed=1), short_campaign(angle_limit_deg=30.0),
                                        tmp_path / "b"))
    assert stopped["outcome"] == "aborted" and "motors_min_confirmed" in stopped["stop"]
    assert problems(Sidecar, stopped) == []


def test_the_check_sees_an_undeclared_and_a_missing_field():
    found = problems(Sidecar, {"provenance": {}, "run": {"index": 1, "extra": 2}, "outcome": "running",
                               "tlog": "a.tlog", "surprise": 1})
    assert "surprise: not in Sidecar" in found and "campaign: missing" in found
    assert "run.extra: not in RunRef" in found and "provenance.schema: missing" in found
