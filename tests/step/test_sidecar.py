"""The per-run JSON sidecar: atomic write, checked read, finished-ness for --resume."""

from __future__ import annotations

import json

import pytest

from benchtool.provenance import SCHEMA_VERSION
from benchtool.records.sidecar import (
    SidecarError,
    is_finished,
    new_sidecar,
    read_sidecar,
    sidecar_path,
    write_sidecar,
)


def _sidecar(**kw):
    base = dict(campaign={"name": "c"}, run={"id": "r", "index": 1, "of": 1}, tlog="r.tlog")
    base.update(kw)
    return new_sidecar(**base)


def test_round_trip_and_provenance(tmp_path):
    path = sidecar_path(tmp_path / "d" / "r.tlog")
    assert path.name == "r.json"
    data = _sidecar(parameters_read_back={"ETC_ALPHA": 0.1})
    write_sidecar(path, data)
    back = read_sidecar(path)
    assert back == json.loads(json.dumps(data))
    assert back["provenance"]["schema"] == "benchtool/step-run"
    assert back["provenance"]["schema_version"] == SCHEMA_VERSION
    assert "pymavlink" in back["provenance"]["versions"]
    assert back["outcome"] == "running" and not is_finished(path)
    back["outcome"] = "completed"
    write_sidecar(path, back)
    assert is_finished(path)
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temporary file left behind


def test_finished_only_when_completed(tmp_path):
    for outcome in ("running", "aborted", "failed"):
        path = tmp_path / f"{outcome}.json"
        write_sidecar(path, _sidecar(outcome=outcome))
        assert not is_finished(path)
    assert not is_finished(tmp_path / "missing.json")
    (tmp_path / "garbage.json").write_text("{ not json")
    assert not is_finished(tmp_path / "garbage.json")


def test_bad_sidecars_name_the_field(tmp_path):
    with pytest.raises(SidecarError, match="outcome"):
        write_sidecar(tmp_path / "x.json", _sidecar(outcome="exploded"))
    path = tmp_path / "y.json"
    path.write_text(json.dumps({"provenance": {"schema": "benchtool/calibration", "schema_version": 1},
                                "campaign": {}, "run": {}, "outcome": "completed", "tlog": "y.tlog"}))
    with pytest.raises(SidecarError, match="provenance.schema"):
        read_sidecar(path)
    data = _sidecar()
    del data["tlog"]
    path.write_text(json.dumps(data))
    with pytest.raises(SidecarError, match="tlog: missing"):
        read_sidecar(path)
    data = _sidecar()
    data["provenance"]["schema_version"] = SCHEMA_VERSION + 1
    path.write_text(json.dumps(data))
    with pytest.raises(SidecarError, match="schema_version"):
        read_sidecar(path)
