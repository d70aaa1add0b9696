"""`TelemetryPublisher`: the one way every process (autopilot, companion, `fly`) publishes telemetry.

    from bridge.telemetry.publisher import TelemetryPublisher
    from bridge.telemetry.zenoh_pub import ZenohSink, open_session
    from bridge.telemetry.mcap_io import McapSink

    sink = ZenohSink(open_session())                     # or McapSink("out.mcap"), FoxgloveSink(8765), TeeSink([a, b])
    pub = TelemetryPublisher("sitl0", sink, controller="ltv-mpc", limits=(vehicle.limits.u_min, vehicle.limits.u_max))
    pub.publish_mission(0.0, mission, vehicle, "ltv-mpc", seed, 0.012)   # mission + obstacles scene, repeated at 1 Hz
    every control step at simulated time t [s]:
        pub.publish_state(t, state)                       # autopilot: plant.simulator.State
        pub.publish_reference(t, mission.reference.at(t), mission.tracks)      # companion
        pub.publish_setpoint(t, u_cmd)                    # companion: the command for [t, t + T_s)
        pub.publish_controller(t, command.diagnostics)    # companion: controllers.base.Diagnostics
    pub.publish_status(t, "warning", "switched to HOLD")  # any time
    pub.publish_mode(t, "MISSION", armed=True)            # autopilot: on every mode / arming change
    pub.close()                                           # closes the sink

Every method is cheap when the topic is not due: each topic of `topics.TOPICS` is published at
its period in SIMULATED time (the first call at or after each multiple of the period), so callers
simply call every step. No method ever raises (a telemetry failure never ends a flight): an
encoding error, a sink that raises (a full disk, a closed Zenoh session) or a bad argument is
counted in `errors` (with what the sink absorbed on its own, e.g. a background writer's failures)
and the first is logged with its traceback (`bridge.failures.FailureLog`); the others are only
counted, and the caller reports the count (`fly`'s summary `telemetry_errors`, the SITL processes'
exit lines).

Timestamps: `clock="simulated"` (default) stamps messages with epoch_ns + t (epoch: wall clock at
construction unless given; `fly` and lockstep SITL, where simulated time runs faster or slower
than the wall); `clock="wall"` stamps them with the wall clock at publication (real-time SITL:
both processes then agree without sharing an epoch). The stamp is the payload's `timestamp`, the
MCAP publish/log time of `McapSink`, and the 8-byte little-endian attachment of Zenoh samples.

`publish_controller` reads the typed fields of `controllers.base.Diagnostics` and nothing else:
status, detail, iterations, step and solve times, failures, saturation, loop times and `in_tube`
(the stats topic, every step); `prediction` (world positions of B or the load, thinned to at most
MAX_PATH_POINTS points), `tube` (its boxes) and `goal` (goal[0], the goal now, and the goal over the
horizon) when due and present, and their 3-D scene.

Sinks implement `register(topic, key) -> handle`, `write(handle, payload: bytes, time_ns: int)`
and `close()`; a sink may raise from any of them (counted here). A sink that absorbs failures itself
(a background writer) says how many in an `errors` attribute.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import orjson

from bridge.failures import FailureLog, never_raises
from bridge.telemetry import messages as msg
from bridge.telemetry.topics import TOPICS, Topic

LOG = logging.getLogger(__name__)

STATE_TOPICS = (
    "state_uav",
    "state_load",
    "pose_uav",
    "pose_load",
    "tf",
    "scene_vehicle",
    "location_uav",
    "location_load",
)
MAX_PATH_POINTS = 25  # predicted paths are thinned to at most this many points
ATTACHMENT_BYTES = 8  # the publish time [ns] as little-endian uint64 on every Zenoh sample


class Sink(Protocol):
    def register(self, topic: Topic, key: str): ...

    def write(self, handle, payload: bytes, time_ns: int) -> None: ...

    def close(self) -> None: ...


class TeeSink:
    """Writes to several sinks (e.g. Zenoh and an MCAP file)."""

    def __init__(self, sinks: Sequence[Sink]):
        self.sinks = list(sinks)

    @property
    def errors(self) -> int:
        """The failures the sinks absorbed themselves (their `errors`)."""
        return sum(int(getattr(s, "errors", 0)) for s in self.sinks)

    def register(self, topic: Topic, key: str):
        return [s.register(topic, key) for s in self.sinks]

    def write(self, handle, payload: bytes, time_ns: int) -> None:
        """Write to every sink; a sink that raises does not keep the message from the others (the
        first error is raised after all were tried, so the publisher counts it)."""
        error = None
        for s, h in zip(self.sinks, handle, strict=False):
            try:
                s.write(h, payload, time_ns)
            except Exception as exc:  # noqa: BLE001
                error = error or exc
        if error is not None:
            raise error

    def close(self) -> None:
        """Close every sink; one failing to close never keeps the others open (the first error is
        raised after all were closed, so the publisher counts it)."""
        error = None
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:  # noqa: BLE001
                error = error or exc
        if error is not None:
            raise error


_never_raises = never_raises(lambda publisher: publisher.failures)


class TelemetryPublisher:
    """Publishes the topics of the table for one vehicle (see the module docstring)."""

    def __init__(
        self,
        vehicle_name: str,
        sink: Sink,
        *,
        controller: str = "controller",
        limits=None,
        clock: str = "simulated",
        epoch_ns: int | None = None,
        topics: Sequence[str] | None = None,
        origin=None,
    ):
        if clock not in ("simulated", "wall"):
            raise ValueError(f"clock must be 'simulated' or 'wall', not {clock!r}")
        self.vehicle_name = vehicle_name
        self.controller = controller
        self.sink = sink
        self.clock = clock
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self.limits = limits
        self.origin = origin  # missions.geodesy.LocalFrame of the map topics (None: the mission's, else DEFAULT_HOME)
        wanted = set(topics) if topics is not None else None
        self.topics = {t.name: t for t in TOPICS if wanted is None or t.name in wanted}
        self.keys = {name: t.key_for(vehicle_name, controller) for name, t in self.topics.items()}
        self.failures = FailureLog(LOG, f"telemetry of {vehicle_name}")
        self._handles = {name: self._register(t, self.keys[name]) for name, t in self.topics.items()}
        self._due: dict[str, float] = {name: -math.inf for name in self.topics}
        self._latched: dict[str, dict] = {}
        self.counts = {name: 0 for name in self.topics}
        self._closed = False

    @property
    def errors(self) -> int:
        """Failures so far: the publisher's (raised by a sink, an encoding, a bad argument) and what
        the sink absorbed itself (its `errors`)."""
        return self.failures.count + int(getattr(self.sink, "errors", 0))

    # ------------------------------------------------------------------ plumbing
    def _register(self, topic: Topic, key: str):
        """The sink's handle of a topic; None (every write then fails and is counted) if it refused."""
        try:
            return self.sink.register(topic, key)
        except Exception as exc:  # noqa: BLE001 - telemetry never stops a flight
            self.failures.record(exc, f"declaring {key}")
            return None

    def time_ns(self, t: float) -> int:
        """The stamp of simulated time t [s]."""
        return time.time_ns() if self.clock == "wall" else self.epoch_ns + int(round(t * 1e9))

    def is_due(self, name: str, t: float) -> bool:
        """Whether topic `name` would be published at t (without marking it)."""
        return name in self.topics and (self.topics[name].period_s is None or t >= self._due[name] - 1e-9)

    def due(self, name: str, t: float) -> bool:
        """Whether topic `name` is due at simulated time t (and then mark it published)."""
        topic = self.topics.get(name)
        if topic is None:
            return False
        if topic.period_s is None:
            return True
        if t < self._due[name] - 1e-9:
            return False
        k = math.floor(t / topic.period_s + 1e-6)
        self._due[name] = (k + 1) * topic.period_s
        return True

    def _send(self, name: str, payload: dict, time_ns: int) -> None:
        try:
            payload["timestamp"] = msg.stamp(time_ns)
            data = orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)  # NaN/inf become null
            self.sink.write(self._handles[name], data, time_ns)
            self.counts[name] += 1
        except Exception as exc:  # noqa: BLE001 - telemetry never stops a flight
            self.failures.record(exc, f"on {self.keys.get(name)}")

    def _tick(self, t: float) -> None:
        """Republish the latched topics (mission, world scene) when due: the same bytes as their first
        publication (its timestamp too), so that a late subscriber or a recording's seek finds them."""
        for name, data in self._latched.items():
            if self.due(name, t):
                try:
                    self.sink.write(self._handles[name], data, self.time_ns(t))
                    self.counts[name] += 1
                except Exception as exc:  # noqa: BLE001
                    self.failures.record(exc, f"on {self.keys.get(name)}")

    # ------------------------------------------------------------------ the API
    @_never_raises
    def publish_mission(self, t: float, mission, vehicle, controller: str, seed: int, period_s: float) -> None:
        """The mission (tiltrotor.Mission) and the world scene, now and then every period (latched;
        a new mission replaces the previous one at once)."""
        try:
            record = msg.mission_record(mission, vehicle, controller, seed, period_s)
            record["t"] = float(t)
            self.limits = (record["u_min"], record["u_max"])
            scene = msg.world_scene(msg.stamp(self.time_ns(t)), record["obstacles"], msg.reference_path(mission))
            if mission.origin is not None and self.origin is None:
                self.origin = mission.origin
            geo = msg.obstacles_geojson(self.map_origin(), record["obstacles"])
        except Exception as exc:  # noqa: BLE001
            self.failures.record(exc, "describing the mission")
            return
        for name, payload in (("mission", record), ("scene_world", scene), ("geo_world", geo)):
            self._latch(t, name, payload)
        self._tick(t)

    def _latch(self, t: float, name: str, payload: dict) -> None:
        """Make `payload` (stamped now) the latched message of topic `name`, due at once."""
        if name in self.topics:
            try:
                payload["timestamp"] = msg.stamp(self.time_ns(t))
                self._latched[name] = orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)
                self._due[name] = -math.inf
            except Exception as exc:  # noqa: BLE001
                self.failures.record(exc, f"on {self.keys.get(name)}")

    @_never_raises
    def publish_state(self, t: float, state) -> None:
        """The plant state (`plant.simulator.State`): state_uav, state_load, poses, tf, vehicle scene."""
        self._tick(t)
        names = [n for n in STATE_TOPICS if self.due(n, t)]
        if not names:
            return
        ts_ns = self.time_ns(t)
        ts = msg.stamp(ts_ns)
        try:
            uav = msg.uav_pose(np.asarray(state.x_uav, dtype=float))
            load = msg.load_pose(np.asarray(state.x_load, dtype=float))
        except Exception as exc:  # noqa: BLE001
            self.failures.record(exc, f"reading the state at t = {t:.3f} s")
            return
        for name in names:
            if name == "state_uav":
                self._send(name, msg.uav_state(t, state), ts_ns)
            elif name == "state_load":
                self._send(name, msg.load_state(t, state), ts_ns)
            elif name == "pose_uav":
                self._send(name, msg.pose_in_frame(*uav), ts_ns)
            elif name == "pose_load":
                self._send(name, msg.pose_in_frame(*load), ts_ns)
            elif name == "tf":
                self._send(name, msg.frame_transforms(ts, uav, load), ts_ns)
            elif name == "location_uav":
                self._send(name, msg.location_fix(self.map_origin(), uav[0], "uav", msg.UAV_MAP_COLOUR), ts_ns)
            elif name == "location_load":
                self._send(name, msg.location_fix(self.map_origin(), load[0], "load", msg.LOAD_MAP_COLOUR), ts_ns)
            else:
                self._send(name, msg.vehicle_scene(ts, uav, load), ts_ns)

    @_never_raises
    def publish_reference(self, t: float, sample, tracks: str) -> None:
        """The reference sample at t (`mission.reference.at(t)`) of the tracked point ("load" or "uav")."""
        self._tick(t)
        if self.due("reference", t):
            self._send("reference", msg.reference(t, sample, tracks), self.time_ns(t))

    @_never_raises
    def publish_setpoint(self, t: float, u) -> None:
        """The actuator command u = [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m) for [t, t + T_s)."""
        if not self.due("setpoint", t):
            return
        if self.limits is None:
            lo, hi = [-math.inf] * 4, [math.inf] * 4
        else:
            lo, hi = (np.asarray(v, dtype=float).tolist() for v in self.limits)
        self._send("setpoint", msg.setpoint(t, u, lo, hi), self.time_ns(t))

    @_never_raises
    def publish_controller(self, t: float, diagnostics, *, error: bool = False) -> None:
        """Controller step: stats every step; prediction, tube, goal and their scene when due and present.

        diagnostics: the step's `controllers.base.Diagnostics` (None, or Status.ERROR, when the
        controller raised: error=True).
        """
        self._tick(t)
        ts_ns = self.time_ns(t)
        if self.due("stats", t):
            self._send("stats", msg.controller_stats(t, self.controller, diagnostics, error), ts_ns)
        if diagnostics is None:
            return
        scene_due = self.is_due("scene_controller", t)
        prediction = diagnostics.prediction if (self.is_due("prediction", t) or scene_due) else None
        tube = diagnostics.tube if (self.is_due("tube", t) or scene_due) else None
        goal = diagnostics.goal if (self.is_due("goal", t) or scene_due) else None
        if prediction is None and tube is None and goal is None:
            return
        try:
            path = None if prediction is None else thinned(prediction)
            boxes = None if tube is None else (tube.centres, tube.half_widths)
            goal = None if goal is None else np.atleast_2d(np.asarray(goal, dtype=float))
        except Exception as exc:  # noqa: BLE001
            self.failures.record(exc, f"reading the controller's diagnostics at t = {t:.3f} s")
            return
        if path is not None and self.due("prediction", t):
            points, dt = path
            self._send("prediction", msg.prediction(t, self.controller, points, dt, prediction.point.value), ts_ns)
        if tube is not None and self.due("tube", t):
            self._send(
                "tube", msg.tube(t, self.controller, tube.centres, tube.half_widths, tube.dt_s, tube.point.value), ts_ns
            )
        if goal is not None and self.due("goal", t):
            self._send("goal", msg.goal(t, self.controller, goal[0], goal[1:]), ts_ns)
        if scene_due and self.due("scene_controller", t):
            try:
                scene = msg.controller_scene(msg.stamp(ts_ns), None if path is None else path[0], boxes, goal)
            except Exception as exc:  # noqa: BLE001 - telemetry never stops a flight
                self.failures.record(exc, f"drawing the controller's scene at t = {t:.3f} s")
                return
            self._send("scene_controller", scene, ts_ns)

    @_never_raises
    def publish_mode(self, t: float, mode: str, armed: bool) -> None:
        """The flight mode (a `bridge.sitl.protocol.FlightMode` name) and arming state; call it on changes
        (latched: repeated every period with its first stamp, so a late subscriber knows the mode)."""
        if "mode" in self.topics:
            self._latch(t, "mode", msg.flight_mode(t, mode, armed))
            self._tick(t)

    def map_origin(self):
        """The geodetic origin of the map topics: `origin` if set (the mission's, or the autopilot's
        home), else the autopilot's default home."""
        if self.origin is None:
            from bridge.sitl.autopilot import DEFAULT_HOME
            from missions.geodesy import LocalFrame

            self.origin = LocalFrame(*DEFAULT_HOME)
        return self.origin

    @_never_raises
    def publish_status(self, t: float, level: str, text: str) -> None:
        """A status line (foxglove.Log); level: debug, info, warning, error, fatal."""
        if "status" in self.topics:
            self._send("status", msg.status(text, level, f"{self.vehicle_name}"), self.time_ns(t))

    @_never_raises
    def close(self) -> None:
        """Close the sink (once; later calls do nothing). A sink that fails to close (an MCAP file on
        a full disk) is counted like any other failure."""
        if not self._closed:
            self._closed = True
            self.sink.close()


def thinned(prediction) -> tuple[np.ndarray, float]:
    """((n, 3) world positions [m], dt [s]) of a `controllers.base.Prediction`, at most MAX_PATH_POINTS.

    A horizon of N steps is thinned to every ceil(N / MAX)-th point (dt = that stride times the
    prediction's dt_s; point k is still at t + (k + 1) dt), which draws the same path for a fraction
    of the cost.
    """
    points = prediction.points
    stride = max(1, math.ceil(len(points) / MAX_PATH_POINTS))
    return points[stride - 1 :: stride], stride * prediction.dt_s
