"""The obstacle matrix of issue 12: obstacle controllers x obstacle kinds x placements, as missions.

Every mission is built programmatically through the mission schema (`missions.loader.mission_from_data`)
on the path of the thesis's trajectory 1 (ch4_obstacles): B hovers at z = 1.5 m (the load 1 m below),
holds 3 s, flies 10 m along +x in 30 s (peak 0.82 m/s), holds 5 s; measurement noise as the thesis's
(section 4.4.3), seed 3. The obstacles sit at x = 5 m (several in a row: x = 2.5, 5, 7.5 m):

- centre: on the path, dead centre (the body's straight path goes through it);
- beside: off the path so that B's straight path clears it by 0.2 m but the aircraft's body (rotors
  and propellers, 0.41 m from B) does not;
- below: under the path, so that B passes above it but the load, hanging 1 m below B, would hit it;
- row: three of the kind on the path (the spacing of ch4_obstacles).

Not applicable: an unbounded cylinder below the path (it spans every height: that is the centre case).

`cd tests && python -m support.obstacle_matrix [CONTROLLER ...]` flies the grid and prints it as a Markdown table.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from missions.loader import mission_from_data

CONTROLLERS = ("empc", "rempc")
KINDS = ("sphere", "cylinder", "pillar", "prism")  # pillar: a cylinder unbounded in z
PLACEMENTS = ("centre", "beside", "below", "row")
NOT_APPLICABLE = {
    ("pillar", "below"): "an unbounded cylinder spans every height: below the path it is the centre case",
}
PLANAR_NOTE = (
    "the REMPC is planar (the tube cascade holds altitude): it cannot fly over an obstacle below the "
    "path, it flies round it (every obstacle is a full-height disc to it)"
)
END_TOLERANCE_M = 0.35  # the acceptance: the flight ends this close to the reference's end [m]
Z_PATH = 1.5  # [m]
END = (10.0, 0.0, Z_PATH)  # [m]


def _obstacle(kind: str, x: float, y: float, placement: str) -> dict:
    """One obstacle of `kind` centred at (x, y) for `placement` (sizes: module docstring)."""
    below = placement == "below"
    if kind == "sphere":
        return {"kind": "sphere", "centre": [x, y, 0.3 if below else Z_PATH], "radius": 0.4}
    if kind == "cylinder":  # a drum: bounded in z
        z = {"z_min": 0.0, "z_max": 0.8} if below else {"z_min": 0.9, "z_max": 2.1}
        return {"kind": "cylinder", "centre": [x, y], "radius": 0.45, **z}
    if kind == "pillar":
        return {"kind": "cylinder", "centre": [x, y], "radius": 0.45}
    if kind == "prism":  # a 1 m x 1 m box, unbounded in z (a fence), below: a box on the ground 0.8 m high
        h = 0.5
        box = {"kind": "prism", "vertices": [[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]}
        return {**box, "z_max": 0.8} if below else box
    raise ValueError(f"unknown kind {kind!r}")


def _offset(kind: str) -> float:
    """Lateral offset [m] of a `beside` obstacle: B's straight path clears its surface by 0.2 m."""
    half = {"sphere": 0.4, "cylinder": 0.45, "pillar": 0.45, "prism": 0.5}[kind]
    return half + 0.2


def obstacles(kind: str, placement: str, x: float = 5.0) -> list[dict]:
    """The mission-file obstacles of one cell of the matrix (centred at x [m]; a row at x -/+ 2.5 m too)."""
    if (kind, placement) in NOT_APPLICABLE:
        raise ValueError(NOT_APPLICABLE[(kind, placement)])
    if placement == "row":
        return [_obstacle(kind, x + dx, y, placement) for dx, y in ((-2.5, 0.05), (0.0, -0.05), (2.5, 0.0))]
    y = -_offset(kind) if placement == "beside" else 0.0
    return [_obstacle(kind, x, y, placement)]


def mission_data(obstacle_list: list[dict], name: str = "matrix", line_s: float = 30.0, end=END) -> dict:
    """The mission file (as data) of the straight path (module docstring) with these obstacles."""
    return {
        "version": 1,
        "name": name,
        "description": f"obstacle matrix: {name}",
        "tracks": "uav",
        "initial": {"hover": {"position": [0.0, 0.0, Z_PATH], "psi": 0.0}},
        "duration": 3.0 + line_s + 5.0,
        "reference": {
            "yaw": "constant",
            "segments": [
                {"kind": "hold", "duration": 3.0},
                {"kind": "line", "to": list(end), "duration": line_s},
                {"kind": "hold", "duration": 5.0},
            ],
        },
        "obstacles": obstacle_list,
        "noise": {
            "enabled": True,
            "position_3sigma": 0.15,
            "angle_3sigma": 0.02,
            "velocity_3sigma": 0.01,
            "angular_rate_3sigma": 0.02,
        },
        "controller": "empc",
        "seed": 3,
    }


def straight_mission(obstacle_list: list[dict], name: str = "matrix", line_s: float = 30.0, end=END):
    """A `Mission` along the straight path (module docstring) with these mission-file obstacles."""
    return mission_from_data(mission_data(obstacle_list, name, line_s, end), Path(f"<{name}>"))


def cells(controllers=CONTROLLERS) -> list[tuple[str, str, str]]:
    """Every (controller, kind, placement) of the grid, the not-applicable ones included."""
    return [(c, k, p) for c in controllers for k in KINDS for p in PLACEMENTS]


@dataclasses.dataclass(frozen=True)
class CellResult:
    """One flight of the matrix: outcome, least clearance over the body balls and the load [m], the
    distance of B from the reference's end at the end [m], the largest lateral and vertical
    departures from the path [m], solver failures, wall time [s]."""

    controller: str
    kind: str
    placement: str
    outcome: str
    detail: str
    clearance_m: float
    end_error_m: float
    max_lateral_m: float
    max_climb_m: float
    solver_failures: int
    wall_s: float

    @property
    def passed(self) -> bool:
        return self.outcome == "completed" and self.clearance_m > 0.0 and self.end_error_m < END_TOLERANCE_M


def fly_cell(controller: str, kind: str, placement: str, mission=None) -> CellResult:
    """Fly one cell of the grid in-process (or `mission`, labelled with the cell)."""
    from bridge.flight import fly

    if mission is None:
        mission = straight_mission(obstacles(kind, placement), name=f"{kind}_{placement}")
    end = np.asarray(mission.reference.at(mission.duration).p_d[0], dtype=float)
    t0 = time.perf_counter()
    result = fly(mission, controller)
    s = result.summary
    log = result.log.arrays()
    final_B = log["x_uav"][-1, :3]  # B at the last control step [m]
    return CellResult(
        controller,
        kind,
        placement,
        s["outcome"],
        s["outcome_detail"],
        float(s["min_obstacle_clearance_m"]),
        float(np.linalg.norm(np.asarray(final_B) - end)),
        float(np.max(np.abs(log["x_uav"][:, 1]))),
        float(np.max(log["x_uav"][:, 2]) - Z_PATH),
        int(s["solver_failures"]),
        time.perf_counter() - t0,
    )


def markdown(results: list[CellResult]) -> str:
    """The results as a Markdown table."""
    lines = [
        "| controller | kind | placement | outcome | clearance [m] | end error [m] | max lateral [m] | max climb [m] "
        "| solver failures | pass |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r.controller} | {r.kind} | {r.placement} | {r.outcome} | {r.clearance_m:.3f} | {r.end_error_m:.3f} "
            f"| {r.max_lateral_m:.2f} | {r.max_climb_m:.2f} | {r.solver_failures} | {'yes' if r.passed else 'NO'} |"
        )
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Fly the grid (or the controllers named in argv) and print the table."""
    from threadpoolctl import threadpool_limits

    controllers = tuple(argv) or CONTROLLERS
    results = []
    with threadpool_limits(limits=1):
        for controller, kind, placement in cells(controllers):
            if (kind, placement) in NOT_APPLICABLE:
                continue
            results.append(fly_cell(controller, kind, placement))
            print(results[-1], file=sys.stderr, flush=True)
    print(markdown(results))
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
