"""The plant's true parameters: the airframe file plus what the seed draws (asymmetry, biases).

The tools under test must estimate these; tests compare their estimates with `Truth.describe()`.
"""

from __future__ import annotations

import math
import random
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchtool.plant.errors import PlantConfigError
from benchtool.units import STANDARD_GRAVITY_M_S2

#: calibrations/thesis-stand.toml beside the package (a checkout or an editable install).
DEFAULT_AIRFRAME = Path(__file__).resolve().parents[2] / "calibrations" / "thesis-stand.toml"

_SECTIONS = ("stand", "motors", "battery", "estimator", "thrust_stand")
#: thrust models of the optional [rotor] section: "linear" (the thesis's curve, the [motors] settings) or
#: "rotor" (a real rotor's curve, a cubic from the start-up with a voltage power law, fitted to the shared
#: Tyto xNova data)
THRUST_MODELS = ("linear", "rotor")
_ROTOR_KEYS = ("start_us", "start_N", "lin_N_per_us", "quad_N_per_us2", "cubic_N_per_us3", "ref_voltage_V",
               "voltage_exponent")


@dataclass
class Truth:
    """Everything physical about the simulated bench, in SI units (angles in rad inside)."""

    airframe: dict[str, dict[str, Any]]
    source: str
    seed: int = 0
    motor_gain: list[float] = field(default_factory=list)  # per motor, multiplies the thrust curve
    roll_bias_rad: float = 0.0
    rate_bias_rad_s: list[float] = field(default_factory=list)

    # --- convenient views -------------------------------------------------------------------
    def s(self, section: str, key: str) -> Any:
        return self.airframe[section][key]

    @property
    def thrust_model(self) -> str:
        return str(self.airframe.get("rotor", {}).get("model", "linear"))

    def c_T(self, voltage_V: float) -> float:
        """True slope of the thrust curve in the linear window (N/us) at a terminal voltage. The rotor
        model has no linear window: its c_T is the through-origin least-squares slope of its curve over
        the window [u_lin_lo_us, u_lin_hi_us] at 50 us levels (what a step sweep there fits)."""
        m = self.airframe["motors"]
        if self.thrust_model == "rotor":
            return self.c_T_over(voltage_V, _levels(m["u_lin_lo_us"], m["u_lin_hi_us"], 50.0))
        c = m["cT_ref_N_per_us"] * (1.0 + m["cT_per_volt"] * (voltage_V - m["cT_ref_voltage_V"]))
        return max(c, 0.0)  # a collapsed pack gives no thrust, never negative thrust

    def c_T_over(self, voltage_V: float, u_levels_us: list[float]) -> float:
        """The through-origin least-squares slope of the true static curve over these pulse widths."""
        num = sum(u * self.thrust_N(u, voltage_V) for u in u_levels_us)
        den = sum(u * u for u in u_levels_us)
        return num / den if den else 0.0

    def rotor_thrust_N(self, u_us: float, voltage_V: float) -> float:
        """The rotor model: 0 up to start_us, then (V / ref_voltage_V)^voltage_exponent (start_N + a x +
        b x^2 + c x^3), x = u - start_us (the ESC starts the motor at start_us with a jump of start_N)."""
        r = self.airframe["rotor"]
        x = min(u_us, 1000.0) - r["start_us"]
        if x <= 0 or voltage_V <= 0:
            return 0.0
        shape = r["start_N"] + x * (r["lin_N_per_us"] + x * (r["quad_N_per_us2"] + x * r["cubic_N_per_us3"]))
        return max(shape, 0.0) * (voltage_V / r["ref_voltage_V"]) ** r["voltage_exponent"]

    def thrust_N(self, u_us: float, voltage_V: float) -> float:
        """True static thrust of a nominal motor (gain 1) at pulse width u above 1000 us."""
        if self.thrust_model == "rotor":
            return self.rotor_thrust_N(u_us, voltage_V)
        m = self.airframe["motors"]
        c = self.c_T(voltage_V)
        lo, hi, dead = m["u_lin_lo_us"], m["u_lin_hi_us"], m["u_dead_us"]
        if u_us <= dead:
            return 0.0
        if u_us < lo:
            x = (u_us - dead) / (lo - dead)
            return c * lo * x * x
        if u_us <= hi:
            return c * u_us
        s = m["sat_scale_us"]
        return c * (hi + s * (1.0 - math.exp(-(min(u_us, 1000.0) - hi) / s)))

    def ocv_V(self, soc: float) -> float:
        """Open-circuit pack voltage at a state of charge (linear interpolation of the table)."""
        b = self.airframe["battery"]
        xs, ys = b["ocv_soc"], b["ocv_cell_V"]
        soc = min(max(soc, xs[0]), xs[-1])
        for i in range(1, len(xs)):
            if soc <= xs[i]:
                f = (soc - xs[i - 1]) / (xs[i] - xs[i - 1])
                return b["cells"] * (ys[i - 1] + f * (ys[i] - ys[i - 1]))
        return b["cells"] * ys[-1]

    def hover_voltage_V(self, u_hover_us: float, soc: float | None = None) -> float:
        """Terminal voltage with all four motors at u_hover (the sag under their current), at a charge."""
        m, b = self.airframe["motors"], self.airframe["battery"]
        ocv = self.ocv_V(b["soc_initial"] if soc is None else soc)
        v = ocv
        for _ in range(20):  # the current depends on the voltage (power / V) and the thrust on c_T(V)
            power = sum((g * self.thrust_N(u_hover_us, v)) ** 1.5 for g in self.motor_gain)
            current = b["idle_current_A"] + m["power_W_per_N15"] * power / max(v, 1.0)
            v = ocv - current * b["internal_resistance_ohm"]
        return v

    def steady_roll_offset(
        self, reference_rad: float, params: dict[str, float], voltage_V: float | None = None
    ) -> dict[str, float]:
        """Where the stand comes to rest under the onboard controller, from the truth and the board's
        parameters: the controller has no integral action, so a constant disturbance torque leaves a
        proportional error. At rest its torque is c_phi e - delta_phi b_p (e = reference - estimate, in
        the linear region e < phi_l; b_p the rate estimate's bias); the motors deliver it scaled by
        r = (c_T(V) / ETC_CT) (g3 + g4) / 2 (true over assumed slope, the roll motors' gains); the
        disturbance is the roll motors' mismatch at hover, d c_T(V) u_hover (g3 - g4), minus the
        centre-of-mass torque m g r_com sin(roll). Dry friction holds the stand anywhere within
        +-coulomb / (r c_phi) of that rest point (the estimator's noise dithers it toward the middle).
        Returns degrees: the estimate's offset (estimate - reference, what ATTITUDE shows), the true
        roll's (minus the estimator's roll bias), the friction band's half-width, and the torques."""
        st = self.airframe["stand"]
        u_h = float(params["ETC_U_HOVER"])
        v = self.hover_voltage_V(u_h) if voltage_V is None else voltage_V
        c = self.c_T(v)
        g3, g4 = self.motor_gain[2], self.motor_gain[3]
        ratio = c / float(params["ETC_CT"]) * (g3 + g4) / 2.0
        tau_asym = st["arm_d_m"] * c * u_h * (g3 - g4)
        tau_com = st["mass_kg"] * STANDARD_GRAVITY_M_S2 * st["com_offset_m"] * math.sin(reference_rad)
        tau_dist = tau_asym - tau_com
        c_phi, delta_phi = float(params["ETC_C_PHI"]), float(params["ETC_DELTA_PHI"])
        b_p = self.rate_bias_rad_s[0] if self.rate_bias_rad_s else 0.0
        e0 = (delta_phi * b_p - tau_dist / ratio) / c_phi
        return {
            "reference_deg": math.degrees(reference_rad),
            "voltage_V": v,
            "offset_estimate_deg": -math.degrees(e0),
            "offset_true_deg": -math.degrees(e0) - math.degrees(self.roll_bias_rad),
            "friction_band_deg": math.degrees(st["friction_coulomb_Nm"] / (ratio * c_phi)),
            "asymmetry_torque_Nm": tau_asym,
            "com_torque_Nm": tau_com,
            "torque_ratio": ratio,
        }

    def describe(self) -> dict[str, Any]:
        """The truth as one JSON-able dict (what `--describe --json` prints)."""
        m = self.airframe["motors"]
        volts = [12.6, 12.4, 12.0, 11.6, 11.4, 11.1, 10.5]
        return {
            "airframe_source": self.source,
            "seed": self.seed,
            "airframe": self.airframe,
            "J_roll_kgm2": self.s("stand", "J_roll_kgm2"),
            "friction": {
                "viscous_Nms": self.s("stand", "friction_viscous_Nms"),
                "coulomb_Nm": self.s("stand", "friction_coulomb_Nm"),
            },
            "linear_window_us": [m["u_lin_lo_us"], m["u_lin_hi_us"]],
            "motor_lag_s": m["lag_s"],
            "motor_gain": self.motor_gain,
            "thrust_model": self.thrust_model,
            "c_T_model": ("c_T(V) = max(0, cT_ref (1 + cT_per_volt (V - cT_ref_voltage_V)))"
                          if self.thrust_model == "linear" else
                          "c_T(V): the through-origin least-squares slope of the rotor curve over "
                          "linear_window_us at 50 us levels"),
            "c_T_vs_voltage": [{"voltage_V": v, "c_T_N_per_us": self.c_T(v)} for v in volts],
            "thrust_curve": (
                "F = 0 for u <= u_dead; c_T lo ((u - dead)/(lo - dead))^2 below lo; c_T u in [lo, hi]; "
                "c_T (hi + s (1 - exp(-(u - hi)/s))) above hi; times motor_gain[i]"
                if self.thrust_model == "linear" else
                "F = 0 for u <= start_us; (V / ref_voltage_V)^voltage_exponent (start_N + lin x + quad x^2 + "
                "cubic x^3), x = u - start_us; times motor_gain[i] ([rotor])"
            ),
            "noise": {
                "roll_noise_rad": math.radians(self.s("estimator", "roll_noise_deg")),
                "pitch_yaw_noise_rad": math.radians(self.s("estimator", "pitch_yaw_noise_deg")),
                "rate_noise_rad_s": self.s("estimator", "rate_noise_rad_s"),
                "roll_bias_rad": self.roll_bias_rad,
                "rate_bias_rad_s": self.rate_bias_rad_s,
            },
            "battery": {
                "cells": self.s("battery", "cells"),
                "capacity_mAh": self.s("battery", "capacity_mAh"),
                "internal_resistance_ohm": self.s("battery", "internal_resistance_ohm"),
                "ocv_full_V": self.ocv_V(1.0),
                "ocv_empty_V": self.ocv_V(0.0),
            },
            "thrust_stand": dict(self.airframe["thrust_stand"]),
            # where a 45 degree reference comes to rest with the board's default parameters (docs/plant.md)
            "steady_roll_offset_45deg": self.steady_roll_offset(math.radians(45.0), _default_board_params()),
        }


def _default_board_params() -> dict[str, float]:
    from benchtool.protocols import board_contract as bc

    return {p.name: float(p.default) for p in bc.ALL_PARAMS}


#: airframe settings that may be negative (all others are magnitudes), and those that must not be zero
_SIGNED = {("stand", "com_offset_m")}
_NONZERO = {("stand", "J_roll_kgm2"), ("stand", "arm_d_m"), ("stand", "mass_kg"), ("battery", "cells"),
            ("battery", "capacity_mAh"), ("motors", "sat_scale_us"), ("thrust_stand", "lever_ratio")}


def _check_airframe(data: dict, path: Path) -> None:
    """Every setting of the default airframe present, a finite number (or list of them), not negative
    unless signed: a typo'd or missing value is one line naming it, not a crash or a plant that makes
    up physics."""
    reference = tomllib.loads(DEFAULT_AIRFRAME.read_text()) if path != DEFAULT_AIRFRAME else data
    for section in _SECTIONS:
        if not isinstance(data[section], dict):
            raise PlantConfigError(f"airframe file {path}: [{section}] must be a table")
        for key, ref in reference.get(section, {}).items():
            name = f"airframe file {path}: {section}.{key}"
            if key not in data[section]:
                raise PlantConfigError(f"{name}: missing")
            value = data[section][key]
            values = value if isinstance(ref, list) and isinstance(value, list) else [value]
            finite = all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                         for v in values)
            if isinstance(ref, list) != isinstance(value, list) or not finite:
                raise PlantConfigError(f"{name}: must be {'a list of ' if isinstance(ref, list) else 'a '}"
                                       f"finite number{'s' if isinstance(ref, list) else ''}, got {value!r}")
            if (section, key) not in _SIGNED and min(values) < 0:
                raise PlantConfigError(f"{name}: must not be negative, got {value!r}")
            if (section, key) in _NONZERO and min(values) <= 0:
                raise PlantConfigError(f"{name}: must be > 0, got {value!r}")


def _levels(lo: float, hi: float, step: float) -> list[float]:
    n = int((hi - lo) / step + 1e-9)
    return [lo + k * step for k in range(n + 1)]


def _check_rotor(data: dict, path: Path) -> None:
    """The optional [rotor] section: a known model and, for "rotor", every coefficient a finite number."""
    rotor = data.get("rotor")
    if rotor is None:
        return
    name = f"airframe file {path}: rotor"
    if not isinstance(rotor, dict):
        raise PlantConfigError(f"{name}: [rotor] must be a table")
    model = rotor.get("model", "linear")
    if model not in THRUST_MODELS:
        raise PlantConfigError(f"{name}.model: {model!r} is not one of {', '.join(THRUST_MODELS)}")
    if model == "linear":
        return
    for key in _ROTOR_KEYS:
        value = rotor.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise PlantConfigError(f"{name}.{key}: must be a finite number, got {value!r}")
    if rotor["ref_voltage_V"] <= 0 or rotor["start_us"] < 0 or rotor["voltage_exponent"] < 0:
        raise PlantConfigError(f"{name}: ref_voltage_V must be > 0, start_us and voltage_exponent >= 0")
    for key in sorted(set(rotor) - set(_ROTOR_KEYS) - {"model"}):
        raise PlantConfigError(f"unknown airframe setting rotor.{key}")


def load_truth(path: str | Path | None = None, *, seed: int = 0, overrides: dict | None = None) -> Truth:
    """Read an airframe TOML (default calibrations/thesis-stand.toml) and draw the seeded parts."""
    path = Path(path) if path is not None else DEFAULT_AIRFRAME
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise PlantConfigError(f"airframe file not found: {path}") from exc
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise PlantConfigError(f"cannot read airframe file {path}: {exc}") from exc
    missing = [s for s in _SECTIONS if s not in data]
    if missing:
        raise PlantConfigError(f"airframe file {path} lacks section(s) {', '.join(missing)}")
    for (section, key), value in (overrides or {}).items():
        if section not in data or key not in data[section]:
            raise PlantConfigError(f"unknown airframe setting {section}.{key}")
        data[section][key] = value
    _check_airframe(data, path)
    _check_rotor(data, path)
    rng = random.Random(f"benchtool-plant-truth-{seed}")
    a = data["motors"]["asymmetry_pct"] / 100.0
    est = data["estimator"]
    return Truth(
        airframe=data,
        source=str(path),
        seed=seed,
        motor_gain=[1.0 + rng.uniform(-a, a) for _ in range(4)],
        roll_bias_rad=math.radians(rng.uniform(-1, 1) * est["roll_bias_max_deg"]),
        rate_bias_rad_s=[rng.uniform(-1, 1) * est["rate_bias_max_rad_s"] for _ in range(3)],
    )
