"""Plain-text summary of a mission (for `tiltrotor missions show`): settings, the timeline of the
reference, the obstacles with the reference's closest approach, the disturbances."""

from __future__ import annotations

import math

import numpy as np

from missions.mission import Mission

SAMPLE_DT = 0.02  # [s] sampling of the reference for closest approaches


def reference_samples(mission: Mission, dt: float = SAMPLE_DT):
    """The reference sampled every dt [s] over [0, max(duration, reference end)]."""
    t_end = max(mission.duration, mission.reference.duration)
    return mission.reference.sample(np.arange(0.0, t_end + 0.5 * dt, dt))


def summary_lines(mission: Mission) -> list[str]:
    """Human-readable lines describing the mission."""
    ref = mission.reference
    init = mission.initial
    lines = [
        f"{mission.name}: {mission.description}",
        f"  file        {mission.source}",
        f"  vehicle     {mission.vehicle}"
        + (f" (rope length {mission.rope_length:g} m)" if mission.rope_length else ""),
        f"  controller  {mission.controller}"
        + (f" {dict(mission.controller_overrides)}" if mission.controller_overrides else ""),
        f"  tracks      {mission.tracks} ({'load centre' if mission.tracks == 'load' else 'UAV point B'})",
        f"  initial     {init.state}, UAV B at {_v(init.uav_position)} m, load at {_v(init.load_position)} m, psi {init.psi:.4g} rad",
        f"  duration    {mission.duration:.6g} s (reference ends at {ref.duration:.6g} s)",
        f"  noise       {'on' if mission.noise.enabled else 'off'} (3-sigma: position {mission.noise.position_3sigma:g} m, angle {mission.noise.angle_3sigma:g} rad, velocity {mission.noise.velocity_3sigma:g} m/s, rate {mission.noise.angular_rate_3sigma:g} rad/s)",
        f"  seed        {mission.seed}",
    ]
    if mission.origin is not None:
        o = mission.origin
        lines.append(f"  origin      lat {o.lat0:.8f} deg, lon {o.lon0:.8f} deg, alt {o.alt0:.6g} m (ENU)")
    if mission.plan is not None:
        lines.append(f"  plan        {mission.plan}")
    lines.append(
        "  timeline    t0 [s]    t1 [s]  piece                  end position [m]           end psi [rad]  from"
    )
    for piece in ref.pieces:
        end = ref.at(piece.t0 + piece.T)
        origin = (
            mission.segment_origins[piece.segment] if piece.segment is not None and mission.segment_origins else "-"
        )
        lines.append(
            f"            {piece.t0:7.2f}  {piece.t0 + piece.T:8.2f}  {piece.label:<22} {_v(end.p):<25} {end.psi:8.4f}  {origin}"
        )
    window = reference_samples(mission)
    speed = np.linalg.norm(window.p_d[:, 1], axis=1)
    lines.append(
        f"  peak speed  {speed.max():.3g} m/s, peak acceleration {np.linalg.norm(window.p_d[:, 2], axis=1).max():.3g} m/s^2, peak yaw rate {np.abs(window.psi_d[:, 1]).max():.3g} rad/s"
    )
    if mission.obstacles:
        lines.append("  obstacles")
        for k, obstacle in enumerate(mission.obstacles):
            d = np.asarray(obstacle.distance(window.p))
            j = int(np.argmin(d))
            verdict = (
                "goes through it"
                if d[j] < 0
                else ("enters its safe zone" if d[j] <= obstacle.d_star else "stays clear")
            )
            lines.append(
                f"    [{k}] {obstacle.describe()}; the reference {verdict} (closest {d[j]:.3g} m at t = {window.t[j]:.2f} s)"
            )
    else:
        lines.append("  obstacles   none")
    if mission.disturbance.pieces:
        lines.append("  disturbance")
        for piece in mission.disturbance.pieces:
            end = getattr(piece, "end", math.inf)
            until = "forever" if math.isinf(end) else f"{end:.4g} s"
            lines.append(
                f"    {type(piece).__name__:<13} on {piece.body:<4} force {_v(piece.force)} N from {piece.start:.4g} s until {until}"
            )
    else:
        lines.append("  disturbance none")
    if mission.wind is not None:
        w = mission.wind
        lines.append(
            f"  wind        mean {_v(w.mean_wind)} m/s, Dryden sigma [u, v, w] {_v(w.sigma)} m/s, "
            f"scale lengths {_v(w.scale_lengths)} m, airspeed {w.airspeed:.3g} m/s"
        )
    return lines


def _v(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.round(np.asarray(v, dtype=float), 9) + 0.0) + "]"
