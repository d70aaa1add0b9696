"""`tiltrotor trim`: print the hover equilibrium of a vehicle (4.86)."""

from __future__ import annotations

import argparse
import json

from plant.coordinates import INPUT_NAMES, Perspective
from plant.model import Model
from plant.trim import FIXED_COORDINATES, hover_trim
from plant.vehicle import load_vehicle

UNITS = {"f_R": "N", "f_L": "N", "tau_alpha_R": "N m", "tau_alpha_L": "N m"}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "trim",
        help="print the hover equilibrium (state and input) of a vehicle",
        description="Hover equilibrium of the Euler-Lagrange model at rest, (4.86).",
    )
    p.add_argument("--vehicle", metavar="FILE", help="vehicle YAML (default: the shipped PROVANT-2 with load)")
    p.add_argument(
        "--perspective",
        choices=[p.value for p in Perspective],
        default="uav",
        help="coordinates of the answer: uav (A.11) or load (A.31) (default uav)",
    )
    p.add_argument(
        "--position",
        nargs=3,
        type=float,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z"),
        help="position of B (uav) or of the load (load) [m] (default 0 0 0)",
    )
    p.add_argument("--psi", type=float, default=0.0, help="yaw [rad] (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    vehicle = load_vehicle(args.vehicle)
    perspective = Perspective(args.perspective)
    trim = hover_trim(Model(vehicle, perspective), tuple(args.position), args.psi)
    result = trim.as_dict()
    if args.json:
        print(json.dumps(result))
        return 0
    fixed = FIXED_COORDINATES[trim.coords.name]
    print(
        f"hover equilibrium of {vehicle.name} ({vehicle.thrust_moments.value} thrust moments), "
        f"{perspective.value} perspective"
    )
    print("  fixed: " + ", ".join(f"{n} = {v:g}" for n, v in zip(fixed, (*args.position, args.psi), strict=False)))
    for name, value in result["q"].items():
        print(f"  {name:<12} {value:+.6f} rad")
    for name in INPUT_NAMES:
        print(f"  {name:<12} {result['u'][name]:+.6f} {UNITS[name]}")
    print(f"  residual     {trim.residual:.1e}")
    return 0
