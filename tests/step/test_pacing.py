"""The reference loop's pacing on a scripted board clock: the rate in board time, no bursts, the echo.

`ScriptedClockBoard` is a test double of the few MavlinkBoard members the hold loop uses; its clock advances
only when the loop waits, in the steps the script gives, so the schedule can be checked exactly.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from benchtool.procedures import step_campaign as sc
from benchtool.procedures.campaign_steps import CampaignContext, HoldReference
from benchtool.procedures.safety import SafetyGuard
from benchtool.procedures.step_board import event_check


class ScriptedClockBoard:
    def __init__(self, steps_s, echo_delay_s: float = 0.0):
        self.t = 0.0
        self.steps = iter(steps_s)
        self.sent: list[tuple[float, float]] = []  # (board time stamp, roll deg)
        self.echo_delay_s = echo_delay_s
        self.pending: list[tuple[float, float]] = []  # (echo board time, roll rad)
        self.echo: sc.EchoWatch | None = None

    @property
    def board_time_s(self) -> float:
        return self.t

    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float:
        while self.t < t_s:
            self.t = round(self.t + next(self.steps), 6)
            for due, roll in [p for p in self.pending if p[0] <= self.t]:  # the board's 50 Hz echo
                self.pending.remove((due, roll))
                q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
                msg = SimpleNamespace(get_type=lambda: "ATTITUDE_TARGET", time_boot_ms=int(due * 1000), q=q)
                self.echo(msg)
        return self.t

    def send_attitude_target(self, roll: float, pitch: float, yaw: float, stamp_s: float | None = None
                             ) -> None:
        self.sent.append((self.t if stamp_s is None else stamp_s, math.degrees(roll)))
        self.pending.append((self.t + self.echo_delay_s, roll))

    def attitude(self):
        return None

    def battery(self):
        return math.nan, math.nan


def hold(board, roll_deg, hold_s, rate_hz=20.0):
    send = sc.ReferenceSender(board, "attitude_target")
    echo = board.echo = sc.EchoWatch()
    sidecar = {"reference": {"steps": []}, "references_sent": 0}
    guard = SafetyGuard(install_signals=False)
    ctx = CampaignContext(board=board, guard=guard, send=send, echo=echo, rate_hz=rate_hz, stall_s=1.0,
                          loop_hz=50.0, sidecar=sidecar, write=lambda: None, progress=sc._Progress(False, 1),
                          t0=0.0)
    HoldReference(roll_deg, 0.0, 0.0, hold_s, start_s=0.0).execute(ctx)
    return sidecar


def constant(step_s):
    while True:
        yield step_s


def test_rate_on_a_smooth_clock():
    # ATTITUDE every 20 ms of board time: 20 Hz sends land on the next 20 ms tick, 20 per second on average
    board = ScriptedClockBoard(constant(0.02))
    side = hold(board, -45.0, 5.0)
    stamps = [t for t, _ in board.sent]
    assert all(r == pytest.approx(-45.0) for _, r in board.sent)
    assert len(stamps) == side["references_sent"] == side["reference"]["steps"][0]["sent"]
    assert len(stamps) == pytest.approx(20 * 5.0, abs=1)
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert max(gaps) <= 0.06 + 1e-9 and min(gaps) >= 0.04 - 1e-9


def test_the_hold_is_timed_from_the_echo():
    # the board shows the new reference 0.3 s after the first send: the hold lasts 2 s from then
    board = ScriptedClockBoard(constant(0.02), echo_delay_s=0.3)
    entry = hold(board, 30.0, 2.0)["reference"]["steps"][0]
    assert entry["echo_board_start_s"] == pytest.approx(0.3)
    assert entry["board_end_s"] == pytest.approx(2.3)


def test_no_burst_after_the_clock_jumps():
    # the clock jumps 1 s (a loaded host): one send at the new time, then the rate resumes, never two at once
    board = ScriptedClockBoard(iter([0.02] * 10 + [1.0] + [0.02] * 500))
    hold(board, 10.0, 3.0)
    stamps = [t for t, _ in board.sent]
    assert len(stamps) == len(set(stamps))
    after = [t for t in stamps if t >= 1.2]
    assert after[0] == pytest.approx(1.2)
    gaps = [b - a for a, b in zip(after, after[1:])]
    assert max(gaps) <= 0.06 + 1e-9
    assert len(after) == pytest.approx(20 * (3.0 - 1.2), abs=2)


def test_rate_below_10_hz_is_refused_by_the_campaign(tmp_path):
    from benchtool.procedures.campaign import CampaignError, load_campaign

    path = tmp_path / "c.toml"
    path.write_text('[campaign]\nname = "x"\n[controller]\nc_T_N_per_us = 0.0065\nJ1_kg_m2 = 0.015\n'
                    '[reference]\nrate_hz = 9.5\n[[reference.step]]\nroll_deg = 1\nhold_s = 1\n'
                    '[[run]]\nrule = "periodic"\n')
    with pytest.raises(CampaignError, match="reference.rate_hz"):
        load_campaign(path)


def test_event_check_warns_when_events_are_missing():
    class Counts:
        board_time_s = 10.0

        def __init__(self, n):
            self.n = n

        def message_count(self, mtype):
            assert mtype == "DEBUG_FLOAT_ARRAY"
            return self.n

    ok = event_check(Counts(500), 0, 0.0, 50.0)  # 500 in 10 s of board time: every 50 Hz sample
    assert ok == {"event_rate_hz": 50.0}
    short = event_check(Counts(200), 0, 0.0, 50.0)
    assert short["event_rate_hz"] == 20.0 and "20.0 Hz" in short["warning"]
