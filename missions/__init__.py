"""Mission files: reference trajectories with derivatives, obstacles, disturbances, noise.

Public interface (see README, "Missions"):

- `load_mission(path, known_controllers=None) -> Mission`, raising `MissionError` (a ValueError,
  one line `<file>: <field.path>: <problem>`); the controller names are `controllers.registry`'s,
  passed in by the bridge.
- `Mission`, `Initial`; `Reference` with `.at(t) -> RefSample` and `.window(t0, dt, n) -> RefWindow`;
  `ConstantReference` (one point held, the same interface).
- Obstacles `Sphere`, `Cylinder`, `Prism`; `DisturbanceProfile` d(t) = [d_B, d_L] [N]; the
  measurement noise is a `plant.sensors.SensorNoise` (`Mission.noise`).
- `missions.geodesy.LocalFrame` (ENU, z up); `missions.qgc.load_plan` for QGroundControl .plan files.
- `shipped_missions()`, `default_mission_path()`, `resolve_mission(name_or_path)`.

This package stands on the floor above `plant`: it imports `plant.vehicle` (to validate the vehicle
file a mission names) and `plant.sensors.SensorNoise` (the noise parameters, defined once there),
never `controllers` or `bridge`.
"""

from missions.catalog import default_mission_path, resolve_mission, shipped_missions
from missions.disturbance import ConstantForce, DisturbanceProfile, GustForce, RampForce
from missions.errors import MissionError
from missions.loader import load_mission
from missions.mission import Initial, Mission
from missions.obstacles import Cylinder, Obstacle, Prism, Sphere
from missions.reference import ConstantReference, Reference, RefSample, RefWindow

__all__ = [
    "ConstantForce",
    "ConstantReference",
    "Cylinder",
    "DisturbanceProfile",
    "GustForce",
    "Initial",
    "Mission",
    "MissionError",
    "Obstacle",
    "Prism",
    "RampForce",
    "RefSample",
    "RefWindow",
    "Reference",
    "Sphere",
    "default_mission_path",
    "load_mission",
    "resolve_mission",
    "shipped_missions",
]
