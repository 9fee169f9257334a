"""Corrupted and truncated copies of a log: the report's analysis gives a result or a one-line input error."""

from __future__ import annotations

import numpy as np
from synth_logs import write_step_tlog

from benchtool.report.build import ReportInputError, analyse_log


def test_corrupted_copies_never_raise_anything_else(tmp_path):
    raw = write_step_tlog(tmp_path / "good.tlog", duration_s=6.0, seed=9).path.read_bytes()
    rng = np.random.default_rng(0)
    outcomes = {"ok": 0, "input-error": 0}
    for i in range(24):
        b = np.frombuffer(raw, dtype=np.uint8).copy()
        if i % 3 == 0:  # flipped bytes
            b[rng.integers(0, len(b), 200)] = rng.integers(0, 256, 200, dtype=np.uint8)
        elif i % 3 == 1:  # truncated anywhere
            b = b[: rng.integers(0, len(b))]
        else:  # a run of garbage
            s = int(rng.integers(0, len(b)))
            e = min(len(b), s + int(rng.integers(1, 5000)))
            b[s:e] = rng.integers(0, 256, e - s, dtype=np.uint8)
        path = tmp_path / f"bad{i}.tlog"
        path.write_bytes(b.tobytes())
        try:
            a = analyse_log(path, 5.0)
        except ReportInputError as exc:
            assert str(exc).count("\n") == 0
            outcomes["input-error"] += 1
            continue
        outcomes["ok"] += 1
        tr = a.triggers
        if tr.updates is not None and tr.baseline_samples:
            assert 0 <= tr.updates <= tr.baseline_samples
    assert outcomes["ok"] > 0
