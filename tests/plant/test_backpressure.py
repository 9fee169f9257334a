"""Backpressure: a TCP client that reads slower than the plant streams sees board time slow down.

The reader takes small bites with sleeps in between (far fewer bytes per wall second than the plant makes
at speed 20). Every so often it stops and drains the socket at once, without sleeping: the board time in
the last drained message is (to a few ms) where the plant stands, so the board time between it and the
last message read slowly is the backlog the client was behind by. Without backpressure that backlog grows
by seconds of board time per wall second; with it, it stays within the plant's budget (BACKLOG_BOARD_S).
"""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mav2

from benchtool.plant.launcher import start_plant
from benchtool.plant.server import BACKLOG_BOARD_S

SPEED = 20.0
BITE_B = 256
BITE_SLEEP_S = 0.005  # ~50 kB per wall second: a fraction of what the plant streams at speed 20
SLOW_WALL_S = 1.5
ROUNDS = 3
#: the budget, plus the messages of one tick and the granularity of 50 Hz stamps (20 ms)
MAX_BACKLOG_S = BACKLOG_BOARD_S + 0.15


def _stamp_ms(msg) -> int | None:
    if hasattr(msg, "time_boot_ms"):
        return int(msg.time_boot_ms)
    if hasattr(msg, "time_usec"):
        return int(msg.time_usec // 1000)
    return None


class _Reader:
    def __init__(self, host: str, port: int):
        self.sock = socket.create_connection((host, port), timeout=10.0)
        self.parser = mav2.MAVLink(None)
        self.parser.robust_parsing = True
        self.last_ms: int | None = None
        self.attitude_ms: list[int] = []
        self.seqs: list[int] = []

    def feed(self, data: bytes) -> None:
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                continue
            self.seqs.append(msg.get_seq())
            ms = _stamp_ms(msg)
            if ms is not None and 0 < ms < 10**9:  # SYSTEM_TIME etc. carry time_boot_ms too
                self.last_ms = max(self.last_ms or 0, ms)
            if msg.get_type() == "ATTITUDE":
                self.attitude_ms.append(msg.time_boot_ms)

    def read_slowly(self, wall_s: float) -> None:
        self.sock.setblocking(True)
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.feed(self.sock.recv(BITE_B))
            time.sleep(BITE_SLEEP_S)

    def drain(self) -> None:
        """Everything queued for us right now, as fast as the kernel hands it over."""
        self.sock.setblocking(False)
        got = bytearray()
        while True:  # the bytes first, parsed afterwards: the drain must not give the plant time to run on
            try:
                data = self.sock.recv(1 << 20)
            except BlockingIOError:
                break
            if not data:
                break
            got += data
        self.feed(bytes(got))


def test_a_slow_tcp_reader_is_never_more_than_the_budget_behind_and_loses_nothing():
    with start_plant(speed=SPEED) as plant:
        host, port = plant.mavlink_url.split(":")[1:]
        reader = _Reader(host, int(port))
        try:
            reader.read_slowly(0.3)
            backlogs_ms = []
            for _ in range(ROUNDS):
                reader.read_slowly(SLOW_WALL_S)
                behind = reader.last_ms
                reader.drain()
                assert behind is not None and reader.last_ms is not None
                backlogs_ms.append(reader.last_ms - behind)
        finally:
            reader.sock.close()
        plant.stop()
        end = [r for r in plant.records() if r["kind"] == "end"]
    # the client was never more than the budget behind the plant's board time
    assert max(backlogs_ms) <= MAX_BACKLOG_S * 1000, backlogs_ms
    # ... and it did get data for all that time: board time moved on (slowly), and it did so by waiting
    assert reader.attitude_ms[-1] - reader.attitude_ms[0] > 200
    # nothing dropped or reordered: 50 Hz ATTITUDE every 20 ms of board time, MAVLink seq without a gap
    gaps = {b - a for a, b in zip(reader.attitude_ms, reader.attitude_ms[1:])}
    assert gaps == {20}, sorted(gaps)
    seq_steps = {(b - a) % 256 for a, b in zip(reader.seqs, reader.seqs[1:])}
    assert seq_steps == {1}, sorted(seq_steps)
    assert end and end[-1]["holds"] > 0
