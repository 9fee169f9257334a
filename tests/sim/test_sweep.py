"""benchtool sweep: the grid, the per-point statistics, resuming, the fronts, the campaign, Dask."""

import json

import numpy as np
import pytest

from benchtool.cli.sweep import main
from benchtool.procedures.campaign import build_plan, load_campaign
from benchtool.sim import pareto
from benchtool.sim.chunks import StreamingStats, chunk_tasks, run_chunk
from benchtool.sim.scenarios import RunSpec
from benchtool.sim.sweep import RuleGrid, build_points, parse_values, point_id, points_table, run_sweep

SMALL = ["--scenario", "stand-step", "--duration", "2", "--runs", "6", "--scheduler", "none"]


def test_parse_values():
    assert parse_values("0.1:0.3:3") == [0.1, 0.2, 0.3]
    assert parse_values("log:0.01:1:3") == [0.01, 0.1, 1.0]
    assert parse_values("0.3,0.1, 0.2") == [0.1, 0.2, 0.3]
    for bad in ("a:b:c", "0.1:0.2", "log:0:1:3", "1:2:0", ""):
        with pytest.raises(ValueError):
            parse_values(bad)


def test_grid_adds_the_thesis_choice_and_the_baseline():
    base = RunSpec("stand-step", runs=4).resolved()
    pts = build_points(base, [RuleGrid("3.17", (0.2, 0.3)), RuleGrid("3.12")], [50.0, 100.0])
    by_rate = {r: [(p.rule, p.alpha) for p in pts if p.rate_hz == r] for r in (50.0, 100.0)}
    assert by_rate[50.0] == [("3.12", 0.1), ("3.17", 0.1), ("3.17", 0.2), ("3.17", 0.3), ("periodic", 0.1)]
    assert len({point_id(p) for p in pts}) == len(pts) == 10


def test_sweep_json_tables_resume_and_campaign(tmp_path, capsys):
    out = tmp_path / "sw"
    args = [*SMALL, "--rule", "3.17", "--alpha", "0.2,0.4", "--rule", "3.18", "--delta-e", "0.05",
            "--out", str(out), "--suggest-campaign", "2", "--json"]
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["computed"] == 6 and res["reused"] == 0
    keys = {"rule", "rate_hz", "runs", "updates_mean", "update_share_mean", "settling_time_s_mean",
            "settling_time_s_p95", "settled_share"}
    for p in res["points"]:
        assert keys <= set(p)
        assert ("alpha" in p) and ("delta_e" in p)
        assert p["runs"] == 6 and 0 < p["update_share_mean"] <= 1
    thesis = [p for p in res["points"] if p["thesis_choice"]]
    assert sorted((p["rule"], p["alpha"] or p["delta_e"]) for p in thesis) == [("3.17", 0.1), ("3.18", 0.1)]
    assert {f["scope"] for f in res["pareto"]} == {"all", "periodic", "3.17", "3.18"}
    for name in ("points.csv", "runs.csv", "pareto.csv", "pareto.png", "update_share.png", "sweep.json"):
        assert (out / name).is_file()
    assert (out / "points.csv").read_text().startswith("# schema: ")
    # one periodic run and a point's re-run with simulate give the stored numbers
    point = next(p for p in res["points"] if p["rule"] == "3.17" and p["alpha"] == 0.2)
    from benchtool.cli.simulate import main as simulate

    cmd = point["simulate_command"].split()[2:] + ["--json"]
    assert simulate(cmd) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["stats"]["updates"]["mean"] == pytest.approx(point["updates_mean"], rel=1e-12)
    assert again["stats"]["settling_time_s"]["p95"] == point["settling_time_s_p95"]
    # resume: nothing recomputed; a new value computes one point only
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 0
    args[args.index("0.2,0.4")] = "0.2,0.3,0.4"
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 1
    # the campaign runs as is (dry) and carries the predictions
    plan = build_plan(load_campaign(out / "campaign.toml"))
    assert plan.runs[0].rule == "periodic" and plan.runs[0].predicted["updates_mean"] == 100
    assert all(r.predicted.get("updates_mean") for r in plan.runs) and len(plan.runs) <= 3


def test_fronts_are_non_dominated():
    rows = [
        {"point_id": str(i), "rule": "r", "parameter": "", "rate_hz": 50.0, "updates_mean": u,
         "settling_time_s_mean": s, "iae_deg_s_mean": s, "settled_share": 1.0, "thesis_choice": False}
        for i, (u, s) in enumerate([(10, 3.0), (20, 2.0), (25, 2.5), (30, 1.0), (40, 1.0)])
    ]
    assert [p["point_id"] for p in pareto.front(rows, "settling")] == ["0", "1", "3"]
    rows[0]["settled_share"] = 0.9
    assert [p["point_id"] for p in pareto.front(rows, "settling")] == ["1", "3"]
    assert [p["point_id"] for p in pareto.front(rows, "iae")] == ["0", "1", "3"]


def test_sweep_usage_errors(tmp_path, capsys):
    out = ["--out", str(tmp_path / "x")]
    for args, word in (
        ([*SMALL, *out], "--rule"),
        ([*SMALL, *out, "--rule", "3.17"], "--alpha"),
        ([*SMALL, *out, "--rule", "3.12", "--alpha", "0.1"], "alpha"),
        ([*SMALL, *out, "--rule", "3.17", "--alpha", "0.1:2:3"], "--alpha"),
        ([*SMALL, *out, "--rule", "nope"], "unknown rule"),
        ([*SMALL, "--rule", "3.12"], "--out"),
        ([*SMALL, *out, "--rule", "3.12", "--scheduler", "http://x"], "--scheduler"),
        ([*SMALL, *out, "--rule", "3.12", "--rate", "0"], "--rate"),
        (["--scenario", "table3.2", *out, "--rule", "3.12", "--suggest-campaign", "2"], "stand-step"),
    ):
        assert main(args) == 2, args
        assert word in capsys.readouterr().err, args


@pytest.mark.slow
def test_two_worker_local_cluster_gives_the_single_process_numbers(tmp_path):
    distributed = pytest.importorskip("distributed")
    from benchtool.sim.sweep_dask import dask_map

    base = RunSpec("stand-step", runs=9, duration_s=1.0).resolved()
    pts = build_points(base, [RuleGrid("3.18", (0.05,))], [50.0])
    alone, _ = run_sweep(pts, tmp_path / "one")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster) as client:
        # several chunks per point, so the two workers share a point and finish in any order
        spread, computed = run_sweep(pts, tmp_path / "two", map_fn=dask_map(client), workers=2,
                                     chunk_size=2)
    assert len(computed) == len(pts)
    assert points_table(pts, alone) == points_table(pts, spread)
    for pid in alone:
        for k, v in alone[pid].items():
            np.testing.assert_array_equal(v, spread[pid][k])


def test_chunk_results_do_not_depend_on_the_order_they_arrive():
    spec = RunSpec("stand-step", "3.18", runs=7, duration_s=1.0).resolved()
    chunks = [run_chunk(spec, a, J, 0) for a, J, _ in chunk_tasks(spec, 3)]
    forward, backward = StreamingStats(), StreamingStats()
    forward.add({k: np.concatenate([c.metrics[k] for c in chunks]) for k in chunks[0].metrics})
    for c in sorted(chunks, key=lambda c: c.start):
        backward.add(c.metrics)
    assert forward.result()["updates"]["p95"] == backward.result()["updates"]["p95"]


def test_report_shows_a_campaign_runs_prediction():
    from benchtool.report import render
    from benchtool.report.sidecars import sidecar_summary

    side = sidecar_summary({"run": {"id": "3.17-0.5", "rule": "3.17",
                                    "predicted": {"updates_mean": 89.5, "settling_time_s_mean": 1.44,
                                                  "bad": "x"}}})
    assert side["predicted"] == {"updates_mean": 89.5, "settling_time_s_mean": 1.44}
    row = {"run": "3.17-0.5", "rule": "3.17", "parameters": "alpha=0.5", "updates": 95, "updates_pct": 38.0,
           "settling_time_s": 1.5, "overshoot_pct": 12.0, "source": "events", "outcome": "completed",
           "sidecar_parameters": {}, "predicted_updates": 89.5, "predicted_settling_time_s": 1.44}
    cells = render._campaign_rows({"campaign": [row]})[0]
    assert "predicted 90" in cells[3] and "predicted 1.44" in cells[4]


def test_points_packed_into_one_batch_give_their_own_numbers(tmp_path):
    """Several values of one rule in one batch (one value per run) change no run's numbers."""
    base = RunSpec("stand-step", runs=5, duration_s=1.0).resolved()
    pts = build_points(base, [RuleGrid("3.17", (0.2, 0.4)), RuleGrid("3.18", (0.05, 0.2))], [50.0])
    packed, _ = run_sweep(pts, tmp_path / "packed")  # 5 runs a point: every rule's values in one chunk
    alone, _ = run_sweep(pts, tmp_path / "alone", chunk_size=5)  # one point a chunk
    for pid in alone:
        for k, v in alone[pid].items():
            np.testing.assert_array_equal(v, packed[pid][k])
