"""The `tiltrotor` command line.

Each sub-command lives in a module of `bridge.commands` with `register(subparsers)`; the module
adds its parser and sets `handler` (a function of the parsed arguments returning an exit code).
User mistakes (`bridge.errors.UserError`, `plant.vehicle.VehicleFileError`, any `ValueError` raised
while reading user files) print one line `tiltrotor: error: ...` and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from bridge.errors import EXIT_USER_ERROR, UserError
from plant.vehicle import VehicleFileError

ONE_TIME_WORK = (
    "plant.codegen",
    "controllers.linear.terminal_set",
    "controllers.inner.tuning",
    "controllers.tube.design",
)

COMMAND_MODULES = (
    "bridge.commands.trim",
    "bridge.commands.bench",
    "bridge.commands.missions",
    "bridge.commands.fly",
    "bridge.commands.record",
    "bridge.commands.foxglove",
    "bridge.commands.replay",
    "bridge.commands.export",
    "bridge.commands.report",
    "bridge.commands.autopilot",
    "bridge.commands.companion",
    "bridge.commands.sitl",
    "bridge.commands.campaign",
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="tiltrotor",
        description="Software-in-the-loop flight stack for a tilt-rotor UAV carrying a suspended load.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress and debug details")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    for announced in ONE_TIME_WORK:  # say so when compiling or computing sets for a minute or two
        logging.getLogger(announced).setLevel(logging.DEBUG if args.verbose else logging.INFO)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_USER_ERROR
    from threadpoolctl import threadpool_limits

    try:
        with threadpool_limits(limits=1):  # small matrices: BLAS threads only contend with the plant
            return int(args.handler(args) or 0)
    except (UserError, VehicleFileError) as exc:
        print(f"tiltrotor: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
