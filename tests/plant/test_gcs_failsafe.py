"""The plant board: ground-station failsafe, one-controller lock, heartbeat routing, signing across links.

In-process: the real Board driven by its scheduler (no sockets, no wall clock), messages fed to `on_data` at
chosen board times, its answers parsed back with pymavlink.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.plant.board import FS_GCS_CHECK_PERIOD_S, Board, BoardOptions
from benchtool.plant.onboard import Onboard
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth

M = mavlink


class Bench:
    """A Board in-process; `send(t, chan, msg)` hands it bytes at board time t; `acks` what it answered."""

    def __init__(self, key: bytes | None = None) -> None:
        truth = load_truth(None, seed=0)
        self.ph = Physics(truth, dt_s=2e-3, seed=0)
        self.sched = Scheduler()
        self.out = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.out.robust_parsing = True
        self.received: list = []
        self.forwarded: list[tuple[int, bytes]] = []
        self.rec = _ListRecorder()
        self.board = Board(self.ph, self.sched, self._got, self.rec, BoardOptions(5.0, signing_key=key))
        self.board.forward = lambda chan, frame: self.forwarded.append((chan, frame))
        self.board.onboard = Onboard(self.board.params)
        self.board.start()

    def _got(self, data: bytes) -> None:
        self.received.extend(self.out.parse_buffer(data) or [])

    def run_to(self, t_end: float) -> None:
        while (ev := self.sched.pop_due(t_end)) is not None:
            t, fn = ev
            self.ph.advance_to(t)
            self.board.t = t
            fn(t)
        self.board.t = max(self.board.t, t_end)

    def send(self, chan: int, client: M.MAVLink, msg) -> None:
        self.board.on_data(chan, msg.pack(client))

    def acks(self, command: int) -> list[int]:
        return [m.result for m in self.received if m.get_type() == "COMMAND_ACK" and m.command == command]

    def motor_outputs(self) -> list[int]:
        return self.board.outputs[:4]


class _ListRecorder(Recorder):
    def __init__(self) -> None:
        super().__init__(None)
        self.rows: list[dict] = []

    def write(self, kind: str, t_s: float, **fields) -> None:
        self.rows.append({"kind": kind, "t_s": t_s, **fields})

    def events(self, what: str) -> list[dict]:
        return [r for r in self.rows if r["kind"] == "event" and r.get("what") == what]


def gcs(sysid: int = 255) -> M.MAVLink:
    return M.MAVLink(None, srcSystem=sysid, srcComponent=190)


def heartbeat(c: M.MAVLink):
    return c.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def motor_test(c: M.MAVLink, motor: int = 1, pwm: float = 1400, timeout_s: float = 30.0):
    return c.command_long_encode(1, 1, M.MAV_CMD_DO_MOTOR_TEST, 0, motor, M.MOTOR_TEST_THROTTLE_PWM, pwm,
                                 timeout_s, 1, M.MOTOR_TEST_ORDER_BOARD, 0)


def arm(c: M.MAVLink, on: int = 1):
    return c.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, on, 0, 0, 0, 0, 0, 0)


def enable_failsafe(b: Bench, timeout_s: float = 1.0) -> None:
    b.board.params["FS_GCS_ENABLE"] = 1.0
    b.board.params["FS_GCS_TIMEOUT"] = timeout_s


def test_lost_gcs_heartbeat_ends_a_motor_test_within_timeout_plus_one_check():
    b = Bench()
    enable_failsafe(b, 1.0)
    host = gcs()
    t = 0.0
    while t < 2.0:  # heartbeats at 5 Hz of board time, a motor test kept alive
        b.run_to(t)
        b.send(1, host, heartbeat(host))
        if t == 0.0:
            b.send(1, host, motor_test(host))
        t = round(t + 0.2, 6)
    assert b.motor_outputs()[0] == 1400 and not b.rec.events("failsafe")
    last_hb = b.board.gcs_seen_s
    b.run_to(last_hb + 3.0)  # the host is gone: no heartbeat from here on
    (fs,) = b.rec.events("failsafe")
    assert fs["armed"] is True and fs["active"] is True
    # detection: FS_GCS_TIMEOUT after the last heartbeat, checked at 3.3 Hz
    assert last_hb + 1.0 < fs["t_s"] <= last_hb + 1.0 + FS_GCS_CHECK_PERIOD_S + 1e-9
    stops = [r for r in b.rec.rows if r["kind"] == "outputs" and r["reason"] == "gcs-failsafe"]
    assert stops and stops[0]["t_s"] == fs["t_s"] and stops[0]["pwm_us"][:4] == [1000] * 4
    assert b.board.motor_test is None and not b.board.armed and b.board.owner is None
    texts = [m.text for m in b.received if m.get_type() == "STATUSTEXT"]
    assert "GCS Failsafe - Disarming" in texts


def test_armed_run_is_disarmed_and_the_failsafe_clears_when_the_gcs_is_back():
    b = Bench()
    enable_failsafe(b, 1.0)
    host = gcs()
    b.send(1, host, heartbeat(host))
    b.send(1, host, arm(host))
    assert b.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED] and b.board.armed
    b.run_to(2.0)
    assert not b.board.armed and b.board.failsafe_gcs
    b.send(1, host, heartbeat(host))
    b.run_to(2.5)
    assert not b.board.failsafe_gcs
    assert "GCS Failsafe Cleared" in [m.text for m in b.received if m.get_type() == "STATUSTEXT"]


@pytest.mark.parametrize("enable,hb_sysid", [(0, 255), (1, 254)])
def test_disabled_or_another_system_id_is_not_the_failsafe_s_gcs(enable, hb_sysid):
    """FS_GCS_ENABLE 0: nothing happens. Heartbeats from a system other than SYSID_MYGCS (255) never count:
    the GCS is 'never seen', so the failsafe stays off (ArduCopter's gcs_last_seen_ms == 0)."""
    b = Bench()
    b.board.params["FS_GCS_ENABLE"] = float(enable)
    b.board.params["FS_GCS_TIMEOUT"] = 1.0
    host = gcs(hb_sysid)
    b.send(1, host, heartbeat(host))
    b.send(1, host, motor_test(host))
    b.run_to(5.0)
    assert not b.rec.events("failsafe") and b.motor_outputs()[0] == 1400


def test_a_second_ground_station_is_denied_the_motors_until_the_first_lets_go():
    b = Bench()
    first, second = gcs(255), gcs(254)
    b.send(1, first, motor_test(first, pwm=1300))
    b.send(2, second, motor_test(second, pwm=1900))  # another system id
    b.send(3, first, motor_test(first, pwm=1900))  # the same id on another connection
    b.send(2, second, arm(second))
    ok, denied = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
    assert b.acks(M.MAV_CMD_DO_MOTOR_TEST) == [ok, denied, denied]
    assert b.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert b.motor_outputs()[0] == 1300
    refusals = b.rec.events("denied-not-owner")
    assert [d["src"] for d in refusals] == [[254, 2], [255, 3], [254, 2]] and refusals[0]["owner"] == [255, 1]
    b.send(2, second, arm(second, 0))  # anyone may stop the motors
    assert b.motor_outputs() == [1000] * 4 and b.board.owner is None
    b.send(2, second, motor_test(second, pwm=1250))
    assert b.acks(M.MAV_CMD_DO_MOTOR_TEST)[-1] == M.MAV_RESULT_ACCEPTED and b.board.owner == (254, 2)


def test_gcs_heartbeats_are_routed_to_the_other_links():
    b = Bench()
    other = gcs(254)
    b.send(2, other, heartbeat(other))
    ((chan, frame),) = b.forwarded
    assert chan == 2
    (msg,) = M.MAVLink(None).parse_buffer(frame)
    assert msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 254


def test_a_signed_frame_replayed_on_another_connection_is_ignored():
    key = bytes(range(32))
    b = Bench(key)
    host = gcs()
    host.signing.secret_key = key
    host.signing.sign_outgoing = True
    host.signing.timestamp = b.board.signing_in.timestamp + 1000
    frame = motor_test(host, pwm=1300).pack(host)
    b.board.on_data(1, frame)
    assert b.motor_outputs()[0] == 1300
    b.send(1, host, arm(host, 0))
    b.board.on_data(2, frame)  # the same bytes on a new connection: its timestamp is not newer
    assert b.motor_outputs()[0] == 1000
    rx = [r for r in b.rec.rows if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"]
    assert [r.get("ignored") for r in rx] == [None, None, "unsigned"]
