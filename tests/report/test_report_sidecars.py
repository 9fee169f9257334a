"""Sidecars read tolerantly, and the rule label of a Table 5.2 row from parameters or the sidecar."""

from __future__ import annotations

import json

import pytest

from benchtool.protocols.board_contract import RuleCode
from benchtool.records.sidecar import new_sidecar, write_sidecar
from benchtool.report.build import rule_label
from benchtool.report.sidecars import load_sidecar, sidecar_summary


def test_the_runners_sidecar_is_summarised(tmp_path):
    data = new_sidecar(
        campaign={"name": "table5_2"},
        run={"index": 3, "of": 6, "id": "3.17-0.1", "rule": "3.17", "rule_code": 3, "repeat": 1},
        parameters_requested={"ETC_RULE": 3, "ETC_ALPHA": 0.1},
        parameters_read_back={"ETC_RULE": 3.0, "ETC_ALPHA": 0.10000000149},
        files=[{"role": "calibration", "path": "c.json", "sha256": "ab" * 32, "values": {}}],
        tlog="3.17-0.1.tlog",
    )
    write_sidecar(tmp_path / "3.17-0.1.json", data)
    side, warn = load_sidecar(tmp_path / "3.17-0.1.tlog")
    assert warn is None
    s = sidecar_summary(side)
    assert s["campaign"] == "table5_2" and s["run_id"] == "3.17-0.1" and s["index"] == 3
    assert s["parameters_source"] == "read back" and s["parameters"]["ETC_ALPHA"] == pytest.approx(0.1)
    assert s["files"][0]["role"] == "calibration" and s["outcome"] == "running"


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", "\udcff".encode("utf-8", "surrogateescape")])
def test_bad_sidecars_are_warnings(tmp_path, text):
    p = tmp_path / "r.json"
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    side, warn = load_sidecar(tmp_path / "r.tlog")
    assert side is None and "ignored" in warn


def test_missing_keys_are_fine(tmp_path):
    (tmp_path / "r.json").write_text(
        json.dumps({"run": "not a dict", "parameters_requested": {"ETC_RULE": 4}})
    )
    side, _ = load_sidecar(tmp_path / "r.tlog")
    s = sidecar_summary(side)
    assert s["parameters"] == {"ETC_RULE": 4} and s["parameters_source"] == "requested"
    assert load_sidecar(tmp_path / "none.tlog") == (None, None)


def test_rule_labels_as_table_5_2():
    assert rule_label({"ETC_RULE": 3.0, "ETC_ALPHA": 0.01}, {}) == ("(3.17)", "alpha = 0.01")
    assert rule_label({"ETC_RULE": 4.0, "ETC_DELTA_E": 0.1}, {}) == ("(3.18)", "delta_e = 0.1")
    assert rule_label({"ETC_RULE": 0.0}, {}) == ("Baseline (periodic)", "")
    assert rule_label({"ETC_RULE": 2.0}, {}) == ("(3.12)", "")
    # no parameters in the log: the sidecar's rule name and parameters
    assert rule_label({}, {"rule": "3.18-relative", "parameters": {"ETC_DELTA_E": 0.05}}) == (
        "(3.18) relative",
        "delta_e = 0.05",
    )
    assert rule_label({}, {})[0].startswith("unknown")
    assert rule_label({"ETC_RULE": float(int(RuleCode.DIRECT)), "ETC_ALPHA": 0.5}, {}) == (
        "(3.8)",
        "alpha = 0.5",
    )
