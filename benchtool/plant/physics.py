"""The physics of the bench: four motors with lag, the one-axis roll stand, the battery, the thrust stand.

Pure-Python floats on purpose: the state is a handful of numbers and a fixed step must cost a few
microseconds so the plant keeps up at --speed 20 (numpy's per-call overhead would dominate).
Body frame FRD: positive roll lowers the right side; motor 3 is on the left (y = -d), motor 4 on the
right, so the roll torque is d (F3 - F4), as in the mixer (2.11).
"""

from __future__ import annotations

import bisect
import math
import random

from benchtool.plant.truth import Truth
from benchtool.units import STANDARD_GRAVITY_M_S2

G = STANDARD_GRAVITY_M_S2  # m/s^2
PWM_ZERO_US = 1000.0  # the ESCs' calibrated zero-throttle pulse (true; independent of MOT_PWM_MIN)


class Physics:
    """State and fixed-step integration of everything physical. Board time `t_s` starts at 0."""

    def __init__(self, truth: Truth, *, dt_s: float = 0.001, seed: int = 0, soc: float | None = None):
        self.truth = truth
        self.dt_s = dt_s
        self.rng = random.Random(f"benchtool-plant-noise-{seed}")
        st, mo, ba = truth.airframe["stand"], truth.airframe["motors"], truth.airframe["battery"]
        self.J = st["J_roll_kgm2"]
        self.d = st["arm_d_m"]
        self.b_visc = st["friction_viscous_Nms"]
        self.b_coul = st["friction_coulomb_Nm"]
        self.com_torque = st["mass_kg"] * G * st["com_offset_m"]  # N.m at 90 degrees
        self.roll_limit = math.radians(st["roll_limit_deg"])
        self.lag_a = math.exp(-dt_s / mo["lag_s"])
        self.cT_ref, self.cT_ref_V, self.cT_per_volt = (
            mo["cT_ref_N_per_us"],
            mo["cT_ref_voltage_V"],
            mo["cT_per_volt"],
        )
        self.u_lo, self.u_hi, self.u_dead = mo["u_lin_lo_us"], mo["u_lin_hi_us"], mo["u_dead_us"]
        # the rotor model (airframe [rotor] model = "rotor"): a real rotor's curve, no linear window
        self.rotor = dict(truth.airframe["rotor"]) if truth.thrust_model == "rotor" else None
        if self.rotor is not None:
            self.u_dead = self.rotor["start_us"]
        self.k_power = mo["power_W_per_N15"]
        self.capacity_As = ba["capacity_mAh"] * 3.6
        self.r_int = ba["internal_resistance_ohm"]
        self.idle_A = ba["idle_current_A"]
        self.gain = list(truth.motor_gain)
        self.stand_motor = int(truth.airframe["thrust_stand"]["motor"])
        self.lever = truth.airframe["thrust_stand"]["lever_ratio"]
        self.rig_g = truth.airframe["thrust_stand"]["rig_mass_g"]
        # state
        self.t_s = 0.0
        self.steps = 0
        self.roll = 0.0
        self.rate = 0.0
        self.u_cmd = [0.0, 0.0, 0.0, 0.0]  # pulse width above 1000 us commanded to the ESCs
        self.u_eff = [0.0, 0.0, 0.0, 0.0]  # after the motors' lag
        self.thrust = [0.0, 0.0, 0.0, 0.0]  # N, true
        self.failed = [False, False, False, False]
        self.soc = ba["soc_initial"] if soc is None else soc
        self.current_A = self.idle_A
        self.consumed_As = 0.0
        self.voltage_V = truth.ocv_V(self.soc) - self.current_A * self.r_int
        self._ocv = truth.ocv_V(self.soc)
        # the scale asks for the load at past times too (its stability window): keep a short history
        self.keep_load_history = False
        self._hist_t: list[float] = []
        self._hist_g: list[float] = []

    # --- inputs --------------------------------------------------------------------------------
    def set_pwm(self, index: int, pwm_us: float) -> None:
        """Command output `index` (0-based) to an absolute pulse width."""
        self.u_cmd[index] = min(max(pwm_us - PWM_ZERO_US, 0.0), 1000.0)

    def fail_motor(self, index: int) -> None:
        self.failed[index] = True

    def collapse_battery(self) -> None:
        """A failing pack: the charge is nearly gone and the internal resistance rises eightfold."""
        self.soc = min(self.soc, 0.03)
        self.r_int *= 8.0
        self._ocv = self.truth.ocv_V(self.soc)

    # --- integration ---------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Step until board time reaches t_s (to within one step)."""
        n = int((t_s - self.t_s) / self.dt_s + 1e-9)
        if n > 1 and self._quiescent():
            self._idle_steps(n)
            return
        for _ in range(n):
            self.step()

    def _quiescent(self) -> bool:
        """Motors off and below the dead band, the stand at rest and held by stiction: nothing moves."""
        return (
            self.rate == 0.0
            and not any(self.u_cmd)
            and max(self.u_eff) <= self.u_dead
            and abs(self.com_torque * math.sin(self.roll)) <= self.b_coul
        )

    def _idle_steps(self, n: int) -> None:
        """n steps at once in closed form while quiescent (what n calls of step() would give, to rounding):
        the lag decays geometrically, the battery drains at the idle current."""
        dt = self.dt_s
        decay = self.lag_a**n
        self.u_eff = [u * decay for u in self.u_eff]
        self.thrust = [0.0, 0.0, 0.0, 0.0]
        self.current_A = self.idle_A
        self.consumed_As += self.idle_A * n * dt
        self.soc = max(self.soc - self.idle_A * n * dt / self.capacity_As, 0.0)
        self.steps += n
        self._ocv = self.truth.ocv_V(self.soc)
        self.voltage_V = self._ocv - self.current_A * self.r_int
        self.t_s = self.steps * dt
        if self.keep_load_history:
            self._hist_t.append(self.t_s)
            self._hist_g.append(self.stand_load_g())

    def step(self) -> None:
        dt = self.dt_s
        a = self.lag_a
        v = self.voltage_V
        tr = self.truth
        power = 0.0
        u_eff, u_cmd, thrust, gain, failed = self.u_eff, self.u_cmd, self.thrust, self.gain, self.failed
        c = max(self.cT_ref * (1.0 + self.cT_per_volt * (v - self.cT_ref_V)), 0.0)  # Truth.c_T, inlined
        lo, hi = self.u_lo, self.u_hi
        rotor = self.rotor
        if rotor is not None:  # Truth.rotor_thrust_N, inlined: the voltage factor once per step
            vf = (max(v, 0.0) / rotor["ref_voltage_V"]) ** rotor["voltage_exponent"]
            r0, r1, r2, r3 = (rotor["start_N"], rotor["lin_N_per_us"], rotor["quad_N_per_us2"],
                              rotor["cubic_N_per_us3"])
        for i in range(4):
            u = u_cmd[i] + (u_eff[i] - u_cmd[i]) * a
            u_eff[i] = u
            if failed[i] or u <= self.u_dead:
                thrust[i] = 0.0
                continue
            if rotor is not None:
                x = min(u, 1000.0) - self.u_dead
                f = gain[i] * vf * max(r0 + x * (r1 + x * (r2 + x * r3)), 0.0)
            else:
                f = gain[i] * (c * u if lo <= u <= hi else tr.thrust_N(u, v))
            thrust[i] = f
            power += f * math.sqrt(f)
        # roll: drive torque, bearing friction (viscous + dry with stiction), centre-of-mass offset
        tau = self.d * (thrust[2] - thrust[3]) - self.com_torque * math.sin(self.roll)
        w = self.rate
        if w == 0.0:
            if abs(tau) <= self.b_coul:  # stiction holds the stand
                tau = 0.0
            else:
                tau -= math.copysign(self.b_coul, tau)
            w_new = tau / self.J * dt
        else:
            tau -= self.b_visc * w + math.copysign(self.b_coul, w)
            w_new = w + tau / self.J * dt
            if (w_new > 0.0) != (w > 0.0):
                w_new = 0.0  # dry friction stops the stand rather than reversing it within a step
        self.rate = w_new
        self.roll += w_new * dt
        if abs(self.roll) > self.roll_limit:  # the stand's stops: inelastic
            self.roll = math.copysign(self.roll_limit, self.roll)
            self.rate = 0.0
        # battery: current from motor power at the present terminal voltage
        self.steps += 1
        self.current_A = self.idle_A + self.k_power * power / max(v, 1.0)
        self.consumed_As += self.current_A * dt
        self.soc = max(self.soc - self.current_A * dt / self.capacity_As, 0.0)
        if self.steps % 10 == 0:
            self._ocv = tr.ocv_V(self.soc)
        if self.keep_load_history and self.steps % 5 == 0:
            self._hist_t.append(self.steps * dt)
            self._hist_g.append(self.stand_load_g())
            if len(self._hist_t) > 4000:  # keep 10-20 s
                del self._hist_t[:2000], self._hist_g[:2000]
        self.voltage_V = self._ocv - self.current_A * self.r_int
        self.t_s = self.steps * dt

    # --- outputs -------------------------------------------------------------------------------
    def stand_load_g(self, t_s: float | None = None) -> float:
        """True load on the scale's pan (g): the rig's weight plus the stand motor's thrust.

        t_s in the past (within the kept history) gives the load then, to 5 physics steps; otherwise now."""
        if t_s is not None and self._hist_t and t_s < self._hist_t[-1]:
            i = bisect.bisect_right(self._hist_t, t_s) - 1
            return self._hist_g[max(i, 0)]
        f = self.thrust[self.stand_motor - 1]
        return self.rig_g + self.lever * f / G * 1000.0

    def estimate(self) -> tuple[float, float, float, float, float, float]:
        """(roll, pitch, yaw, p, q, r) as the board's attitude estimator reports them: truth + bias + noise"""
        tr = self.truth
        est = tr.airframe["estimator"]
        g = self.rng.gauss
        n_roll = math.radians(est["roll_noise_deg"])
        n_py = math.radians(est["pitch_yaw_noise_deg"])
        n_w = est["rate_noise_rad_s"]
        b = tr.rate_bias_rad_s
        return (
            self.roll + tr.roll_bias_rad + g(0.0, n_roll),
            g(0.0, n_py),
            g(0.0, n_py),
            self.rate + b[0] + g(0.0, n_w),
            b[1] + g(0.0, n_w),
            b[2] + g(0.0, n_w),
        )

    def battery_remaining_pct(self) -> int:
        return int(round(100.0 * self.soc))
