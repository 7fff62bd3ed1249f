"""Geometry, masses and inertia of the CDPR (NumPy reference): the paper's 4 cables, or any n in 3..12.

Conventions (see docs/model.md, which also describes the presets and why ``crossed`` is the default):

* Base frame: origin at a floor corner of the room, z up, gravity ``g`` along -z. Lengths in m.
* Body frame: fixed to the moving platform, its origin at the **combined centre of mass** (CoM) of
  platform and payload, axes parallel to the base frame when alpha = beta = gamma = 0. The attachment
  plane of the cables is the body plane z = +d, d the depth of the combined CoM below it.
* Cable ``i`` (1-based in names, 0-based in arrays) runs from anchor ``anchors[i]`` (base frame) to the
  attachment point ``attach[i]`` (body frame, relative to the combined CoM).

The FMU parameter names (``anchor[i].x`` ... ``g``, see :data:`FMU_PARAMETER_NAMES` for 4 cables and
:func:`fmu_parameter_names` for n) are a public contract shared with the plant and controller FMUs. A robot
with another number of cables comes from a robot file (:mod:`cdpr_cosim.scenario.robot`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "DEFAULT_PRESET",
    "FMU_PARAMETER_NAMES",
    "MAX_CABLES",
    "MIN_CABLES",
    "PRESET_NAMES",
    "Geometry",
    "build_geometry",
    "fmu_parameter_names",
    "preset",
]

_AXES = ("x", "y", "z")
_INERTIA_COMPONENTS = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))

#: the fewest and the most cables a geometry may have
MIN_CABLES = 3
MAX_CABLES = 12


def fmu_parameter_names(n: int = 4) -> tuple[str, ...]:
    """The FMU parameter names of an n-cable geometry, in the order of :meth:`Geometry.fmu_parameters`."""
    return (
        tuple(f"anchor[{i}].{c}" for i in range(1, n + 1) for c in _AXES)
        + tuple(f"attach[{i}].{c}" for i in range(1, n + 1) for c in _AXES)
        + ("mass",)
        + tuple(f"inertia.{c}" for c, _, _ in _INERTIA_COMPONENTS)
        + ("g",)
    )


#: FMU parameter names of the paper's 4-cable robot, in the order of :meth:`Geometry.fmu_parameters`.
FMU_PARAMETER_NAMES: tuple[str, ...] = fmu_parameter_names(4)


def _frozen(a: ArrayLike, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Return a read-only float64 copy of ``a``, checking its shape and finiteness."""
    arr = np.array(a, dtype=float, copy=True)
    if arr.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Geometry:
    """Geometry and mass properties of the CDPR.

    Attributes:
        name: preset or user name.
        anchors: (n, 3) anchor points a_i of the n cables (MIN_CABLES <= n <= MAX_CABLES; 4 for the paper's
            robot), base frame [m].
        attach: (n, 3) attachment points b_i, body frame, relative to the combined CoM [m].
        mass: total moving mass m, platform + payload [kg].
        inertia: (3, 3) symmetric inertia tensor about the combined CoM, body frame [kg m^2].
        g: gravitational acceleration magnitude, acting along -z [m/s^2].
        tension_min: lowest admissible cable tension [N].
        tension_max: highest admissible cable tension [N].
        tilt_max: largest admissible |alpha| and |beta| [rad].
        room: (3,) room size; the room is the box [0, room[0]] x [0, room[1]] x [0, room[2]] [m].

    All arrays are stored as read-only float64 copies. Instances compare equal when every field is equal
    (arrays element-wise).
    """

    name: str
    anchors: np.ndarray
    attach: np.ndarray
    mass: float
    inertia: np.ndarray
    g: float = 9.81
    tension_min: float = 1.0
    tension_max: float = 500.0
    tilt_max: float = math.radians(30.0)
    room: np.ndarray = field(default_factory=lambda: np.array([5.0, 5.0, 3.0]))

    @property
    def inertia_inverse(self) -> np.ndarray | None:
        """The inverse body inertia (3, 3) [1/(kg m^2)], read-only, computed once; None when singular."""
        return self._inertia_inv

    def __post_init__(self) -> None:
        n = int(np.shape(self.anchors)[0]) if np.ndim(self.anchors) == 2 else -1
        if not MIN_CABLES <= n <= MAX_CABLES:
            raise ValueError(f"anchors must have shape (n, 3) with {MIN_CABLES} <= n <= {MAX_CABLES}, got "
                             f"{np.shape(self.anchors)}")
        object.__setattr__(self, "anchors", _frozen(self.anchors, (n, 3), "anchors"))
        object.__setattr__(self, "attach", _frozen(self.attach, (n, 3), "attach"))
        inertia = _frozen(self.inertia, (3, 3), "inertia")
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(inertia).max()))):
            raise ValueError("inertia must be symmetric")
        object.__setattr__(self, "inertia", inertia)
        # Not a field: the inverse body inertia, computed once for the fast dynamics path (None if singular).
        try:
            inv = np.linalg.inv(inertia)
            inv.setflags(write=False)
        except np.linalg.LinAlgError:
            inv = None
        object.__setattr__(self, "_inertia_inv", inv)
        object.__setattr__(self, "room", _frozen(self.room, (3,), "room"))
        for attr in ("mass", "g", "tension_min", "tension_max", "tilt_max"):
            value = float(getattr(self, attr))
            if not math.isfinite(value):
                raise ValueError(f"{attr} must be finite")
            object.__setattr__(self, attr, value)
        if self.mass <= 0.0:
            raise ValueError(f"mass must be positive, got {self.mass}")
        if self.tension_min > self.tension_max:
            raise ValueError("tension_min must not exceed tension_max")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    def __hash__(self) -> int:
        parts = []
        for f in fields(self):
            v = getattr(self, f.name)
            parts.append(v.tobytes() if isinstance(v, np.ndarray) else v)
        return hash(tuple(parts))

    @property
    def ncables(self) -> int:
        """The number of cables n."""
        return int(self.anchors.shape[0])

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The FMU parameter names of this geometry (:func:`fmu_parameter_names` of its n)."""
        return FMU_PARAMETER_NAMES if self.ncables == 4 else fmu_parameter_names(self.ncables)

    def fmu_parameters(self) -> dict[str, float]:
        """The model parameters under their FMU names, in the order of :attr:`parameter_names`.

        ``anchor[i].x/y/z`` (base frame [m]), ``attach[i].x/y/z`` (body frame, relative to the combined
        CoM [m]) for i = 1..n, ``mass`` [kg], ``inertia.xx/yy/zz/xy/xz/yz`` (about the combined CoM, body
        frame [kg m^2]; ``xy`` is the matrix element [0, 1], i.e. the tensor component, not its negative
        product of inertia) and ``g`` [m/s^2].
        """
        out: dict[str, float] = {}
        for i in range(self.ncables):
            for k, c in enumerate(_AXES):
                out[f"anchor[{i + 1}].{c}"] = float(self.anchors[i, k])
        for i in range(self.ncables):
            for k, c in enumerate(_AXES):
                out[f"attach[{i + 1}].{c}"] = float(self.attach[i, k])
        out["mass"] = self.mass
        for c, r, k in _INERTIA_COMPONENTS:
            out[f"inertia.{c}"] = float(self.inertia[r, k])
        out["g"] = self.g
        return out

    def with_parameters(self, values: Mapping[str, float]) -> Geometry:
        """A copy with some FMU parameters (names of :attr:`parameter_names`) overridden.

        Off-diagonal inertia components set both symmetric elements. Unknown names raise ``ValueError``
        naming them. Fields that are not FMU parameters (name, limits, room) are kept.
        """
        names = self.parameter_names
        unknown = [k for k in values if k not in names]
        if unknown:
            raise ValueError(
                f"unknown geometry parameter(s): {', '.join(unknown)}; "
                f"valid names: {', '.join(names)}"
            )
        anchors = np.array(self.anchors)
        attach = np.array(self.attach)
        inertia = np.array(self.inertia)
        mass, g = self.mass, self.g
        for i in range(self.ncables):
            for k, c in enumerate(_AXES):
                anchors[i, k] = values.get(f"anchor[{i + 1}].{c}", anchors[i, k])
                attach[i, k] = values.get(f"attach[{i + 1}].{c}", attach[i, k])
        for c, r, k in _INERTIA_COMPONENTS:
            v = values.get(f"inertia.{c}")
            if v is not None:
                inertia[r, k] = inertia[k, r] = float(v)
        mass = float(values.get("mass", mass))
        g = float(values.get("g", g))
        return Geometry(
            name=self.name,
            anchors=anchors,
            attach=attach,
            mass=mass,
            inertia=inertia,
            g=g,
            tension_min=self.tension_min,
            tension_max=self.tension_max,
            tilt_max=self.tilt_max,
            room=self.room,
        )


def build_geometry(
    name: str,
    anchors: ArrayLike,
    corners: ArrayLike,
    cable_to_corner: Sequence[int],
    platform_mass: float,
    platform_com_depth: float,
    plate_size: float | Sequence[float],
    payload_mass: float,
    payload_depth: float,
    *,
    g: float = 9.81,
    tension_min: float = 1.0,
    tension_max: float = 500.0,
    tilt_max: float = math.radians(30.0),
    room: ArrayLike = (5.0, 5.0, 3.0),
) -> Geometry:
    """Build a :class:`Geometry` from a plate-and-payload description.

    Args:
        name: name of the geometry.
        anchors: (4, 3) anchor points a_i of cables 1..4, base frame [m].
        corners: (4, 3) corners c1..c4 of the plate in the attachment plane, body-frame axes, relative to
            the plate centre (z = 0 is the attachment plane) [m].
        cable_to_corner: for cables 1..4 the **1-based** corner number each one is attached to, a
            permutation of (1, 2, 3, 4); e.g. ``(1, 4, 3, 2)`` for cable 1 -> c1, 2 -> c4, 3 -> c3, 4 -> c2.
        platform_mass: mass of the plate [kg], a uniform thin plate.
        platform_com_depth: depth of the plate's CoM below the attachment plane [m] (> 0: below).
        plate_size: plate side lengths (a along body x, b along body y) [m], or one value for a square.
        payload_mass: payload mass [kg], a point mass.
        payload_depth: depth of the payload below the plate's CoM [m].
        g, tension_min, tension_max, tilt_max, room: as in :class:`Geometry`.

    The combined CoM lies on the body z axis at depth d = (m_p d_p + m_l (d_p + d_l)) / (m_p + m_l) below
    the attachment plane; ``attach = corner - CoM``. Inertia about the combined CoM, body frame: the plate's
    own inertia (I_xx = m_p b^2 / 12, I_yy = m_p a^2 / 12, I_zz = m_p (a^2 + b^2) / 12) plus the
    parallel-axis terms m (|r|^2 I - r r^T) of plate and payload, r their offsets from the combined CoM.
    """
    corners_arr = np.asarray(corners, dtype=float)
    if corners_arr.shape != (4, 3):
        raise ValueError(f"corners must have shape (4, 3), got {corners_arr.shape}")
    mapping = [int(c) for c in cable_to_corner]
    if sorted(mapping) != [1, 2, 3, 4]:
        raise ValueError(f"cable_to_corner must be a permutation of the corner numbers 1..4, got {mapping}")
    if np.ndim(plate_size) == 0:
        a = b = float(plate_size)  # type: ignore[arg-type]
    else:
        a, b = (float(v) for v in plate_size)  # type: ignore[union-attr]
    mp, ml = float(platform_mass), float(payload_mass)
    m = mp + ml
    if mp < 0.0 or ml < 0.0 or m <= 0.0:
        raise ValueError("masses must be non-negative with a positive total")
    # Positions in body axes relative to the plate centre (attachment plane at z = 0, down is -z).
    r_plate = np.array([0.0, 0.0, -float(platform_com_depth)])
    r_load = np.array([0.0, 0.0, -float(platform_com_depth) - float(payload_depth)])
    com = (mp * r_plate + ml * r_load) / m
    inertia = np.diag([mp * b * b / 12.0, mp * a * a / 12.0, mp * (a * a + b * b) / 12.0])
    for mi, ri in ((mp, r_plate - com), (ml, r_load - com)):
        inertia = inertia + mi * (float(ri @ ri) * np.eye(3) - np.outer(ri, ri))
    attach = corners_arr[[c - 1 for c in mapping]] - com
    return Geometry(
        name=name,
        anchors=anchors,
        attach=attach,
        mass=m,
        inertia=inertia,
        g=g,
        tension_min=tension_min,
        tension_max=tension_max,
        tilt_max=tilt_max,
        room=room,
    )


DEFAULT_ROOM = (5.0, 5.0, 3.0)
PRESET_ANCHORS = ((0.0, 0.0, 3.0), (5.0, 0.0, 3.0), (5.0, 5.0, 3.0), (0.0, 5.0, 3.0))
PRESET_CORNERS = ((-0.25, -0.25, 0.0), (0.25, -0.25, 0.0), (0.25, 0.25, 0.0), (-0.25, 0.25, 0.0))
PRESET_MAPPINGS = {
    "crossed": (1, 4, 3, 2),  # cable 1 -> c1, 2 -> c4, 3 -> c3, 4 -> c2 (cables 2 and 4 cross)
    "radial": (1, 2, 3, 4),  # cable i -> ci (anchor and attachment squares homothetic)
}

#: Names accepted by :func:`preset`.
PRESET_NAMES: tuple[str, ...] = tuple(PRESET_MAPPINGS)
#: The default preset (docs/model.md).
DEFAULT_PRESET = "crossed"


def preset(name: str = DEFAULT_PRESET) -> Geometry:
    """A named geometry preset (docs/model.md): ``crossed`` (default) or ``radial``.

    Both: room 5 x 5 x 3 m, anchors A1..A4 = (0,0,3), (5,0,3), (5,5,3), (0,5,3); 0.5 m x 0.5 m plate of
    10 kg with its CoM 0.2 m below the attachment plane; 20 kg point payload 0.4 m below the plate CoM
    (combined CoM 0.46667 m below the attachment plane, inertia diag(1.275, 1.275, 0.41667) kg m^2);
    tensions 1..500 N; tilt limit 30 deg. ``crossed`` attaches cables 1..4 to corners c1, c4, c3, c2;
    ``radial`` attaches cable i to corner ci. Unknown names raise ``ValueError``.
    """
    if name not in PRESET_MAPPINGS:
        raise ValueError(f"unknown geometry preset {name!r}; valid names: {', '.join(PRESET_NAMES)}")
    return build_geometry(
        name,
        anchors=PRESET_ANCHORS,
        corners=PRESET_CORNERS,
        cable_to_corner=PRESET_MAPPINGS[name],
        platform_mass=10.0,
        platform_com_depth=0.2,
        plate_size=0.5,
        payload_mass=20.0,
        payload_depth=0.4,
        room=DEFAULT_ROOM,
    )
