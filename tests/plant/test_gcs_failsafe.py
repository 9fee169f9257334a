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


def test_a_motor_test_suspends_the_failsafe_and_its_own_timeout_stops_the_motor():
    """As ArduCopter (motor_test.cpp disables failsafe_gcs for the test; checked on its SITL): the host goes
    silent during a motor test; the test runs on to its own timeout, then the failsafe, live again, fires on a
    disarmed board (a warning only)."""
    b = Bench()
    enable_failsafe(b, 1.0)
    host = gcs()
    b.send(1, host, heartbeat(host))
    b.send(1, host, motor_test(host, timeout_s=3.0))
    b.run_to(2.5)
    assert b.motor_outputs()[0] == 1400 and not b.rec.events("failsafe")  # 2.5 s without a heartbeat
    b.run_to(4.0)
    stops = [r for r in b.rec.rows if r["kind"] == "outputs" and r["reason"] == "motor-test-timeout"]
    assert stops and stops[0]["t_s"] == pytest.approx(3.0) and stops[0]["pwm_us"][:4] == [1000] * 4
    (fs,) = b.rec.events("failsafe")
    assert fs["armed"] is False and 3.0 <= fs["t_s"] <= 3.0 + FS_GCS_CHECK_PERIOD_S + 1e-9
    assert "GCS Failsafe" in [m.text for m in b.received if m.get_type() == "STATUSTEXT"]


def test_armed_run_is_disarmed_and_the_failsafe_clears_when_the_gcs_is_back():
    b = Bench()
    enable_failsafe(b, 1.0)
    host = gcs()
    b.send(1, host, heartbeat(host))
    b.send(1, host, arm(host))
    assert b.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED] and b.board.armed
    b.run_to(2.0)
    assert not b.board.armed and b.board.failsafe_gcs
    (fs,) = b.rec.events("failsafe")
    assert fs["armed"] is True and 1.0 < fs["t_s"] <= 1.0 + FS_GCS_CHECK_PERIOD_S + 1e-9  # heard at 0
    stops = [r for r in b.rec.rows if r["kind"] == "outputs" and r["reason"] == "gcs-failsafe"]
    assert stops and stops[0]["t_s"] == fs["t_s"] and stops[0]["pwm_us"][:4] == [1000] * 4
    assert "GCS Failsafe - Disarming" in [m.text for m in b.received if m.get_type() == "STATUSTEXT"]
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
    b.send(1, host, arm(host))
    b.run_to(5.0)
    assert not b.rec.events("failsafe") and b.board.armed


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
    b.send(2, second, arm(second, 0))  # a disarm of the disarmed board: accepted, the test runs on
    assert b.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[-1] == ok and b.motor_outputs()[0] == 1300
    b.send(2, second, motor_test(second, pwm=0, timeout_s=0))  # anyone may stop the motors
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
    b.send(1, host, motor_test(host, pwm=0, timeout_s=0))  # the end-of-test pulse
    b.board.on_data(2, frame)  # the same bytes on a new connection: its timestamp is not newer
    assert b.motor_outputs()[0] == 1000
    rx = [r for r in b.rec.rows if r["kind"] == "rx" and r["msg"] == "COMMAND_LONG"]
    assert [r.get("ignored") for r in rx] == [None, None, "unsigned"]


def test_an_older_timestamp_under_another_link_id_is_refused():
    """pymavlink keys signing streams by (link id, system, component): a sender's old frame re-sent under a
    new link id would start a new stream. Both ends key them by (system, component) instead."""
    from benchtool.protocols.signing import SystemComponentStreams

    key = bytes(range(32))
    sender = gcs()
    sender.signing.secret_key = key
    sender.signing.sign_outgoing = True
    sender.signing.timestamp = 10_000_000
    old = motor_test(sender, pwm=1300).pack(sender)
    sender.signing.link_id = 1
    new = arm(sender, 0).pack(sender)  # a later timestamp, another link id
    for table, replay_accepted in ((dict(), True), (SystemComponentStreams(), False)):
        rx = M.MAVLink(None)
        rx.signing.secret_key = key
        rx.signing.stream_timestamps = table
        rx.signing.allow_unsigned_callback = lambda mav, msg_id: False
        assert rx.parse_buffer(new)[0].get_type() == "COMMAND_LONG"
        try:
            got = rx.parse_buffer(old) or []
        except M.MAVError:
            got = []
        assert bool(got) is replay_accepted


def test_a_disarm_of_a_disarmed_board_is_accepted_and_leaves_a_motor_test_running():
    """As ArduCopter 4.5 SITL (probed: motor test 1 at 1,300 us, then a forced disarm, ACCEPTED, the output
    still at 1,300 us 5 s later). The host's stop sends the disarm whatever it believes of the armed state,
    and ends a motor test with the out-of-range pulse; the plant must not stop the test on the disarm alone,
    or its tests would pass on a stop that real firmware ignores."""
    b = Bench()
    host = gcs()
    b.send(1, host, heartbeat(host))
    b.send(1, host, motor_test(host, pwm=1300, timeout_s=10.0))
    b.run_to(1.0)
    b.send(1, host, arm(host, on=0))
    b.run_to(2.0)
    assert b.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    assert b.motor_outputs()[0] == 1300 and not b.rec.events("disarm")
    b.send(1, host, motor_test(host, pwm=0, timeout_s=0.0))  # the host's end-of-test pulse
    b.run_to(2.5)
    assert b.motor_outputs() == [1000] * 4
