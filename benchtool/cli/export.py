"""`benchtool export LOG --types A,B --format csv|parquet|feather|json --out DIR [--json]`."""

from __future__ import annotations

import os
import sys

from benchtool.cli.common import UsageError, make_parser, print_json, run_verb


def main(argv: list[str] | None = None) -> int:
    parser = make_parser("export", "export message types of a tlog, DataFlash or PX4 ULog, one file per type")
    parser.add_argument("log", help="a .tlog, a DataFlash .bin, a PX4 .ulg or a benchtool CSV")
    parser.add_argument(
        "--types", default=None,
        help="comma-separated message types (ATTITUDE,RCOU; patterns like 'ATT*'); default all present",
    )
    parser.add_argument("--format", default="csv",
                        help="csv (default), parquet or feather (typed columns, the fastest), or json")
    parser.add_argument("--out", required=True, help="output folder (created)")
    parser.add_argument("--json", action="store_true", help="print one JSON object describing the export")
    args = parser.parse_args(argv)

    def body() -> int:
        # no linear algebra here: spare the start-up of BLAS threads (read when numpy loads)
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        from benchtool.records.export import FORMATS, ExportError, export
        from benchtool.records.logdata import LogReadError, read_log

        if args.format not in FORMATS:
            raise UsageError(f"unknown format {args.format!r} (choose from {', '.join(FORMATS)})")
        types = [t.strip() for t in args.types.split(",") if t.strip()] if args.types else None
        # plain names: decode only those (patterns need every type); numpy columns, no pandas
        wanted = None if types is None or any(ch in t for t in types for ch in "*?[") else types
        try:
            log = read_log(args.log, types=wanted, frames=False)
        except IsADirectoryError:
            raise UsageError(f"{args.log} is a directory, not a log") from None
        except PermissionError:
            raise UsageError(f"cannot read {args.log}: permission denied") from None
        except LogReadError as exc:
            raise UsageError(str(exc)) from None
        if log.stats.packets == 0:
            raise UsageError(f"no MAVLink or DataFlash messages found in {args.log}")
        try:
            files = export(log, types, args.format, args.out)
        except ExportError as exc:
            raise UsageError(str(exc)) from None
        counts = {p.stem: log.counts().get(p.stem, 0) for p in files}
        if args.json:
            print_json({"log": args.log, "kind": log.kind, "format": args.format, "out": args.out,
                        "files": [str(p) for p in files], "counts": counts, "stats": log.stats.as_dict()})
        else:
            for path in files:
                print(path)
            s = log.stats
            tail = ", truncated at the end" if s.truncated else ""
            print(f"{log.kind}: {s.packets} messages, {s.bad_crc} bad checksums, "
                  f"{s.skipped_bytes} bytes skipped{tail}", file=sys.stderr)
        return 0

    return run_verb("export", body)
