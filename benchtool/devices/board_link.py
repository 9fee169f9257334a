"""The link half of `MavlinkBoard`: the pymavlink connection, its receive thread and the state it keeps.

`BoardLink` opens the connection (MAVLink 2, ardupilotmega, optional signing), runs one receive thread that
reads every message, and offers:
- state: `board_time_s`, `heartbeat_age_s` (board time), `heartbeat_age_wall_s` (monotonic), `armed`,
  `latest(type)`, `message_count(type)`, `wait_message(type, timeout_s)`, `wait_board_time(t_s)`;
- recording: `start_tlog(path)` / `stop_tlog()`: everything received from then on goes to a .tlog (pymavlink's
  logfile format: 8-byte big-endian wall-clock microseconds, then the raw frame); a new `start_tlog` swaps
  files between two messages, never inside one, so a run of many experiments keeps one link and one tlog each;
- listeners: `add_listener(callback)` / `remove_listener(callback)`: `callback(msg)` on every message, called
  from the receive thread after the state above is updated (so it must be quick and must not block);
- `mavlink`: the pymavlink dialect module selected at connect time (enums and message ids).

Board time is the `time_boot_ms` / `time_usec` of the latest message that carries one (the largest seen;
a `time_usec` that looks like Unix time is ignored): callers wait durations on it, so an accelerated replay
plant runs in a fraction of the wall time and a real board is paced by its own clock. The host sends a GCS
HEARTBEAT every 0.25 s of wall time or 0.2 s of board time, whichever comes first, so the board sees a
ground station (and its failsafe, counting board time, does not fire on a plant run faster than real
time). Sends are serialised by a re-entrant lock (a signal handler may stop motors mid-send); the receive
thread sends nothing but that heartbeat.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, BinaryIO

from benchtool.devices.board_params import BoardError
from benchtool.devices.board_watch import BoardWatch
from benchtool.protocols.signing import SystemComponentStreams

__all__ = ["BoardLink", "NoHeartbeat", "TlogRecorder"]

#: time_usec values above this are Unix time (after 1973), not time since boot.
_UNIX_USEC_THRESHOLD = 1e14
#: the host's GCS HEARTBEAT goes out this often, of wall time or of board time whichever comes first: the
#: board's ground-station failsafe (FS_GCS_TIMEOUT, 1 s when a tool enables it) counts board time, which an
#: accelerated plant runs many times faster than the wall clock
HEARTBEAT_WALL_S = 0.25
HEARTBEAT_BOARD_S = 0.2

Listener = Callable[[Any], None]


class NoHeartbeat(BoardError):
    pass


def _mavutil():
    """Import pymavlink's mavutil with MAVLink 2 selected (set before the import, as mavutil reads it)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    return mavutil


def _msg_board_time(msg: Any) -> float | None:
    d = msg.__dict__
    if "time_boot_ms" in d:
        return d["time_boot_ms"] * 1e-3
    if "time_usec" in d and 0 < d["time_usec"] < _UNIX_USEC_THRESHOLD:
        return d["time_usec"] * 1e-6
    return None


def _link_closed() -> None:
    raise ConnectionError("the board closed the link")


class TlogRecorder:
    """A file-like object for pymavlink's `logfile`: writes go to the current tlog (or nowhere), swapped
    atomically. pymavlink writes each message's timestamp + frame in one call from the receive thread; the
    lock makes a swap land between two messages."""

    def __init__(self) -> None:
        self._fh: BinaryIO | None = None
        self._lock = threading.Lock()
        self.path: str | None = None

    def write(self, data: bytes) -> int:
        with self._lock:
            if self._fh is None:
                return len(data)
            return self._fh.write(data)

    def switch(self, path: str | os.PathLike | None) -> None:
        new = open(path, "wb") if path is not None else None  # noqa: SIM115 - owned until the next switch
        with self._lock:
            old, self._fh = self._fh, new
            self.path = os.fspath(path) if path is not None else None
        if old is not None:
            old.close()

    def flush(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.flush()

    def close(self) -> None:
        self.switch(None)


def _tcp_graceful_end(conn: Any) -> None:
    """A TCP link: FIN after what was sent, and our unread input drained, before close(). Closing a socket
    with unread input resets the connection, and the board's stack then drops what it had not read yet:
    the last commands, which on the failure paths are the motor stops (seen with ArduPilot SITL)."""
    sock = getattr(conn, "port", None)
    if not isinstance(sock, socket.socket) or sock.type != socket.SOCK_STREAM:
        return
    try:
        sock.shutdown(socket.SHUT_WR)
        sock.setblocking(False)
        for _ in range(64):
            if not sock.recv(65536):
                break
    except OSError:  # nothing more to read (EAGAIN), or the link is already gone
        pass


class BoardLink:
    """Connection, receive thread and received state; `MavlinkBoard` adds parameters and commands."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 255,
        baud: int = 115200,
        signing_key: bytes | None = None,
        tlog_path: str | os.PathLike | None = None,
        source_component: int = 190,  # MAV_COMP_ID_MISSIONPLANNER: a ground station
    ) -> None:
        self.url = url
        self.source_system = source_system
        self.source_component = source_component
        self.baud = baud
        self.signing_key = signing_key
        self.tlog_path = tlog_path
        self.target_system = 0
        self.target_component = 0
        self._conn: Any = None
        self._mavlink: Any = None  # the dialect module selected at connect time
        self._tlog = TlogRecorder()
        self._listeners: list[Listener] = []
        self.listener_errors: list[str] = []  # what listeners raised (kept, not fatal to the receive thread)
        self._cond = threading.Condition()
        self._send_lock = threading.RLock()
        self._latest: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._params: dict[str, tuple[float, int, int]] = {}  # name -> (value, type, receipt count)
        self._param_count = -1
        self._param_index: dict[int, str] = {}
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, receipt count)
        self._intervals: dict[int, tuple[float, int]] = {}  # message id -> (interval_us, receipt count)
        self._board_time_s = 0.0
        self._hb_board_s: float | None = None
        self._clock_seen = False  # a stamped message (time_boot_ms, time_usec) has arrived
        self._hb_wall: float | None = None
        self._armed = False
        self._running = False
        self._thread: threading.Thread | None = None
        self._rx_error: BaseException | None = None
        self.watch: BoardWatch | None = None  # refused commands, other ground stations (set at connect)

    # -- connection -----------------------------------------------------------------------------------
    def connect(self, heartbeat_timeout_s: float = 5.0) -> None:
        """Open the link, start the receive thread, wait for the vehicle's first heartbeat."""
        if self.signing_key is not None and len(self.signing_key) != 32:  # before a port is opened
            raise BoardError("signing key must be 32 bytes (MAVLink 2 signing)")
        mavutil = _mavutil()
        try:
            conn = mavutil.mavlink_connection(
                self.url, baud=self.baud, source_system=self.source_system,
                source_component=self.source_component, dialect="ardupilotmega",
                **({"retries": 1} if self.url.startswith("tcp:") else {}),
            )
        except Exception as exc:  # serial.SerialException, OSError, ConnectionRefusedError...
            raise BoardError(f"cannot open board link {self.url!r}: {exc}") from exc
        self._mavlink = mavutil.mavlink
        self._conn = conn
        if hasattr(conn, "handle_eof"):  # pymavlink's TCP link: a peer that closed (a board rebooting)
            conn.handle_eof = _link_closed  # an error, rather than a print to stdout on every read after
        self.watch = BoardWatch(self._mavlink, self.source_system, self.source_component)
        conn.mav.WIRE_PROTOCOL_VERSION = "2.0"
        try:
            if self.signing_key is not None:
                conn.setup_signing(self.signing_key, sign_outgoing=True)
                # a replayed frame is refused whatever link id it claims (protocols.signing)
                conn.mav.signing.stream_timestamps = SystemComponentStreams()
            conn.logfile = self._tlog  # records nothing until start_tlog
            if self.tlog_path is not None:
                self.start_tlog(self.tlog_path)
        except BaseException:  # an unwritable tlog path: do not leave the port open behind the error
            self.close()
            raise
        self._running = True
        self._thread = threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + heartbeat_timeout_s
        with self._cond:
            while self._hb_wall is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._rx_error is not None:
                    self.close()
                    why = f" ({self._rx_error})" if self._rx_error else ""
                    raise NoHeartbeat(f"no heartbeat from {self.url} within {heartbeat_timeout_s:g} s{why}")
                self._cond.wait(min(left, 0.1))

    def close(self) -> None:
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        self.stop_tlog()
        if self._conn is not None:
            try:
                self._conn.logfile = None
                _tcp_graceful_end(self._conn)
                self._conn.close()
            except Exception:  # closing a dead link must not mask the real error
                pass
            self._conn = None

    def __enter__(self) -> BoardLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def mavlink(self) -> Any:
        """The pymavlink dialect module of the connection (MAV_CMD_*, MAVLINK_MSG_ID_*...)."""
        if self._mavlink is None:
            raise BoardError("board not connected (call connect() first)")
        return self._mavlink

    # -- recording and listeners ----------------------------------------------------------------------
    def start_tlog(self, path: str | os.PathLike) -> None:
        """Record everything received from now on into a new .tlog at `path` (closing the previous one)."""
        self._tlog.switch(path)

    def stop_tlog(self) -> None:
        """Close the current tlog; nothing is recorded until the next `start_tlog`."""
        self._tlog.close()

    @property
    def tlog_file(self) -> str | None:
        """The path being recorded into, or None."""
        return self._tlog.path

    def add_listener(self, callback: Listener) -> None:
        """Call `callback(msg)` for every message received (from the receive thread; keep it short)."""
        with self._cond:
            self._listeners = [*self._listeners, callback]

    def remove_listener(self, callback: Listener) -> None:
        with self._cond:
            self._listeners = [cb for cb in self._listeners if cb is not callback]

    # -- receive thread -------------------------------------------------------------------------------
    def _rx_loop(self) -> None:
        last_hb_sent = 0.0
        last_hb_board = -math.inf
        mav = self._mavlink
        while self._running:
            now = time.monotonic()
            board_now = self._board_time_s
            if now - last_hb_sent >= HEARTBEAT_WALL_S or board_now - last_hb_board >= HEARTBEAT_BOARD_S:
                last_hb_sent, last_hb_board = now, board_now
                try:
                    with self._send_lock:
                        self._conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                except Exception:
                    pass  # an outbound failure shows up as heartbeat loss on the inbound side
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:  # link died: record it and let heartbeat_age_wall_s grow
                with self._cond:
                    self._rx_error = exc
                    self._cond.notify_all()
                if not self._running:
                    return
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            self._on_message(msg)

    def _on_message(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        mav = self._mavlink
        with self._cond:
            self._latest[mtype] = msg
            self._counts[mtype] = self._counts.get(mtype, 0) + 1
            t = _msg_board_time(msg)
            if t is not None:
                if not self._clock_seen:
                    # a heartbeat that came before any stamped message was sent at about this board time
                    # (a board that has been up for minutes: its first HEARTBEAT is not at time 0)
                    self._clock_seen = True
                    if self._hb_board_s is not None:
                        self._hb_board_s = t
                if t + 5.0 < self._board_time_s:  # the board rebooted: follow its clock
                    self._board_time_s = t
                else:
                    self._board_time_s = max(self._board_time_s, t)
            vehicle = mtype == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS
            if mtype == "HEARTBEAT" and self.watch is not None:
                self.watch.on_heartbeat(msg)
            if vehicle and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                if self.target_system == 0:
                    self.target_system = msg.get_srcSystem()
                    self.target_component = msg.get_srcComponent()
                if msg.get_srcSystem() == self.target_system:
                    self._hb_board_s = self._board_time_s
                    self._hb_wall = time.monotonic()
                    self._armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            elif mtype == "PARAM_VALUE":
                name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
                prev = self._params.get(name)
                self._params[name] = (msg.param_value, msg.param_type, (prev[2] + 1) if prev else 1)
                self._param_count = msg.param_count
                if 0 <= msg.param_index < msg.param_count:  # 65535: an answer to a read by name
                    self._param_index[msg.param_index] = name
            elif mtype == "COMMAND_ACK":
                if self.watch is not None:
                    self.watch.on_ack(msg)
                prev_ack = self._acks.get(msg.command)
                self._acks[msg.command] = (msg.result, (prev_ack[1] + 1) if prev_ack else 1)
            elif mtype == "STATUSTEXT" and self.watch is not None:
                self.watch.on_statustext(msg)
            elif mtype == "MESSAGE_INTERVAL":
                prev_iv = self._intervals.get(msg.message_id)
                self._intervals[msg.message_id] = (msg.interval_us, (prev_iv[1] + 1) if prev_iv else 1)
            listeners = self._listeners
            self._cond.notify_all()
        for callback in listeners:  # outside the lock: a listener may read the board's state
            try:
                callback(msg)
            except Exception as exc:  # a broken listener must not stop the link
                if len(self.listener_errors) < 100:
                    self.listener_errors.append(f"{type(exc).__name__}: {exc}")

    def _require(self) -> Any:
        if self._conn is None:
            raise BoardError("board not connected (call connect() first)")
        return self._conn

    def _send(self, name: str, *args: Any) -> None:
        conn = self._require()
        with self._send_lock:
            getattr(conn.mav, f"{name}_send")(*args)

    def _wait_until(self, ready: Callable[[], bool], deadline: float) -> bool:
        """Wait (wall time, on the receive thread's notifications) until `ready()`; False at the deadline.
        Call with `self._cond` held; `ready` reads the state under it."""
        while not ready():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._cond.wait(min(left, 0.1))
        return True

    # -- state ----------------------------------------------------------------------------------------
    @property
    def board_time_s(self) -> float:
        with self._cond:
            return self._board_time_s

    @property
    def heartbeat_age_s(self) -> float:
        """Board time since the last vehicle heartbeat (inf before the first)."""
        with self._cond:
            return math.inf if self._hb_board_s is None else self._board_time_s - self._hb_board_s

    @property
    def heartbeat_age_wall_s(self) -> float:
        """Host monotonic time since the last vehicle heartbeat (inf before the first)."""
        with self._cond:
            return math.inf if self._hb_wall is None else time.monotonic() - self._hb_wall

    @property
    def link_error(self) -> BaseException | None:
        """The last error the receive thread met reading the link (a closed socket, a vanished serial
        port); None if it never met one."""
        with self._cond:
            return self._rx_error

    @property
    def armed(self) -> bool:
        with self._cond:
            return self._armed

    def latest(self, mtype: str) -> Any | None:
        """The latest message of a type (pymavlink object), or None."""
        with self._cond:
            return self._latest.get(mtype)

    def message_count(self, mtype: str) -> int:
        with self._cond:
            return self._counts.get(mtype, 0)

    def wait_message(self, mtype: str, timeout_s: float = 2.0) -> Any:
        """Wait (wall time) for a message of `mtype` newer than the call; BoardError on timeout."""
        with self._cond:
            start = self._counts.get(mtype, 0)
            deadline = time.monotonic() + timeout_s
            if not self._wait_until(lambda: self._counts.get(mtype, 0) != start, deadline):
                raise BoardError(f"no {mtype} from the board within {timeout_s:g} s")
            return self._latest[mtype]

    def wait_board_time(self, t_s: float, stall_timeout_s: float = 2.0) -> float:
        """Block until board time reaches `t_s`; BoardError if board time stops advancing for
        `stall_timeout_s` of wall time (the link is dead). Returns the board time reached."""
        with self._cond:
            last, last_wall = self._board_time_s, time.monotonic()
            while self._board_time_s < t_s:
                self._cond.wait(0.05)
                now = time.monotonic()
                if self._board_time_s > last:
                    last, last_wall = self._board_time_s, now
                elif now - last_wall > stall_timeout_s:
                    raise BoardError(f"board time stalled at {last:.3f} s for {stall_timeout_s:g} s"
                                     " (link lost?)")
            return self._board_time_s
