import json
import subprocess
import sys

import pytest

from benchtool.cli.simulate import main
from benchtool.sim.report import read_timeseries_csv, simulation_report

KEYS = (
    "updates",
    "samples",
    "update_ratio",
    "settling_time_s",
    "max_vdot",
    "final_phi_deg",
    "final_theta_deg",
)


def test_json_keys(capsys):
    assert main(["--rule", "3.18", "--rate", "100", "--duration", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for k in KEYS:
        assert k in out
    assert isinstance(out["updates"], int) and out["samples"] == 100
    assert out["update_ratio"] == pytest.approx(out["updates"] / 100)


def test_runs_give_per_run_lists_and_stats(capsys):
    assert main(["--rule", "3.12", "--duration", "0.5", "--runs", "3", "--seed", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["per_run"]["updates"]) == 3 and out["per_run"]["updates"][0] == out["updates"]
    assert out["stats"]["updates"]["min"] <= out["stats"]["updates"]["mean"] <= out["stats"]["updates"]["max"]


def test_out_writes_figure_and_csv_with_provenance(tmp_path, capsys):
    assert (
        main(["--scenario", "stand-step", "--rule", "3.17", "--duration", "1", "--out", str(tmp_path)]) == 0
    )
    assert "updates" in capsys.readouterr().out
    csv = next(tmp_path.glob("*.csv"))
    frame, header = read_timeseries_csv(csv)
    assert header["schema"] == "benchtool/simulation" and header["spec"]["rule"] == "3.17"
    assert header["params"]["r_phi"] == 0.5 and len(frame) == 50
    assert next(tmp_path.glob("*.png")).stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv,word",
    [
        (["--rule", "3.99"], "rule"),
        (["--scenario", "moon"], "scenario"),
        (["--alpha", "0"], "alpha"),
        (["--alpha", "1.5"], "alpha"),
        (["--rate", "0"], "rate"),
        (["--rate", "-100"], "rate"),
        (["--variant", "x"], "variant"),
        (["--runs", "0"], "runs"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, word, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and word in err


def test_bad_input_through_the_console_script():
    proc = subprocess.run(
        [sys.executable, "-m", "benchtool", "simulate", "--rule", "nope"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and "nope" in proc.stderr


def test_simulation_report_fast(tmp_path):
    res = simulation_report(tmp_path, fast=True)
    for name in ("fig3_1", "fig3_2", "fig3_3", "fig3_4", "fig3_5"):
        assert (tmp_path / f"{name}.png").is_file() and (tmp_path / f"{name}.csv").is_file()
    assert (tmp_path / "table-3-2.md").is_file() and (tmp_path / "summary.json").is_file()
    rows = {(r["rate_hz"], r["rule"]): r for r in res["table"]}
    assert rows[(100, "periodic")]["thesis"] == 250 and rows[(100, "3.12")]["printed"] == 204
    assert res["figures"]["fig3_3"]["summary"]["updates"] == rows[(100, "3.12")]["corrected"]
