"""The fit's result keeps to its types (benchtool.analysis.fit_result): every key fit_thrust returns and
`benchtool fit --json` prints is declared (so documented in docs/fit.md), every required one there."""

from __future__ import annotations

import json

import pytest
from test_fit import GRID, synth

from benchtool.analysis.fit_result import FitResult, FitSummary, fit_summary
from benchtool.analysis.thrust_fit import FitOptions, fit_thrust
from benchtool.analysis.thrust_input import load
from benchtool.cli import fit as fit_cli
from benchtool.records.schema import problems


def test_a_synthetic_fit_keeps_to_the_types():
    r = fit_thrust([synth(GRID, r=0.08), synth(GRID, v0=11.6, seed=2)],
                   FitOptions(window=(100, 600), battery_bins=2))
    assert len(r["levels"]) == 2 and r["c_T_vs_voltage"] is not None
    assert problems(FitResult, r) == []
    summary = fit_summary(r)
    assert problems(FitSummary, summary) == []
    assert summary["plateaus"] == len(r["plateaus"]) and summary["ramp"] is None


@pytest.mark.parametrize("name,fmt,args", [("xNova-SR-steps.csv", "tyto", ["--window", "100:600"]),
                                           ("xNova-SR-ramp.csv", "tyto", ["--affine"])])
def test_the_real_fits_keep_to_the_types(realdata, capsys, tmp_path, name, fmt, args):
    r = fit_thrust(load(realdata / name, fmt), FitOptions(window=(100, 600) if "--window" in args else None,
                                                          through_origin="--affine" not in args))
    assert problems(FitResult, r) == []
    assert ("ramp" in r) == (name == "xNova-SR-ramp.csv")
    assert fit_cli.main([str(realdata / name), "--format", fmt, *args, "--json", "--out", str(tmp_path),
                         "--no-plots"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert problems(FitSummary, printed) == [] and printed["out"] == str(tmp_path)
    calibration = json.loads((tmp_path / "calibration.json").read_text(encoding="utf-8"))
    body = {k: v for k, v in calibration.items() if k in FitResult.__annotations__}
    assert problems(FitResult, body) == []
