"""The autopilot's parameters, served with the MAVLink parameter protocol in PX4's bytewise encoding.

PX4 (and so QGroundControl and MAVSDK talking to it) carries integer parameters bit for bit in
PARAM_VALUE/PARAM_SET's float field: the 4 bytes of the int32 are reinterpreted as a float32
(`encode_value` / `decode_value`), not converted. AUTOPILOT_VERSION advertises this with
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE.

Each `ParamSpec` has a type, a default, a range (or a set of allowed values) and a rule for when a
set may take effect (`Apply.ALWAYS` or `Apply.DISARMED`); `ParamStore.set` answers (accepted,
reason) so the caller can refuse with a STATUSTEXT saying why (the PARAM_VALUE it sends back then
carries the unchanged value, as PX4 does).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32
PARAM_ID_LENGTH = 16


def encode_value(value: float, param_type: int) -> float:
    """The float32 wire value of `value` (bytewise for integers)."""
    if param_type == REAL32:
        return float(value)
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def decode_value(wire: float, param_type: int) -> float | int:
    """The value carried by a wire float of `param_type` (bytewise for integers)."""
    if param_type == REAL32:
        return float(wire)
    return struct.unpack("<i", struct.pack("<f", float(wire)))[0]


class Apply(enum.Enum):
    """When a new value may take effect."""

    ALWAYS = "always"
    DISARMED = "disarmed"  # only while disarmed (rebuilds the plant or the controller)


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), MAV_PARAM_TYPE, default, bounds, allowed values, description."""

    name: str
    param_type: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf
    allowed: tuple[int, ...] | None = None  # INT32 enumerations: the supported values
    apply: Apply = Apply.ALWAYS
    description: str = ""

    def __post_init__(self):
        if len(self.name) > PARAM_ID_LENGTH:
            raise ValueError(f"parameter name {self.name!r} is longer than {PARAM_ID_LENGTH} characters")

    def problem(self, value: float) -> str | None:
        """Why `value` is not acceptable (None if it is)."""
        if not math.isfinite(value):
            return f"{self.name}: {value} is not a finite number"
        if self.param_type == INT32 and value != int(value):
            return f"{self.name}: {value} is not an integer"
        if self.allowed is not None and int(value) not in self.allowed:
            return f"{self.name}: {int(value)} not supported (supported: {', '.join(map(str, self.allowed))})"
        if not self.minimum <= value <= self.maximum:
            return f"{self.name}: {value:g} outside [{self.minimum:g}, {self.maximum:g}]"
        return None


class ParamStore:
    """Values of a fixed, ordered list of `ParamSpec`s with effect callbacks.

    `on_change[name](value) -> str | None` applies a new value and may refuse it with a reason.
    """

    def __init__(self, specs: tuple[ParamSpec, ...], on_change: dict[str, Callable[[float], str | None]] | None = None):
        self.specs = tuple(specs)
        self._index = {s.name: k for k, s in enumerate(self.specs)}
        if len(self._index) != len(self.specs):
            names = [s.name for s in self.specs]
            raise ValueError(f"parameters listed twice: {sorted({n for n in names if names.count(n) > 1})}")
        self._values = {s.name: (int(s.default) if s.param_type == INT32 else float(s.default)) for s in self.specs}
        self.on_change = dict(on_change or {})

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str):
        return self._values[name]

    def spec(self, name: str) -> ParamSpec:
        return self.specs[self._index[name]]

    def index(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        return self.specs[index].name if 0 <= index < len(self.specs) else None

    def set(self, name: str, value: float, armed: bool) -> tuple[bool, str]:
        """Set `name` to `value`; (accepted, reason)."""
        if name not in self._index:
            return False, f"{name}: no such parameter"
        spec = self.spec(name)
        problem = spec.problem(value)
        if problem:
            return False, problem
        if spec.apply is Apply.DISARMED and armed and value != self._values[name]:
            return False, f"{name}: can be changed only while disarmed"
        new = int(value) if spec.param_type == INT32 else float(value)
        callback = self.on_change.get(name)
        if callback is not None and new != self._values[name]:
            refusal = callback(new)
            if refusal:
                return False, refusal
        self._values[name] = new
        return True, ""

    def param_value(self, mav, name: str):
        """PARAM_VALUE message of `name` (encoded with `mav`)."""
        spec = self.spec(name)
        return mav.param_value_encode(
            name.encode(),
            encode_value(self._values[name], spec.param_type),
            spec.param_type,
            len(self.specs),
            self._index[name],
        )


def param_name(raw) -> str:
    """A param_id field as text (NUL padding removed)."""
    text = raw.decode("ascii", errors="replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return text.split("\x00", 1)[0]


# PX4's COM_OBL_RC_ACT values and what the autopilot does for them (the others are refused)
OBL_POSITION, OBL_RETURN, OBL_LAND, OBL_HOLD = 0, 3, 4, 5


def autopilot_params(vehicle, controller_names: tuple[str, ...], controller: str | None) -> tuple[ParamSpec, ...]:
    """The parameter list of the autopilot: PX4 names where PX4 has them, TR_* for the tilt-rotor.

    Controller parameters (TR_CTRL, TR_MPC_NP, TR_MPC_NC, TR_MPC_POS_ERR, TR_MPC_ANG_ERR, TR_MPC_QPOS,
    TR_MPC_R) are kept by the autopilot and read by the companion (PARAM_REQUEST_READ on its link)
    when it builds its controller; `controller_overrides(params)` gives them as the chapter 3 MPC
    overrides (`Chapter3Tuning` fields). TR_CTRL is the index into `controller_names` (listed in its
    description).
    """
    ctrl_default = controller_names.index(controller) if controller in controller_names else 0
    listing = ", ".join(f"{k} {n}" for k, n in enumerate(controller_names))
    return (
        ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.3, 50.0, description="take-off altitude above home of B [m]"),
        ParamSpec(
            "COM_OF_LOSS_T",
            REAL32,
            1.0,
            0.05,
            60.0,
            description="offboard/companion setpoint loss time-out [simulated s]",
        ),
        ParamSpec(
            "COM_OBL_RC_ACT",
            INT32,
            OBL_LAND,
            allowed=(OBL_POSITION, OBL_RETURN, OBL_LAND, OBL_HOLD),
            description="after offboard loss and hold: 0 position (hold), 3 return, 4 land, 5 hold",
        ),
        ParamSpec(
            "COM_OBL_HOLD_T",
            REAL32,
            1.0,
            0.0,
            60.0,
            description="time in hold after offboard loss before COM_OBL_RC_ACT [simulated s]",
        ),
        ParamSpec("COM_DISARM_LAND", REAL32, 2.0, 0.1, 60.0, description="auto-disarm delay after landing [s]"),
        ParamSpec("RTL_RETURN_ALT", REAL32, 3.0, 0.5, 100.0, description="return altitude above home of B [m]"),
        ParamSpec(
            "MPC_LAND_SPEED",
            REAL32,
            0.5,
            0.1,
            1.0,
            description="landing descent speed of B [m/s] (below the touchdown limit)",
        ),
        ParamSpec(
            "TR_ROPE_LEN",
            REAL32,
            float(vehicle.l),
            0.2,
            5.0,
            apply=Apply.DISARMED,
            description="rope length l [m]; rebuilds the plant and the stabiliser",
        ),
        ParamSpec(
            "TR_CTRL",
            INT32,
            ctrl_default,
            allowed=tuple(range(len(controller_names))),
            description=f"companion controller: {listing}",
        ),
        ParamSpec("TR_MPC_NP", INT32, 100, 2, 400, description="chapter 3 MPC prediction horizon N_p [steps]"),
        ParamSpec("TR_MPC_NC", INT32, 10, 1, 50, description="chapter 3 MPC control horizon N_c [steps]"),
        ParamSpec("TR_MPC_POS_ERR", REAL32, 1.0, 0.05, 10.0, description="MPC position error bound (3.48) [m]"),
        ParamSpec("TR_MPC_ANG_ERR", REAL32, 0.8, 0.05, 1.5, description="MPC angle error bound (3.48) [rad]"),
        ParamSpec(
            "TR_MPC_QPOS",
            REAL32,
            1.0,
            0.01,
            100.0,
            description="scale of the MPC position weights of Q (3.49) [-] (override position_weight)",
        ),
        ParamSpec(
            "TR_MPC_R",
            REAL32,
            1.0,
            0.01,
            100.0,
            description="scale of the MPC input weights R (3.50) [-] (override input_weight)",
        ),
    )


# TR_* controller parameters -> Chapter3Tuning override fields
CONTROLLER_OVERRIDES = {
    "TR_MPC_NP": "N_p",
    "TR_MPC_NC": "N_c",
    "TR_MPC_POS_ERR": "position_error",
    "TR_MPC_ANG_ERR": "angle_error",
    "TR_MPC_QPOS": "position_weight",
    "TR_MPC_R": "input_weight",
}


def controller_overrides(values, defaults: dict | None = None) -> dict:
    """The controller overrides of parameter `values` (a mapping name -> value, e.g. a `ParamStore`
    or what the companion read): only those that differ from `defaults` (name -> default value,
    default: `autopilot_params`' defaults), so a controller's own tuning (e.g. N_p = 2 of
    lti-mpc-short) stays unless a parameter was set."""
    out = {}
    for name, field in CONTROLLER_OVERRIDES.items():
        if name not in values:
            continue
        default = (defaults or _DEFAULTS)[name]
        if values[name] != default:
            out[field] = int(values[name]) if name in ("TR_MPC_NP", "TR_MPC_NC") else float(values[name])
    return out


_DEFAULTS = {
    "TR_MPC_NP": 100,
    "TR_MPC_NC": 10,
    "TR_MPC_POS_ERR": 1.0,
    "TR_MPC_ANG_ERR": 0.8,
    "TR_MPC_QPOS": 1.0,
    "TR_MPC_R": 1.0,
}
