"""`benchtool step` and other ground stations, against the replay plant: the campaign refuses to start
while one is on the link (naming it), and with --allow-other-gcs a refused arming stops the run with the
command and its result."""

from __future__ import annotations

import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_step_plant import LONG_HOLD, SPEED, events, final_records, short_campaign

from benchtool.plant.launcher import start_plant
from benchtool.procedures.step_campaign import run_campaign
from benchtool.records.sidecar import read_sidecar


class OtherStation(threading.Thread):
    """A plain pymavlink ground station as system 254 heartbeating at 1 Hz of wall time (as QGC does), in
    its own thread; `motor_test()` starts a long motor test of its own."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(url, source_system=254, source_component=190)
        self.conn.wait_heartbeat(timeout=10)
        self.stop = threading.Event()
        self.acks: list[int] = []

    def run(self) -> None:
        end = time.monotonic()
        while not self.stop.is_set():
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            # on a 1 s cadence (not 1 s after a late beat: the campaign listens 1.2 s for other stations, and
            # this thread's late wake-ups on a busy host would add up to more than that 0.2 s margin)
            end = end + 1.0 if time.monotonic() < end + 0.5 else time.monotonic() + 1.0
            while time.monotonic() < end and not self.stop.is_set():
                msg = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                if msg is not None and msg.target_system == 254:
                    self.acks.append(msg.result)

    def motor_test(self) -> None:
        self.conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_MOTOR_TEST, 0, 1, mav.MOTOR_TEST_THROTTLE_PWM,
                                        1200, 600, 1, 0, 0)

    def close(self) -> None:
        self.stop.set()
        self.join(5)
        self.conn.close()


def test_step_refuses_while_another_ground_station_is_on_the_link(tmp_path):
    path = short_campaign(tmp_path, LONG_HOLD)
    with start_plant(speed=SPEED) as plant:
        other = OtherStation(plant.mavlink_url)
        other.start()
        try:
            summary = run_campaign(plant.mavlink_url, path, tmp_path / "logs", arm=True)
        finally:
            other.close()
        records = final_records(plant)
    assert not summary["ok"] and summary["failed"] == 1
    side = read_sidecar(summary["runs"][0]["sidecar"])
    assert side["cause"].startswith("preflight: another ground station is on the link: system 254 "), \
        side["cause"]
    assert not events(records, "arm")
    # nothing was set on the board (the refusal comes before the streams and the failsafe are touched)
    assert not [r for r in records if r["kind"] == "rx" and r["src"] == [255, 190]
                and r["msg"] in ("PARAM_SET", "COMMAND_LONG")]


def test_with_allow_other_gcs_a_denied_arm_stops_the_run_naming_it(tmp_path):
    path = short_campaign(tmp_path, LONG_HOLD)
    with start_plant(speed=SPEED) as plant:
        other = OtherStation(plant.mavlink_url)
        other.start()
        try:
            other.motor_test()  # the motors are the other station's now
            deadline = time.monotonic() + 10
            while not other.acks and time.monotonic() < deadline:
                time.sleep(0.05)
            assert other.acks[:1] == [mav.MAV_RESULT_ACCEPTED]
            summary = run_campaign(plant.mavlink_url, path, tmp_path / "logs", arm=True, allow_other_gcs=True)
        finally:
            other.close()
        records = final_records(plant)
    side = read_sidecar(summary["runs"][0]["sidecar"])
    assert side["outcome"] == "aborted"
    # (the synchronous check of the arm's ack, or the guard's watch of every motor command's ack: first wins)
    assert side["cause"] in ("MAV_CMD_COMPONENT_ARM_DISARM (arm): DENIED",
                             "MAV_CMD_COMPONENT_ARM_DISARM: DENIED")
    assert side["preflight"]["other_ground_stations"]["allowed"] is True
    assert "system 254" in side["preflight"]["other_ground_stations"]["seen"][0]
    denied = events(records, "denied-not-owner")
    assert denied and denied[0]["src"][0] == 255 and denied[0]["owner"][0] == 254
    assert not events(records, "arm")


def test_dry_run_validates_what_the_real_run_validates(tmp_path, capsys):
    from benchtool.cli.step import main

    assert main(["--campaign", "table5_2", "--dry-run", "--signing-key", " "]) == 2
    assert "--signing-key is empty" in capsys.readouterr().err
    assert main(["--campaign", "table5_2", "--dry-run", "--heartbeat-timeout", "nan"]) == 2


def test_a_failed_run_leaves_no_empty_folder(tmp_path):
    from benchtool.cli.step import main

    out = tmp_path / "logs"
    rc = main(["--board", "tcp:127.0.0.1:9", "--campaign", "table5_2", "--out", str(out),
               "--heartbeat-timeout", "0.5"])
    assert rc == 1
    assert not out.exists()
