"""Telemetry of an in-process `fly`: a `bridge.flight.FlightObserver` that feeds a `TelemetryPublisher`.

    publisher = TelemetryPublisher(vehicle_name, McapSink("out.mcap"), controller=name)
    fly(mission, name, observer=FlightTelemetry(publisher))

At every control step it publishes the state at t, the reference at t, the command for
[t, t + T_s) and the controller's diagnostics — the same topics the autopilot and the companion
publish in SITL; at the start the mission and the world scene, a status line at start and end.
The publisher is closed when the flight ends (`close_on_end`).

Nothing here raises (a telemetry failure never ends a flight): the publisher counts and logs its
own failures (`TelemetryPublisher.errors`), and a step that fails here is counted the same way;
`errors` is the total that `fly` reports as the summary's `telemetry_errors`.
"""

from __future__ import annotations

import logging
import time

from bridge.telemetry.publisher import TelemetryPublisher
from controllers.base import Status

LOG = logging.getLogger(__name__)


class FlightTelemetry:
    """Publishes a `fly` (see the module docstring).

    publish_time_s: wall time spent publishing, per control step [s]; publish_cpu_s: CPU time of
    the calling thread over the same span [s] (what the publishing costs the control loop when the
    machine is shared and the wall time includes time spent descheduled).
    """

    def __init__(self, publisher: TelemetryPublisher, close_on_end: bool = True):
        self.publisher = publisher
        self.close_on_end = close_on_end
        self.publish_time_s: list[float] = []
        self.publish_cpu_s: list[float] = []
        self._mission = None
        self._last_status = Status.OPTIMAL

    @property
    def errors(self) -> int:
        """Telemetry failures of the flight so far (the publisher's count, its sink's included)."""
        return self.publisher.errors

    def flight_started(self, mission, vehicle, controller, seed: int, state) -> None:
        self._mission = mission
        try:
            self.publisher.limits = (vehicle.limits.u_min, vehicle.limits.u_max)
        except Exception as exc:  # noqa: BLE001 - a telemetry failure never ends a flight
            self.publisher.failures.record(exc, "reading the vehicle's limits")
        self.publisher.publish_mission(state.t, mission, vehicle, controller.name, seed, controller.period_s)
        self.publisher.publish_status(state.t, "info", f"flight of {mission.name} with {controller.name}, seed {seed}")
        self.publisher.publish_mode(state.t, "MISSION", True)  # `fly` has no autopilot: the mission, armed throughout

    def control_step(self, t: float, state, command, u_cmd, diagnostics) -> None:
        """Publish one step; never raises (a telemetry failure never ends a flight).

        diagnostics: the step's `controllers.base.Diagnostics` (Status.ERROR when the controller raised).
        """
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            self._publish_step(t, state, command, u_cmd, diagnostics)
        except Exception as exc:  # noqa: BLE001
            self.publisher.failures.record(exc, f"at t = {t:.3f} s")
        self.publish_time_s.append(time.perf_counter() - t0)
        self.publish_cpu_s.append(time.thread_time() - c0)

    def _publish_step(self, t: float, state, command, u_cmd, diagnostics) -> None:
        pub, mission = self.publisher, self._mission
        pub.publish_state(t, state)
        pub.publish_reference(t, mission.reference.at(t), mission.tracks)
        pub.publish_setpoint(t, u_cmd)
        status = diagnostics.status
        pub.publish_controller(t, diagnostics, error=status is Status.ERROR)
        if status is not self._last_status:
            level = {Status.OPTIMAL: "info", Status.FALLBACK: "warning", Status.ERROR: "error"}[status]
            pub.publish_status(t, level, f"controller status: {diagnostics.status_text}")
        self._last_status = status

    def flight_ended(self, result) -> None:
        try:
            level = "info" if result.outcome.ok else "error"
            text = f"flight ended: {result.outcome.value} ({result.summary['outcome_detail']})"
            self.publisher.publish_status(float(result.summary["duration_s"]), level, text)
        except Exception as exc:  # noqa: BLE001 - a telemetry failure never ends a flight
            self.publisher.failures.record(exc, "at the end of the flight")
        if self.close_on_end:
            self.publisher.close()
