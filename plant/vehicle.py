"""Vehicle parameters (Table A.1 of Santos 2018) loaded from a YAML file and validated.

A `Vehicle` is a frozen dataclass of plain numbers and read-only numpy arrays, in SI units. It is
the only place the plant's physical parameters come from; `plant.model.Model` is built from it.

Bad files are refused with `VehicleFileError`, whose message is one line naming the file, the field
and the problem (the command line turns it into exit code 2).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

DEFAULT_VEHICLE = "provant2_load"


class VehicleFileError(ValueError):
    """A vehicle file that cannot be used; the message is `file: field: problem`."""


class ThrustMoments(enum.Enum):
    """How the thrust forces produce moments on the main body.

    PRINTED: the torque vectors tau_R, tau_L of (A.27) exactly as printed in the thesis (they drop
        the x lever arms of the rotor centres and the d^z c(alpha) s(beta) roll term, and the drag
        vectors are not parallel to the rotor axes). This is the model the thesis's numbers, e.g.
        the equilibrium (4.86), come from, so it is the default.
    EXACT: each thrust applied at its rotor centre d_Ci^B with the full lever arm, and each rotor's
        drag torque lambda_i (k_tau / b) f_i along its own rotor axis (counter-rotating rotors).
    """

    PRINTED = "printed"
    EXACT = "exact"


@dataclasses.dataclass(frozen=True)
class RigidBody:
    """One rigid body of the mechanism.

    mass: m_i [kg]; d_B: centre of mass in the body frame B, d_Ci^B [m] (unused for the load, whose
    position follows from the rope); inertia: I_i about the centre of mass in the body's own axes
    [kg m^2], symmetric positive definite.
    """

    mass: float
    d_B: np.ndarray
    inertia: np.ndarray


@dataclasses.dataclass(frozen=True)
class Limits:
    """Actuator ranges [lower, upper]: thrusts [N], servo torques [N m]."""

    f_R: tuple[float, float]
    f_L: tuple[float, float]
    tau_alpha_R: tuple[float, float]
    tau_alpha_L: tuple[float, float]

    @property
    def u_min(self) -> np.ndarray:
        """Lower bounds of u = [f_R, f_L, tau_alpha_R, tau_alpha_L]."""
        return np.array([self.f_R[0], self.f_L[0], self.tau_alpha_R[0], self.tau_alpha_L[0]])

    @property
    def u_max(self) -> np.ndarray:
        """Upper bounds of u = [f_R, f_L, tau_alpha_R, tau_alpha_L]."""
        return np.array([self.f_R[1], self.f_L[1], self.tau_alpha_R[1], self.tau_alpha_L[1]])


@dataclasses.dataclass(frozen=True)
class Ground:
    """Ground contact of the aircraft (not in the thesis; used by take-off and landing).

    clearance: height of B above the ground when the aircraft rests on its gear [m];
    max_touchdown_speed: a faster vertical touchdown is a ground impact [m/s];
    max_touchdown_tilt: a larger |phi| or |theta| at touchdown is a ground impact [rad].
    """

    clearance: float
    max_touchdown_speed: float
    max_touchdown_tilt: float


@dataclasses.dataclass(frozen=True)
class Aerodynamics:
    """Quadratic drag of the airframe and of the load (not in the thesis; used with wind, see
    `plant.aerodynamics`).

    air_density: rho [kg/m^3]; aircraft_drag_area: C_D A of the aircraft along its body axes x, y, z
    [m^2] (the force acts at B); load_drag_area: C_D A of the load, the same in every direction [m^2].
    """

    air_density: float
    aircraft_drag_area: np.ndarray
    load_drag_area: float

    def coefficients(self) -> np.ndarray:
        """k = rho C_D A / 2 [kg/m]: [k_x, k_y, k_z] of the aircraft's body axes, then k_L of the load."""
        return 0.5 * self.air_density * np.r_[self.aircraft_drag_area, self.load_drag_area]


@dataclasses.dataclass(frozen=True)
class MassScales:
    """Factors on the vehicle file's mass properties (campaign perturbations of the plant).

    aircraft_mass: on m_1, m_2, m_3; aircraft_inertia: on I_1, I_2, I_3; load_mass: on m_L and I_L
    (a load of the same shape and another density). All 1: the vehicle as written.
    """

    aircraft_mass: float = 1.0
    aircraft_inertia: float = 1.0
    load_mass: float = 1.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"mass scale {field.name} must be a positive finite number, got {value}")

    def as_array(self) -> np.ndarray:
        """[aircraft_mass, aircraft_inertia, load_mass], the order of the plant model's parameter p."""
        return np.array([self.aircraft_mass, self.aircraft_inertia, self.load_mass], dtype=float)


@dataclasses.dataclass(frozen=True)
class BodyPoint:
    """A point of the aircraft that obstacles must not touch (not in Table A.1).

    name: a short identifier ("B", "rotor_R", ...); position_B: the point in the body frame B [m]
    (fixed in the main body: the rotor centres d_C2^B, d_C3^B do not move when the thrusters tilt);
    radius: the part around it is the ball of this radius [m] (0: the point alone).
    """

    name: str
    position_B: np.ndarray
    radius: float


@dataclasses.dataclass(frozen=True)
class BodyGeometry:
    """The vehicle's extent for obstacles: the aircraft's `points` (balls fixed in B, B first) and the
    load, a ball of `load_radius` [m] at its centre of mass. Used by the simulator's collision check,
    the flight's clearance metric and the obstacle-avoiding MPCs."""

    points: tuple[BodyPoint, ...]
    load_radius: float

    @property
    def names(self) -> tuple[str, ...]:
        """The aircraft's point names, then "load"."""
        return tuple(p.name for p in self.points) + ("load",)

    @property
    def radii(self) -> np.ndarray:
        """The radii of the aircraft's points, then the load's [m]."""
        return np.array([p.radius for p in self.points] + [self.load_radius])

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest ball about B holding every aircraft point's ball, max |d_k| + r_k [m]
        (the load not included)."""
        return float(max(np.linalg.norm(p.position_B) + p.radius for p in self.points))


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """Parameters of the tilt-rotor UAV with suspended load (Table A.1), SI units."""

    name: str
    g: float  # gravitational acceleration magnitude [m/s^2]
    main_body: RigidBody  # C_1
    right_thruster: RigidBody  # C_2
    left_thruster: RigidBody  # C_3
    load: RigidBody  # C_4 = L
    l: float  # rope length [m]
    mu_gamma: float  # hinge friction [N m / (rad/s)]
    k_tau: float  # drag-torque coefficient [N m s^2]
    b: float  # thrust coefficient [N s^2]
    beta: float  # cant of the thruster groups [rad]
    spin_R: int  # lambda_R [-]
    spin_L: int  # lambda_L [-]
    thrust_moments: ThrustMoments
    limits: Limits
    ground: Ground
    body: BodyGeometry  # extent for obstacles (geometry only: not part of the fingerprint)
    aerodynamics: Aerodynamics | None = None  # drag areas (optional section of the file)
    source: str = ""  # the file it came from

    @property
    def m_uav(self) -> float:
        """Mass of the aircraft without the load, m = m_1 + m_2 + m_3 [kg]."""
        return self.main_body.mass + self.right_thruster.mass + self.left_thruster.mass

    @property
    def m_total(self) -> float:
        """Mass of aircraft and load [kg]."""
        return self.m_uav + self.load.mass

    def with_rope_length(self, l: float) -> Vehicle:
        """The same vehicle with another rope length l [m]."""
        if not (math.isfinite(l) and l > 0):
            raise ValueError(f"rope length must be a positive finite number, got {l}")
        return dataclasses.replace(self, l=float(l))

    def scaled(self, scales: MassScales) -> Vehicle:
        """The same vehicle with its masses and inertias multiplied by `scales`."""

        def body(b: RigidBody, mass: float, inertia: float) -> RigidBody:
            scaled_inertia = b.inertia * inertia
            scaled_inertia.setflags(write=False)
            return RigidBody(mass=b.mass * mass, d_B=b.d_B, inertia=scaled_inertia)

        a, i, m_L = scales.aircraft_mass, scales.aircraft_inertia, scales.load_mass
        return dataclasses.replace(
            self,
            main_body=body(self.main_body, a, i),
            right_thruster=body(self.right_thruster, a, i),
            left_thruster=body(self.left_thruster, a, i),
            load=body(self.load, m_L, m_L),
        )

    def with_thrust_moments(self, moments: ThrustMoments) -> Vehicle:
        """The same vehicle with the other thrust-moment model."""
        return dataclasses.replace(self, thrust_moments=moments)

    def fingerprint(self) -> str:
        """A stable text of every parameter, used to key caches of compiled code and offline sets."""
        parts = []
        for field in dataclasses.fields(self):
            if field.name in _NOT_DYNAMICS:
                continue
            parts.append(f"{field.name}={_canonical(getattr(self, field.name))}")
        return ";".join(parts)


_NOT_DYNAMICS = ("source", "body")  # fields that change no model, compiled code or offline set


def _canonical(value: Any) -> str:
    if dataclasses.is_dataclass(value):
        return "{" + ",".join(f"{f.name}:{_canonical(getattr(value, f.name))}" for f in dataclasses.fields(value)) + "}"
    if isinstance(value, np.ndarray):
        return "[" + ",".join(repr(float(v)) for v in value.ravel()) + "]"
    if isinstance(value, (tuple, list)):
        return "[" + ",".join(_canonical(v) for v in value) + "]"
    if isinstance(value, enum.Enum):
        return str(value.value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def default_vehicle_path() -> Path:
    """Path of the shipped default vehicle file, plant/vehicles/provant2_load.yaml."""
    return Path(str(resources.files("plant") / "vehicles" / f"{DEFAULT_VEHICLE}.yaml"))


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle file (default: the shipped PROVANT-2 with load).

    Raises VehicleFileError with `file: field: problem` for a missing, unreadable or invalid file.
    """
    path = Path(path) if path is not None else default_vehicle_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise VehicleFileError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise VehicleFileError(f"{path}: not valid YAML{where}") from None
    return vehicle_from_dict(data, source=str(path))


def vehicle_from_dict(data: Any, source: str = "<dict>") -> Vehicle:
    """Build a validated Vehicle from the parsed YAML mapping."""
    reader = _Reader(source, data)
    vehicle = Vehicle(
        name=reader.text("name"),
        g=reader.positive("gravity"),
        main_body=reader.body("main_body"),
        right_thruster=reader.body("right_thruster"),
        left_thruster=reader.body("left_thruster"),
        load=reader.body("load", needs_position=False),
        l=reader.positive("rope.length"),
        mu_gamma=reader.non_negative("rope.friction"),
        k_tau=reader.non_negative("rotors.k_tau"),
        b=reader.positive("rotors.b"),
        beta=math.radians(reader.number("rotors.beta_deg")),
        spin_R=reader.spin("rotors.spin_R"),
        spin_L=reader.spin("rotors.spin_L"),
        thrust_moments=reader.choice("rotors.thrust_moments", ThrustMoments),
        limits=Limits(
            f_R=reader.interval("limits.f_R"),
            f_L=reader.interval("limits.f_L"),
            tau_alpha_R=reader.interval("limits.tau_alpha_R"),
            tau_alpha_L=reader.interval("limits.tau_alpha_L"),
        ),
        ground=Ground(
            clearance=reader.positive("ground.clearance"),
            max_touchdown_speed=reader.positive("ground.max_touchdown_speed"),
            max_touchdown_tilt=reader.positive("ground.max_touchdown_tilt"),
        ),
        aerodynamics=reader.aerodynamics("aerodynamics"),
        body=reader.body_geometry("body"),
        source=source,
    )
    return vehicle


_POSITIONED_BODIES = ("main_body", "right_thruster", "left_thruster")


class _Reader:
    """Reads dotted fields from the parsed YAML, raising one-line errors that name the field."""

    def __init__(self, source: str, data: Any, prefix: str = ""):
        self.source = source
        self.prefix = prefix  # where `data` sits in the file ("body.points[1]."; "" at the top level)
        if not isinstance(data, dict):
            self.fail("(top level)" if not prefix else "", "expected a mapping of fields")
        self.data = data

    def fail(self, field: str, problem: str):
        where = (self.prefix + field).rstrip(".")
        raise VehicleFileError(f"{self.source}: {where}: {problem}")

    def raw(self, field: str) -> Any:
        node: Any = self.data
        for part in field.split("."):
            if not isinstance(node, dict) or part not in node:
                self.fail(field, "missing")
            node = node[part]
        return node

    def text(self, field: str) -> str:
        value = self.raw(field)
        if not isinstance(value, str) or not value:
            self.fail(field, "expected a non-empty text")
        return value

    def number(self, field: str) -> float:
        value = self.raw(field)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            self.fail(field, f"expected a finite number, got {value!r}")
        return float(value)

    def positive(self, field: str) -> float:
        value = self.number(field)
        if value <= 0:
            self.fail(field, f"must be positive, got {value!r}")
        return value

    def non_negative(self, field: str) -> float:
        value = self.number(field)
        if value < 0:
            self.fail(field, f"must not be negative, got {value!r}")
        return value

    def spin(self, field: str) -> int:
        value = self.number(field)
        if value not in (1.0, -1.0):
            self.fail(field, f"must be +1 or -1, got {value!r}")
        return int(value)

    def choice(self, field: str, kind: type[enum.Enum]) -> Any:
        value = self.raw(field)
        try:
            return kind(value)
        except ValueError:
            allowed = ", ".join(str(k.value) for k in kind)
            self.fail(field, f"must be one of {allowed}, got {value!r}")

    def array(self, field: str, shape: tuple[int, ...]) -> np.ndarray:
        value = self.raw(field)
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(field, f"expected numbers of shape {shape}")
        if arr.shape != shape:
            self.fail(field, f"expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            self.fail(field, "expected finite numbers")
        arr.setflags(write=False)
        return arr

    def interval(self, field: str) -> tuple[float, float]:
        arr = self.array(field, (2,))
        if arr[0] >= arr[1]:
            self.fail(field, f"lower bound {arr[0]} must be below upper bound {arr[1]}")
        return float(arr[0]), float(arr[1])

    def aerodynamics(self, field: str) -> Aerodynamics | None:
        """The optional drag section (None when the file has none)."""
        if field not in self.data:
            return None
        area = self.array(f"{field}.aircraft_drag_area", (3,))
        if np.any(area < 0):
            self.fail(f"{field}.aircraft_drag_area", "must not be negative")
        return Aerodynamics(
            air_density=self.positive(f"{field}.air_density"),
            aircraft_drag_area=area,
            load_drag_area=self.non_negative(f"{field}.load_drag_area"),
        )

    def body_geometry(self, field: str) -> BodyGeometry:
        """`body`: a list `points` of {name, at, radius} (at: [x, y, z] in B [m], or the name of a
        rigid body whose d_B it is) and `load_radius` [m]; a point named B at the origin is required."""
        listed = self.raw(f"{field}.points")
        if not isinstance(listed, list) or not listed:
            self.fail(f"{field}.points", "expected a non-empty list of {name, at, radius}")
        points, seen = [], set()
        for k, item in enumerate(listed):
            where = f"{field}.points[{k}]"
            if not isinstance(item, dict):
                self.fail(where, "expected a mapping {name, at, radius}")
            sub = _Reader(self.source, item, prefix=f"{where}.")
            unknown = sorted(set(item) - {"name", "at", "radius"})
            if unknown:
                sub.fail(unknown[0], "unknown field (known: name, at, radius)")
            name = sub.text("name")
            if name in seen or name == "load":
                sub.fail("name", f"{name!r} is {'taken by the load' if name == 'load' else 'used twice'}")
            seen.add(name)
            at = sub.raw("at")
            if isinstance(at, str):
                if at not in _POSITIONED_BODIES:
                    sub.fail("at", f"expected [x, y, z] [m] or one of {', '.join(_POSITIONED_BODIES)}, got {at!r}")
                position = self.array(f"{at}.d_B", (3,))
            else:
                position = sub.array("at", (3,))
            points.append(BodyPoint(name, position, sub.non_negative("radius")))
        first = points[0]
        if first.name != "B" or np.any(first.position_B != 0.0):
            self.fail(f"{field}.points[0]", "the first point must be B at [0, 0, 0]")
        return BodyGeometry(tuple(points), self.non_negative(f"{field}.load_radius"))

    def body(self, field: str, needs_position: bool = True) -> RigidBody:
        mass = self.positive(f"{field}.mass")
        d_B = self.array(f"{field}.d_B", (3,)) if needs_position else np.zeros(3)
        inertia = self.array(f"{field}.inertia", (3, 3))
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            self.fail(f"{field}.inertia", "must be symmetric")
        if np.min(np.linalg.eigvalsh(inertia)) <= 0:
            self.fail(f"{field}.inertia", "must be positive definite")
        return RigidBody(mass=mass, d_B=d_B, inertia=inertia)
