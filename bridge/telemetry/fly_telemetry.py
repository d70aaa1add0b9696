"""Telemetry of an in-process `fly`: a `bridge.flight.FlightObserver` that feeds a `TelemetryPublisher`.

    publisher = TelemetryPublisher(vehicle_name, McapSink("out.mcap"), controller=name)
    fly(mission, name, observer=FlightTelemetry(publisher))

At every control step it publishes the state at t, the reference at t, the command for
[t, t + T_s) and the controller's diagnostics — the same topics the autopilot and the companion
publish in SITL; at the start the mission and the world scene, a status line at start and end.
The publisher is closed when the flight ends (`close_on_end`).
"""

from __future__ import annotations

import time

from bridge.telemetry.publisher import TelemetryPublisher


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
        self._period_s = 0.012
        self._last_status = "optimal"

    def flight_started(self, mission, vehicle, controller, seed: int, state) -> None:
        self._mission = mission
        self._vehicle = vehicle
        self._period_s = controller.period_s
        self.publisher.limits = (vehicle.limits.u_min, vehicle.limits.u_max)
        self.publisher.publish_mission(state.t, mission, vehicle, controller.name, seed, controller.period_s)
        self.publisher.publish_status(state.t, "info", f"flight of {mission.name} with {controller.name}, seed {seed}")

    def control_step(self, t: float, state, command, u_cmd, status: str) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        pub, mission = self.publisher, self._mission
        pub.publish_state(t, state)
        pub.publish_reference(t, mission.reference.at(t), mission.tracks)
        pub.publish_setpoint(t, u_cmd)
        diagnostics = None if command is None else command.diagnostics
        pub.publish_controller(
            t,
            diagnostics,
            reference=mission.reference,
            tracks=mission.tracks,
            rope_length=float(self._vehicle.l),
            period_s=self._period_s,
            error=command is None,
        )
        if status != self._last_status and (
            command is None or not str(status).startswith("optimal") or not str(self._last_status).startswith("optimal")
        ):
            level = "error" if command is None else ("info" if str(status).startswith("optimal") else "warning")
            pub.publish_status(t, level, f"controller status: {status}")
        self._last_status = status
        self.publish_time_s.append(time.perf_counter() - t0)
        self.publish_cpu_s.append(time.thread_time() - c0)

    def flight_ended(self, result) -> None:
        level = "info" if result.outcome.ok else "error"
        self.publisher.publish_status(
            float(result.summary["duration_s"]),
            level,
            f"flight ended: {result.outcome.value} ({result.summary['outcome_detail']})",
        )
        if self.close_on_end:
            self.publisher.close()
