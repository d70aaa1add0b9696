"""`tiltrotor sitl`: autopilot and companion processes, one pair per vehicle, one command.

    tiltrotor sitl [--mission FILE]... [--controller NAME]... [--lockstep|--realtime] [--instance I]
                   [--count N] [--spacing M] [--sys-id S] [--gcs-port PORT] [--api-port PORT]
                   [--autostart] [--seed N] [--record OUT.mcap] [--zenoh] [--foxglove [PORT]]

Vehicle k (0 .. N-1) is instance I+k with PX4's multi-vehicle layout (`bridge.sitl.protocol`):
system id S+k (default 1+I+k), every GCS link sent to the same UDP port (`--gcs-port`, default
14550: one QGroundControl or MAVProxy shows all vehicles), the API link to 14540+I+k (PX4: 14549
above instance 9; `--api-port P` puts vehicle k on P+k), its companion on 14600+I+k. Homes are
spread `--spacing` metres apart eastwards from the first mission's origin (else UFMG, Belo
Horizonte). `--mission` and `--controller` are given once (every vehicle) or once per vehicle.

Starts every `python -m bridge.cli companion ...` first and waits until each is ready (controller
built; it says hello at 10 Hz), then the `python -m bridge.cli autopilot ...` processes with the same
mission, seed and instance, so a lockstep autopilot finds its companion at once; once every autopilot
printed its banner (links open) it prints the connection strings and runs until Ctrl-C or SIGTERM,
then stops every child (SIGTERM, SIGKILL after `STOP_GRACE_S`) and exits 0. If an autopilot ends on
its own, every other process is stopped too and the exit code is non-zero (the autopilot's code, or
1); if a companion ends, its autopilot stays up and flies its offboard-loss failsafe, the wrapper says
what died, and `--restart-companion` starts that companion again (`bridge.commands.sitl_supervisor`).
A `--mission` its `--controller` cannot fly is refused before anything starts
(`bridge.sitl.feasibility`). Children run in their own sessions, so a Ctrl-C reaches only this
process, which stops them in order.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import subprocess
import sys
import threading
import time

from bridge.commands.sitl_supervisor import supervise
from bridge.errors import UserError
from bridge.stop_flag import StopFlag
from controllers.registry import controller_names

STOP_GRACE_S = 5.0
AUTOPILOT_READY_LINE = "tiltrotor autopilot ("  # the first line `tiltrotor autopilot` prints, its links open
READY_TIMEOUT_S = 300.0  # first run: compiling a controller can take minutes
MAX_COUNT = 20  # vehicle 20's API local port 14580+20 would be vehicle 0's companion port 14600
DEFAULT_SPACING_M = 5.0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl",
        help="run autopilot and companion processes (one pair per vehicle) for MAVSDK / QGC / MAVProxy",
        description="Start `tiltrotor autopilot` and `tiltrotor companion` as separate processes (N pairs with "
        "--count N, PX4's multi-vehicle ports), print the connection strings, stop all on Ctrl-C.",
    )
    p.add_argument(
        "--mission",
        metavar="FILE",
        action="append",
        help="mission file or shipped mission name: once for every vehicle, or once per vehicle",
    )
    p.add_argument(
        "--controller",
        action="append",
        help=f"the companion's controller, once or once per vehicle: {', '.join(controller_names())}",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--lockstep",
        dest="pace",
        action="store_const",
        const="lockstep",
        help="advance the plant one period per setpoint (deterministic; default)",
    )
    pace.add_argument(
        "--realtime",
        dest="pace",
        action="store_const",
        const="realtime",
        help="pace the plant by the wall clock, holding the last setpoint",
    )
    p.add_argument("--instance", type=int, default=0, metavar="I", help="instance of the first vehicle (ports + I)")
    p.add_argument("--count", type=int, default=1, metavar="N", help=f"number of vehicles, 1..{MAX_COUNT} (default 1)")
    p.add_argument(
        "--spacing",
        type=float,
        default=DEFAULT_SPACING_M,
        metavar="M",
        help=f"east distance between the homes of consecutive vehicles [m] (default {DEFAULT_SPACING_M:g})",
    )
    p.add_argument("--sys-id", type=int, metavar="S", help="system id of the first vehicle (default 1+I)")
    p.add_argument(
        "--gcs-port", type=int, default=14550, metavar="PORT", help="UDP port every GCS link sends to (default 14550)"
    )
    p.add_argument(
        "--api-port",
        type=int,
        metavar="PORT",
        help="API port of the first vehicle, vehicle k on PORT+k (default PX4's)",
    )
    p.add_argument(
        "--autostart", action="store_true", help="start at the mission's initial state, armed, in MISSION mode at t = 0"
    )
    p.add_argument("--seed", type=int, help="seed of the measurement noise (default: the mission's)")
    p.add_argument(
        "--restart-companion",
        action="store_true",
        help="start the companion again when it dies (the autopilot stays up either way and flies its failsafe)",
    )
    from bridge.telemetry import sitl as sitl_telemetry

    sitl_telemetry.add_arguments(p)  # --record OUT.mcap: a `tiltrotor record` process records the children
    from bridge.telemetry import foxglove_ws

    foxglove_ws.add_arguments(p)  # --foxglove [PORT]: a `tiltrotor foxglove` relay serves every child
    p.set_defaults(handler=run, pace="lockstep")


@dataclasses.dataclass(frozen=True)
class VehiclePlan:
    """One autopilot + companion pair of a run."""

    index: int  # k, 0 .. N-1
    instance: int
    system_id: int
    mission: str | None  # absolute path
    controller: str | None
    home: tuple[float, float, float] | None  # None: the autopilot's default (the mission's origin)
    ports: object  # bridge.sitl.protocol.Ports
    name_suffix: str  # "" for a single vehicle, else the index (child names, telemetry vehicle names)


def _per_vehicle(values: list | None, count: int, option: str) -> list:
    if not values:
        return [None] * count
    if len(values) == 1:
        return list(values) * count
    if len(values) != count:
        raise UserError(f"{option}: given {len(values)} times for --count {count} (give it once or {count} times)")
    return list(values)


def plan_vehicles(args: argparse.Namespace) -> list[VehiclePlan]:
    """The pairs of a run (UserError for bad options: counts, ports, missions, controllers)."""
    from bridge.mission_files import load_mission_file
    from bridge.sitl.autopilot import DEFAULT_HOME
    from bridge.sitl.protocol import (
        MAX_INSTANCE,
        MAX_SYSTEM_ID,
        Endpoint,
        Ports,
        check_ports,
        system_id_for_instance,
    )
    from missions.geodesy import LocalFrame

    if args.instance < 0:
        raise UserError(f"--instance {args.instance}: must not be negative")
    if not 1 <= args.count <= MAX_COUNT:
        raise UserError(f"--count {args.count}: outside 1..{MAX_COUNT}")
    if args.instance + args.count - 1 > MAX_INSTANCE:
        raise UserError(f"--instance {args.instance} --count {args.count}: instances above {MAX_INSTANCE}")
    for option, port in (("--gcs-port", args.gcs_port), ("--api-port", args.api_port)):
        if port is not None and not 0 < port < 65536 - args.count:
            raise UserError(f"{option} {port}: outside 1..{65535 - args.count}")
    if not args.spacing >= 0:
        raise UserError(f"--spacing {args.spacing}: must not be negative")
    first_sys = args.sys_id if args.sys_id is not None else system_id_for_instance(args.instance)
    if args.sys_id is not None and not 1 <= args.sys_id <= MAX_SYSTEM_ID - args.count + 1:
        raise UserError(
            f"--sys-id {args.sys_id}: the system ids of {args.count} vehicles must stay in 1..{MAX_SYSTEM_ID}"
        )
    controllers = _per_vehicle(args.controller, args.count, "--controller")
    for name in controllers:
        if name is not None and name not in controller_names():
            raise UserError(f"--controller {name!r}: unknown; available: {', '.join(controller_names())}")
    from bridge.sitl.feasibility import mission_problem

    missions = []
    origin = None
    for name, controller in zip(_per_vehicle(args.mission, args.count, "--mission"), controllers, strict=True):
        if name is None:
            missions.append(None)
            continue
        mission = load_mission_file(name)  # one clear line now rather than two from the children
        path = str(mission.source.resolve())
        flown_by = controller or mission.controller
        problem = mission_problem(mission, flown_by) if flown_by in controller_names() else None
        if problem:
            raise UserError(f"--mission {path} with --controller {flown_by}: {problem}")
        if origin is None and mission.origin is not None:
            origin = mission.origin
        missions.append(path)
    if args.autostart and any(m is None for m in missions):
        raise UserError("--autostart needs --mission FILE (the mission whose initial state it starts from)")
    base = origin if origin is not None else LocalFrame(*DEFAULT_HOME)
    plans = []
    for k in range(args.count):
        instance = args.instance + k
        ports = Ports.for_instance(instance, gcs_port=args.gcs_port)
        if args.api_port is not None:
            ports = dataclasses.replace(ports, api_remote=Endpoint(ports.api_remote.host, args.api_port + k))
        home = None
        if args.count > 1:
            lat, lon, alt = base.to_geodetic(k * args.spacing, 0.0, 0.0)
            home = (float(lat), float(lon), float(alt))
        suffix = "" if args.count == 1 else str(k)
        plans.append(VehiclePlan(k, instance, first_sys + k, missions[k], controllers[k], home, ports, suffix))
    clash = check_ports({f"vehicle {p.index} (instance {p.instance})": p.ports for p in plans})
    if clash:
        raise UserError(f"--instance {args.instance} --count {args.count}: {clash}")
    return plans


def child_commands(args: argparse.Namespace, plan: VehiclePlan) -> tuple[list[str], list[str]]:
    """(companion argv, autopilot argv) of one vehicle."""
    base = [sys.executable, "-m", "bridge.cli"]
    if getattr(args, "verbose", False):
        base.append("-v")
    common = ["--instance", str(plan.instance), "--sys-id", str(plan.system_id)]
    if plan.mission is not None:
        common += ["--mission", plan.mission]
    if args.seed is not None:
        common += ["--seed", str(args.seed)]
    companion = base + ["companion", *common]
    if plan.controller is not None:
        companion += ["--controller", plan.controller]
    p = plan.ports
    autopilot = base + [
        "autopilot",
        *common,
        f"--{args.pace}",
        "--gcs-url",
        f"{p.gcs_remote.host}:{p.gcs_remote.port}",
        "--api-url",
        f"{p.api_remote.host}:{p.api_remote.port}",
    ]
    if plan.home is not None:
        autopilot += ["--home", *(f"{v:.9f}" for v in plan.home)]
    if args.autostart:
        autopilot.append("--autostart")
    return companion, autopilot


def _free_loopback_endpoint() -> str:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def _telemetry(args: argparse.Namespace, stop: threading.Event) -> tuple[list[_Child], list[str]]:
    """(the listener children, the telemetry options of every child) for --record / --zenoh / --foxglove.

    With --record, a `tiltrotor record` process, and with --foxglove, a `tiltrotor foxglove` relay
    (the one Foxglove server that shows both processes' topics), each listens on its own free
    loopback port (or joins the --zenoh-connect / --zenoh-config endpoints) and every child
    connect to every one of them; they are ready before the children start. A listener that ends
    does not end the flight, and a Foxglove relay that cannot start (its port taken) is left out
    with a warning: the flight goes on without the live view."""
    from bridge.telemetry import sitl as sitl_telemetry

    foxglove_port = getattr(args, "foxglove", None)
    if not (args.record or args.zenoh or foxglove_port is not None):
        return [], []
    argv = ["--zenoh"]
    shared: list[str] | None = None  # endpoints every process joins (an external router or config)
    if args.zenoh_config:
        shared = ["--zenoh-config", args.zenoh_config]
    elif args.zenoh_connect:
        shared = [x for e in args.zenoh_connect for x in ("--zenoh-connect", e)]
    if shared is not None:
        argv += shared
    keys = f"tiltrotor/{sitl_telemetry.vehicle_name(args)}/**" if args.count == 1 else "tiltrotor/**"
    wanted = []
    if args.record:
        wanted.append(("recorder", ["record", str(args.record), "--keys", keys], "recording"))
    if foxglove_port is not None:
        from bridge.commands.foxglove import READY_LINE

        fox = ["foxglove", "--port", str(foxglove_port), "--host", args.foxglove_host, "--keys", keys]
        wanted.append(("foxglove", fox, READY_LINE))
    listeners: list[_Child] = []
    for name, command, ready in wanted:
        if shared is not None:
            endpoints = shared
        else:
            endpoint = _free_loopback_endpoint()
            endpoints = ["--zenoh-listen", endpoint]
            argv += ["--zenoh-connect", endpoint]
        listeners.append(_Child(name, [sys.executable, "-m", "bridge.cli", *command, *endpoints], ready))
    deadline = time.monotonic() + 60
    for child in list(listeners):
        while not child.ready.wait(0.2):
            if stop.is_set() or child.poll() is not None or time.monotonic() > deadline:
                if child.name == "foxglove" and not stop.is_set():  # a live view never stops a flight
                    child.stop()
                    listeners.remove(child)
                    print(
                        f"tiltrotor sitl: --foxglove {foxglove_port}: the Foxglove relay did not start (exit code "
                        f"{child.poll()}); flying without the live view",
                        file=sys.stderr,
                        flush=True,
                    )
                    break
                for other in listeners:
                    other.stop()
                raise UserError(f"--record {args.record}: the {child.name} did not start (exit code {child.poll()})")
    return listeners, argv


def _vehicle_name(args: argparse.Namespace, plan: VehiclePlan) -> list[str]:
    """The --vehicle-name of one vehicle's children (default sitl<instance>; a given name gets the index)."""
    if getattr(args, "vehicle_name", None):
        return ["--vehicle-name", f"{args.vehicle_name}{plan.name_suffix}"]
    return []


def connection_strings(instance: int, gcs_port: int = 14550) -> dict[str, str]:
    from bridge.sitl.protocol import Ports

    return Ports.for_instance(instance, gcs_port=gcs_port).connection_strings()


class _Child:
    """A child process whose stderr is forwarded line by line; `ready` is set on `ready_line`."""

    def __init__(self, name: str, argv: list[str], ready_line: str):
        self.name = name
        self.ready = threading.Event()
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            bufsize=1,
        )
        self._ready_line = ready_line
        self._threads = [
            threading.Thread(target=self._forward, args=(self.proc.stdout, sys.stdout), daemon=True),
            threading.Thread(target=self._forward, args=(self.proc.stderr, sys.stderr), daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _forward(self, source, sink) -> None:
        for line in source:
            if line.startswith(self._ready_line):
                self.ready.set()
            sink.write(f"[{self.name}] {line}")
            sink.flush()

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self) -> int:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            except ProcessLookupError:
                pass
        for thread in self._threads:
            thread.join(1.0)
        return self.proc.returncode


def _wait_ready(children: list[_Child], watched: list[_Child], stop: threading.Event, deadline: float) -> bool:
    """Wait until every child of `children` is ready; False if stopped, a watched child ended, or time ran out."""
    while not all(c.ready.is_set() for c in children):
        if stop.is_set() or any(c.poll() is not None for c in watched) or time.monotonic() > deadline:
            return False
        stop.wait(0.2)
    return not stop.is_set()


def _banner(
    args: argparse.Namespace, plans: list[VehiclePlan], pairs: list[tuple[_Child, _Child]], listeners: list[_Child]
) -> None:
    for plan, (companion, autopilot) in zip(plans, pairs, strict=True):
        who = f"vehicle {plan.index}, " if len(plans) > 1 else ""
        print(
            f"tiltrotor sitl: {who}instance {plan.instance}, system {plan.system_id}, {args.pace}, pids companion "
            f"{companion.proc.pid} autopilot {autopilot.proc.pid}",
            flush=True,
        )
        p = plan.ports
        print(f"  api (MAVSDK): udpin://0.0.0.0:{p.api_remote.port}", flush=True)
        print(f"  companion: udpout:{p.companion.host}:{p.companion.port}", flush=True)
    gcs = plans[0].ports.gcs_remote
    print(f"  gcs (QGroundControl, MAVProxy): udpin:{gcs.host}:{gcs.port}", flush=True)
    if any(listener.name == "foxglove" for listener in listeners):
        print(f"  Foxglove (WebSocket): ws://{args.foxglove_host}:{args.foxglove}", flush=True)
    print("  Ctrl-C stops both" if len(plans) == 1 else f"  Ctrl-C stops all {len(plans)} vehicles", flush=True)


def _supervise_all(
    args: argparse.Namespace,
    plans: list[VehiclePlan],
    companions: list[_Child],
    autopilots: list[_Child],
    companion_argvs: list[list[str]],
    stop: threading.Event,
    ready_line: str,
) -> tuple[int | None, list[_Child]]:
    """One `sitl_supervisor.supervise` per vehicle (a thread each), until Ctrl-C or an autopilot ends
    (then every vehicle is stopped: its code is returned). Returns (that code or None, the children
    alive at the end, restarted companions included)."""
    watched = [
        {"companion": companion, "autopilot": autopilot}
        for companion, autopilot in zip(companions, autopilots, strict=True)
    ]
    codes: list[int | None] = [None] * len(plans)

    def watch(k: int) -> None:
        plan, argv = plans[k], companion_argvs[k]
        restart = None
        if getattr(args, "restart_companion", False):
            restart = lambda: _Child(f"companion{plan.name_suffix}", argv, ready_line)  # noqa: E731
        codes[k] = supervise(watched[k], stop, restart)
        stop.set()  # an autopilot ended (or Ctrl-C): every vehicle stops

    threads = [threading.Thread(target=watch, args=(k,), daemon=True) for k in range(len(plans))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    alive = [c for w in watched for c in (w.get("companion"), w["autopilot"]) if c is not None]
    return next((code for code in codes if code is not None), None), alive


def run(args: argparse.Namespace) -> int:
    from bridge.commands.companion import READY_LINE

    plans = plan_vehicles(args)
    stop = StopFlag()  # set by the signal handler: no lock (bridge.stop_flag)
    received: list[int] = []

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children: list[_Child] = []
    listeners: list[_Child] = []
    autopilot_code: int | None = None
    try:
        listeners, telemetry_argv = _telemetry(args, stop)
        argvs = [child_commands(args, plan) for plan in plans]
        companions = []
        for plan, (companion_argv, _) in zip(plans, argvs, strict=True):
            child = _Child(
                f"companion{plan.name_suffix}", companion_argv + telemetry_argv + _vehicle_name(args, plan), READY_LINE
            )
            companions.append(child)
            children.append(child)
        deadline = time.monotonic() + READY_TIMEOUT_S
        autopilots = []
        if _wait_ready(companions, children, stop, deadline):
            for plan, (_, autopilot_argv) in zip(plans, argvs, strict=True):
                child = _Child(
                    f"autopilot{plan.name_suffix}",
                    autopilot_argv + telemetry_argv + _vehicle_name(args, plan),
                    AUTOPILOT_READY_LINE,
                )
                autopilots.append(child)
                children.append(child)
            if _wait_ready(autopilots, children, stop, deadline):
                _banner(args, plans, list(zip(companions, autopilots, strict=True)), listeners)
                companion_argvs = [
                    argv[0] + telemetry_argv + _vehicle_name(args, plan)
                    for plan, argv in zip(plans, argvs, strict=True)
                ]
                autopilot_code, children = _supervise_all(
                    args, plans, companions, autopilots, companion_argvs, stop, READY_LINE
                )
    finally:
        codes = {c.name: c.stop() for c in reversed(children)}
        for listener in listeners:  # last: the recorder closes the file (summary section) on SIGTERM
            listener.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if received:
        return 0
    if autopilot_code is not None:  # the autopilot ended on its own (sitl_supervisor said so)
        return autopilot_code
    failed = {name: code for name, code in codes.items() if code not in (0, None)}
    for name, code in codes.items():
        print(f"tiltrotor sitl: {name} exited with code {code}", file=sys.stderr)
    if failed:
        return next(iter(failed.values())) if next(iter(failed.values())) > 0 else 1
    return 1
