"""`tiltrotor missions ...`: list, validate, show and import mission files.

    tiltrotor missions list                          shipped missions with one-line descriptions
    tiltrotor missions validate FILE...              check mission files (all problems, one line each)
    tiltrotor missions show FILE [--plot OUT.png]    summary, and a 3-D picture with obstacles
    tiltrotor missions import FILE.plan -o OUT.yaml  QGroundControl plan -> self-contained mission

FILE may also be the name of a shipped mission (e.g. `ch3_square`). Bad files exit with code 2 and
one line `tiltrotor: error: <file>: <field.path>: <problem>`.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from bridge.errors import EXIT_USER_ERROR, UserError
from bridge.mission_files import load_mission_file
from controllers.registry import controller_names
from missions import MissionError, load_mission, resolve_mission, shipped_missions
from missions.qgc import load_plan, mission_dict
from missions.summary import summary_lines
from missions.writer import dump_mission_yaml
from plant.vehicle import VehicleFileError, load_vehicle


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "missions",
        help="list, validate, show and import mission files",
        description="Mission files: reference trajectories, obstacles, disturbances, noise (see README, Missions).",
    )
    parser.set_defaults(handler=lambda args: _no_action(parser))
    actions = parser.add_subparsers(dest="missions_command", metavar="ACTION")

    p = actions.add_parser("list", help="shipped missions with one-line descriptions")
    p.set_defaults(handler=run_list)

    p = actions.add_parser("validate", help="check mission files; one line per problem, exit 2 if any")
    p.add_argument("files", nargs="+", metavar="FILE", help="mission YAML files or shipped mission names")
    p.set_defaults(handler=run_validate)

    p = actions.add_parser("show", help="summary of a mission and, with --plot, a 3-D picture")
    p.add_argument("file", metavar="FILE", help="mission YAML file or shipped mission name")
    p.add_argument("--plot", metavar="OUT", help="write a picture (.png, .pdf, .svg) of the path, obstacles and forces")
    p.set_defaults(handler=run_show)

    p = actions.add_parser("import", help="convert a QGroundControl .plan into a mission YAML file")
    p.add_argument("plan", metavar="FILE.plan", help="QGroundControl plan file")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml", help="mission file to write")
    p.add_argument(
        "--tracks",
        choices=("uav", "load"),
        default="uav",
        help="which point the plan's positions are for (default uav)",
    )
    p.add_argument("--controller", default="empc", help="controller of the mission (default empc)")
    p.add_argument(
        "--cruise-speed", type=float, default=1.0, metavar="M_S", help="peak horizontal speed [m/s] (default 1.0)"
    )
    p.add_argument("--climb-speed", type=float, default=0.5, metavar="M_S", help="peak climb speed [m/s] (default 0.5)")
    p.add_argument(
        "--descent-speed", type=float, default=0.3, metavar="M_S", help="peak descent speed [m/s] (default 0.3)"
    )
    p.add_argument(
        "--fence-d-star",
        type=float,
        default=0.5,
        metavar="M",
        help="safe distance d* of fence obstacles [m] (default 0.5)",
    )
    p.add_argument("--vehicle", metavar="FILE", help="vehicle YAML for the ground clearance (default: the shipped one)")
    p.add_argument("--force", action="store_true", help="overwrite OUT.yaml if it exists")
    p.set_defaults(handler=run_import)


def _no_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return EXIT_USER_ERROR


def run_list(args: argparse.Namespace) -> int:
    status = 0
    for path in shipped_missions():
        try:
            mission = load_mission(path, known_controllers=controller_names())
        except MissionError as exc:
            print(f"{path.stem:<26} INVALID: {exc}")
            status = EXIT_USER_ERROR
            continue
        print(f"{path.stem:<26} {mission.description}")
    return status


def run_validate(args: argparse.Namespace) -> int:
    status = 0
    for name in args.files:
        try:
            mission = load_mission(resolve_mission(name), known_controllers=controller_names())
        except MissionError as exc:
            print(f"tiltrotor: error: {exc}", file=sys.stderr)
            status = EXIT_USER_ERROR
            continue
        pieces = mission.reference.pieces
        print(
            f"ok {mission.source}: {mission.name}, {len(pieces)} reference pieces, {mission.reference.duration:.6g} s, "
            f"{len(mission.obstacles)} obstacles, controller {mission.controller}"
        )
    return status


def run_show(args: argparse.Namespace) -> int:
    mission = load_mission_file(args.file)
    print("\n".join(summary_lines(mission)))
    if args.plot:
        from missions.plot import plot_mission

        try:
            out = plot_mission(mission, args.plot)
        except (ValueError, OSError) as exc:
            raise UserError(f"{args.plot}: cannot write the picture ({exc})") from None
        print(f"picture written to {out}")
    return 0


def run_import(args: argparse.Namespace) -> int:
    out = Path(args.output)
    if out.exists() and not args.force:
        raise UserError(f"{out}: exists; use --force to overwrite it")
    for name in ("cruise_speed", "climb_speed", "descent_speed", "fence_d_star"):
        value = getattr(args, name)
        if not value > 0 or value == float("inf"):
            raise UserError(f"--{name.replace('_', '-')}: must be a positive number, got {value}")
    try:
        plan = load_plan(args.plan)
    except MissionError as exc:
        raise UserError(str(exc)) from None
    vehicle = load_vehicle(args.vehicle)  # VehicleFileError is reported by the command line
    z_ground = vehicle.ground.clearance if args.tracks == "uav" else 0.0
    plan_path = Path(args.plan)
    try:
        data = mission_dict(
            plan,
            name=out.stem,
            tracks=args.tracks,
            z_ground=z_ground,
            controller=args.controller,
            cruise_speed=args.cruise_speed,
            climb_speed=args.climb_speed,
            descent_speed=args.descent_speed,
            fence_d_star=args.fence_d_star,
        )
    except MissionError as exc:
        raise UserError(str(exc)) from None
    if args.vehicle:
        data = {**data, "vehicle": os.path.relpath(Path(args.vehicle).resolve(), out.resolve().parent)}
    header = [
        f"Imported from {plan_path.name} by `tiltrotor missions import`.",
        f"Local frame: ENU (x east, y north, z up) [m] at the plan's home, lat {plan.home[0]:.8f} deg,",
        f"lon {plan.home[1]:.8f} deg, alt {plan.home[2]:g} m AMSL (`origin`). Positions are of the {'load centre' if args.tracks == 'load' else 'UAV point B'}.",
        "Segments are timed rest-to-rest; `speed` is a peak speed. Edit freely; `tiltrotor missions validate` checks it.",
    ]
    text = dump_mission_yaml(data, header)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".yaml", dir=out.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        try:
            mission = load_mission(tmp, known_controllers=controller_names())
        except MissionError as exc:
            raise UserError(f"the imported mission does not validate: {exc}") from None
        except VehicleFileError as exc:
            raise UserError(str(exc)) from None
        tmp.replace(out)
    finally:
        if tmp.exists():
            tmp.unlink()
    print(
        f"wrote {out}: {len(mission.reference.pieces)} reference pieces, {mission.reference.duration:.6g} s, "
        f"{len(mission.obstacles)} obstacles"
    )
    return 0
