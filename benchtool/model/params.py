"""Parameters of the saturating controller: a typed, validated, immutable object with the thesis's presets.

Field names are those of the "params" object of `controller-vectors.json`. Angles in rad, gains in N.m/rad,
damping in N.m.s/rad, rates in rad/s, inertia in kg.m^2, torques in N.m.

The ETC_ board-parameter names are those of `benchtool.protocols.board_contract` (the model imports nothing
outside `benchtool.model`, so the mapping is spelled out here and a test checks it against the contract).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from dataclasses import replace as _dc_replace
from typing import Any

VARIANTS: tuple[str, ...] = ("corrected", "thesis")

#: field -> ETC_ board parameter name (board_contract.ETC_PARAMS); ETC_VARIANT carries 0 corrected / 1 thesis.
BOARD_NAMES: dict[str, str] = {
    "phi_l": "ETC_PHI_L",
    "phi_u": "ETC_PHI_U",
    "Dphi": "ETC_DPHI",
    "c_phi": "ETC_C_PHI",
    "vphimax": "ETC_VPHI_MAX",
    "dphi": "ETC_DELTA_PHI",
    "r_phi": "ETC_R_PHI",
    "v_phi": "ETC_V_PHI",
    "th_l": "ETC_TH_L",
    "th_u": "ETC_TH_U",
    "Dth": "ETC_DTH",
    "c_th": "ETC_C_TH",
    "vthmax": "ETC_VTH_MAX",
    "dz": "ETC_DELTA_Z",
    "r_th": "ETC_R_TH",
    "v_th": "ETC_V_TH",
    "txy": "ETC_TAU_XY_MAX",
    "tz": "ETC_TAU_Z_MAX",
    "J1": "ETC_J1",
    "J2": "ETC_J2",
}
VARIANT_BOARD_NAME = "ETC_VARIANT"


@dataclass(frozen=True)
class ControllerParams:
    """The saturating controller's parameters (Table 3.1 names of [28]; see docs/simulate.md)."""

    phi_l: float  # end of the linear region of Lambda_phi (rad)
    th_l: float  # same for theta (rad)
    phi_u: float  # start of the descending region of Lambda_phi (rad)
    th_u: float
    Dphi: float  # Delta_phi: width of the chi2 blends in phi (rad)
    Dth: float
    c_phi: float  # potential gain (N.m/rad)
    c_th: float
    vphimax: float  # switching-curve speed at phi_l (rad/s)
    vthmax: float
    dphi: float  # delta_phi: damping near the equilibrium and d_perp (N.m.s/rad)
    dz: float  # delta_z (N.m.s/rad)
    r_phi: float  # switching-curve interpolation factor (1)
    r_th: float
    v_phi: float  # low-speed limit of the acceleration gain (rad/s)
    v_th: float
    J1: float  # design inertia J^ = diag(J1, J1, J2) (kg.m^2)
    J2: float
    txy: float  # tau_xy_max (N.m)
    tz: float  # tau_z_max (N.m)
    variant: str = "corrected"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "variant":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{f.name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name}: must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if self.variant not in VARIANTS:
            raise ValueError(f"variant: must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        for name in (
            "c_phi",
            "c_th",
            "vphimax",
            "vthmax",
            "dphi",
            "dz",
            "v_phi",
            "v_th",
            "J1",
            "J2",
            "txy",
            "tz",
            "Dphi",
            "Dth",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("r_phi", "r_th"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: must lie in [0, 1[, got {getattr(self, name)!r}")
        for low, up, width in (("phi_l", "phi_u", "Dphi"), ("th_l", "th_u", "Dth")):
            zl, zu, dw = getattr(self, low), getattr(self, up), getattr(self, width)
            if not zl > 0.0:
                raise ValueError(f"{low}: must be > 0, got {zl!r}")
            if not zu < math.pi:
                raise ValueError(f"{up}: must be < pi, got {zu!r}")
            # chi2 needs zl <= zl + D <= zu - D <= zu
            if not zl + dw <= zu - dw:
                raise ValueError(
                    f"{width}: {low} + {width} must not exceed {up} - {width} ({zl}, {dw}, {zu})"
                )

    # --- conversions -------------------------------------------------------------------------------
    def replace(self, **changes: Any) -> ControllerParams:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"{sorted(unknown)[0]}: not a ControllerParams field")
        return _dc_replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> ControllerParams:
        names = {f.name for f in fields(cls)}
        unknown = set(mapping) - names
        if unknown:
            raise ValueError(f"{sorted(unknown)[0]}: not a ControllerParams field")
        missing = names - set(mapping) - {"variant"}
        if missing:
            raise ValueError(f"{sorted(missing)[0]}: missing")
        return cls(**dict(mapping))

    def to_board_params(self) -> dict[str, float]:
        """ETC_ name -> value, as sent with PARAM_SET (ETC_VARIANT: 0 corrected, 1 thesis)."""
        out = {board: float(getattr(self, name)) for name, board in BOARD_NAMES.items()}
        out[VARIANT_BOARD_NAME] = float(VARIANTS.index(self.variant))
        return out

    @classmethod
    def from_board_params(cls, mapping: Mapping[str, float]) -> ControllerParams:
        """Read the ETC_ parameters back (extra names such as ETC_RULE are ignored)."""
        kw: dict[str, Any] = {}
        for name, board in BOARD_NAMES.items():
            if board not in mapping:
                raise ValueError(f"{name}: board parameter {board} missing")
            kw[name] = float(mapping[board])
        if VARIANT_BOARD_NAME in mapping:
            code = float(mapping[VARIANT_BOARD_NAME])
            if code not in (0.0, 1.0):
                raise ValueError(f"variant: {VARIANT_BOARD_NAME} must be 0 or 1, got {code!r}")
            kw["variant"] = VARIANTS[int(code)]
        return cls(**kw)

    @property
    def J_hat(self) -> Any:
        """The design inertia diag(J1, J1, J2) as a (3, 3) array."""
        import numpy as np

        return np.diag([self.J1, self.J1, self.J2])


#: Table 3.1 ([28]'s Table I): the 3-D simulation of chapter 3.
TABLE_3_1 = ControllerParams(
    phi_l=10 * math.pi / 180,
    th_l=15 * math.pi / 180,
    phi_u=175 * math.pi / 180,
    th_u=175 * math.pi / 180,
    Dphi=5 * math.pi / 180,
    Dth=5 * math.pi / 180,
    c_phi=0.817,
    c_th=0.109,
    vphimax=1.425,
    vthmax=0.624,
    dphi=0.1999,
    dz=0.0961,
    r_phi=0.75,
    r_th=0.75,
    v_phi=0.1,
    v_th=0.1,
    J1=8.5e-3,
    J2=14e-3,
    txy=0.15,
    tz=0.03,
)


def table_5_1(J1: float, J2: float | None = None, *, variant: str = "corrected") -> ControllerParams:
    """Table 5.1 (the one-axis stand): Table 3.1's phi values, r_phi = 0.5, J from the inertia estimate.

    The theta values are Table 3.1's (the thesis omits them: yaw is not controllable on the stand). When J2 is
    not given it keeps Table 3.1's ratio J2/J1.
    """
    if J2 is None:
        J2 = J1 * TABLE_3_1.J2 / TABLE_3_1.J1
    return TABLE_3_1.replace(r_phi=0.5, J1=J1, J2=J2, variant=variant)


def derive(
    tau_xy_max: float,
    tau_z_max: float,
    J1: float,
    J2: float,
    *,
    phi_l: float = 10 * math.pi / 180,
    th_l: float = 15 * math.pi / 180,
    phi_u: float = 175 * math.pi / 180,
    th_u: float = 175 * math.pi / 180,
    Dphi: float = 5 * math.pi / 180,
    Dth: float = 5 * math.pi / 180,
    r_phi: float = 0.75,
    r_th: float = 0.75,
    v_phi: float = 0.1,
    v_th: float = 0.1,
    variant: str = "corrected",
) -> ControllerParams:
    """Parameters for another airframe from its torque limits and inertia, by [29]'s rules.

    c_phi = 0.95 tau_xy_max / phi_l; delta_phi = 1.2 sqrt(4 J1 c_phi) (1.2 x critical damping);
    v_phi_max solves -c_phi phi_l + delta_phi v = 0.95 tau_xy_max; c_theta = 0.95 tau_z_max / theta_l.
    [29] covers the thrust direction only; delta_z and v_theta_max follow the same rules with (J2, c_theta,
    theta_l, tau_z_max). For Table 3.1's inputs these give delta_z = 0.0937 and v_theta_max = 0.608 where
    [28] printed 0.0961 and 0.624 (the phi values agree to the printed digits): see docs/simulate.md.
    """
    for name, value in (("tau_xy_max", tau_xy_max), ("tau_z_max", tau_z_max), ("J1", J1), ("J2", J2)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be a positive number, got {value!r}")
    c_phi = 0.95 * tau_xy_max / phi_l
    dphi = 1.2 * math.sqrt(4.0 * J1 * c_phi)
    vphimax = (0.95 * tau_xy_max + c_phi * phi_l) / dphi
    c_th = 0.95 * tau_z_max / th_l
    dz = 1.2 * math.sqrt(4.0 * J2 * c_th)
    vthmax = (0.95 * tau_z_max + c_th * th_l) / dz
    return ControllerParams(
        phi_l=phi_l,
        th_l=th_l,
        phi_u=phi_u,
        th_u=th_u,
        Dphi=Dphi,
        Dth=Dth,
        c_phi=c_phi,
        c_th=c_th,
        vphimax=vphimax,
        vthmax=vthmax,
        dphi=dphi,
        dz=dz,
        r_phi=r_phi,
        r_th=r_th,
        v_phi=v_phi,
        v_th=v_th,
        J1=J1,
        J2=J2,
        txy=tau_xy_max,
        tz=tau_z_max,
        variant=variant,
    )
