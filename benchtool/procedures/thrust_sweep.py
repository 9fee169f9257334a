"""The thrust sweep: a plan of PWM steps (dry-runnable), and the step kinds that drive one motor through the
board, read the scale, detect settling, and record every raw sample to raw.csv as it goes.

The plan is a list of steps (`plan_sweep`: `LevelStep`, `RampStep`, `CooldownStep`, each with `describe()`),
so `--dry-run` and the tests just list it. `run_sweep` runs `Tare`, the plan and `BackToIdle` through the
one executor (`procedures.plan.execute_plan`, which enters the `SafetyGuard`) against a `SweepContext`, whose
`command` and `sample` are everything a step does to the motor and the scale. It is paced by board time only
(scale samples are stamped with the board's clock), keeps the motor test alive by re-sending it well before
its timeout (so a dead host leaves the board to stop the motor by itself within `motor_timeout_s`), and
does everything that touches the motor through the `SafetyGuard`. The first command of every step waits
for its COMMAND_ACK: anything but ACCEPTED (DENIED, FAILED, UNSUPPORTED, no answer) trips the guard with
one line naming the command and the result (the keep-alives are checked as their acks come, by the
session's guard conditions). A motor that makes no thrust while its
PWM is well above idle (two levels at least NO_THRUST_ABOVE_IDLE_US above MOT_PWM_MIN whose thrust is within
the scale's noise of the tare) trips it too: "no thrust at 1,300 us: motor not turning, or the scale is not
under it".

Settling: a step is settled when, over the last `window_s` of samples, either the spread (max - min) is below
the threshold (`SettleSpec.threshold_N`), or, in "auto" mode, the two halves of the window agree within
three standard errors (plus 0.2 % of the level, for vibration), and at least `min_s` has passed. If neither
happens within `timeout_s` the step is averaged anyway but its samples are flagged unsettled (settled = 0),
so the fit leaves them out.
"""

from __future__ import annotations

import math
import random
import statistics
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from benchtool.devices.ports import MotorBoard, Telemetry
from benchtool.devices.scales import Sample, Scale, ScaleError
from benchtool.procedures.plan import ExecutionContext, Outcome, PlanStep, execute_plan
from benchtool.procedures.safety import SafetyGuard, SafetyStop
from benchtool.protocols.board_contract import EVENT_MESSAGE
from benchtool.records.rawcsv import RawCsvWriter
from benchtool.units import STANDARD_GRAVITY_M_S2

G0 = STANDARD_GRAVITY_M_S2
SWEEP_MODES = ("up", "down", "updown", "random", "ramp")
#: wall time the first command of a step waits for its COMMAND_ACK
ACK_TIMEOUT_S = 1.0
#: a level this far above MOT_PWM_MIN spins any motor (ESCs start within ~100 us): no thrust there is a fault
NO_THRUST_ABOVE_IDLE_US = 150.0
#: "within the scale's noise of the tare": 3 standard deviations of the tared idle readings, at least 1 gf
NO_THRUST_FLOOR_N = 0.00981
#: after the board's motor test timed out under a sweep (a stalled host), the readings of this long (board
#: time) are flagged "lapsed" while the motor spins back up: ten time constants of a 0.1 s motor
LAPSE_RECOVERY_S = 1.0
#: this many timeouts in one sweep end it: the host or the scale cannot keep the motor test alive
MAX_LAPSES = 3

#: The streams during a sweep (Hz): what it reads, faster, and the fast attitude/controller streams off, since
#: on an accelerated plant (or a slow host) parsing them would delay every reading. They stay so until the
#: board reboots, so the sweep's caller restores them (`benchtool.procedures.bench_session`).
SWEEP_STREAM_RATES: dict[str, float | None] = {
    "HEARTBEAT": 4.0, "SYS_STATUS": 10.0, "BATTERY_STATUS": 10.0, "SERVO_OUTPUT_RAW": 20.0,
    "ATTITUDE": 0.0, "ATTITUDE_QUATERNION": 0.0, "ATTITUDE_TARGET": 0.0, EVENT_MESSAGE: 0.0,
}


@dataclass(frozen=True)
class SweepStep:
    """A step of the plan (what the dry run lists): its place, its PWM and its time. The kinds below say what
    it does: `LevelStep` (settle, then average), `RampStep` (continuous samples), `CooldownStep` (idle)."""

    index: int
    sweep: int  # repetition number
    direction: str  # "up", "down", "random" or "cooldown"
    pwm_us: float
    dwell_s: float  # a ramp: its duration
    ramp_us_per_s: float = 0.0  # > 0: a ramp from the previous step's PWM to pwm_us at this rate

    def describe(self) -> str:
        what = (f"ramp {self.ramp_us_per_s:g} us/s, {self.dwell_s:g} s" if self.ramp_us_per_s > 0
                else f"dwell {self.dwell_s:g} s")
        return f"step {self.index:3d}  sweep {self.sweep}  {self.direction:8s} {self.pwm_us:7.1f} us  {what}"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    def execute(self, ctx: SweepContext) -> None:
        ctx.step, ctx.sweep, ctx.direction = self.index, self.sweep, self.direction
        self.run(ctx)

    def run(self, ctx: SweepContext) -> None:
        raise NotImplementedError(f"{type(self).__name__} is not a step kind (use LevelStep, RampStep or "
                                  "CooldownStep)")


@dataclass(frozen=True)
class SettleSpec:
    threshold_N: float | None = None  # None: auto
    window_s: float = 0.6
    min_s: float = 0.3
    timeout_s: float = 6.0


@dataclass
class StepResult:
    index: int
    sweep: int
    direction: str
    pwm_us: float
    settled: bool
    settle_s: float
    n: int
    thrust_N: float
    thrust_sd_N: float
    voltage_V: float
    current_A: float


def pwm_levels(lo: float, hi: float, step: float) -> list[float]:
    if step <= 0 or hi < lo:
        raise ValueError(f"bad PWM range {lo:g}:{hi:g}:{step:g} (need lo <= hi and step > 0)")
    n = int(math.floor((hi - lo) / step + 1e-9))
    return [lo + i * step for i in range(n + 1)]


def plan_sweep(lo: float, hi: float, step: float, *, mode: str = "up", repeat: int = 1, dwell_s: float = 2.0,
               cooldown_s: float = 0.0, idle_pwm_us: float = 1000.0, seed: int = 0,
               ramp_us_per_s: float = 20.0) -> list[SweepStep]:
    """The steps of a sweep; a cooldown (at `idle_pwm_us`) between repetitions when `cooldown_s` > 0.

    "ramp": a step to `lo` (settled and averaged like any step: a plateau, and a step response that shows
    the motor's time constant), then a ramp up to `hi` and back down to `lo` at `ramp_us_per_s`, sampled
    continuously (benchtool fit reads it as quasi-static data, the up and down ramps apart)."""
    if mode not in SWEEP_MODES:
        raise ValueError(f"unknown sweep {mode!r} (choose from {', '.join(SWEEP_MODES)})")
    if repeat < 1:
        raise ValueError("repeat must be at least 1")
    if mode == "ramp":
        if not ramp_us_per_s > 0 or not hi > lo:
            raise ValueError(f"a ramp needs LO < HI and a positive rate (got {lo:g}:{hi:g}, "
                             f"{ramp_us_per_s:g} us/s)")
        ramp_s = (hi - lo) / ramp_us_per_s
        plan: list[SweepStep] = []
        for k in range(repeat):
            if k and cooldown_s > 0:
                plan.append(CooldownStep(len(plan), k, "cooldown", idle_pwm_us, cooldown_s))
            plan.append(LevelStep(len(plan), k, "up", lo, dwell_s))
            plan.append(RampStep(len(plan), k, "up", hi, ramp_s, ramp_us_per_s))
            plan.append(RampStep(len(plan), k, "down", lo, ramp_s, ramp_us_per_s))
        return plan
    levels = pwm_levels(lo, hi, step)
    rng = random.Random(seed)
    steps: list[SweepStep] = []
    for k in range(repeat):
        if k and cooldown_s > 0:
            steps.append(CooldownStep(len(steps), k, "cooldown", idle_pwm_us, cooldown_s))
        if mode == "up":
            seq = [(p, "up") for p in levels]
        elif mode == "down":
            seq = [(p, "down") for p in reversed(levels)]
        elif mode == "updown":
            seq = [(p, "up") for p in levels] + [(p, "down") for p in reversed(levels[:-1])]
        else:
            shuffled = levels[:]
            rng.shuffle(shuffled)
            seq = [(p, "random") for p in shuffled]
        base = len(steps)
        steps.extend(LevelStep(base + i, k, d, p, dwell_s) for i, (p, d) in enumerate(seq))
    return steps


def expected_duration_s(plan: list[SweepStep], settle: SettleSpec, tare_s: float = 1.5
                        ) -> tuple[float, float]:
    """(expected, worst case) duration in seconds of board time."""
    typical = worst = tare_s
    for s in plan:
        if s.direction == "cooldown" or s.ramp_us_per_s > 0:
            typical += s.dwell_s
            worst += s.dwell_s
        else:
            typical += max(settle.min_s, settle.window_s) + s.dwell_s
            worst += settle.timeout_s + s.dwell_s
    return typical, worst


def _settled(win: list[tuple[float, float]], spec: SettleSpec, noise_N: float) -> bool:
    vals = [v for _, v in win]
    if len(vals) < 4:
        return False
    if spec.threshold_N is not None:
        return max(vals) - min(vals) <= spec.threshold_N
    half = len(vals) // 2
    a, b = vals[:half], vals[half:]
    sd = max(statistics.pstdev(vals), noise_N)
    se = sd * math.sqrt(1 / len(a) + 1 / len(b))
    return abs(statistics.fmean(b) - statistics.fmean(a)) <= 3 * se + 0.002 * abs(statistics.fmean(vals))


@dataclass
class SweepConfig:
    motor: int = 1  # MAV_CMD_DO_MOTOR_TEST's number (the test order, A = 1); with use_servo, the output
    lever_ratio: float = 1.0  # thrust per unit of force on the scale (stand geometry)
    motor_timeout_s: float = 1.0  # the board stops the motor by itself this long after the last command
    keepalive_s: float = 0.25  # re-send the motor test this often (board time; at most a quarter timeout)
    tare_samples: int = 20
    use_servo: bool = False  # MAV_CMD_DO_SET_SERVO instead of the motor test
    scale_silence_s: float = 1.0  # the guard's scale watch (--scale-silence): how long a reading may take


Progress = Callable[[int, StepResult | None, dict[str, float]], None]


@dataclass
class SweepContext(ExecutionContext):
    """A sweep under way: its devices, its record (raw.csv, a row per scale reading), its settings, and the
    state the steps share (the PWM commanded and when, where the plan is, the tare, the step results).
    `command` and `sample` are everything a step does to the motor and the scale."""

    board: MotorBoard
    scale: Scale
    writer: RawCsvWriter
    settle: SettleSpec
    config: SweepConfig
    progress: Progress | None = None
    idle: float = 1000.0  # MOT_PWM_MIN, read by the tare (the first step)
    pwm: float = 1000.0
    last_cmd_t: float = -math.inf
    step: int = -1
    sweep: int = 0
    direction: str = "idle"
    tared: bool = False
    tare_g: float = math.nan
    noise_N: float = 0.0
    results: list[StepResult] = field(default_factory=list)
    dead_levels: list[float] = field(default_factory=list)  # PWM levels well above idle that made no thrust
    finished: bool = False  # every step ran, back to idle at the end
    watched: int | None = None  # the output whose SERVO_OUTPUT_RAW echo times a step (None: not known)
    lapses: int = 0  # times the board's motor test timed out under a running sweep (a stalled host)
    recovering_until: float = -math.inf  # board time: samples until then are "lapsed"
    last_lapsed: bool = False  # the latest sample was taken while the motor had stopped or was recovering

    def begin(self) -> None:
        """Read MOT_PWM_MIN (1000 us when the board does not say) and start there; find the output that
        SERVO_OUTPUT_RAW shows the motor on, and stop before anything moves if the frame has no such motor
        (ArduCopter would accept it and spin nothing)."""
        self.idle = self.pwm = self.board.pwm_min()
        # a servo is its own output; a motor test's number is the motor's test order, which the board's
        # frame maps to an output (quad X: motor 2 is output 4)
        target = None if self.config.use_servo else self.board.motor_test_target(self.config.motor)
        self.watched = self.config.motor if target is None else target.output
        missing = None if target is None else target.missing()
        if missing is not None:
            self.guard.trip(missing)
            raise SafetyStop(missing)

    @property
    def factor(self) -> float:
        """Grams on the scale -> newtons of thrust."""
        return self.config.lever_ratio * G0 / 1000.0

    def command(self, pwm: float, confirm: bool = False) -> None:
        """The motor to `pwm` (through the guard); with `confirm`, wait for the COMMAND_ACK and trip the
        guard on anything but ACCEPTED."""
        board, guard, config = self.board, self.guard, self.config
        mav = board.mavlink
        cmd_id = mav.MAV_CMD_DO_SET_SERVO if config.use_servo else mav.MAV_CMD_DO_MOTOR_TEST
        ticket = board.ack_ticket(cmd_id) if confirm else None
        if config.use_servo:
            guard.command(board.set_servo, config.motor, pwm)
        else:
            guard.command(board.motor_test, config.motor, pwm, config.motor_timeout_s)
        self.pwm, self.last_cmd_t = pwm, board.board_time_s
        if ticket is not None:  # waited for outside the guard's lock: a trip meanwhile is not held up
            what = f"{'output' if config.use_servo else 'motor'} {config.motor} at {pwm:,.0f} µs"
            problem = board.refusal(cmd_id, what, board.wait_ack(ticket, ACK_TIMEOUT_S))
            if problem is not None:
                guard.trip(problem)
                raise SafetyStop(problem)

    def sample(self, phase: str, settled: bool) -> tuple[float, float, float, float]:
        """The next scale reading, recorded (raw.csv) and fed to the guard; the motor test kept alive."""
        s = self._next_reading(phase)
        volts, amps = self.board.battery()
        thrust = s.grams * self.factor
        self.last_lapsed = self._lapsed(s.t_s, phase)
        if self.last_lapsed:  # the board did not drive pwm_us for this reading: kept, flagged, never averaged
            phase, settled = "lapsed", False
        self.writer.row(t_s=s.t_s, sweep=self.sweep, direction=self.direction, step=self.step,
                        pwm_us=self.pwm, raw=s.raw, raw_unit=s.unit, thrust_N=thrust, voltage_V=volts,
                        current_A=amps, settled=settled, phase=phase)
        if self.tared:
            self.guard.update(thrust_N=abs(thrust), current_A=amps, voltage_V=volts)
        else:  # before the tare the reading includes the rig's weight: not a thrust to limit
            self.guard.update(current_A=amps, voltage_V=volts)
        if s.t_s - self.last_cmd_t >= self._keepalive_s and phase != "tare":
            self.command(self.pwm)
        return s.t_s, thrust, volts, amps

    @property
    def _keepalive_s(self) -> float:
        return min(self.config.keepalive_s, self.config.motor_timeout_s / 4)

    def _next_reading(self, phase: str) -> Sample:
        """The next scale reading, waited for in slices of the keep-alive period: a scale slower than the
        motor test's timeout (a 0.5 Hz load-cell amplifier with --scale-silence 3) must not let the board
        stop the motor between two readings. Between slices the guard is checked (its scale watch ends a
        silent scale's run) and the keep-alive goes out when due. ScaleError past twice the scale watch's
        limit (the guard's own watch trips first)."""
        last = self.scale.latest()
        after = last.seq if last else -1
        limit_s = max(1.5, 2.0 * self.config.scale_silence_s)
        waited = 0.0
        while True:
            slice_s = min(self._keepalive_s, limit_s - waited)
            try:
                return self.scale.wait_sample(after, timeout_s=slice_s)
            except ScaleError:
                waited += slice_s
                if waited >= limit_s - 1e-9:
                    raise
            self.guard.check()
            if phase != "tare" and self.board.board_time_s - self.last_cmd_t >= self._keepalive_s:
                self.command(self.pwm)

    def _lapsed(self, t_s: float, phase: str) -> bool:
        """Whether a reading at board time t_s came after the board's motor test timed out: the host stalled
        longer than motor_timeout_s between two commands (seen at the plant's speed 20 under load: 1.25 s of
        board time, 62 ms of the host's), so the board stopped the motor by itself, as it should, and the
        reading is of a stopped or spinning-up motor, not of pwm_us. The keep-alive below restarts the test;
        the readings of the next LAPSE_RECOVERY_S are flagged too (the motor spinning back up)."""
        if phase == "tare" or self.config.use_servo:  # a servo output holds its PWM: no timeout
            return False
        gap = t_s - self.last_cmd_t
        if self.pwm > self.idle and gap > self.config.motor_timeout_s:
            self.lapses += 1
            self.recovering_until = t_s + LAPSE_RECOVERY_S
            if self.lapses >= MAX_LAPSES:  # not a stall now and then: nothing keeps the motor running
                problem = (f"the board's motor test timed out {self.lapses} times (the last after "
                           f"{gap:.2f} s of board time without a command; its timeout is "
                           f"{self.config.motor_timeout_s:g} s): the host or the scale is too slow to keep "
                           "the motor test alive")
                self.guard.trip(problem)
                raise SafetyStop(problem)
        return t_s <= self.recovering_until

    def live(self, index: int, result: StepResult | None, thrust: float, volts: float, amps: float) -> None:
        if self.progress:
            self.progress(index, result, {"thrust_N": thrust, "voltage_V": volts, "current_A": amps})

    def result(self) -> dict[str, Any]:
        return {"steps": [asdict(r) for r in self.results], "tare_g": self.tare_g, "noise_N": self.noise_N,
                "pwm_idle_us": self.idle, "motor_test_lapses": self.lapses}


@dataclass(frozen=True)
class Tare:
    """Motor at minimum, the stand left 0.5 s to come to rest, then the scale zeroed in software and its
    noise measured at idle (the no-thrust check's dead band)."""

    def describe(self) -> str:
        return "tare: motor at minimum for 0.5 s, then zero the scale and measure its noise"

    def execute(self, ctx: SweepContext) -> None:
        ctx.begin()
        ctx.guard.check()
        if ctx.board.armed:
            # a sweep runs by motor test, on a disarmed board: on an armed ArduCopter the test is accepted,
            # but a script's overrides hold the motors, and the test's end disarms the motor layer only
            # (the arming state stays armed: plant/commands.py, motor_test)
            problem = "the board is armed: disarm it before a thrust sweep (it runs by motor test)"
            ctx.guard.trip(problem)
            raise SafetyStop(problem)
        t0 = ctx.board.board_time_s
        while ctx.board.board_time_s < t0 + 0.5:
            ctx.sample("tare", False)
        ctx.tare_g = ctx.scale.tare(samples=ctx.config.tare_samples)
        ctx.tared = True
        idle_vals = [ctx.sample("tare", False)[1] for _ in range(ctx.config.tare_samples)]
        ctx.noise_N = statistics.pstdev(idle_vals) if len(idle_vals) > 1 else 0.0


@dataclass(frozen=True)
class LevelStep(SweepStep):
    """Command the level (its COMMAND_ACK awaited), wait until the thrust settles (or `settle.timeout_s`),
    then average it over `dwell_s`; two levels well above idle with no thrust trip the guard."""

    def run(self, ctx: SweepContext) -> None:
        ctx.command(self.pwm_us, confirm=True)
        # time the step from when the board reports driving the new PWM (SERVO_OUTPUT_RAW), when it does:
        # a command can reach the board late, and samples from before the change must not count as settled
        t_start = _wait_output(ctx.board, ctx.watched, self.pwm_us, ctx.board.board_time_s,
                               lambda: ctx.sample("settle", False))
        settled = self._settle(ctx, t_start)
        t_settle = ctx.board.board_time_s - t_start
        vals: list[tuple[float, float, float]] = []
        t_dwell = ctx.board.board_time_s
        while ctx.board.board_time_s < t_dwell + self.dwell_s or not vals:
            _, thrust, volts, amps = ctx.sample("dwell", settled)
            if ctx.last_lapsed:
                continue
            vals.append((thrust, volts, amps))
            ctx.live(self.index, None, thrust, volts, amps)
        th = [v[0] for v in vals]
        res = StepResult(self.index, self.sweep, self.direction, self.pwm_us, settled, t_settle, len(vals),
                         statistics.fmean(th), statistics.pstdev(th) if len(th) > 1 else 0.0,
                         _nanmean([v[1] for v in vals]), _nanmean([v[2] for v in vals]))
        ctx.results.append(res)
        self._check_thrust(ctx, res)
        ctx.live(self.index, res, res.thrust_N, res.voltage_V, res.current_A)

    def _settle(self, ctx: SweepContext, t_start: float) -> bool:
        """Sample until the window of the last `window_s` is settled (True) or the timeout passes (False)."""
        spec = ctx.settle
        win: list[tuple[float, float]] = []
        while True:
            t, thrust, volts, amps = ctx.sample("settle", False)
            if ctx.last_lapsed:  # the motor stopped: settling starts again once it is back
                win = []
            elif t >= t_start:
                win.append((t, thrust))
            # the window: the last window_s of board time, but never fewer than 5 samples (a slow scale)
            win = [w for i, w in enumerate(win) if w[0] >= t - spec.window_s or i >= len(win) - 5]
            full = bool(win) and win[0][0] <= t - 0.8 * spec.window_s
            if t - t_start >= spec.min_s and full and _settled(win, spec, ctx.noise_N):
                return True
            if t - t_start >= spec.timeout_s:
                return False
            if not win:
                continue
            ctx.live(self.index, None, thrust, volts, amps)

    def _check_thrust(self, ctx: SweepContext, res: StepResult) -> None:
        dead_band_N = max(3 * ctx.noise_N, NO_THRUST_FLOOR_N)
        if self.pwm_us >= ctx.idle + NO_THRUST_ABOVE_IDLE_US and abs(res.thrust_N) <= dead_band_N:
            ctx.dead_levels.append(self.pwm_us)
            if len(ctx.dead_levels) >= 2:
                problem = (f"no thrust at {max(ctx.dead_levels):,.0f} µs: motor not turning, or the scale is "
                           "not under it")
                ctx.guard.trip(problem)
                raise SafetyStop(problem)


@dataclass(frozen=True)
class RampStep(SweepStep):
    """Move the PWM from where it is to `pwm_us` at `ramp_us_per_s` of board time, commanding each whole
    microsecond as the ramp reaches it (the outputs resolve 1 us, and ArduPilot truncates a motor test's PWM
    to an integer: a fractional command would be recorded higher than it was driven), a sample recorded
    (phase "ramp") at each scale reading with the PWM commanded at the time."""

    def run(self, ctx: SweepContext) -> None:
        pos, end = float(ctx.pwm), self.pwm_us
        sign = 1.0 if end >= pos else -1.0
        t_prev = ctx.board.board_time_s
        while True:
            # the ramp advances with board time, but never by more than 0.2 s worth at once: when the host
            # stalls (a busy machine; the plant's board time runs on), the ramp pauses instead of jumping, so
            # no sample is taken in the transient that a jump would cause
            now = ctx.board.board_time_s
            pos += sign * self.ramp_us_per_s * min(max(now - t_prev, 0.0), 0.2)
            t_prev = now
            done = (pos - end) * sign >= 0
            target = end if done else pos
            if round(target) != ctx.pwm:
                ctx.command(float(round(target)))
            ctx.sample("ramp", False)
            if done:
                return


@dataclass(frozen=True)
class CooldownStep(SweepStep):
    """Idle (`pwm_us`, MOT_PWM_MIN-ish) for `dwell_s` between repetitions, sampled, not averaged."""

    def run(self, ctx: SweepContext) -> None:
        ctx.command(self.pwm_us, confirm=True)
        t_start = ctx.board.board_time_s
        while ctx.board.board_time_s < t_start + self.dwell_s:
            ctx.sample("cooldown", False)


@dataclass(frozen=True)
class BackToIdle:
    """The motor back to MOT_PWM_MIN before leaving (the guard's exit stops the motors as well)."""

    def describe(self) -> str:
        return "back to idle (MOT_PWM_MIN)"

    def execute(self, ctx: SweepContext) -> None:
        ctx.command(ctx.idle)
        ctx.finished = True


def sweep_steps(plan: list[SweepStep]) -> list[PlanStep]:
    """What the executor runs: the tare, the plan, and back to idle."""
    return [Tare(), *plan, BackToIdle()]


def run_sweep(
    board: MotorBoard,
    scale: Scale,
    plan: list[SweepStep],
    writer: RawCsvWriter,
    guard: SafetyGuard,
    settle: SettleSpec,
    config: SweepConfig,
    progress: Progress | None = None,
    *,
    on_enter: Callable[[], None] | None = None,
) -> tuple[dict[str, Any], Outcome]:
    """Run the plan inside `guard` (entered here; `on_enter` runs first inside it). Returns the result,
    {"steps": [...], "tare_g": .., "noise_N": .., "pwm_idle_us": ..} when every step ran (else {}), and how
    it ended."""
    ctx = SweepContext(board=board, guard=guard, writer=writer, scale=scale, settle=settle, config=config,
                       progress=progress)
    outcome = execute_plan(sweep_steps(plan), ctx, on_enter=on_enter)
    return (ctx.result() if ctx.finished else {}), outcome


def _wait_output(board: Telemetry, channel: int | None, pwm_us: float, t_cmd: float,
                 sample: Callable[[], object], timeout_s: float = 1.0) -> float:
    """Board time at which output `channel` was seen at `pwm_us`; `t_cmd` if the board does not echo it (or
    which output it drives is not known)."""
    if channel is None or board.output_pwm(channel) is None:
        return t_cmd
    while True:
        echo = board.output_pwm(channel)
        if echo is not None and abs(echo[0] - pwm_us) <= 1.0 and echo[1] >= t_cmd - 0.05:
            return max(echo[1], t_cmd)
        if board.board_time_s - t_cmd > timeout_s:
            return t_cmd  # no echo: carry on with the command time (the settle test still applies)
        sample()


def _nanmean(vals: list[float]) -> float:
    good = [v for v in vals if not math.isnan(v)]
    return statistics.fmean(good) if good else math.nan
