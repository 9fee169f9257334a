"""BoardWatch, in-process with pymavlink messages: refused and unanswered motor commands, other ground
stations (heartbeats, acks to someone else, acks this host never asked for), the board's failsafe texts;
and the guard conditions the session builds from it."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from benchtool.devices.board_watch import NO_ACK_S, BoardWatch, mav_result_name  # noqa: E402
from benchtool.procedures.safety import SafetyGuard  # noqa: E402


def ack(command: int, result: int, target=(255, 190)):
    return M.MAVLink_command_ack_message(command, result, 0, 0, *target)


def test_results_are_named_and_only_motor_commands_count_as_failures():
    w = BoardWatch(M, 255, 190)
    assert mav_result_name(M, M.MAV_RESULT_DENIED) == "DENIED" and mav_result_name(M, None) == "no answer"
    w.sent(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0.0)
    w.on_ack(ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_UNSUPPORTED), 0.1)  # a stream: not a motor
    w.sent(M.MAV_CMD_DO_MOTOR_TEST, 0.2)
    w.on_ack(ack(M.MAV_CMD_DO_MOTOR_TEST, M.MAV_RESULT_ACCEPTED), 0.3)
    assert w.failures == [] and w.others == []
    w.sent(M.MAV_CMD_DO_MOTOR_TEST, 0.4)
    w.on_ack(ack(M.MAV_CMD_DO_MOTOR_TEST, M.MAV_RESULT_DENIED), 0.5)
    w.sent(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.6)
    w.on_ack(ack(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_FAILED), 0.7)
    assert w.failures == ["MAV_CMD_DO_MOTOR_TEST: DENIED", "MAV_CMD_COMPONENT_ARM_DISARM: FAILED"]


def test_an_unanswered_motor_command_is_overdue_and_a_lost_ack_is_forgotten():
    w = BoardWatch(M, 255, 190)
    w.sent(M.MAV_CMD_DO_MOTOR_TEST, 0.0)  # its ack is lost
    w.sent(M.MAV_CMD_DO_MOTOR_TEST, 1.0)
    assert w.overdue(1.0) is None
    w.on_ack(ack(M.MAV_CMD_DO_MOTOR_TEST, M.MAV_RESULT_ACCEPTED), NO_ACK_S + 0.5)  # the second one's
    assert w.overdue(NO_ACK_S + 0.6) is None  # the lost one was cleared by the later ack
    w.sent(M.MAV_CMD_DO_MOTOR_TEST, 10.0)
    assert w.overdue(10.0 + NO_ACK_S - 0.01) is None
    assert w.overdue(10.0 + NO_ACK_S + 0.01) == f"MAV_CMD_DO_MOTOR_TEST: no answer within {NO_ACK_S:g} s"


def test_other_ground_stations():
    w = BoardWatch(M, 255, 190)
    vehicle = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)
    w.on_heartbeat(vehicle)
    assert w.others == []  # the vehicle
    gcs = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    gcs._header = M.MAVLink_header(0, 0, 0, srcSystem=254, srcComponent=190)
    w.on_heartbeat(gcs)
    assert w.others == ["system 254 component 190 sends ground-station heartbeats"] and w.commanders == []
    w.on_ack(ack(M.MAV_CMD_DO_MOTOR_TEST, M.MAV_RESULT_ACCEPTED, target=(254, 190)))  # to someone else
    w.on_ack(ack(M.MAV_CMD_DO_MOTOR_TEST, M.MAV_RESULT_ACCEPTED))  # to our ids, but we sent nothing
    assert w.commanders == [
        "system 254 component 190 commands the board (COMMAND_ACK for its MAV_CMD_DO_MOTOR_TEST)",
        "a COMMAND_ACK for MAV_CMD_DO_MOTOR_TEST that this host did not send (another ground station as "
        "system 255 component 190)"]
    assert w.others[1:] == w.commanders and w.failures == []


def test_failsafe_texts():
    w = BoardWatch(M, 255, 190)
    for text in ("Arming motors", "GCS Failsafe - Disarming", "GCS Failsafe Cleared"):
        w.on_statustext(M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, text.encode()))
    assert w.failsafes == ["GCS Failsafe - Disarming"]


def test_the_on_board_controllers_stop_texts_are_kept_in_order_repeats_too():
    w = BoardWatch(M, 255, 190)
    for text in ("ETC: engaged, rule 3", "ETC: stopped: disarmed", "ETC: stopped: mode change",
                 "ETC: stopped: disarmed", "ETC: error, script stopped: boom", "Disarming motors"):
        w.on_statustext(M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, text.encode()))
    assert w.controller_stops == ["ETC: stopped: disarmed", "ETC: stopped: mode change",
                                  "ETC: stopped: disarmed", "ETC: error, script stopped: boom"]


def test_the_scripts_stop_texts_are_the_ones_the_watch_knows():
    """Every STATUSTEXT with which the shipped script stops (its `release(why)` and its error handler) starts
    with one of board_contract.CONTROLLER_STOP_PREFIXES, and a disarm's is CONTROLLER_STOP_ON_DISARM."""
    import re
    from importlib.resources import files

    from benchtool.protocols.board_contract import CONTROLLER_STOP_ON_DISARM, CONTROLLER_STOP_PREFIXES

    lua = (files("benchtool.firmware") / "benchtool_etc.lua").read_text()
    assert 'gcs:send_text(SEV_WARNING, "ETC: stopped: " .. why)' in lua
    assert 'gcs:send_text(SEV_CRITICAL, "ETC: error, script stopped: " .. tostring(result))' in lua
    reasons = set(re.findall(r'release\((?:armed and "[^"]+" or )?"([^"]+)"', lua))
    assert {"disarmed", "mode change", "motors shut down", "failsafe", "host heartbeat lost"} <= reasons
    assert all(f"ETC: stopped: {why}".startswith(CONTROLLER_STOP_PREFIXES) for why in reasons)
    assert "ETC: error, script stopped: x".startswith(CONTROLLER_STOP_PREFIXES)
    assert CONTROLLER_STOP_ON_DISARM == "ETC: stopped: disarmed"


def test_a_guard_condition_trips_with_its_reason():
    problem: list[str] = []
    stops: list[int] = []
    # (a watchdog poll of 1000 s: in effect no thread, check() polls)
    guard = SafetyGuard([lambda: stops.append(1)], install_signals=False, poll_s=1e3)
    guard.watch_condition(lambda: problem[0] if problem else None)
    with guard:
        guard.check()
        problem.append("MAV_CMD_DO_MOTOR_TEST: DENIED")
        try:
            guard.check()
        except Exception as exc:
            assert type(exc).__name__ == "SafetyStop" and str(exc) == "MAV_CMD_DO_MOTOR_TEST: DENIED"
        else:
            raise AssertionError("the guard did not trip")
    assert guard.reason == "MAV_CMD_DO_MOTOR_TEST: DENIED" and stops
