"""Picture of a mission (for `tiltrotor missions show --plot`): a 3-D view of the reference with
the obstacles and their safe zones, beside time plots of position, yaw and disturbance forces.

Rendered with matplotlib's Agg canvas directly (no pyplot, no global backend change), so it works
headless and never opens a window. Units: metres, seconds, radians, newtons (axes say so).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from missions.mission import Mission
from missions.obstacles import Cylinder, Sphere
from missions.summary import reference_samples

OBSTACLE_COLOUR = "tab:blue"
SAFE_COLOUR = "tab:cyan"


def plot_mission(mission: Mission, out: str | Path, dpi: int = 110) -> Path:
    """Render the mission to an image file (format from the suffix, e.g. .png, .pdf, .svg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    out = Path(out)
    window = reference_samples(mission, dt=0.05)
    p = window.p
    l = _rope_length(mission)
    hang = np.array([0.0, 0.0, l])
    other = p + hang if mission.tracks == "load" else np.maximum(p - hang, [-np.inf, -np.inf, 0.0])
    other_name = "UAV point B (nominal, rope taut)" if mission.tracks == "load" else "load (nominal, hanging l below B)"
    tracked_name = "load centre (reference)" if mission.tracks == "load" else "UAV point B (reference)"

    fig = Figure(figsize=(15, 8.5), layout="constrained")
    fig.get_layout_engine().set(wspace=0.06)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.55, 1.0))
    ax = fig.add_subplot(grid[:, 0], projection="3d")

    lo, hi = _bounds(np.vstack([p, other, mission.initial.uav_position, mission.initial.load_position]), mission)
    ax.plot(*p.T, color="tab:green", lw=2.0, label=tracked_name)
    ax.plot(*other.T, color="tab:gray", lw=1.0, ls="--", label=other_name)
    ax.scatter(*p[0], color="tab:green", marker="o", s=50, depthshade=False, label="start")
    ax.scatter(*p[-1], color="tab:red", marker="s", s=50, depthshade=False, label="end")
    picks = _arrow_samples(p, window.psi, 30)
    psi = window.psi[picks]
    size = 0.05 * float(np.max(hi - lo))
    ax.quiver(
        *p[picks].T,
        np.cos(psi),
        np.sin(psi),
        np.zeros_like(psi),
        length=size,
        color="tab:orange",
        lw=0.8,
        normalize=True,
    )
    obstacle_handles = draw_world(ax, mission.obstacles, lo, hi, zoom=0.88)
    ax.set_title(f"{mission.name}: {mission.description}", fontsize=10, wrap=True)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="tab:orange", lw=1.0, label="yaw psi (heading arrows)"))
    ax.legend(handles=handles + obstacle_handles, loc="upper left", fontsize=8)

    t = window.t
    ax_p = fig.add_subplot(grid[0, 1])
    for k, name in enumerate("xyz"):
        ax_p.plot(t, p[:, k], label=name)
    ax_p.set_ylabel("position [m]")
    ax_p.set_title(f"reference of the {'load centre' if mission.tracks == 'load' else 'UAV point B'}", fontsize=9)
    ax_p.legend(fontsize=8, loc="best")
    ax_y = fig.add_subplot(grid[1, 1], sharex=ax_p)
    ax_y.plot(t, window.psi, color="tab:orange", label="psi")
    ax_y.plot(t, window.psi_d[:, 1], color="tab:purple", lw=0.8, label="psi rate [rad/s]")
    ax_y.set_ylabel("yaw [rad], rate [rad/s]")
    ax_y.legend(fontsize=8, loc="best")
    ax_d = fig.add_subplot(grid[2, 1], sharex=ax_p)
    forces = mission.disturbance.sample(t)
    names = ("d_B,x", "d_B,y", "d_B,z", "d_L,x", "d_L,y", "d_L,z")
    drawn = False
    for k, name in enumerate(names):
        if np.any(forces[:, k] != 0.0):
            ax_d.plot(t, forces[:, k], label=name)
            drawn = True
    if not drawn:
        ax_d.plot(t, np.zeros_like(t), color="tab:gray", label="no disturbance")
    ax_d.set_ylabel("force [N]")
    ax_d.set_xlabel("time t [s]")
    ax_d.legend(fontsize=8, loc="best", ncol=2)
    for a in (ax_p, ax_y, ax_d):
        a.grid(True, alpha=0.3)
    fig.savefig(out, dpi=dpi)
    return out


def _arrow_samples(p: np.ndarray, psi: np.ndarray, count: int) -> np.ndarray:
    """Indices of about `count` samples evenly spaced along the path length, plus the yaw changes in place."""
    step = np.linalg.norm(np.diff(p, axis=0), axis=1) + 0.05 * np.abs(np.diff(psi))  # turning counts as travel
    s = np.concatenate(([0.0], np.cumsum(step)))
    if s[-1] <= 1e-9:
        return np.array([0])
    marks = np.linspace(0.0, s[-1], count)
    return np.unique(np.minimum(np.searchsorted(s, marks), len(p) - 1))


def _rope_length(mission: Mission) -> float:
    if mission.rope_length is not None:
        return float(mission.rope_length)
    from plant.vehicle import load_vehicle

    return float(load_vehicle(mission.vehicle).l)


def _bounds(points: np.ndarray, mission: Mission) -> tuple[np.ndarray, np.ndarray]:
    """Axis limits covering the path, the ground and the bounded obstacles with their safe zones."""
    boxes = [points.min(axis=0), points.max(axis=0), np.array([np.nan, np.nan, 0.0])]
    for o in mission.obstacles:
        reach = getattr(o, "radius", 0.0) + o.d_star
        if isinstance(o, Sphere):
            boxes += [o.centre - reach, o.centre + reach]
        elif isinstance(o, Cylinder):
            c = np.append(o.centre_xy, np.nan)
            boxes += [c - [reach, reach, 0.0], c + [reach, reach, 0.0]]
        else:
            boxes += [
                np.append(o.vertices_xy.min(axis=0) - o.d_star, np.nan),
                np.append(o.vertices_xy.max(axis=0) + o.d_star, np.nan),
            ]
        for z in (getattr(o, "z_min", None), getattr(o, "z_max", None)):
            if z is not None and math.isfinite(z):
                boxes.append(np.array([np.nan, np.nan, z]))
    stack = np.vstack(boxes)
    lo, hi = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
    span = max(float(np.max(hi - lo)), 1.0)
    pad = 0.08 * span
    lo, hi = lo - pad, hi + pad
    lo[2] = min(lo[2], 0.0)
    return lo, hi


def draw_world(ax, obstacles, lo: np.ndarray, hi: np.ndarray, zoom: float) -> list:
    """The world box lo..hi [m] (x east, y north, z up) in the 3-D axes `ax`, true to scale, with the
    obstacles and their safe zones; returns the legend handles of the obstacles (none without)."""
    from matplotlib.patches import Patch

    for obstacle in obstacles:
        _draw_obstacle(ax, obstacle, lo, hi)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-6)), zoom=zoom)
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_zlabel("z (up) [m]")
    if not len(obstacles):
        return []
    return [
        Patch(color=OBSTACLE_COLOUR, alpha=0.6, label="obstacle"),
        Patch(color=SAFE_COLOUR, alpha=0.25, label="safe zone (radius + d*)"),
    ]


def _draw_obstacle(ax, obstacle, lo: np.ndarray, hi: np.ndarray) -> None:
    if isinstance(obstacle, Sphere):
        for radius, colour, alpha in (
            (obstacle.radius, OBSTACLE_COLOUR, 0.55),
            (obstacle.radius + obstacle.d_star, SAFE_COLOUR, 0.12),
        ):
            u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 36), np.linspace(0, np.pi, 18))
            x = obstacle.centre[0] + radius * np.cos(u) * np.sin(v)
            y = obstacle.centre[1] + radius * np.sin(u) * np.sin(v)
            z = obstacle.centre[2] + radius * np.cos(v)
            ax.plot_surface(x, y, z, color=colour, alpha=alpha, linewidth=0, shade=True)
        return
    z_min = max(obstacle.z_min, lo[2]) if math.isfinite(obstacle.z_min) else lo[2]
    z_max = min(obstacle.z_max, hi[2]) if math.isfinite(obstacle.z_max) else hi[2]
    if isinstance(obstacle, Cylinder):
        for radius, colour, alpha, grow in (
            (obstacle.radius, OBSTACLE_COLOUR, 0.5, 0.0),
            (obstacle.radius + obstacle.d_star, SAFE_COLOUR, 0.12, obstacle.d_star),
        ):
            a, z = np.meshgrid(
                np.linspace(0, 2 * np.pi, 48),
                np.linspace(_grow(z_min, -grow, obstacle.z_min, lo[2]), _grow(z_max, grow, obstacle.z_max, hi[2]), 2),
            )
            ax.plot_surface(
                obstacle.centre_xy[0] + radius * np.cos(a),
                obstacle.centre_xy[1] + radius * np.sin(a),
                z,
                color=colour,
                alpha=alpha,
                linewidth=0,
            )
        return
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = obstacle.vertices_xy
    for verts, colour, alpha in ((v, OBSTACLE_COLOUR, 0.45), (_offset_polygon(v, obstacle.d_star), SAFE_COLOUR, 0.12)):
        faces = []
        for k in range(len(verts)):
            a, b = verts[k], verts[(k + 1) % len(verts)]
            faces.append([(a[0], a[1], z_min), (b[0], b[1], z_min), (b[0], b[1], z_max), (a[0], a[1], z_max)])
        faces.append([(x, y, z_max) for x, y in verts])
        if math.isfinite(obstacle.z_min):
            faces.append([(x, y, z_min) for x, y in verts])
        ax.add_collection3d(Poly3DCollection(faces, facecolor=colour, alpha=alpha, edgecolor="none"))


def _grow(z: float, by: float, limit: float, clip: float) -> float:
    """Safe-zone end in z: the obstacle's end moved by d* if bounded, else the plot's edge."""
    return z + by if math.isfinite(limit) else clip


def _offset_polygon(vertices: np.ndarray, d: float) -> np.ndarray:
    """The polygon grown outwards by d [m] (miter offset; a drawing aid for the safe zone)."""
    out = []
    m = len(vertices)
    for k in range(m):
        prev, here, nxt = vertices[k - 1], vertices[k], vertices[(k + 1) % m]
        n1 = _outward(here - prev)
        n2 = _outward(nxt - here)
        bis = n1 + n2
        norm = np.linalg.norm(bis)
        bis = bis / norm if norm > 1e-12 else n1
        scale = d / max(float(np.dot(bis, n1)), 0.2)
        out.append(here + scale * bis)
    return np.array(out)


def _outward(edge: np.ndarray) -> np.ndarray:
    """Outward unit normal of an edge of a counter-clockwise polygon."""
    n = np.array([edge[1], -edge[0]])
    return n / np.linalg.norm(n)
