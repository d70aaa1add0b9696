"""Telemetry of the SITL processes: command-line options and the adapters the processes call.

    from bridge.telemetry import sitl as sitl_telemetry
    sitl_telemetry.add_arguments(parser)                   # --zenoh, --record, --vehicle-name, --zenoh-*
    publisher = sitl_telemetry.publisher_from_args(args, "autopilot", controller=name)   # None without --zenoh/--record

Autopilot (owns the plant): `AutopilotTelemetry(publisher).step(t, state, mode_name, armed)` after
every plant step, `.status(t, severity, text)` for every STATUSTEXT it sends.
Companion (owns the controller): `CompanionTelemetry(publisher, vehicle)`: `.started(t, mission,
controller_name, seed, period_s)` when a flight (MISSION/OFFBOARD) starts, `.step(t, reference,
mission_t, tracks, u, command, error)` once per answered state frame.

Both stamp with the wall clock (`clock="wall"`): the two processes then agree without sharing an
epoch; every payload's `t` is the plant's simulated time (the state frame's time_usec), so a
report pairs the autopilot's states with the companion's references and setpoints by `t`.
The vehicle name defaults to `sitl<I>` (I = the instance), the same in both processes.

No adapter method raises (a telemetry failure never ends a SITL process): what fails is counted in
the publisher's `errors` (the first logged with its traceback), which the adapter's `errors`
reports; `tiltrotor autopilot` prints it in its exit line, `tiltrotor companion` in its summary
(`telemetry_errors`).
"""

from __future__ import annotations

import logging

from bridge.failures import never_raises
from bridge.telemetry import zenoh_pub
from bridge.telemetry.publisher import TeeSink, TelemetryPublisher

LOG = logging.getLogger(__name__)

SEVERITY_LEVEL = {0: "fatal", 1: "fatal", 2: "fatal", 3: "error", 4: "warning", 5: "info", 6: "info", 7: "debug"}


def add_arguments(parser) -> None:
    """--zenoh, --record FILE, --vehicle-name NAME and the Zenoh endpoint options."""
    parser.add_argument("--zenoh", action="store_true", help="publish the telemetry on Zenoh (default: loopback peer)")
    parser.add_argument("--record", metavar="OUT.mcap", help="write this process's telemetry to an MCAP file")
    parser.add_argument(
        "--vehicle-name", metavar="NAME", help="the {vehicle} chunk of the telemetry keys (default sitl<I>)"
    )
    zenoh_pub.add_arguments(parser)


def vehicle_name(args) -> str:
    return getattr(args, "vehicle_name", None) or f"sitl{getattr(args, 'instance', 0)}"


def publisher_from_args(args, controller: str = "controller", limits=None) -> TelemetryPublisher | None:
    """The publisher the options ask for (None without --zenoh and --record)."""
    from bridge.telemetry.mcap_io import McapSink
    from bridge.telemetry.zenoh_pub import ZenohSink

    sinks = []
    if getattr(args, "zenoh", False):
        sinks.append(ZenohSink(zenoh_pub.session_from_args(args), owns_session=True))
    if getattr(args, "record", None):
        sinks.append(McapSink(args.record))
    if not sinks:
        return None
    sink = sinks[0] if len(sinks) == 1 else TeeSink(sinks)
    return TelemetryPublisher(vehicle_name(args), sink, controller=controller, limits=limits, clock="wall")


def child_arguments(args) -> list[str]:
    """The telemetry options to pass on to a child process (for `tiltrotor sitl`)."""
    out = []
    if getattr(args, "zenoh", False):
        out.append("--zenoh")
    for option, values in (
        ("--zenoh-connect", getattr(args, "zenoh_connect", None)),
        ("--zenoh-listen", getattr(args, "zenoh_listen", None)),
    ):
        for v in values or []:
            out += [option, v]
    if getattr(args, "zenoh_config", None):
        out += ["--zenoh-config", args.zenoh_config]
    if getattr(args, "vehicle_name", None):
        out += ["--vehicle-name", args.vehicle_name]
    return out


_never_raises = never_raises(lambda adapter: adapter.publisher.failures)


class AutopilotTelemetry:
    """The plant's topics (state/*, pose/*, tf, scene/vehicle) and the autopilot's status lines."""

    def __init__(self, publisher: TelemetryPublisher, home=None):
        """home: the autopilot's `missions.geodesy.LocalFrame` (the map topics' origin)."""
        self.publisher = publisher
        if home is not None:
            publisher.origin = home
        self._mode = None

    @property
    def errors(self) -> int:
        """Telemetry failures so far (the publisher's, its sink's included)."""
        return self.publisher.errors

    @_never_raises
    def step(self, t: float, state, mode_name: str | None = None, armed: bool | None = None) -> None:
        self.publisher.publish_state(t, state)
        if mode_name is not None and (mode_name, armed) != self._mode:
            self._mode = (mode_name, armed)
            self.publisher.publish_mode(t, mode_name, bool(armed))
            self.publisher.publish_status(t, "info", f"mode {mode_name}, {'armed' if armed else 'disarmed'}")

    @_never_raises
    def status(self, t: float, severity: int, text: str) -> None:
        self.publisher.publish_status(t, SEVERITY_LEVEL.get(int(severity), "info"), text)

    def close(self) -> None:
        self.publisher.close()  # never raises (counted)


class CompanionTelemetry:
    """The controller's topics: mission, world scene, reference, setpoint, stats, prediction, ..."""

    def __init__(self, publisher: TelemetryPublisher, vehicle):
        self.publisher = publisher
        self.vehicle = vehicle
        self.publisher.limits = (vehicle.limits.u_min, vehicle.limits.u_max)

    @property
    def errors(self) -> int:
        """Telemetry failures so far (the publisher's, its sink's included)."""
        return self.publisher.errors

    @_never_raises
    def started(self, t: float, mission, controller_name: str, seed: int, period_s: float) -> None:
        """A MISSION/OFFBOARD flight starts (mission None: an OFFBOARD hold has no mission record)."""
        if mission is not None:
            self.publisher.publish_mission(t, mission, self.vehicle, controller_name, seed, period_s)
        self.publisher.publish_status(
            t, "info", f"companion: {controller_name} flies" + (f" {mission.name}" if mission is not None else "")
        )

    @_never_raises
    def step(self, t: float, reference, mission_t: float, tracks: str, u, command=None, error: bool = False) -> None:
        """One answered state frame at plant time t [s]; `reference` is sampled at mission time mission_t.
        The command's prediction, tube and goal are world positions and are published as they are."""
        pub = self.publisher
        if reference is not None:
            try:
                pub.publish_reference(t, reference.at(mission_t), tracks)
            except Exception as exc:  # noqa: BLE001 - a reference outside its range never stops the companion
                LOG.debug("telemetry: reference at %.3f: %s", mission_t, exc)
        pub.publish_setpoint(t, u)
        diagnostics = None if command is None else command.diagnostics
        if command is not None or error:
            pub.publish_controller(t, diagnostics, error=error)

    def close(self) -> None:
        self.publisher.close()  # never raises (counted)
