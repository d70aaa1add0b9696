"""`tiltrotor foxglove [--port P] [--keys EXPR]`: serve the Zenoh telemetry to Foxglove over WebSocket.

Subscribes to the telemetry on Zenoh (default every vehicle, `tiltrotor/**`) and relays every
sample to a Foxglove WebSocket server (`bridge.telemetry.foxglove_ws.FoxgloveSink`) on loopback:
open `ws://127.0.0.1:8765` in Foxglove ("Open connection" > "Foxglove WebSocket"). Channels are
named like the keys (the MCAP topics) and carry the topic table's JSON Schemas, so the layout of
`docs/foxglove/layout.json` shows a live SITL flight (`tiltrotor sitl --foxglove` starts this
relay), a `tiltrotor fly --zenoh` or a `tiltrotor replay` the same way. Ctrl-C or SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from bridge.stop_flag import StopFlag
from bridge.telemetry import zenoh_pub
from bridge.telemetry.topics import ROOT

READY_LINE = "serving Foxglove"  # the line `tiltrotor sitl --foxglove` waits for


def register(subparsers) -> None:
    from bridge.telemetry.foxglove_ws import DEFAULT_PORT, LOOPBACK, _port

    p = subparsers.add_parser(
        "foxglove",
        help="serve the Zenoh telemetry to Foxglove (WebSocket, loopback)",
        description="Relay the telemetry from Zenoh to a Foxglove WebSocket server (Ctrl-C or SIGTERM to stop).",
    )
    p.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT})")
    p.add_argument("--host", default=LOOPBACK, help="address to listen on (default 127.0.0.1, this machine only)")
    p.add_argument(
        "--keys", default=f"{ROOT}/**", metavar="EXPR", help=f"Zenoh key expression to serve (default {ROOT}/**)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument(
        "--layout",
        metavar="OUT.json",
        help="write the Foxglove layout (3-D, plots, map, log) for --vehicle's topics and exit",
    )
    p.add_argument(
        "--vehicle",
        default="provant2_load",
        metavar="NAME",
        help="with --layout: the {vehicle} of the topics (default provant2_load, `fly`'s; SITL: sitl<I>)",
    )
    zenoh_pub.add_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.errors import UserError
    from bridge.telemetry.foxglove_ws import FoxgloveSink, relay

    if args.layout:
        from pathlib import Path

        from bridge.telemetry.foxglove_layout import layout_json

        try:
            Path(args.layout).write_text(layout_json(args.vehicle))
        except OSError as exc:
            raise UserError(f"{args.layout}: cannot write ({exc.strerror})") from None
        print(f"wrote the Foxglove layout for vehicle {args.vehicle} to {args.layout}", file=sys.stderr)
        return 0
    stop = StopFlag()  # set by the signal handler: no lock (bridge.stop_flag)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    sink = FoxgloveSink(args.port, args.host)
    if sink.server is None:
        raise UserError(f"--port {args.port}: {sink.failed}")
    session = zenoh_pub.session_from_args(args)
    try:
        subscriber = relay(session, args.keys, sink)
        print(f"{READY_LINE} {args.keys} on {sink.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                break
            stop.wait(0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic())))
        subscriber.undeclare()
    finally:
        session.close()
        sink.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
