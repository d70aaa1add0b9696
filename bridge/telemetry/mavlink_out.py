"""Replay to MAVLink: a recorded flight played as the autopilot's telemetry, for a ground station.

`MavlinkOutput(url)` is a `bridge.telemetry.replay.Output`. It reuses the autopilot's own pieces —
`bridge.sitl.links.Link` (a UDP link of kind "gcs": PX4's GCS-link stream rates, following the
ground station's address when it answers) and the message builders of `bridge.sitl.streams`
(HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ... through `bridge.frames`) — so a
ground station sees the same vehicle as in a live SITL flight:

- `state/uav` messages become the plant state of a `streams.Snapshot` (mode MISSION, armed while
  the aircraft is off the ground, home = the mission's geodetic origin from the `mission` topic,
  else the autopilot's default home); the streams due at the recorded simulated time are sent;
- `setpoint/actuators` gives the thrust fraction (VFR_HUD throttle, battery current);
- `status` lines become STATUSTEXT (INFO, WARNING, ERROR severities);
- HEARTBEAT at least once per second of simulated or wall time.

Only the first vehicle of the recording is played (`vehicle` selects another). Addresses as the
autopilot takes them: "udp:HOST:PORT", "udp://HOST:PORT", "udpout:HOST:PORT" or "HOST:PORT", all
meaning "send to HOST:PORT" (where QGroundControl or MAVProxy listens).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time

import numpy as np

from bridge.telemetry.mcap_io import Record
from bridge.telemetry.topics import topic_for_key, vehicle_of_key
from plant.coordinates import UAV

LOG = logging.getLogger(__name__)

SEVERITY = {0: 6, 1: 7, 2: 6, 3: 4, 4: 3, 5: 2}  # foxglove.Log level -> MAV_SEVERITY


@dataclasses.dataclass
class _ReplayedState:
    """What the autopilot's builders read of a `plant.simulator.State`."""

    t: float
    x_uav: np.ndarray
    uav_on_ground: bool
    u: np.ndarray


class MavlinkOutput:
    """See the module docstring."""

    def __init__(self, url: str, vehicle: str | None = None):
        from bridge.sitl import streams
        from bridge.sitl.links import Link, parse_address
        from bridge.sitl.protocol import Endpoint

        self._streams = streams
        self.link = Link("gcs", Endpoint("0.0.0.0", 0), parse_address(url, "--to-mavlink"), "--to-mavlink")
        self.link.schedule = streams.StreamSchedule("gcs")
        self.vehicle = vehicle
        self.home = None
        self._geodesy = None
        self.u_max = None
        self.thrust_fraction = 0.0
        self.armed_time_s = 0.0
        self._last_t = None
        self._beat_wall = -1e9
        self._beat_sim = -1e9
        self.sent = 0

    def _mine(self, record: Record) -> bool:
        v = vehicle_of_key(record.key)
        if self.vehicle is None and v is not None and topic_for_key(record.key) is not None:
            self.vehicle = v
        return v is not None and v == self.vehicle

    def send(self, record: Record) -> None:
        if not self._mine(record):
            return
        row = topic_for_key(record.key)
        if row is None:
            return
        if row.name == "mission":
            self._mission(json.loads(record.data))
        elif row.name == "setpoint":
            applied = json.loads(record.data)["applied"]
            if self.u_max is not None:
                self.thrust_fraction = float(
                    np.clip((applied["f_R"] + applied["f_L"]) / (self.u_max[0] + self.u_max[1]), 0, 1)
                )
        elif row.name == "status":
            log = json.loads(record.data)
            text = str(log.get("message", ""))[:50].encode()
            self._send(self.link.mav.statustext_encode(SEVERITY.get(int(log.get("level", 2)), 6), text))
        elif row.name == "state_uav":
            self._state(json.loads(record.data))
        self.link.receive()  # follow a ground station that answers from another port; requests are not served

    def _mission(self, mission: dict) -> None:
        from missions.geodesy import LocalFrame

        if self.home is None:
            origin = mission.get("origin")
            if origin:
                self.home = LocalFrame(origin["lat0"], origin["lon0"], origin["alt0"])
        self.u_max = mission.get("u_max", self.u_max)

    def _home(self):
        if self.home is None:
            from bridge.sitl.autopilot import DEFAULT_HOME
            from missions.geodesy import LocalFrame

            self.home = LocalFrame(*DEFAULT_HOME)
        return self.home

    def _state(self, message: dict) -> None:
        tm = self._streams
        from pymavlink.dialects.v20 import common as M

        from bridge.sitl.protocol import FlightMode

        t = float(message["t"])
        x = np.array([*message["q"].values(), *message["q_dot"].values()], dtype=float)
        if x.shape != (UAV.n_x,) or not np.all(np.isfinite(x)):
            return
        on_ground = bool(message.get("uav_on_ground", False))
        if self._last_t is not None and not on_ground:
            self.armed_time_s += max(0.0, t - self._last_t)
        self._last_t = t
        state = _ReplayedState(t, x, on_ground, np.zeros(4))
        landed = M.MAV_LANDED_STATE_ON_GROUND if on_ground else M.MAV_LANDED_STATE_IN_AIR
        mode = FlightMode.READY if on_ground else FlightMode.MISSION
        home = self._home()
        if self._geodesy is None:
            self._geodesy = tm.GeodeticConverter(home)
        snap = tm.Snapshot(
            state, mode, not on_ground, landed, home, self._geodesy, True, self.armed_time_s, self.thrust_fraction
        )
        wall = time.monotonic()
        if wall - self._beat_wall >= 1.0 or t - self._beat_sim >= 1.0 or self._beat_sim > t:
            self._beat_wall, self._beat_sim = wall, t
            self._send(tm.heartbeat(self.link.mav, mode, not on_ground, on_ground))
        for msg_id in self.link.schedule.due(t):
            builder = tm.BUILDER_BY_ID.get(msg_id)
            if builder is not None:
                self._send(builder(self.link.mav, snap))

    def _send(self, msg) -> None:
        self.link.send(msg)
        self.sent += 1

    def close(self) -> None:
        self.link.close()
