"""120 randomly corrupted and truncated copies (seeded) of the real .bin and of a generated tlog: the
readers never raise, and every message pymavlink also decodes from the same bytes at the same offset
has pymavlink's values."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from records_ref import corrupt, expand, make_tlog, pymavlink_dataflash_at, pymavlink_tlog_at, same

from benchtool.records import read_dataflash, read_tlog

COPIES = 60  # of each log, 120 corrupted copies in all (100 each cost about 30 s of the suite)


def _ours_at(log) -> dict:
    out = {}
    for mtype, frame in log.messages.items():
        for offset, row in zip(log.meta["offsets"][mtype].tolist(), frame.to_dict("records")):
            out[(mtype, offset)] = row
    return out


def _check(reader, reference, base: bytes, suffix: str, tmp_path, seed: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(seed)
    seen = matched = ref_failed = 0
    path = tmp_path / f"copy{suffix}"
    for _ in range(COPIES):
        data = corrupt(base, rng)
        path.write_bytes(data)
        log = reader(path)  # must not raise
        s = log.stats
        assert s.packets == sum(len(f) for f in log.messages.values())
        assert 0 <= s.skipped_bytes <= len(data)
        # reading a few types (tlog: only their checksums verified) returns those types unchanged
        few = [t for t in ("ATTITUDE", "SERVO_OUTPUT_RAW", "ATT", "RCOU") if t in log.messages]
        part = reader(path, types=few)
        assert set(part.messages) == set(few)
        for t in few:
            assert part.get(t).equals(log.get(t)), t
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                ref = reference(path)
        except Exception:  # pymavlink itself gives up on some copies (a corrupted FMT, say)
            ref_failed += 1
            continue
        ours = _ours_at(log)
        for key, row in ref.items():
            seen += 1
            if key in ours:
                matched += 1
                got = ours[key]
                bad = {k: (got.get(k), v) for k, v in expand(row).items() if not same(got.get(k), v)}
                assert not bad, (key, bad)
    return seen, matched, ref_failed


# DFReader leaves its file open when its constructor gives up on a corrupted copy
@pytest.mark.filterwarnings("ignore::ResourceWarning", "ignore::pytest.PytestUnraisableExceptionWarning")
def test_corrupted_real_dataflash(real_bin, tmp_path, capfd):
    seen, matched, failed = _check(read_dataflash, pymavlink_dataflash_at, real_bin.read_bytes(), ".bin",
                                   tmp_path, seed=2024)
    capfd.readouterr()  # DFReader's indexer prints to the real stderr
    assert failed < COPIES // 4
    assert seen > 1000 * (COPIES - failed) and matched >= 0.99 * seen


@pytest.fixture(scope="module")
def small_tlog() -> bytes:
    names = ["HEARTBEAT", "ATTITUDE", "SERVO_OUTPUT_RAW", "DEBUG_FLOAT_ARRAY", "PARAM_VALUE", "SYS_STATUS",
             "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "STATUSTEXT", "SYSTEM_TIME", "BATTERY_STATUS",
             "NAMED_VALUE_FLOAT", "RC_CHANNELS", "GPS_RAW_INT"]
    return make_tlog(None, n=500, seed=8, msg_names=names)


def test_corrupted_tlog(small_tlog, tmp_path):
    seen, matched, failed = _check(read_tlog, pymavlink_tlog_at, small_tlog, ".tlog", tmp_path, seed=77)
    assert failed < COPIES // 4
    assert seen > 300 * (COPIES - failed) and matched >= 0.99 * seen


def test_pure_noise_and_tiny_inputs_do_not_raise():
    rng = np.random.default_rng(1)
    for size in (0, 1, 2, 3, 7, 8, 9, 12, 100, 20_000):
        noise = bytes(rng.integers(0, 256, size, dtype=np.uint8))
        assert read_tlog(noise).stats.skipped_bytes >= 0
        assert read_dataflash(noise).stats.skipped_bytes >= 0
    # all magic bytes: every position is a candidate start
    assert read_tlog(b"\xfd" * 5000).stats.packets == 0
    assert read_dataflash(b"\xa3\x95" * 3000).stats.packets == 0
