"""`tiltrotor replay in.mcap [--speed X] [--to-zenoh] [--to-mavlink udp:127.0.0.1:14550]`.

Republishes a recording with its recorded timing scaled by 1 / X: on Zenoh (the recorded keys,
default when no output is named) and/or as MAVLink telemetry of a vehicle for a ground station.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from bridge.errors import UserError
from bridge.telemetry import zenoh_pub


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "replay",
        help="republish a recorded MCAP file (Zenoh, MAVLink)",
        description="Republish an MCAP recording with its recorded timing.",
    )
    p.add_argument("recording", help="MCAP file (a truncated one is read up to its last complete chunk)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="time scale (2 = twice as fast; default 1)")
    p.add_argument("--to-zenoh", action="store_true", help="republish on Zenoh (the default output)")
    p.add_argument(
        "--to-mavlink", metavar="URL", help="send MAVLink telemetry of the vehicle, e.g. udp:127.0.0.1:14550"
    )
    p.add_argument(
        "--keys", metavar="EXPR", help="only the keys matching this expression (e.g. 'tiltrotor/*/state/**')"
    )
    p.add_argument(
        "--wait",
        type=float,
        default=0.0,
        metavar="S",
        help="with Zenoh output: wait up to S seconds for a subscriber before starting (default 0)",
    )
    zenoh_pub.add_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.telemetry.mcap_io import open_messages
    from bridge.telemetry.replay import ZenohOutput, replay
    from bridge.telemetry.topics import key_matches

    if args.speed <= 0:
        raise UserError(f"--speed {args.speed}: must be positive")
    try:
        records = open_messages(args.recording)
    except FileNotFoundError:
        raise UserError(f"{args.recording}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - not an MCAP file at all
        raise UserError(f"{args.recording}: not a readable MCAP file ({exc})") from None
    if args.keys:
        records = [r for r in records if key_matches(args.keys, r.key)]
    if not records:
        raise UserError(f"{args.recording}: no messages to replay" + (f" matching {args.keys}" if args.keys else ""))
    outputs, session = [], None
    if args.to_zenoh or not args.to_mavlink:
        session = zenoh_pub.session_from_args(args)
        outputs.append(ZenohOutput(session))
        if args.wait > 0 and not outputs[-1].wait_for_subscribers({r.key for r in records}, args.wait):
            print(f"no Zenoh subscriber after {args.wait:g} s; replaying anyway", file=sys.stderr)
    if args.to_mavlink:
        from bridge.telemetry.mavlink_out import MavlinkOutput

        outputs.append(MavlinkOutput(args.to_mavlink))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    span = (records[-1].log_time - records[0].log_time) * 1e-9
    print(
        f"replaying {len(records)} messages ({span:.1f} s recorded) at speed {args.speed:g}",
        file=sys.stderr,
        flush=True,
    )
    try:
        sent = replay(records, outputs, args.speed, stop)
    finally:
        for out in outputs:
            out.close()
        if session is not None:
            session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"replayed {sent} messages", file=sys.stderr)
    return 0
