"""`tiltrotor report in.mcap --out DIR`: the thesis's kind of figures and the metrics table of a recording."""

from __future__ import annotations

import argparse
import sys

from bridge.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="figures and metrics table of a recorded flight",
        description="Write PNG figures (3-D trajectory with obstacles, regulated variables, "
        "errors, remaining degrees of freedom, inputs) and metrics.md of a recording.",
    )
    p.add_argument("recording", help="MCAP file written by `tiltrotor fly --record`, `record` or `sitl --record`")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the figures and metrics.md")
    p.add_argument("--vehicle", metavar="NAME", help="the vehicle of the recording to report (default: the first)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from bridge.reports import FlightData, metrics, metrics_markdown, write_report

    try:
        data = FlightData.from_mcap(args.recording, args.vehicle)
    except FileNotFoundError:
        raise UserError(f"{args.recording}: no such file") from None
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - not an MCAP file
        raise UserError(f"{args.recording}: not a readable MCAP recording ({exc})") from None
    if len(data.t) == 0:
        raise UserError(f"{args.recording}: no complete control step recorded")
    paths = write_report(data, args.out)
    sys.stdout.write(metrics_markdown(data, metrics(data)))
    print(f"wrote {', '.join(sorted(p.name for p in paths.values()))} to {args.out}", file=sys.stderr)
    return 0
