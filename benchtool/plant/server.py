"""The plant process: one selectors event loop driving the board, the physics and the scale on board time.

Board time t = (wall - wall_0) * speed. Like a board's main loop, each turn first reads and handles the
bytes that have arrived, then runs one tick: the events of the next scheduled instant (streams, the
control sample, scale polls, timeouts), the physics stepped at a fixed step up to it, or at most
POLL_STEP_S of physics when the next instant is further away. So a command is acted on at the first tick
after it arrives, in board time, however far behind the wall clock the plant is. When it is idle it
sleeps in select() until the next instant or until bytes arrive (then it brings the physics to now first).
If the host is too slow to keep up with --speed, board time slips (runs slower; it never jumps): clients
pace by board time, so what they see stays consistent, and commands never wait behind a batch of ticks.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import signal
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from benchtool.plant.board import Board, BoardOptions
from benchtool.plant.errors import PlantConfigError
from benchtool.plant.faults import Fault
from benchtool.plant.firmware import Firmware, FirmwareOptions
from benchtool.plant.link import Pty, TcpServer, Transport, open_transport
from benchtool.plant.physics import Physics
from benchtool.plant.record import Recorder
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import load_truth
from benchtool.protocols.scales import PROTOCOLS

SCALE_POLL_S = 0.0025  # board time between polls of the scale emulator (its rates are 10-80 Hz)
SCALE_PROTOCOLS = PROTOCOLS  # the scale grammars of benchtool.protocols.scales, one list
#: most board time simulated between two reads of the input: ArduCopter's 400 Hz main loop
POLL_STEP_S = 0.0025
#: further behind the wall clock than this and board time slips: a quarter second of board time (a quarter
#: second of wall time below speed 1). Input is read before every tick, so a lag never delays commands in
#: board time; the bound only says how much backlog is caught up (faster than --speed) after a stall of
#: the host rather than given up (at speed 20 it is 12.5 ms of wall time: stalls of 5-10 ms are common on
#: a shared host, and with a bound of 0.1 s board time slipped dozens of times a second).
_MAX_LAG_WALL_S = 0.25
_MAX_LAG_BOARD_S = 0.25
#: backpressure on stream links (TCP, pty) above speed 1: board time waits while a reading client has more
#: than this much board time's output unconsumed (our buffer + the kernel's queues), so a client that parses
#: slower than the plant streams sees board time slow down instead of falling seconds behind it
BACKLOG_BOARD_S = 0.1
_BACKLOG_MIN_B = 512  # the floor of that budget in bytes (the streams make ~8 kB per board second)
_BACKLOG_CHECK_WALL_S = 0.0005  # measure the backlog at most this often while running (a syscall or two)
_HOLD_POLL_WALL_S = 0.001  # while held: how often the backlog is measured again (input is read meanwhile)


@dataclass
class PlantConfig:
    mavlink: str | None = "tcpin:127.0.0.1:5760"
    mavlink_pty: bool = False
    speed: float = 1.0
    attitude_rate_hz: float = 50.0
    seed: int = 0
    airframe: str | None = None
    stand_motor: int | None = None
    com_offset_m: float | None = None
    soc: float | None = None
    scale_pty: bool = False
    scale_protocol: str = "mt-sics"
    scale_options: dict[str, float] = field(default_factory=dict)  # ScaleEmulator keyword options
    replay: str | None = None
    faults: list[Fault] = field(default_factory=list)
    record: str | None = None
    signing_key: bytes | None = None
    physics_hz: float = 1000.0
    sysid: int = 1
    wait_client: bool = False  # board time stands at 0 until the first MAVLink client appears
    firmware: FirmwareOptions = field(default_factory=FirmwareOptions)  # contract board, or stock ArduCopter
    onboard: str = "python"  # ONBOARD_CHOICES: the model in Python, or the shipped Lua script


#: --onboard: which implementation of the board's controller runs at every control sample
ONBOARD_CHOICES = ("python", "lua")


def make_onboard(kind: str, board: Board):
    """The Python model's onboard controller, or the shipped Lua script in a Lua VM (docs/onboard-lua.md)."""
    if kind == "lua":
        try:
            from benchtool.plant.lua_onboard import LuaOnboard
        except ImportError as exc:  # lupa is the optional 'lua' extra
            raise PlantConfigError(f"--onboard lua needs lupa (pip install 'benchtool[lua]'): {exc}") \
                from None
        return LuaOnboard(board)
    if kind != "python":
        raise PlantConfigError(f"--onboard: must be one of {', '.join(ONBOARD_CHOICES)}, got {kind!r}")
    from benchtool.plant.onboard import Onboard

    return Onboard(board.params)


def build_truth(cfg: PlantConfig):
    overrides: dict[tuple[str, str], Any] = {}
    if cfg.stand_motor is not None:
        overrides[("thrust_stand", "motor")] = cfg.stand_motor
    if cfg.com_offset_m is not None:
        overrides[("stand", "com_offset_m")] = cfg.com_offset_m
    return load_truth(cfg.airframe, seed=cfg.seed, overrides=overrides)


def describe_config(cfg: PlantConfig) -> dict[str, Any]:
    """What `--describe` prints: the truth for these options (and the scale's settings with --scale-pty)."""
    truth = build_truth(cfg)
    out = truth.describe()
    if cfg.scale_pty:
        scale = _make_scale(cfg, Physics(truth, dt_s=1.0 / cfg.physics_hz, seed=cfg.seed, soc=cfg.soc))
        out["scale"] = {"protocol": cfg.scale_protocol, **scale_settings(scale)}
    return out


class Plant:
    def __init__(self, cfg: PlantConfig):
        self.cfg = cfg
        self.closed = False
        # select() rather than epoll: a handful of fds, and its timeout has microsecond resolution where
        # epoll rounds up to whole milliseconds (that alone costs a 400 Hz stream ~1 ms of jitter)
        self.sel = selectors.SelectSelector()
        self.sched = Scheduler()
        self.transports: list[Transport] = []
        self.truth = build_truth(cfg)
        self.physics = Physics(self.truth, dt_s=1.0 / cfg.physics_hz, seed=cfg.seed, soc=cfg.soc)
        self.replay_frames = None
        if cfg.replay is not None:
            from benchtool.plant.replay import read_tlog

            self.replay_frames = read_tlog(cfg.replay)
        self.scale = None
        self.scale_link: Pty | None = None
        if cfg.scale_pty:
            self.scale = _make_scale(cfg, self.physics)
            self.physics.keep_load_history = True
        self.rec = Recorder(cfg.record)
        from benchtool.provenance import provenance

        self.rec.write(
            "header",
            0.0,
            **provenance("plant-record"),
            options=_jsonable_cfg(cfg),
            truth=self.truth.describe(),
        )
        try:
            self.link = open_transport(cfg.mavlink, pty=cfg.mavlink_pty)
            self.transports.append(self.link)
            if self.scale is not None:
                self.scale_link = Pty("scale")
                self.transports.append(self.scale_link)
        except BaseException:
            self.close()
            raise
        if self.replay_frames is None:
            board_opts = BoardOptions(cfg.attitude_rate_hz, cfg.signing_key, list(cfg.faults), cfg.sysid)
            self.board = Board(self.physics, self.sched, self._send, self.rec, board_opts)
            if isinstance(self.link, TcpServer):  # several clients: route heartbeats between them
                self.board.forward = self._forward
            try:
                self.board.onboard = make_onboard(cfg.onboard, self.board)
            except BaseException:
                self.close()
                raise
            self.board.firmware = Firmware(self.board, cfg.firmware)
            self.board.firmware.on_down = getattr(self.link, "drop_clients", None)  # TCP: the link closes
        else:
            self.board = None
        self.t = 0.0
        self.slips = 0
        self.holds = 0  # times board time waited for a client to consume its backlog
        self.held_wall_s = 0.0
        # at speed 1 and below a client of a real board keeps up by design (and a real board never waits)
        self._backpressure = cfg.speed > 1.0 and self.link.kind in ("tcpin", "pty")
        self._next_check = 0.0
        self._replay_started = False
        self._clock_running = not cfg.wait_client
        self.wall0 = time.monotonic()
        self._stop = False
        # what the board sends during one tick goes out in one write at its end (a tick makes ~5 messages;
        # a send() each cost more than the control sample under load). UDP keeps a datagram per message.
        self._out = bytearray()
        self._coalesce = self.link.kind not in ("udpin", "udpout")
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)

    # --- what the launcher reads -----------------------------------------------------------------
    def ready_info(self) -> dict[str, Any]:
        link = self.link.describe()
        return {
            "ready": True,
            "pid": os.getpid(),
            "mavlink": link,
            "mavlink_url": link["mavlink_url"],
            "mavlink_pty": link.get("path"),
            "scale_pty": self.scale_link.path if self.scale_link else None,
            "scale_protocol": self.cfg.scale_protocol if self.scale_link else None,
            "record": self.cfg.record,
            "speed": self.cfg.speed,
            "replay": self.cfg.replay,
            "signing": self.cfg.signing_key is not None,
            "faults": [f.spec() for f in self.cfg.faults],
            "firmware": asdict(self.cfg.firmware),
            "truth": self.describe(),
        }

    def describe(self) -> dict[str, Any]:
        """The truth, plus the scale's noise and rate settings when a scale is served."""
        out = self.truth.describe()
        if self.scale is not None:
            out["scale"] = {"protocol": self.cfg.scale_protocol, **scale_settings(self.scale)}
        return out

    # --- the loop --------------------------------------------------------------------------------
    def now(self) -> float:
        if not self._clock_running:
            return self.t
        return (time.monotonic() - self.wall0) * self.cfg.speed

    def _on_peer(self) -> None:
        if not self._clock_running:
            self._clock_running = True
            self.wall0 = time.monotonic() - self.t / self.cfg.speed
        if self.replay_frames is not None:
            self._schedule_replay()

    def request_stop(self, *_: object) -> None:
        self._stop = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def _set_time(self, t: float) -> None:
        self.t = t
        if self.board is not None:
            self.board.t = t

    def _tick(self, target: float) -> None:
        """One tick of board time toward `target` (the wall clock's board time; the next instant is due)."""
        nxt = self.sched.next_time()
        if nxt is None or nxt > target:
            return
        ph = self.physics
        if nxt - self.t > POLL_STEP_S + 1e-9:  # a long way to the next instant: some physics, then read again
            t = self.t + POLL_STEP_S
            ph.advance_to(t)
            self._set_time(t)
            return
        ph.advance_to(nxt)
        self._set_time(max(self.t, nxt))
        while (ev := self.sched.pop_due(nxt)) is not None:  # every event of this instant, in order
            t_ev, fn = ev
            fn(t_ev)
        lag = target - self.t
        if lag > min(_MAX_LAG_WALL_S * self.cfg.speed, _MAX_LAG_BOARD_S):
            # cannot keep up: let board time slip rather than race through the backlog
            self.wall0 += lag / self.cfg.speed
            self.slips += 1

    def backlog_budget_b(self) -> int:
        """Bytes of output allowed unconsumed: BACKLOG_BOARD_S of board time at the output rate so far."""
        rate = self.link.bytes_sent / self.t if self.t > 1.0 else 0.0
        return max(_BACKLOG_MIN_B, int(BACKLOG_BOARD_S * rate))

    def _over_budget(self) -> bool:
        if not self._backpressure:
            return False
        now = time.monotonic()
        if now < self._next_check:
            return False
        self._next_check = now + _BACKLOG_CHECK_WALL_S
        return self.link.backlog(now) > self.backlog_budget_b()

    def _hold(self) -> None:
        """Board time stands still until the client has consumed most of its backlog; input is handled
        meanwhile (at the held board time) and what it makes is sent. Nothing is dropped or reordered."""
        self.holds += 1
        start = time.monotonic()
        while not self._stop:
            self._read_input(_HOLD_POLL_WALL_S)  # also writes out our buffer as the socket drains
            self._flush()
            if self.link.backlog(time.monotonic()) <= self.backlog_budget_b() // 2:
                break
        now = time.monotonic()
        self.held_wall_s += now - start
        self.wall0 = now - self.t / self.cfg.speed  # board time resumes where it stood: it slowed, not jumped
        self._next_check = now + _BACKLOG_CHECK_WALL_S

    def _read_input(self, timeout: float | None) -> None:
        """Handle whatever bytes have arrived (waiting up to `timeout` wall seconds for some)."""
        for key, mask in self.sel.select(timeout):
            if self._stop:
                break
            key.data(mask)

    def _bring_to_now(self) -> None:
        """After a sleep: the physics to now, without passing an instant whose events have not run."""
        target = self.now()
        nxt = self.sched.next_time()
        upto = target if nxt is None else min(target, nxt)
        if upto > self.t:
            self.physics.advance_to(upto)
            self._set_time(upto)

    def _send(self, data: bytes) -> None:
        if self._coalesce:
            self._out += data
        else:
            self.link.send(data)

    def _forward(self, chan: int, frame: bytes) -> None:
        self._flush()  # after what the board sent before it
        assert isinstance(self.link, TcpServer)
        self.link.send_except(chan, frame)

    def _on_link_event(self, what: str, **info: Any) -> None:
        self.rec.write("event", self.t, what=what, **info)

    def _flush(self) -> None:
        if self._out:
            data = bytes(self._out)
            self._out.clear()
            self.link.send(data)

    def _on_data(self, chan: int, data: bytes) -> None:
        if self.board is not None:
            self.board.on_data(chan, data)
        else:
            self.rec.write("rx", self.t, raw_hex=data.hex())

    def _on_scale_data(self, chan: int, data: bytes) -> None:
        assert self.scale is not None
        self.scale.handle_input(data, self.t)

    def _poll_scale(self, t: float) -> None:
        assert self.scale is not None and self.scale_link is not None
        out = self.scale.poll(t)
        if out:
            self.scale_link.send(out)

    def start(self) -> None:
        self.link.register(self.sel, self._on_data)
        self.link.on_event = self._on_link_event
        self.sel.register(self._wake_r, selectors.EVENT_READ, lambda mask: self._drain_wake())
        if self.scale_link is not None:
            self.scale_link.register(self.sel, self._on_scale_data)
            self.sched.every(SCALE_POLL_S, self._poll_scale, "scale-poll", 0.0)
            if self.board is not None:
                self.board.scale_fault = self.scale.set_fault
        if self.board is not None:
            self.board.start()
        elif isinstance(self.link, Pty) or self.link.kind == "udpout":
            self._schedule_replay()
        # a log replayed to nobody is lost: a replay starts with the first client (TCP accept, UDP datagram)
        self.link.on_peer = self._on_peer
        if isinstance(self.link, Pty) or self.link.kind == "udpout":
            self._clock_running = True  # no way to tell when a client appears
        self.wall0 = time.monotonic()

    def _schedule_replay(self) -> None:
        assert self.replay_frames is not None
        if self._replay_started:
            return
        self._replay_started = True
        frames = self.replay_frames
        t0 = self.t
        idx = [0]
        self.rec.write("event", t0, what="replay-start", frames=len(frames))

        def send_due(t: float) -> None:
            while idx[0] < len(frames) and t0 + frames[idx[0]][0] <= t + 1e-9:
                self.link.send(frames[idx[0]][1])
                idx[0] += 1
            if idx[0] < len(frames):
                self.sched.at(t0 + frames[idx[0]][0], send_due, "replay")
            else:
                self.rec.write("event", t, what="replay-end", frames=len(frames))

        self.sched.at(t0 + frames[0][0], send_due, "replay")

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass

    def run(self) -> dict[str, Any]:
        """Serve until request_stop() (or SIGINT/SIGTERM when installed). Returns the summary."""
        while not self._stop:
            self._flush()  # what the last tick or the last input made, before reading or sleeping again
            target = self.now()
            nxt = self.sched.next_time()
            if nxt is not None and nxt <= target:
                if self._over_budget():  # a client is behind: wait for it rather than stream past it
                    self._hold()
                    continue
                self._read_input(0.0)  # the board reads its input before every tick, at board time t
                if not self._stop:
                    self._tick(target)
                continue
            # nothing due: sleep until the next instant or until bytes arrive
            if nxt is None or not self._clock_running:  # board time stands still until a client comes
                timeout = 0.1
            else:
                timeout = min(max((nxt - target) / self.cfg.speed, 0.0), 0.1)
            ready = self.sel.select(timeout)
            if ready:
                self._bring_to_now()
            for key, mask in ready:
                if self._stop:
                    break
                key.data(mask)
        return self.shutdown()

    def shutdown(self) -> dict[str, Any]:
        """Motors to minimum, then close everything. Idempotent."""
        summary: dict[str, Any] = {
            "t_s": self.t,
            "slips": self.slips,
            "holds": self.holds,
            "held_wall_s": round(self.held_wall_s, 3),
        }
        if self.board is not None and not self.closed:
            from benchtool.plant.commands import stop_outputs

            stop_outputs(self.board, "shutdown")
            summary.update(self.board.summary())
            self._flush()
        if not self.closed:
            self.rec.write("end", self.t, **{k: v for k, v in summary.items() if k != "t_s"})
        self.close()
        return summary

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for tr in self.transports:
            tr.close()
        self.rec.close()
        for s in (getattr(self, "_wake_r", None), getattr(self, "_wake_w", None)):
            if s is not None:
                s.close()
        self.sel.close()


def install_signals(plant: Plant) -> None:
    signal.signal(signal.SIGTERM, plant.request_stop)
    signal.signal(signal.SIGINT, plant.request_stop)
    with contextlib.suppress(AttributeError, ValueError):
        signal.signal(signal.SIGHUP, plant.request_stop)


def _make_scale(cfg: PlantConfig, physics: Physics):
    from benchtool.plant.scale_emulator import ScaleEmulator  # only a plant with a scale needs it

    if cfg.scale_protocol not in SCALE_PROTOCOLS:
        raise PlantConfigError(
            f"unknown scale protocol {cfg.scale_protocol!r} (choose from {', '.join(SCALE_PROTOCOLS)})"
        )
    try:
        return ScaleEmulator(cfg.scale_protocol, physics.stand_load_g, seed=cfg.seed, **cfg.scale_options)
    except (TypeError, ValueError) as exc:
        raise PlantConfigError(f"scale: {exc}") from None


def scale_settings(scale: Any) -> dict[str, Any]:
    """The emulator's declared noise, drift, latency and rate (whatever of them it exposes)."""
    keys = ("rate_hz", "noise_g", "drift_g_per_s", "latency_s", "decimals", "unit", "capacity_g")
    return {k: getattr(scale, k) for k in keys if isinstance(getattr(scale, k, None), int | float | str)}


def _jsonable_cfg(cfg: PlantConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in cfg.__dict__.items():
        if k == "signing_key":
            out[k] = None if v is None else "<set>"
        elif k == "faults":
            out[k] = [f.spec() for f in v]
        elif k == "firmware":
            out[k] = asdict(v)
        elif isinstance(v, Path):
            out[k] = str(v)
        else:
            out[k] = v
    return out
