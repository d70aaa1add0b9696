"""`tiltrotor companion`: the companion computer process (a registry controller over MAVLink)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys

from bridge.errors import UserError
from bridge.heap import freeze_startup_objects
from bridge.stop_flag import StopFlag
from controllers.registry import controller_names

LOG = logging.getLogger("bridge.sitl.companion")
READY_LINE = "companion ready:"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "companion",
        help="run a controller as a MAVLink companion computer (component 191)",
        description="Connect to a `tiltrotor autopilot` companion link, download its mission and fence (or "
        "use --mission), and answer every state frame with SET_ACTUATOR_CONTROL_TARGET.",
    )
    p.add_argument(
        "--mission",
        metavar="FILE",
        help="mission file or shipped mission name (the same the autopilot "
        "flies); default: download the autopilot's mission when MISSION mode starts",
    )
    p.add_argument(
        "--controller", help=f"controller name (default: the mission's, else ltv-mpc): {', '.join(controller_names())}"
    )
    p.add_argument("--connect", metavar="URL", help="autopilot companion link (default udpout:127.0.0.1:14600+I)")
    p.add_argument("--instance", type=int, default=0, metavar="I", help="instance number: ports + I (default 0)")
    p.add_argument(
        "--sys-id", type=int, metavar="N", help="system id to start with (default 1+I; the autopilot's is adopted)"
    )
    p.add_argument("--seed", type=int, help="seed of the measurement noise (default: the mission's, else 0)")
    p.add_argument("--summary", metavar="OUT.json", help="write the counters and step times at exit")
    from bridge.telemetry import sitl as sitl_telemetry

    sitl_telemetry.add_arguments(p)  # --zenoh, --record, --vehicle-name, --zenoh-*: the controller's telemetry topics
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.mission_files import load_mission_file
    from bridge.sitl import protocol
    from bridge.sitl.companion import Companion, companion_link
    from bridge.sitl.companion import run as serve

    if args.instance < 0:
        raise UserError(f"--instance {args.instance}: must not be negative")
    if args.controller is not None and args.controller not in controller_names():
        raise UserError(f"--controller {args.controller!r}: unknown; available: {', '.join(controller_names())}")
    mission = load_mission_file(args.mission) if args.mission is not None else None
    if args.sys_id is not None and not 1 <= args.sys_id <= protocol.MAX_SYSTEM_ID:
        raise UserError(f"--sys-id: {args.sys_id} outside 1..{protocol.MAX_SYSTEM_ID}")
    url = args.connect or f"udpout:127.0.0.1:{protocol.COMPANION_PORT + args.instance}"
    link = companion_link(
        url, args.sys_id if args.sys_id is not None else protocol.system_id_for_instance(args.instance)
    )
    logging.getLogger("bridge.sitl.companion").setLevel(logging.INFO)
    companion = Companion(link, controller_name=args.controller, mission=mission, seed=args.seed)
    from bridge.flight import ignored_obstacles_warning, refusal

    warning = ignored_obstacles_warning(companion.controller_name, mission.obstacles if mission is not None else ())
    if warning is not None:
        print(warning, file=sys.stderr, flush=True)
    problem = refusal(companion.controller, mission) if mission is not None else None
    if problem is not None:
        link.close()
        raise UserError(f"{args.mission}: {problem}")
    from bridge.telemetry import sitl as sitl_telemetry

    publisher = sitl_telemetry.publisher_from_args(args, controller=companion.controller_name)
    if publisher is not None:
        companion.telemetry = sitl_telemetry.CompanionTelemetry(publisher, companion.vehicle)
    stop = StopFlag()  # set by the signal handler: no lock (bridge.stop_flag)

    def on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    LOG.info(
        "companion %s on %s (controller %s, seed %d)",
        protocol.COMPANION_COMPONENT_ID,
        url,
        companion.controller_name,
        companion.seed,
    )
    freeze_startup_objects()  # the controller built: no full GC walk of it in the loop (bridge.heap)
    print(
        f"companion ready: {url}, controller {companion.controller_name}, seed {companion.seed}",
        file=sys.stderr,
        flush=True,
    )  # `tiltrotor sitl` waits for this line (READY_LINE)
    try:
        stats = serve(companion, stop)
    finally:
        link.close()
        if companion.telemetry is not None:
            companion.telemetry.close()
    summary = stats.summary(link.bad_packets)
    summary["telemetry_errors"] = companion.telemetry.errors if companion.telemetry is not None else 0
    LOG.info("companion stopped: %s", summary)
    if args.summary:
        with open(args.summary, "w", encoding="utf-8") as f:
            json.dump(summary, f, indent=2)
    print(json.dumps(summary), file=sys.stderr)
    return 0
