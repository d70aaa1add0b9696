"""`tiltrotor autopilot`: the plant as a MAVLink autopilot (PX4 style), alone, for MAVSDK, QGC, MAVProxy
and a companion process (`tiltrotor companion`)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from bridge.errors import UserError
from bridge.heap import freeze_startup_objects
from bridge.stop_flag import StopFlag

LOG = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "autopilot",
        help="run the plant as a MAVLink autopilot (PX4-style UDP ports)",
        description="Run the simulator as a MAVLink 2 autopilot, PX4's ports: GCS link to 14550 (every instance), "
        "API link to 14540+I (14549 above instance 9), companion link on 14600+I; system id 1+I. "
        "Stops on Ctrl-C or SIGTERM.",
    )
    p.add_argument(
        "--mission", metavar="FILE", help="mission file or shipped mission name (plant, disturbance, reference)"
    )
    stepping = p.add_mutually_exclusive_group()
    stepping.add_argument(
        "--lockstep",
        dest="lockstep",
        action="store_true",
        default=True,
        help="advance the plant one period per companion setpoint (default)",
    )
    stepping.add_argument(
        "--realtime",
        dest="lockstep",
        action="store_false",
        help="pace the plant by the wall clock, holding the last setpoint",
    )
    p.add_argument(
        "--instance", type=int, default=0, metavar="I", help="instance: local ports + I, system id 1+I (default 0)"
    )
    p.add_argument(
        "--sys-id", type=int, metavar="N", help="MAVLink system id (MAV_SYS_ID; default 1+I, wrapping after 250)"
    )
    p.add_argument(
        "--home",
        nargs=3,
        type=float,
        metavar=("LAT", "LON", "ALT"),
        help="home [deg deg m AMSL] (default: the mission's origin, else UFMG, Belo Horizonte)",
    )
    p.add_argument("--gcs-url", metavar="HOST:PORT", help="where GCS traffic goes (default 127.0.0.1:14550)")
    p.add_argument("--gcs-local", metavar="HOST:PORT", help="local address of the GCS link (default 0.0.0.0:18570+I)")
    p.add_argument(
        "--api-url",
        metavar="HOST:PORT",
        help="where API traffic goes (default 127.0.0.1:14540+I, 14549 above instance 9)",
    )
    p.add_argument("--api-local", metavar="HOST:PORT", help="local address of the API link (default 0.0.0.0:14580+I)")
    p.add_argument(
        "--companion-url", metavar="HOST:PORT", help="address the companion link listens on (default 127.0.0.1:14600+I)"
    )
    p.add_argument("--autostart", action="store_true", help="start armed in MISSION mode at t = 0 (needs --mission)")
    p.add_argument("--seed", type=int, help="seed of the run (default: the mission's)")
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="wall time to wait for a setpoint in lockstep [s] (default 0.5)",
    )
    p.add_argument(
        "--signing-key",
        metavar="PASSPHRASE",
        help="sign the links of --signed-links with MAVLink 2 signing (key: SHA-256 of the passphrase, "
        "as MAVProxy's 'signing setup'); unsigned messages are then refused there",
    )
    p.add_argument(
        "--signed-links",
        default="gcs",
        metavar="LIST",
        help="comma-separated links to sign: gcs, api, companion (default gcs; MAVSDK cannot sign)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    from bridge.telemetry import sitl as sitl_telemetry

    sitl_telemetry.add_arguments(p)  # --zenoh, --record, --vehicle-name, --zenoh-*: the plant's telemetry topics
    p.set_defaults(handler=run)


def config_from_args(args: argparse.Namespace):
    """The `AutopilotConfig` of parsed arguments (UserError for bad values)."""
    from bridge.mission_files import load_mission_file
    from bridge.sitl.autopilot import AutopilotConfig
    from bridge.sitl.links import parse_address
    from bridge.sitl.protocol import MAX_INSTANCE, MAX_SYSTEM_ID, Endpoint, Ports
    from missions.geodesy import check_geodetic

    if not 0 <= args.instance <= MAX_INSTANCE:
        raise UserError(f"--instance: {args.instance} outside 0..{MAX_INSTANCE}")
    if args.sys_id is not None and not 1 <= args.sys_id <= MAX_SYSTEM_ID:
        raise UserError(f"--sys-id: {args.sys_id} outside 1..{MAX_SYSTEM_ID}")
    mission = None
    if args.mission:
        mission = load_mission_file(args.mission)
    if args.autostart and mission is None:
        raise UserError("--autostart needs --mission FILE")
    home = None
    if args.home:
        try:
            check_geodetic(*args.home)
        except ValueError as exc:
            raise UserError(f"--home: {exc}") from None
        home = tuple(args.home)
    if not args.lockstep_timeout > 0:
        raise UserError(f"--lockstep-timeout: {args.lockstep_timeout} must be positive")
    ports = Ports.for_instance(args.instance)
    signed = tuple(name.strip() for name in args.signed_links.split(",") if name.strip())
    unknown = sorted(set(signed) - {"gcs", "api", "companion"})
    if unknown:
        raise UserError(f"--signed-links: unknown link {unknown[0]!r} (links: gcs, api, companion)")
    key = None
    if args.signing_key is not None:
        from bridge.sitl.links import signing_key

        if not args.signing_key:
            raise UserError("--signing-key: the passphrase is empty")
        key = signing_key(args.signing_key)

    def local(option, value, default_port):
        return parse_address(value, option, "0.0.0.0") if value else Endpoint("0.0.0.0", default_port)

    return AutopilotConfig(
        mission=mission,
        lockstep=args.lockstep,
        instance=args.instance,
        system_id=args.sys_id,
        home=home,
        gcs_remote=parse_address(args.gcs_url, "--gcs-url") if args.gcs_url else ports.gcs_remote,
        gcs_local=local("--gcs-local", args.gcs_local, ports.gcs_local.port),
        api_remote=parse_address(args.api_url, "--api-url") if args.api_url else ports.api_remote,
        api_local=local("--api-local", args.api_local, ports.api_local.port),
        companion=parse_address(args.companion_url, "--companion-url") if args.companion_url else ports.companion,
        autostart=args.autostart,
        seed=args.seed,
        lockstep_timeout_s=args.lockstep_timeout,
        signing_key=key,
        signed_links=signed,
    )


def run(args: argparse.Namespace) -> int:
    from bridge.sitl.autopilot import Autopilot

    config = config_from_args(args)
    try:
        autopilot = Autopilot(config)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    from bridge.telemetry import sitl as sitl_telemetry

    publisher = sitl_telemetry.publisher_from_args(args)
    if publisher is not None:
        autopilot.telemetry = sitl_telemetry.AutopilotTelemetry(publisher, home=autopilot.home)
    autopilot.open_links()
    freeze_startup_objects()  # plant and links built: no full GC walk of them in the loop (bridge.heap)
    stop = StopFlag()  # set by the signal handler: no lock (bridge.stop_flag)

    def on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    p = autopilot.ports
    mode = "lockstep" if config.lockstep else "realtime"
    print(
        f"tiltrotor autopilot (instance {config.instance}, {mode}, system {autopilot.system_id} component 1, home "
        f"{autopilot.home.lat0:.6f} {autopilot.home.lon0:.6f} {autopilot.home.alt0:.1f} m)",
        flush=True,
    )
    print(f"  MAVSDK:            udpin://0.0.0.0:{p.api_remote.port}   (API link, sent from {p.api_local})", flush=True)
    print(
        f"  QGC / MAVProxy:    udpin:{p.gcs_remote.host}:{p.gcs_remote.port}   (GCS link, sent from {p.gcs_local})",
        flush=True,
    )
    print(f"  companion:         udpout:{p.companion.host}:{p.companion.port}", flush=True)
    if config.signing_key is not None:
        print(f"  signed links:      {', '.join(config.signed_links)} (MAVLink 2 signing)", flush=True)
    if config.mission is not None:
        print(
            f"  mission:           {config.mission.name} ({config.mission.source})"
            f"{', autostart' if config.autostart else ''}",
            flush=True,
        )
    try:
        stats = autopilot.run(stop, until_t=args.duration)
        bad = stats.bad_packets(autopilot.links)
        foreign = sum(link.foreign_packets for link in autopilot.links)
        per_link = ", ".join(f"{link.kind} {link.bad_packets}" for link in autopilot.links)
    finally:
        autopilot.close()
        if autopilot.telemetry is not None:
            autopilot.telemetry.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    telemetry_errors = autopilot.telemetry.errors if autopilot.telemetry is not None else 0
    print(
        f"autopilot stopped at t = {autopilot.state.t:.3f} s: {stats.steps} steps, {stats.lockstep_steps} in "
        f"lockstep, {stats.lockstep_timeouts} lockstep time-outs, {bad} bad packets ({per_link} datagrams, "
        f"{stats.bad_setpoints} bad setpoints), {foreign} ignored from a "
        f"second companion, {stats.handler_errors} handler errors, {telemetry_errors} telemetry errors, "
        f"{stats.realtime_late} of {stats.realtime_frames} real-time frames answered late{late_frames(stats)}",
        file=sys.stderr,
        flush=True,
    )
    return 0


def late_frames(stats) -> str:
    """Where the late real-time frames were (simulated time; `AutopilotStats.late_runs`), e.g.
    ' (at t = 0.000-0.228 s (20 in a row), 13.452 s)'; '' when none was late."""
    if not stats.late_runs:
        return ""
    shown = ", ".join(
        f"{first:.3f} s" if count == 1 else f"{first:.3f}-{last:.3f} s ({count} in a row)"
        for first, last, count in stats.late_runs
    )
    more = "" if sum(run[2] for run in stats.late_runs) == stats.realtime_late else ", ..."
    return f" (at t = {shown}{more})"
