"""Byte transports of the plant: a TCP server, UDP in/out and pseudo-terminals, all non-blocking.

A transport knows nothing of MAVLink: it moves bytes between the event loop and its peers. Each peer
gets a channel id so the board can keep one parser per peer (two TCP clients never interleave).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import selectors
import socket
import struct
import termios
import time
import tty
from collections.abc import Callable

from benchtool.plant.errors import PlantConfigError

#: on_data(channel_id, data)
DataCallback = Callable[[int, bytes], None]

_PTY_STALE_BYTES = 8192  # unread bytes in a pty beyond which we assume no client has it open
_TCP_BACKLOG_LIMIT = 1 << 20  # a client that stops reading loses data beyond 1 MiB rather than stall us
_SIOCOUTQNSD = 0x894B  # Linux: bytes in a TCP send queue not yet sent (SIOCOUTQ also counts unacked ones)
_SOCK_DIAG_BY_FAMILY = 20
_NETLINK_SOCK_DIAG = 4
#: a client that has consumed nothing for this long (wall) no longer holds board time (it has stopped
#: reading, or no client has the pty open): the others, and board time, go on without it. Well below the
#: 1 s wall-clock watchdogs of the tools, so an idle second client cannot make a healthy one see a dead link
STALL_WALL_S = 0.5



def _bind(sock: socket.socket, addr: tuple[str, int], what: str, action: str) -> None:
    """Bind, or close the socket and raise the one-line configuration error (port in use, or why not)."""
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise PlantConfigError(f"{what} is in use") from None
        raise PlantConfigError(f"cannot {action}: {exc.strerror}") from None

class _Consumer:
    """Whether one peer is reading: its unconsumed backlog fell between two measurements recently."""

    def __init__(self, since_wall: float = -1e9) -> None:
        self.last = 0
        self.seen_wall: float | None = None  # None: not seen consuming yet
        self.since_wall = since_wall  # when it appeared (a client that never reads stalls from then)
        self.state = "new"  # "reading" or "stalled" once known (for the record's events)

    def update(self, backlog: int, now_wall: float) -> bool:
        """True while it holds board time: seen consuming within STALL_WALL_S."""
        if backlog < self.last:
            self.seen_wall = now_wall
        self.last = backlog
        return self.seen_wall is not None and now_wall - self.seen_wall <= STALL_WALL_S

    def transition(self, backlog: int, now_wall: float) -> tuple[bool, str | None]:
        """`update`, and "client-stalled" / "client-resumed" when that changed: stalled once it has data
        waiting and has consumed nothing for STALL_WALL_S (since it appeared, if it never read)."""
        holds = self.update(backlog, now_wall)
        ref = self.seen_wall if self.seen_wall is not None else self.since_wall
        if holds:
            state = "reading"
        elif backlog > 0 and now_wall - ref > STALL_WALL_S:
            state = "stalled"
        else:
            state = self.state
        change = None
        if state == "stalled" != self.state:
            change = "client-stalled"
        elif state == "reading" and self.state == "stalled":
            change = "client-resumed"  # (a client starting to read is no news)
        self.state = state
        return holds, change


def _ioctl_int(fd: object, req: int) -> int | None:
    try:
        return struct.unpack("i", fcntl.ioctl(fd, req, b"\0\0\0\0"))[0]  # type: ignore[arg-type]
    except (OSError, ValueError):
        return None


class PeerQueue:
    """Unread bytes in the receive queue of the local peer of a TCP connection (Linux sock_diag).

    On loopback what a slow client has not read yet sits mostly in ITS receive queue (autotuned up to
    tcp_rmem's maximum, megabytes), not in our send queue, so our side alone cannot see the backlog.
    The plant binds loopback only, so its clients are local and their sockets can be looked up.
    """

    def __init__(self) -> None:
        try:
            self.nl: socket.socket | None = socket.socket(socket.AF_NETLINK, socket.SOCK_DGRAM,
                                                          _NETLINK_SOCK_DIAG)
            self.nl.setblocking(False)
        except (OSError, AttributeError):
            self.nl = None

    def rqueue(self, conn: socket.socket) -> int | None:
        """The peer socket's unread bytes, or None when it cannot be seen (not local, no sock_diag)."""
        if self.nl is None:
            return None
        try:
            lhost, lport = conn.getsockname()[:2]
            rhost, rport = conn.getpeername()[:2]
            # the peer's socket id: its source is our destination
            sockid = (struct.pack("!HH", rport, lport) + socket.inet_aton(rhost) + bytes(12)
                      + socket.inet_aton(lhost) + bytes(12) + struct.pack("=III", 0, 0xFFFFFFFF, 0xFFFFFFFF))
            req = struct.pack("=BBBBI", socket.AF_INET, socket.IPPROTO_TCP, 0, 0, 0xFFFFFFFF) + sockid
            self.nl.send(struct.pack("=IHHII", 16 + len(req), _SOCK_DIAG_BY_FAMILY, 1, 0, 0) + req)
            reply = self.nl.recv(8192)
        except OSError:
            return None
        if len(reply) < 16 + 76 or struct.unpack_from("=H", reply, 4)[0] != _SOCK_DIAG_BY_FAMILY:
            return None  # NLMSG_ERROR: no such socket here
        return struct.unpack_from("=I", reply, 16 + 4 + 48 + 4)[0]  # inet_diag_msg.idiag_rqueue

    def close(self) -> None:
        if self.nl is not None:
            self.nl.close()
            self.nl = None


def parse_endpoint(url: str) -> tuple[str, str, int]:
    """'tcpin:HOST:PORT' -> ('tcpin', HOST, PORT). An empty host means 127.0.0.1 (loopback only)."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("tcpin", "udpin", "udpout"):
        raise PlantConfigError(
            f"bad --mavlink endpoint {url!r} (use tcpin:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT)"
        )
    kind, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise PlantConfigError(f"bad port in --mavlink endpoint {url!r}") from None
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise PlantConfigError(f"bad port in --mavlink endpoint {url!r}")
    return kind, host or "127.0.0.1", port


class Transport:
    """Base: register with a selector, send to every peer, close."""

    kind = "?"

    def __init__(self) -> None:
        self.on_data: DataCallback = lambda chan, data: None
        self.on_peer: Callable[[], None] = lambda: None  # a client connected (TCP) or first wrote (udpin)
        self.on_event: Callable[..., None] = lambda what, **info: None  # for the plant's record
        self.sel: selectors.BaseSelector | None = None
        self.bytes_dropped = 0
        self.bytes_sent = 0

    def backlog(self, now_wall: float) -> int:
        """Bytes sent that the slowest reading peer has not consumed yet (0: no such signal, as for UDP)."""
        return 0

    def register(self, sel: selectors.BaseSelector, on_data: DataCallback) -> None:
        self.sel = sel
        self.on_data = on_data

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def describe(self) -> dict[str, object]:
        raise NotImplementedError


class TcpServer(Transport):
    """tcpin: listen on HOST:PORT (0 = a free port), accept any number of clients, send to all."""

    kind = "tcpin"

    def __init__(self, host: str, port: int):
        super().__init__()
        self.host = host
        self.lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        _bind(self.lsock, (host, port), f"port {port} on {host}", f"listen on {host}:{port}")
        self.lsock.listen(4)
        self.lsock.setblocking(False)
        self.port = self.lsock.getsockname()[1]
        self.clients: dict[int, socket.socket] = {}  # channel id -> socket
        self._next_chan = 0
        self.pending: dict[int, bytearray] = {}
        self.consumers: dict[int, _Consumer] = {}
        self.peerq = PeerQueue()

    def unconsumed(self, chan: int) -> int:
        """Our own unsent buffer, the kernel's unsent bytes, and what the (local) peer has not read."""
        conn, buf = self.clients.get(chan), self.pending.get(chan)
        if conn is None or buf is None:
            return 0
        peer = self.peerq.rqueue(conn)
        if peer is None:  # a remote peer: all we can see is our send queue (unacked bytes included)
            return len(buf) + (_ioctl_int(conn, termios.TIOCOUTQ) or 0)
        return len(buf) + (_ioctl_int(conn, _SIOCOUTQNSD) or 0) + peer

    def backlog(self, now_wall: float) -> int:
        """The largest backlog of the clients that are reading. A client that has not consumed anything for
        STALL_WALL_S (or never has) holds nobody: the others and board time go on, what it does not read
        piles up to _TCP_BACKLOG_LIMIT and is dropped beyond; both transitions go to the record."""
        worst = 0
        for chan in list(self.clients):
            n = self.unconsumed(chan)
            reading, change = self.consumers[chan].transition(n, now_wall)
            if change is not None:
                self.on_event(change, channel=chan, unconsumed_bytes=n, bytes_dropped=self.bytes_dropped)
            if reading:
                worst = max(worst, n)
        return worst

    def register(self, sel: selectors.BaseSelector, on_data: DataCallback) -> None:
        super().register(sel, on_data)
        sel.register(self.lsock, selectors.EVENT_READ, self._accept)

    def _accept(self, mask: int) -> None:
        try:
            conn, _ = self.lsock.accept()
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._next_chan += 1  # never reuse an id: a new client must not inherit an old parser's bytes
        chan = self._next_chan
        self.clients[chan] = conn
        self.pending[chan] = bytearray()
        # holds board time only once seen consuming: an idle client that never reads holds nothing
        self.consumers[chan] = _Consumer(time.monotonic())
        assert self.sel is not None
        self.sel.register(conn, selectors.EVENT_READ, lambda m, c=chan: self._io(c, m))
        self.on_peer()

    def _io(self, chan: int, mask: int) -> None:
        conn = self.clients.get(chan)
        if conn is None:
            return
        if mask & selectors.EVENT_READ:
            try:
                data = conn.recv(65536)
            except BlockingIOError:
                data = None
            except OSError:
                data = b""
            if data == b"":
                self._drop(chan)
                return
            if data:
                self.on_data(chan, data)
        if mask & selectors.EVENT_WRITE:
            self._flush(chan)

    def _flush(self, chan: int) -> None:
        conn, buf = self.clients.get(chan), self.pending.get(chan)
        if conn is None or buf is None:
            return
        try:
            n = conn.send(buf) if buf else 0
            del buf[:n]
        except BlockingIOError:
            pass
        except OSError:
            self._drop(chan)
            return
        assert self.sel is not None
        want = selectors.EVENT_READ | (selectors.EVENT_WRITE if buf else 0)
        self.sel.modify(conn, want, lambda m, c=chan: self._io(c, m))

    def drop_clients(self) -> None:
        """Close every client connection (the board rebooting: SITL and USB boards drop theirs too)."""
        for chan in list(self.clients):
            self._drop(chan)

    def _drop(self, chan: int) -> None:
        conn = self.clients.pop(chan, None)
        self.pending.pop(chan, None)
        self.consumers.pop(chan, None)
        if conn is not None:
            assert self.sel is not None
            with contextlib.suppress(KeyError, ValueError):
                self.sel.unregister(conn)
            conn.close()

    def send(self, data: bytes) -> None:
        self.bytes_sent += len(data)
        self._send_to(list(self.clients), data)

    def send_except(self, chan: int, data: bytes) -> None:
        """To every client but `chan` (a frame routed from one client to the others)."""
        self._send_to([c for c in self.clients if c != chan], data)

    def _send_to(self, chans: list[int], data: bytes) -> None:
        for chan in chans:
            buf = self.pending[chan]
            if buf:
                if len(buf) > _TCP_BACKLOG_LIMIT:
                    self.bytes_dropped += len(data)
                else:
                    buf += data
                continue
            try:
                n = self.clients[chan].send(data)
            except BlockingIOError:
                n = 0
            except OSError:
                self._drop(chan)
                continue
            if n < len(data):
                buf += data[n:]
                self._flush(chan)

    def close(self) -> None:
        for chan in list(self.clients):
            self._drop(chan)
        if self.sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self.sel.unregister(self.lsock)
        self.lsock.close()
        self.peerq.close()

    def describe(self) -> dict[str, object]:
        return {
            "endpoint": f"tcpin:{self.host}:{self.port}",
            "mavlink_url": f"tcp:{self.host}:{self.port}",
            "port": self.port,
        }


class UdpLink(Transport):
    """udpin (bind, answer whoever sent last) or udpout (send to a fixed address, read replies)."""

    def __init__(self, kind: str, host: str, port: int):
        super().__init__()
        self.kind = kind
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peers: list[tuple[str, int]] = []
        if kind == "udpin":
            _bind(self.sock, (host, port), f"UDP port {port} on {host}", f"bind UDP {host}:{port}")
        else:
            _bind(self.sock, (host if host.startswith("127.") else "", 0), f"UDP port {port} on {host}",
                  f"bind UDP {host}:{port}")
            self.peers.append((host, port))
        self.sock.setblocking(False)
        self.host = host
        self.port = self.sock.getsockname()[1] if kind == "udpin" else port

    def register(self, sel: selectors.BaseSelector, on_data: DataCallback) -> None:
        super().register(sel, on_data)
        sel.register(self.sock, selectors.EVENT_READ, self._read)

    def _read(self, mask: int) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except OSError:  # nothing more to read now, or ICMP port unreachable from a peer that went away
                return
            if self.kind == "udpin" and addr not in self.peers:
                self.peers.append(addr)
                del self.peers[:-4]  # keep the last few peers
                self.on_peer()
            self.on_data(hash(addr) & 0x7FFFFFFF, data)

    def send(self, data: bytes) -> None:
        for addr in self.peers:
            try:
                self.sock.sendto(data, addr)
            except OSError:  # a full buffer, a peer that went away (ConnectionRefusedError): dropped
                self.bytes_dropped += len(data)

    def close(self) -> None:
        if self.sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self.sel.unregister(self.sock)
        self.sock.close()

    def describe(self) -> dict[str, object]:
        client = "udpout" if self.kind == "udpin" else "udpin"
        return {
            "endpoint": f"{self.kind}:{self.host}:{self.port}",
            "mavlink_url": f"{client}:{self.host}:{self.port}",
            "port": self.port,
        }


class Pty(Transport):
    """A pseudo-terminal like a board (or a scale) on USB: clients open `path` as a serial port.

    We keep the slave end open ourselves so reading the master never fails with EIO while no client
    has the port open; what we write then waits in the terminal's buffer (and is dropped when full).
    """

    kind = "pty"

    def __init__(self, name: str = "pty"):
        super().__init__()
        self.name = name
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self._sends = 0
        self.consumer = _Consumer()

    def backlog(self, now_wall: float) -> int:
        n = self._pending()
        return n if self.consumer.update(n, now_wall) else 0

    def _pending(self) -> int:
        """Bytes written but not yet read by the client."""
        try:
            return struct.unpack("i", fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0"))[0]
        except OSError:
            return 0

    def register(self, sel: selectors.BaseSelector, on_data: DataCallback) -> None:
        super().register(sel, on_data)
        sel.register(self.master, selectors.EVENT_READ, self._read)

    def _read(self, mask: int) -> None:
        try:
            data = os.read(self.master, 65536)
        except OSError:  # nothing to read now (BlockingIOError), or the terminal is gone
            return
        if data:
            self.on_data(0, data)

    def send(self, data: bytes) -> None:
        self._sends += 1
        if self._sends % 50 == 0 and self._pending() > _PTY_STALE_BYTES:
            # nobody is reading (no client has the port open): a USB board's output is lost then too,
            # and a client that opens the port later must not first read seconds-old messages
            with contextlib.suppress(OSError):
                termios.tcflush(self.slave, termios.TCIFLUSH)
            self.consumer.last = 0  # our flush, not a reader: no sign of consumption
        self.bytes_sent += len(data)
        try:
            n = os.write(self.master, data)
            if n < len(data):
                self.bytes_dropped += len(data) - n
        except OSError:  # the terminal's buffer is full (BlockingIOError), or it is gone: dropped
            self.bytes_dropped += len(data)

    def close(self) -> None:
        if self.sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self.sel.unregister(self.master)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def describe(self) -> dict[str, object]:
        return {"endpoint": f"pty:{self.path}", "mavlink_url": self.path, "path": self.path}


def open_transport(url: str | None, *, pty: bool = False) -> Transport:
    """The MAVLink transport for --mavlink URL or --mavlink-pty."""
    if pty:
        return Pty("mavlink")
    assert url is not None
    kind, host, port = parse_endpoint(url)
    if kind == "tcpin":
        return TcpServer(host, port)
    return UdpLink(kind, host, port)
