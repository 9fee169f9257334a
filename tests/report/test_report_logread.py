"""pymavlink's reference decoding and the report's reader (records.read_log) give the same frames."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink_reference import read_with_pymavlink
from synth_logs import write_step_tlog

from benchtool.report.logread import load_log


def test_adapter_matches_the_fast_reader(tmp_path):
    truth = write_step_tlog(tmp_path / "r.tlog", duration_s=3.0, steps=((1.0, -45.0),), seed=2)
    slow = read_with_pymavlink(truth.path)
    fast = load_log(truth.path)
    assert slow.params == pytest.approx(fast.params)
    for mtype, cols in (("ATTITUDE", ["timestamp", "time_boot_ms", "roll"]),
                        ("ATTITUDE_TARGET", ["q[0]", "q[1]"]),
                        ("DEBUG_FLOAT_ARRAY", ["time_usec", "data[0]", "data[2]", "data[4]"]),
                        ("SERVO_OUTPUT_RAW", ["servo1_raw"])):
        a, b = slow.get(mtype), fast.get(mtype)
        assert len(a) == len(b) == len(truth.updated)
        for c in cols:
            np.testing.assert_allclose(a[c].to_numpy(float), b[c].to_numpy(float), rtol=0, atol=1e-6)
    assert list(slow.get("DEBUG_FLOAT_ARRAY")["name"].unique()) == ["ETC"]
