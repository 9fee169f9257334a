"""Mass properties of a body built from simple parts: primitives, rotations, patterns, uncertainty.

Pure math, SI units throughout (kg, m, kg m²). A `Part` is one kind of component (a motor, an arm) with its
shape, mass per copy, dimensions, orientation and where its copies sit. `mass_properties` sums them about the
centre of mass it computes (never assumed at the origin), with the full parallel-axis term
M(|d|² I - d d'), so offsets along several axes and products of inertia come out right.

Conventions:
- Body frame x forward, y left/right as the user's file says, z the yaw axis; the tensor is in that frame.
- Axisymmetric shapes (cylinder, disc, rod) have their axis along local z unless `axis` says otherwise.
- `rotation_deg = (roll, pitch, yaw)` turns a part from its local frame into the body frame as
  R = Rz(yaw) Ry(pitch) Rx(roll), and the part's tensor becomes R J R'.
- A `Pattern` puts `count` copies on a circle about the body z axis; with `rotate_copies` each copy is also
  turned by its angle about z (an arm pointing along x in the first copy points along y in the second).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

SHAPES: tuple[str, ...] = ("box", "cylinder", "disc", "rod", "point")

#: The dimensions each shape takes (metres). Disc thickness may be 0 (an ideal thin disc).
SHAPE_DIMS: dict[str, tuple[str, ...]] = {
    "box": ("size_x", "size_y", "size_z"),
    "cylinder": ("radius", "length"),
    "disc": ("radius", "thickness"),
    "rod": ("length",),
    "point": (),
}


# --- primitives about their own centre, local frame --------------------------------------------------------
def box_inertia(mass_kg: float, size_x_m: float, size_y_m: float, size_z_m: float) -> np.ndarray:
    """Solid cuboid about its centre: diag(M(y²+z²)/12, M(x²+z²)/12, M(x²+y²)/12)."""
    x2, y2, z2 = size_x_m**2, size_y_m**2, size_z_m**2
    return mass_kg / 12.0 * np.diag([y2 + z2, x2 + z2, x2 + y2])


def cylinder_inertia(mass_kg: float, radius_m: float, length_m: float) -> np.ndarray:
    """Solid cylinder, axis along z: transverse M(R²/4 + H²/12), axial M R²/2."""
    transverse = mass_kg * (radius_m**2 / 4.0 + length_m**2 / 12.0)
    return np.diag([transverse, transverse, mass_kg * radius_m**2 / 2.0])


def rod_inertia(mass_kg: float, length_m: float) -> np.ndarray:
    """Thin rod along z about its centre: M L²/12 transverse, 0 axial."""
    transverse = mass_kg * length_m**2 / 12.0
    return np.diag([transverse, transverse, 0.0])


def shape_inertia(shape: str, mass_kg: float, dims_m: dict[str, float]) -> np.ndarray:
    """The local-frame tensor of a primitive about its own centre of mass."""
    if shape == "box":
        return box_inertia(mass_kg, dims_m["size_x"], dims_m["size_y"], dims_m["size_z"])
    if shape == "cylinder":
        return cylinder_inertia(mass_kg, dims_m["radius"], dims_m["length"])
    if shape == "disc":
        return cylinder_inertia(mass_kg, dims_m["radius"], dims_m.get("thickness", 0.0))
    if shape == "rod":
        return rod_inertia(mass_kg, dims_m["length"])
    if shape == "point":
        return np.zeros((3, 3))
    raise ValueError(f"unknown shape {shape!r} (choose from {', '.join(SHAPES)})")


# --- frames ------------------------------------------------------------------------------------------------
def rotation_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Local -> body rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


#: Turns a shape's local z axis onto the named body axis (applied before rotation_deg).
AXIS_ROTATIONS: dict[str, np.ndarray] = {
    "z": np.eye(3),
    "x": rotation_matrix(0.0, math.pi / 2, 0.0),  # Ry(90°) maps z -> x
    "y": rotation_matrix(-math.pi / 2, 0.0, 0.0),  # Rx(-90°) maps z -> y
}


def rotate_tensor(inertia: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The tensor of a body turned by `rotation` (local -> body): R J R'."""
    return rotation @ inertia @ rotation.T


def parallel_axis(inertia_cm: np.ndarray, mass_kg: float, offset_m: Sequence[float]) -> np.ndarray:
    """Tensor about a point at -offset from the centre of mass: J_cm + M(|d|² I - d d')."""
    d = np.asarray(offset_m, dtype=float)
    return inertia_cm + mass_kg * (float(d @ d) * np.eye(3) - np.outer(d, d))


# --- parts -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pattern:
    """`count` copies on a circle of `radius_m` about the body z axis at height `z_m`."""

    count: int
    radius_m: float
    z_m: float = 0.0
    start_deg: float = 0.0
    rotate_copies: bool = True

    def angles_rad(self) -> list[float]:
        return [math.radians(self.start_deg + 360.0 * k / self.count) for k in range(self.count)]


@dataclass(frozen=True)
class Tolerance:
    """Standard uncertainties (1 sigma) of the numbers written for a part, in SI.

    mass_kg and dims_m apply to the part's numbers, so all copies move together (the systematic reading:
    the file states one mass for four motors). position_m applies to each coordinate of each explicit
    position independently, or to a pattern's radius and height (shared by its copies).
    """

    mass_kg: float = 0.0
    dims_m: dict[str, float] = field(default_factory=dict)
    position_m: float = 0.0

    def is_zero(self) -> bool:
        return self.mass_kg == 0 and self.position_m == 0 and not any(self.dims_m.values())


@dataclass(frozen=True)
class Part:
    """One kind of component: mass per copy, shape dimensions (m), orientation, and its copies' places."""

    name: str
    shape: str
    mass_kg: float
    dims_m: dict[str, float] = field(default_factory=dict)
    positions_m: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)
    pattern: Pattern | None = None
    axis: str = "z"
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tolerance: Tolerance = field(default_factory=Tolerance)

    @property
    def count(self) -> int:
        return self.pattern.count if self.pattern is not None else len(self.positions_m)

    def local_rotation(self) -> np.ndarray:
        roll, pitch, yaw = (math.radians(a) for a in self.rotation_deg)
        return rotation_matrix(roll, pitch, yaw) @ AXIS_ROTATIONS[self.axis]

    def copies(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(position, tensor about the copy's own centre in body axes) for each copy."""
        own = rotate_tensor(shape_inertia(self.shape, self.mass_kg, self.dims_m), self.local_rotation())
        if self.pattern is None:
            return [(np.asarray(p, dtype=float), own) for p in self.positions_m]
        out = []
        for a in self.pattern.angles_rad():
            pos = np.array([self.pattern.radius_m * math.cos(a), self.pattern.radius_m * math.sin(a),
                            self.pattern.z_m])
            tensor = rotate_tensor(own, rotation_matrix(0.0, 0.0, a)) if self.pattern.rotate_copies else own
            out.append((pos, tensor))
        return out


@dataclass(frozen=True)
class Contribution:
    """What one part adds to the tensor about the overall centre of mass."""

    name: str
    count: int
    mass_kg: float  # all copies
    own_kg_m2: np.ndarray  # the copies' tensors about their own centres
    transfer_kg_m2: np.ndarray  # the parallel-axis terms to the overall centre of mass
    total_kg_m2: np.ndarray

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "count": self.count, "mass_kg": self.mass_kg,
                "own_kg_m2": self.own_kg_m2.tolist(), "transfer_kg_m2": self.transfer_kg_m2.tolist(),
                "total_kg_m2": self.total_kg_m2.tolist()}


@dataclass(frozen=True)
class MassProperties:
    mass_kg: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray  # about com_m, body axes
    principal_kg_m2: np.ndarray  # ascending
    principal_axes: np.ndarray  # columns are the unit axes of principal_kg_m2
    contributions: list[Contribution]

    def about(self, point_m: Sequence[float]) -> np.ndarray:
        """The tensor about another point (e.g. a test stand's pivot), body axes: J_cm + M(|d|² I - d d')."""
        return parallel_axis(self.inertia_kg_m2, self.mass_kg, self.com_m - np.asarray(point_m, dtype=float))

    def to_dict(self) -> dict[str, object]:
        return {"mass_kg": self.mass_kg, "com_m": self.com_m.tolist(),
                "inertia_kg_m2": self.inertia_kg_m2.tolist(),
                "principal_kg_m2": self.principal_kg_m2.tolist(),
                "principal_axes": self.principal_axes.T.tolist(),
                "contributions": [c.to_dict() for c in self.contributions]}


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (ascending) and axes (columns), each axis signed so its largest component is > 0."""
    sym = 0.5 * (inertia + inertia.T)
    values, vectors = np.linalg.eigh(sym)
    for k in range(3):
        col = vectors[:, k]
        if col[np.argmax(np.abs(col))] < 0:
            vectors[:, k] = -col
    return values, vectors


def mass_properties(parts: Sequence[Part], origin_m: Sequence[float] = (0.0, 0.0, 0.0)) -> MassProperties:
    """Total mass, centre of mass and the tensor about it. `origin_m` shifts every position (a check: the
    tensor about the centre of mass must not depend on where the file puts its origin)."""
    if not parts:
        raise ValueError("no parts")
    origin = np.asarray(origin_m, dtype=float)
    expanded = [(p, [(pos - origin, t) for pos, t in p.copies()]) for p in parts]
    mass = sum(p.mass_kg * len(c) for p, c in expanded)
    if not mass > 0:
        raise ValueError("total mass must be positive")
    com = sum(p.mass_kg * pos for p, c in expanded for pos, _ in c) / mass
    total = np.zeros((3, 3))
    contributions = []
    for p, cs in expanded:
        zero = np.zeros((3, 3))
        own = sum((t for _, t in cs), zero)
        transfer = sum((parallel_axis(zero, p.mass_kg, pos - com) for pos, _ in cs), zero)
        contributions.append(
            Contribution(p.name, len(cs), p.mass_kg * len(cs), own, transfer, own + transfer))
        total = total + own + transfer
    total = 0.5 * (total + total.T)
    moments, axes = principal(total)
    return MassProperties(float(mass), com + origin, total, moments, axes, contributions)


# --- uncertainty -------------------------------------------------------------------------------------------
#: One uncertain scalar: a label, its standard uncertainty, and a function that returns the parts with that
#: scalar moved by delta.
UncertainScalar = tuple[str, float, Callable[[list[Part], float], list[Part]]]


def _with_part(parts: list[Part], index: int, part: Part) -> list[Part]:
    out = list(parts)
    out[index] = part
    return out


def uncertain_scalars(parts: Sequence[Part]) -> list[UncertainScalar]:
    """Every number that carries a tolerance, with how to move it."""
    out: list[UncertainScalar] = []
    for i, part in enumerate(parts):
        tol = part.tolerance
        if tol.mass_kg > 0:
            out.append((f"{part.name}.mass_kg", tol.mass_kg,
                        lambda ps, d, i=i: _with_part(ps, i, replace(ps[i], mass_kg=ps[i].mass_kg + d))))
        for dim, sigma in tol.dims_m.items():
            if sigma > 0 and dim in part.dims_m:
                out.append((f"{part.name}.{dim}_m", sigma, lambda ps, d, i=i, dim=dim: _with_part(
                    ps, i, replace(ps[i], dims_m={**ps[i].dims_m, dim: ps[i].dims_m[dim] + d}))))
        if tol.position_m > 0:
            if part.pattern is not None:
                for attr in ("radius_m", "z_m"):
                    out.append((f"{part.name}.pattern.{attr}", tol.position_m,
                                lambda ps, d, i=i, attr=attr: _with_part(
                                    ps, i, _moved_pattern(ps[i], attr, d))))
            else:
                for k in range(len(part.positions_m)):
                    for axis in range(3):
                        out.append((f"{part.name}.position[{k}].{'xyz'[axis]}", tol.position_m,
                                    lambda ps, d, i=i, k=k, axis=axis: _with_part(
                                        ps, i, _moved_position(ps[i], k, axis, d))))
    return out


def _moved_position(part: Part, k: int, axis: int, delta: float) -> Part:
    pos = [list(p) for p in part.positions_m]
    pos[k][axis] += delta
    return replace(part, positions_m=tuple(tuple(p) for p in pos))


def _moved_pattern(part: Part, attr: str, delta: float) -> Part:
    assert part.pattern is not None
    return replace(part, pattern=replace(part.pattern, **{attr: getattr(part.pattern, attr) + delta}))


def _summary_vector(mp: MassProperties) -> np.ndarray:
    """mass, the 9 tensor entries, the 3 principal moments, the 3 CoM coordinates."""
    return np.concatenate([[mp.mass_kg], mp.inertia_kg_m2.ravel(), mp.principal_kg_m2, mp.com_m])


@dataclass(frozen=True)
class Uncertainty:
    """Standard uncertainties (1 sigma) of the outputs, and how they were obtained."""

    method: str  # "linear" or "montecarlo"
    mass_kg: float
    inertia_kg_m2: np.ndarray  # element-wise sigma of the tensor
    principal_kg_m2: np.ndarray
    com_m: np.ndarray
    samples: int = 0
    seed: int | None = None
    # linear only: (scalar, its share of the variance of trace(J)), largest first
    budget: list[tuple[str, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        return {"method": self.method, "mass_kg": self.mass_kg, "inertia_kg_m2": self.inertia_kg_m2.tolist(),
                "principal_kg_m2": self.principal_kg_m2.tolist(), "com_m": self.com_m.tolist(),
                "samples": self.samples, "seed": self.seed,
                "budget": [{"scalar": k, "share": v} for k, v in self.budget]}


def _unpack(method: str, sigma: np.ndarray, **kw) -> Uncertainty:
    return Uncertainty(method, float(sigma[0]), sigma[1:10].reshape(3, 3), sigma[10:13], sigma[13:16], **kw)


def propagate_linear(parts: Sequence[Part]) -> Uncertainty:
    """First-order propagation: central differences with a step of one sigma, independent scalars."""
    parts = list(parts)
    scalars = uncertain_scalars(parts)
    sens = []
    for _, sigma, move in scalars:
        up = _summary_vector(mass_properties(move(parts, sigma)))
        down = _summary_vector(mass_properties(move(parts, -sigma)))
        sens.append((up - down) / 2.0)  # d(output)/d(scalar) * sigma
    if not sens:
        return _unpack("linear", np.zeros(16))
    sens_arr = np.array(sens)
    sigma_out = np.sqrt((sens_arr**2).sum(axis=0))
    trace_sens = sens_arr[:, [1, 5, 9]].sum(axis=1) ** 2
    budget = sorted(((label, float(v / trace_sens.sum())) for (label, _, _), v in zip(scalars, trace_sens)
                     if trace_sens.sum() > 0), key=lambda kv: -kv[1])
    return _unpack("linear", sigma_out, budget=budget)


def propagate_montecarlo(parts: Sequence[Part], samples: int = 2000, seed: int = 0) -> Uncertainty:
    """Monte Carlo: every tolerated scalar drawn normal(nominal, sigma), seeded; sample deviations."""
    parts = list(parts)
    scalars = uncertain_scalars(parts)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(samples):
        moved = parts
        for _, sigma, move in scalars:
            moved = move(moved, float(rng.normal(0.0, sigma)))
        rows.append(_summary_vector(mass_properties(moved)))
    sigma_out = np.std(np.array(rows), axis=0, ddof=1) if samples > 1 else np.zeros(16)
    return _unpack("montecarlo", sigma_out, samples=samples, seed=seed)
