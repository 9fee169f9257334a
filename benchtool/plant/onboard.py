"""The board's onboard controller: the model's saturating controller and triggering rule, held outputs.

At every control-loop sample: build the error quaternion from the attitude estimate and the reference,
ask the rule whether to update, recompute the torque only then (zero-order hold otherwise), and mix the
held torque to PWM in the linear window. The math is benchtool.model's, the same code the simulator runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from benchtool.model import controller as ctl
from benchtool.model import mixer, quaternion
from benchtool.model.params import ControllerParams
from benchtool.model.rules import ReferenceForced, make_rule
from benchtool.protocols import board_contract as bc

RULE_BY_CODE: dict[int, str] = {int(code): name for name, code in bc.RULE_NAMES.items()}
_N_DATA = 58  # DEBUG_FLOAT_ARRAY.data length


@dataclass
class Sample:
    updated: bool
    pwm_us: list[float]
    event_fields: list[float] | None  # DEBUG_FLOAT_ARRAY data as EVENT_FIELDS (None: nothing sent)


class Onboard:
    #: whether the controller stops by itself on a shut-down motor layer (the Lua script does; this model
    #: has no stops of its own, so the plant board stands in for it)
    reads_spool_state = False

    def __init__(self, params: Mapping[str, float]):
        self.samples = 0
        self.updates = 0
        self.tau = np.zeros(3)
        self._ref_key: tuple[float, float, float] | None = None
        self._q_d = None
        # the PWM depends on the held torque and a few parameters only: recomputed at updates (and when
        # one of those parameters changes), not at every sample of the hold
        self._tau_version = 0
        self._pwm_key: tuple[float, ...] | None = None
        self._pwm: list[float] = []
        err = self.set_params(params)
        if err:
            raise ValueError(err)

    def set_params(self, params: Mapping[str, float]) -> str | None:
        """Rebuild the controller parameters and the rule; an error message (and no change) if invalid."""
        try:
            cp = ControllerParams.from_board_params(params)
            code = int(params["ETC_RULE"])
            rule = make_rule(
                RULE_BY_CODE[code], cp, alpha=float(params["ETC_ALPHA"]), delta_e=float(params["ETC_DELTA_E"])
            )
            mixer.mix(
                np.zeros(3), 0.0, float(params["ETC_CT"]), float(params["ETC_CD"]), float(params["ETC_ARM_D"])
            )
        except (ValueError, KeyError) as exc:
            return str(exc)
        old = getattr(self, "_key", None)
        key = (cp, code, float(params["ETC_ALPHA"]), float(params["ETC_DELTA_E"]))
        self.cp = cp
        # V-dot is a fact about V: it uses the exact gradient (the corrected T) in both variants
        self.cp_exact = cp if cp.variant == "corrected" else cp.replace(variant="corrected")
        self.J_hat = np.asarray(cp.J_hat, dtype=float)
        if key != old:  # a new rule (or new constants) starts from a fresh update
            # with the model's forced update when the reference moves (rules.REFERENCE_STEP_DEG), as the Lua
            # script has it
            self.rule = ReferenceForced(rule)
            self._key = key
        return None

    def reset(self) -> None:
        self.rule.reset()
        self.tau = np.zeros(3)
        self._tau_version += 1

    def idle_pwm(self, params: Mapping[str, float]) -> list[float]:
        return [float(params["MOT_PWM_MIN"]) + float(params["ETC_U_HOVER"])] * 4

    def sample(
        self, est: tuple[float, ...], reference: tuple[float, float, float], params: Mapping[str, float]
    ) -> Sample:
        roll, pitch, yaw, p, q_rate, r = est
        q_b = quaternion.from_euler(roll, pitch, yaw)
        if reference != self._ref_key:  # the reference changes rarely: convert it once
            self._ref_key, self._q_d = reference, quaternion.from_euler(*reference)
        q_d = self._q_d
        q = quaternion.error_quaternion(q_b, q_d)
        w = np.array([p, q_rate, r])
        self.samples += 1
        updated = bool(self.rule.decide(q, w, q_d))  # the rule, or the reference moved since the last update
        out = None
        if updated:
            out = ctl.control(q, w, self.cp)
            self.rule.commit(q, w, out, q_ref=q_d)
            self.tau = np.asarray(out.tau, dtype=float)
            self._tau_version += 1
            self.updates += 1
        # V and V-dot as ctl.lyapunov / ctl.lyapunov_rate define them, reusing T where it is at hand
        V = float(0.5 * w @ self.J_hat @ w + ctl.potential_energy(q, self.cp))
        T = (
            out.T
            if (out is not None and self.cp is self.cp_exact)
            else ctl.artificial_torque(q, self.cp_exact)
        )
        Vdot = float(w @ (self.tau - np.asarray(T, dtype=float)))
        if out is not None:
            phi, theta = float(out.phi), float(out.theta)
        else:
            dec = ctl.decompose(q)
            phi, theta = float(dec.phi), float(dec.theta)
        pwm = self._held_pwm(params)
        values = {
            "updated": 1.0 if updated else 0.0,
            "sample": float(self.samples),
            "updates": float(self.updates),
            "V": V,
            "Vdot": Vdot,
            "tau_x": float(self.tau[0]),
            "tau_y": float(self.tau[1]),
            "tau_z": float(self.tau[2]),
            "phi": phi,
            "theta": theta,
            "err_roll": reference[0] - roll,
            "w_x": p,
            "w_y": q_rate,
            "w_z": r,
        }
        data = [values[name] for name, _ in bc.EVENT_FIELDS]
        data += [0.0] * (_N_DATA - len(data))
        return Sample(updated, pwm, data)

    def _held_pwm(self, params: Mapping[str, float]) -> list[float]:
        """The held torque mixed to PWM in the linear window (cached until the torque or a constant moves)."""
        key = (
            self._tau_version,
            params["ETC_U_HOVER"],
            params["ETC_CT"],
            params["ETC_CD"],
            params["ETC_ARM_D"],
            params["ETC_U_MIN"],
            params["ETC_U_MAX"],
            params["MOT_PWM_MIN"],
        )
        if key != self._pwm_key:
            u = mixer.mix(
                self.tau,
                float(params["ETC_U_HOVER"]),
                float(params["ETC_CT"]),
                float(params["ETC_CD"]),
                float(params["ETC_ARM_D"]),
            )
            u = mixer.saturate(u, float(params["ETC_U_MIN"]), float(params["ETC_U_MAX"]))
            self._pwm_key = key
            self._pwm = [float(params["MOT_PWM_MIN"]) + float(v) for v in u]
        return list(self._pwm)
