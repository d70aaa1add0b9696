"""`tiltrotor record out.mcap [--keys EXPR]`: subscribe to the telemetry over Zenoh and write MCAP.

Channels are registered on the first message of each key (schema from the topic table), and the
first message of a vehicle registers every topic of the table for it (present even without
messages, e.g. the tube of a controller that has none; the `mission` names the controller); log time
= arrival time (wall clock), publish time = the publisher's stamp (the sample's attachment). The
file is chunked, zstd-compressed and flushed at least every second; SIGINT (Ctrl-C) and SIGTERM
close it cleanly (summary section written). `--duration S` stops after S wall seconds.

A failing write (a full disk) never ends the process: the recording stops there (the file keeps
every chunk written before, ended as a valid MCAP, see `bridge.telemetry.mcap_io`), the first
failure is logged with its traceback, the messages that could not be written are counted, and the
process runs until it is stopped like any other time, exiting 0; its last line says how many
messages were recorded and how many were not ("... 1234 not written: OSError: ...").
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time

from bridge.failures import FailureLog
from bridge.stop_flag import StopFlag
from bridge.telemetry import zenoh_pub
from bridge.telemetry.topics import ROOT, markdown_table

LOG = logging.getLogger("bridge.telemetry.record")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "record",
        help="record the Zenoh telemetry to an MCAP file",
        description="Subscribe to the telemetry over Zenoh and write an MCAP file (Ctrl-C or SIGTERM to stop).",
    )
    p.add_argument("out", nargs="?", help="the MCAP file to write")
    p.add_argument(
        "--keys",
        default=f"{ROOT}/**",
        metavar="EXPR",
        help=f"Zenoh key expression to record (default {ROOT}/**, every vehicle)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument(
        "--compression", choices=["zstd", "lz4", "none"], default="zstd", help="chunk compression (default zstd)"
    )
    p.add_argument("--chunk-size", type=int, default=256 * 1024, metavar="BYTES", help="chunk size (default 262144)")
    p.add_argument("--list-topics", action="store_true", help="print the topic table (Markdown) and exit")
    zenoh_pub.add_arguments(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.errors import UserError
    from bridge.telemetry.mcap_io import McapRecorder

    if args.list_topics:
        print(markdown_table())
        return 0
    if not args.out:
        raise UserError("record: name the MCAP file to write (tiltrotor record out.mcap)")
    stop = StopFlag()  # set by the signal handler: no lock (bridge.stop_flag)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = zenoh_pub.session_from_args(args)
    recorder = McapRecorder(args.out, chunk_size=args.chunk_size, compression=args.compression, register_table=True)
    failures = FailureLog(LOG, f"recording to {args.out}")

    def on_sample(key: str, data: bytes, stamp: int | None) -> None:
        try:
            recorder.write(key, data, time.time_ns(), stamp)
        except Exception as exc:  # noqa: BLE001 - a failing disk never ends the recorder
            failures.record(exc, f"on {key}")

    try:
        subscriber = zenoh_pub.subscribe(session, args.keys, on_sample)
        print(f"recording {args.keys} to {args.out} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set():
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                break
            stop.wait(0.5 if remaining is None else min(0.5, remaining))
            try:
                recorder.flush_if_idle()
            except Exception as exc:  # noqa: BLE001 - a failing disk never ends the recorder
                failures.record(exc, "flushing the file")
        subscriber.undeclare()
    finally:
        session.close()
        try:
            recorder.close()
        except Exception as exc:  # noqa: BLE001 - the file is ended and closed; count the failure
            failures.record(exc, "closing the file")
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    lost = f"; {failures.count} not written: {failures.first}" if failures.count else ""
    print(
        f"recorded {recorder.count} messages on {len(recorder.channels)} channels to {args.out}{lost}", file=sys.stderr
    )
    return 0
