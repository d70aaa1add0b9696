"""`tiltrotor sitl`: the autopilot and the companion as two separate processes, one command.

    tiltrotor sitl [--mission FILE] [--controller NAME] [--lockstep|--realtime] [--instance I]
                   [--autostart] [--seed N] [--record OUT.mcap] [--zenoh] [--foxglove [PORT]]

Starts `python -m bridge.cli companion ...` first and waits until it is ready (its controller
built; it then says hello at 10 Hz), then `python -m bridge.cli autopilot ...` with the same
mission, seed and instance, so a lockstep autopilot finds its companion at once; once the
autopilot printed its banner (links open) it prints the
connection strings (QGroundControl / MAVProxy on UDP 14550+I, MAVSDK `udpin://0.0.0.0:14540+I`),
and runs until Ctrl-C or SIGTERM, then stops both (SIGTERM, SIGKILL after `STOP_GRACE_S`) and exits
0. If the autopilot ends on its own, the companion is stopped too and the exit code is non-zero (the
autopilot's code, or 1); if the companion ends, the autopilot stays up and flies its offboard-loss
failsafe, the wrapper says what died, and `--restart-companion` starts the companion again
(`bridge.commands.sitl_supervisor`). A `--mission` the `--controller` cannot fly is refused before
anything starts (`bridge.sitl.feasibility`). Both children run in their own sessions, so a Ctrl-C
reaches only this process, which stops them in order.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time

from bridge.commands.sitl_supervisor import supervise
from bridge.errors import UserError
from controllers.registry import controller_names

STOP_GRACE_S = 5.0
AUTOPILOT_READY_LINE = "tiltrotor autopilot ("  # the first line `tiltrotor autopilot` prints, its links open
READY_TIMEOUT_S = 300.0  # first run: compiling a controller can take minutes


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl",
        help="run the autopilot and the companion (two processes) for MAVSDK / QGC / MAVProxy",
        description="Start `tiltrotor autopilot` and `tiltrotor companion` as separate processes, print the "
        "connection strings, stop both on Ctrl-C.",
    )
    p.add_argument("--mission", metavar="FILE", help="mission file or shipped mission name for both processes")
    p.add_argument("--controller", help=f"the companion's controller: {', '.join(controller_names())}")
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
    p.add_argument("--instance", type=int, default=0, metavar="I", help="instance number: every port + I")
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

    sitl_telemetry.add_arguments(p)  # --record OUT.mcap: a `tiltrotor record` process records both children
    from bridge.telemetry import foxglove_ws

    foxglove_ws.add_arguments(p)  # --foxglove [PORT]: a `tiltrotor foxglove` relay serves both children
    p.set_defaults(handler=run, pace="lockstep")


def child_commands(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """(companion argv, autopilot argv) of the two processes."""
    base = [sys.executable, "-m", "bridge.cli"]
    if getattr(args, "verbose", False):
        base.append("-v")
    common = ["--instance", str(args.instance)]
    if args.mission is not None:
        common += ["--mission", str(args.mission)]
    if args.seed is not None:
        common += ["--seed", str(args.seed)]
    companion = base + ["companion", *common]
    if args.controller is not None:
        companion += ["--controller", args.controller]
    autopilot = base + ["autopilot", *common, f"--{args.pace}"]
    if args.autostart:
        autopilot.append("--autostart")
    return companion, autopilot


def _free_loopback_endpoint() -> str:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def _telemetry(args: argparse.Namespace, stop: threading.Event) -> tuple[list[_Child], list[str]]:
    """(the listener children, the telemetry options of both children) for --record / --zenoh / --foxglove.

    With --record, a `tiltrotor record` process, and with --foxglove, a `tiltrotor foxglove` relay
    (the one Foxglove server that shows both processes' topics), each listens on its own free
    loopback port (or joins the --zenoh-connect / --zenoh-config endpoints) and both children
    connect to every one of them; they are ready before the children start. A listener that ends
    does not end the flight, and a Foxglove relay that cannot start (its port taken) is left out
    with a warning: the flight goes on without the live view."""
    from bridge.telemetry import sitl as sitl_telemetry

    foxglove_port = getattr(args, "foxglove", None)
    if not (args.record or args.zenoh or foxglove_port is not None):
        return [], []
    vehicle = sitl_telemetry.vehicle_name(args)
    argv = ["--zenoh", "--vehicle-name", vehicle]
    shared: list[str] | None = None  # endpoints every process joins (an external router or config)
    if args.zenoh_config:
        shared = ["--zenoh-config", args.zenoh_config]
    elif args.zenoh_connect:
        shared = [x for e in args.zenoh_connect for x in ("--zenoh-connect", e)]
    if shared is not None:
        argv += shared
    keys = f"tiltrotor/{vehicle}/**"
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


def connection_strings(instance: int) -> dict[str, str]:
    from bridge.sitl.protocol import Ports

    return Ports.for_instance(instance).connection_strings()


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


def run(args: argparse.Namespace) -> int:
    from bridge.commands.companion import READY_LINE

    if args.instance < 0:
        raise UserError(f"--instance {args.instance}: must not be negative")
    if args.controller is not None and args.controller not in controller_names():
        raise UserError(f"--controller {args.controller!r}: unknown; available: {', '.join(controller_names())}")
    if args.mission is not None:
        from bridge.mission_files import load_mission_file

        mission = load_mission_file(args.mission)  # one clear line now rather than two from the children
        args.mission = str(mission.source.resolve())
        from bridge.sitl.feasibility import mission_problem

        controller = args.controller or mission.controller
        problem = mission_problem(mission, controller) if controller in controller_names() else None
        if problem:
            raise UserError(f"--mission {args.mission} with --controller {controller}: {problem}")
    if args.autostart and args.mission is None:
        raise UserError("--autostart needs --mission FILE (the mission whose initial state it starts from)")

    stop = threading.Event()
    received: list[int] = []

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    companion_argv, autopilot_argv = child_commands(args)
    children: list[_Child] = []
    listeners: list[_Child] = []
    autopilot_code: int | None = None
    try:
        listeners, telemetry_argv = _telemetry(args, stop)
        companion_argv += telemetry_argv
        autopilot_argv += telemetry_argv
        companion = _Child("companion", companion_argv, READY_LINE)
        children.append(companion)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not companion.ready.wait(0.2):
            if stop.is_set() or companion.poll() is not None or time.monotonic() > deadline:
                break
        if companion.ready.is_set() and not stop.is_set():
            autopilot = _Child("autopilot", autopilot_argv, AUTOPILOT_READY_LINE)
            children.append(autopilot)
            while not autopilot.ready.wait(0.2):
                if (
                    stop.is_set()
                    or autopilot.poll() is not None
                    or companion.poll() is not None
                    or time.monotonic() > deadline
                ):
                    break
        if len(children) == 2 and children[1].ready.is_set() and not stop.is_set():
            print(
                f"tiltrotor sitl: instance {args.instance}, {args.pace}, pids companion {companion.proc.pid} "
                f"autopilot {children[1].proc.pid}",
                flush=True,
            )
            for who, url in connection_strings(args.instance).items():
                print(f"  {who}: {url}", flush=True)
            if any(listener.name == "foxglove" for listener in listeners):
                print(f"  Foxglove (WebSocket): ws://{args.foxglove_host}:{args.foxglove}", flush=True)
            print("  Ctrl-C stops both", flush=True)
            watched = {"companion": companion, "autopilot": children[1]}
            restart = None
            if getattr(args, "restart_companion", False):
                restart = lambda: _Child("companion", companion_argv, READY_LINE)  # noqa: E731
            autopilot_code = supervise(watched, stop, restart)
            children = [c for c in (watched.get("companion"), watched["autopilot"]) if c is not None]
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
