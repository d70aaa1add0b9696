"""`tiltrotor export IN.mcap --ulog OUT.ulg`: a recording as a PX4 ULog file (Flight Review, PlotJuggler).

The topics, frames and units: `bridge.telemetry.ulog_export` (docs/ulog.md).
"""

from __future__ import annotations

import argparse
import sys

from bridge.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="convert a recording (MCAP) to another format (PX4 ULog)",
        description="Convert an MCAP recording of the telemetry to a PX4 ULog file.",
    )
    p.add_argument("recording", help="MCAP file (a truncated one is read up to its last complete chunk)")
    p.add_argument("--ulog", metavar="OUT.ulg", required=True, help="the ULog file to write")
    p.add_argument("--vehicle", metavar="NAME", help="the vehicle to export (default: the first one)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.telemetry.ulog_export import export_ulog

    try:
        counts = export_ulog(args.recording, args.ulog, args.vehicle)
    except FileNotFoundError:
        raise UserError(f"{args.recording}: no such file") from None
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{args.ulog}: cannot write ({exc.strerror})") from None
    except Exception as exc:  # noqa: BLE001 - not an MCAP file at all
        raise UserError(f"{args.recording}: not a readable MCAP recording ({exc})") from None
    total = sum(counts.values())
    print(f"wrote {args.ulog}: {total} messages on {len(counts)} topics", file=sys.stderr)
    return 0
