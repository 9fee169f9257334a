"""`benchtool export` and records.export: one file per type, exact values, bad arguments exit 2."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from records_ref import compare_rows, pymavlink_dataflash, pymavlink_tlog

from benchtool.cli.export import main
from benchtool.records import ExportError, export, read_log


def test_csv_of_every_real_type_reads_back_as_dfreader(real_bin, tmp_path):
    assert main([str(real_bin), "--out", str(tmp_path), "--format", "csv"]) == 0
    ref = pymavlink_dataflash(real_bin)
    for mtype, rows in ref.items():
        frame = pd.read_csv(tmp_path / f"{mtype}.csv", keep_default_na=False,
                            na_values={"timestamp": [""]})
        assert compare_rows(frame, rows) == [], mtype
    manifest = json.loads((tmp_path / "export.json").read_text())
    assert manifest["schema"] == "benchtool/export" and manifest["counts"]["ATT"] == len(ref["ATT"])
    assert manifest["units"]["ATT"]["timestamp"] == "s" and manifest["stats"]["truncated"] == 1


def test_tlog_csv_json_parquet_feather_agree(all_types_tlog, tmp_path, capsys):
    types = "ATTITUDE,SERVO_OUTPUT_RAW,DEBUG_FLOAT_ARRAY,PARAM_VALUE"
    for fmt in ("csv", "json", "parquet", "feather"):
        assert main([str(all_types_tlog), "--types", types, "--format", fmt, "--out", str(tmp_path / fmt),
                     "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["counts"]["ATTITUDE"] > 0 and len(out["files"]) == 4
    ref = pymavlink_tlog(all_types_tlog)
    for mtype in types.split(","):
        csv = pd.read_csv(tmp_path / "csv" / f"{mtype}.csv", keep_default_na=False)
        blob = json.loads((tmp_path / "json" / f"{mtype}.json").read_text())
        from_json = pd.DataFrame(blob["rows"], columns=blob["columns"])
        parquet = pd.read_parquet(tmp_path / "parquet" / f"{mtype}.parquet")
        feather = pd.read_feather(tmp_path / "feather" / f"{mtype}.feather")
        import pyarrow.ipc

        with pyarrow.ipc.open_file(tmp_path / "feather" / f"{mtype}.feather") as ipc:
            meta = json.loads(ipc.schema.metadata[b"benchtool"])
        assert meta["type"] == mtype and meta["units"]["timestamp"] == "s"
        for frame in (csv, from_json, parquet, feather):
            assert compare_rows(frame, ref[mtype]) == [], mtype
        assert blob["units"]["timestamp"] == "s" and blob["provenance"]["schema"] == "benchtool/export"


def test_library_export_patterns_and_absent_known_type(real_bin, tmp_path):
    log = read_log(real_bin)
    files = export(log, ["NKF*", "ATT"], "csv", tmp_path)
    assert [p.name for p in files][:2] == ["NKF1.csv", "NKF2.csv"] and files[-1].name == "ATT.csv"
    with pytest.raises(ExportError, match="unknown message type 'NOPE'"):
        export(log, ["NOPE"], "csv", tmp_path)
    with pytest.raises(ExportError, match="unknown format"):
        export(log, ["ATT"], "xml", tmp_path)


def test_absent_dialect_type_gives_an_empty_file_with_its_columns(all_types_tlog, tmp_path):
    log = read_log(all_types_tlog, types=["ATTITUDE"])
    log.messages.pop("ATTITUDE")
    (path,) = export(log, ["ATTITUDE"], "csv", tmp_path)
    assert pd.read_csv(path).columns.tolist()[:3] == ["timestamp", "time_boot_ms", "roll"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["{log}", "--types", "NOPE", "--out", "{out}"], "unknown message type 'NOPE'"),
        (["{log}", "--format", "xml", "--out", "{out}"], "unknown format 'xml'"),
        (["{missing}", "--out", "{out}"], "no such file"),
        (["{dir}", "--out", "{out}"], "is a directory"),
        (["{empty}", "--out", "{out}"], "is empty"),
        (["{log}"], "--out"),
    ],
)
def test_bad_arguments_one_line_exit_2(args, message, real_bin, tmp_path, capsys):
    (tmp_path / "empty.bin").write_bytes(b"")
    values = {"log": real_bin, "out": tmp_path / "o", "missing": tmp_path / "nope.tlog", "dir": tmp_path,
              "empty": tmp_path / "empty.bin"}
    argv = [a.format(**values) for a in args]
    with pytest.raises(SystemExit) if args == ["{log}"] else _nothing() as exc:
        rc = main(argv)
    rc = exc.value.code if args == ["{log}"] else rc
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def test_noise_file_says_no_messages(tmp_path, capsys):
    path = tmp_path / "noise.tlog"
    path.write_bytes(bytes(range(256)) * 10)
    assert main([str(path), "--out", str(tmp_path / "o")]) == 2
    assert "no MAVLink or DataFlash messages" in capsys.readouterr().err


def test_benchtool_raw_csv_dispatches_to_rawcsv(tmp_path):
    from benchtool.records.rawcsv import RawCsvWriter

    path = tmp_path / "raw.csv"
    writer = RawCsvWriter(path, {"board": "sim"})
    for i in range(4):
        writer.row(t_s=0.5 * i, sweep=0, direction="up", step=i, pwm_us=1100 + 10 * i, raw=1.0, raw_unit="g",
                   thrust_N=0.25 * i, voltage_V=22.0, current_A=1.0, settled=1, phase="step")
    writer.stop({"reason": "completed"})
    writer.close()
    log = read_log(path)
    assert log.kind == "csv" and log.get("RAW")["timestamp"].tolist() == [0.0, 0.5, 1.0, 1.5]
    assert log.units["RAW"]["thrust_N"] == "N" and "raw_unit" not in log.units["RAW"]
    (out,) = export(log, None, "csv", tmp_path / "o")
    assert pd.read_csv(out)["thrust_N"].tolist() == [0.0, 0.25, 0.5, 0.75]
