"""Flight reports like the thesis's figures, from a `fly` result or from an MCAP recording.

`FlightData` is what every figure reads: the series of one flight (states in both perspectives,
reference, commanded and applied inputs, controller step times) and its mission record (name,
controller, tracks, obstacles, actuator limits). It is built from a `bridge.flight.FlightResult`
(`from_result`) or from the telemetry of a recording (`from_mcap`, the topic table's state/uav,
state/load, reference, setpoint/actuators, controller/stats, mission and status), so that
`tiltrotor fly --plot` and `tiltrotor report` draw with the same code.

`write_report(data, out_dir)` writes (PNG, metres, seconds, radians, newtons on the axes):
- trajectory_3d.png: 3-D path of the UAV's point B and of the load, the reference, the obstacles
  and their safe zones (radius + d*), with a top view beside it;
- regulated.png: x, y, z, psi of the tracked point (load or B) against the reference;
- errors.png: the tracking errors of those four;
- remaining_dof.png: the other degrees of freedom: roll and pitch of the aircraft, the tilt angles
  alpha_R, alpha_L, the rope angles gamma_1, gamma_2, the load's roll and pitch, the rope tension,
  the load's swing (rope angle from the vertical) and its rate;
- inputs.png: f_R, f_L, tau_alpha_R, tau_alpha_L commanded and applied, with the actuator limits;
- overview.png: regulated variables, errors and inputs on one page (the `fly --plot` figure);
- metrics.md: the metrics table of `fly` (MSE, IADU, step times, limit violations, saturated
  steps, solver failures, controller errors, outcome, the tube MPCs' containment), the load's swing, position error and rope tension range
  (`controllers.load_metrics`), plus the minimum clearance of B and of the load to each obstacle.
The metrics are recomputed from the series with `controllers.metrics` (the same functions `fly`
uses), so a recording of a `fly` reproduces its summary.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from controllers.base import Status
from controllers.load_metrics import load_summary, swing
from controllers.metrics import REGULATED_NAMES, iadu, limit_summary, mse, timing, tube_summary
from plant.coordinates import INPUT_NAMES, LOAD, UAV
from plant.rotations import wrap_angle

UNITS = {"x": "m", "y": "m", "z": "m", "psi": "rad", "f_R": "N", "f_L": "N", "tau_alpha_R": "N m", "tau_alpha_L": "N m"}
REMAINING = (
    ("uav", "phi", "roll phi of the aircraft"),
    ("uav", "theta", "pitch theta of the aircraft"),
    ("uav", "alpha_R", "tilt alpha_R"),
    ("uav", "alpha_L", "tilt alpha_L"),
    ("uav", "gamma_1", "rope angle gamma_1"),
    ("uav", "gamma_2", "rope angle gamma_2"),
    ("load", "phi_L", "roll phi_L of the load"),
    ("load", "theta_L", "pitch theta_L of the load"),
)
FIGURES = ("trajectory_3d.png", "regulated.png", "errors.png", "remaining_dof.png", "inputs.png", "overview.png")


@dataclasses.dataclass
class FlightData:
    """One flight's series (rows = control steps at times t [s]) and its mission record.

    x_uav, x_load: (n, 20) states (A.11), (A.31); ref_p (n, 3) [m], ref_psi (n,) [rad] of the tracked
    point; u_cmd, u (n, 4): commanded and applied inputs; step_time_s (n,) of the controller (NaN
    where unknown); rope_tension (n,) [N]; mission: a tiltrotor.Mission record (dict); outcome,
    outcome_detail: how the flight ended ("" if unknown); status (n,): the controller's
    `controllers.base.Status` of each step (None where unknown); errors (n,) bool: the controller raised.
    """

    t: np.ndarray
    x_uav: np.ndarray
    x_load: np.ndarray
    ref_p: np.ndarray
    ref_psi: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    step_time_s: np.ndarray
    rope_tension: np.ndarray
    mission: dict
    outcome: str = ""
    outcome_detail: str = ""
    status: list = dataclasses.field(default_factory=list)
    errors: np.ndarray | None = None
    solver_failures: int = 0
    source: str = ""
    modes: list = dataclasses.field(default_factory=list)  # plant contact mode per step (carried, tethered, slack)
    saturated: np.ndarray | None = None  # (n, 4) bool: Diagnostics.saturated of each step (None if unknown)
    raw_limit_violation: list = dataclasses.field(default_factory=list)  # per step, None where unknown
    in_tube: list = dataclasses.field(default_factory=list)  # tube MPCs' outer steps (None elsewhere)
    tube_in_first_section: list = dataclasses.field(default_factory=list)
    tube_disturbance_in_W: list = dataclasses.field(default_factory=list)

    @property
    def tracks(self) -> str:
        return self.mission.get("tracks", "load")

    @property
    def controller(self) -> str:
        return self.mission.get("controller", "?")

    def tracked(self) -> np.ndarray:
        """(n, 4): x, y, z, psi of the tracked point."""
        if self.tracks == "load":
            return np.column_stack([self.x_load[:, LOAD.qs("x_L", "y_L", "z_L")], self.x_load[:, LOAD.q("psi_L")]])
        return np.column_stack([self.x_uav[:, UAV.qs("x", "y", "z")], self.x_uav[:, UAV.q("psi")]])

    def reference(self) -> np.ndarray:
        return np.column_stack([self.ref_p, self.ref_psi])

    def errors_tracked(self) -> np.ndarray:
        err = self.tracked() - self.reference()
        err[:, 3] = wrap_angle(err[:, 3])
        return err

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_result(cls, result) -> FlightData:
        """From a `bridge.flight.FlightResult`."""
        from bridge.telemetry.messages import mission_record

        a = result.log.arrays()
        n = len(result.log.t)
        record = mission_record(result.mission, result.vehicle, result.controller, result.seed, 0.012)
        empty = np.zeros((0, 4))
        return cls(
            t=a["t"],
            x_uav=a["x_uav"].reshape(n, -1),
            x_load=a["x_load"].reshape(n, -1),
            ref_p=a["ref_p"].reshape(n, 3),
            ref_psi=a["ref_psi"],
            u_cmd=a["u_cmd"].reshape(n, 4) if n else empty,
            u=a["u"].reshape(n, 4) if n else empty,
            step_time_s=a["step_time_s"],
            rope_tension=a["rope_tension"],
            mission=record,
            outcome=result.outcome.value,
            outcome_detail=result.summary["outcome_detail"],
            status=list(result.log.status),
            errors=np.array([s is Status.ERROR for s in result.log.status], dtype=bool),
            solver_failures=int(result.summary["solver_failures"]),
            source=str(result.mission.source),
            modes=list(result.log.mode),
            saturated=np.array(result.log.saturated, dtype=bool).reshape(n, 4),
            raw_limit_violation=list(result.log.raw_limit_violation),
            in_tube=[None if c is None else c.in_reachable_set for c in result.log.tube_check],
            tube_in_first_section=[None if c is None else c.in_first_section for c in result.log.tube_check],
            tube_disturbance_in_W=[None if c is None else c.disturbance_in_W for c in result.log.tube_check],
        )

    @classmethod
    def from_mcap(cls, path: str | Path, vehicle: str | None = None) -> FlightData:
        """From a recording (ValueError naming the file when the telemetry of a flight is missing)."""
        from bridge.telemetry.mcap_io import open_messages
        from bridge.telemetry.topics import topic_for_key, vehicle_of_key

        records = open_messages(path)
        vehicles = sorted({vehicle_of_key(r.key) for r in records if topic_for_key(r.key)} - {None})
        if not vehicles:
            raise ValueError(f"{path}: no tiltrotor telemetry in this recording")
        if vehicle is None:
            vehicle = vehicles[0]
        elif vehicle not in vehicles:
            raise ValueError(f"{path}: no vehicle {vehicle!r}; the recording has {', '.join(vehicles)}")
        by_topic: dict[str, list[dict]] = {}
        for r in records:
            row = topic_for_key(r.key)
            if row is not None and vehicle_of_key(r.key) == vehicle:
                by_topic.setdefault(row.name, []).append(r.json())
        for needed in ("state_uav", "state_load", "reference", "setpoint"):
            if not by_topic.get(needed):
                raise ValueError(
                    f"{path}: vehicle {vehicle!r} has no {needed} messages; a report needs "
                    "state/uav, state/load, reference and setpoint/actuators"
                )
        uav = _by_time(by_topic["state_uav"])
        t = np.array(sorted(uav))
        load = _by_time(by_topic["state_load"])
        ref = _by_time(by_topic["reference"])
        sp = _by_time(by_topic["setpoint"])
        stats = _by_time(by_topic.get("stats", []))
        t = np.array([k for k in t if k in load and k in ref and k in sp])
        mission = by_topic.get("mission", [{}])[0]
        mission.setdefault("name", vehicle)
        mission.setdefault("tracks", ref[t[0]]["tracks"] if len(t) else "load")
        mission.setdefault("obstacles", [])
        mission.setdefault("controller", stats[t[0]]["controller"] if len(t) and t[0] in stats else "?")
        outcome, detail = "", ""
        for log in by_topic.get("status", []):
            text = log.get("message", "")
            if text.startswith("flight ended: "):
                rest = text[len("flight ended: ") :]
                outcome, _, detail = rest.partition(" (")
                detail = detail.rstrip(")")
        nan = float("nan")
        return cls(
            t=t,
            x_uav=np.array([[*uav[k]["q"].values(), *uav[k]["q_dot"].values()] for k in t], dtype=float).reshape(
                len(t), -1
            ),
            x_load=np.array([[*load[k]["q"].values(), *load[k]["q_dot"].values()] for k in t], dtype=float).reshape(
                len(t), -1
            ),
            ref_p=np.array([ref[k]["position"] for k in t], dtype=float).reshape(len(t), 3),
            ref_psi=np.array([ref[k]["psi"] for k in t], dtype=float),
            u_cmd=np.array([[sp[k]["commanded"][n] for n in INPUT_NAMES] for k in t], dtype=float).reshape(len(t), 4),
            u=np.array([[sp[k]["applied"][n] for n in INPUT_NAMES] for k in t], dtype=float).reshape(len(t), 4),
            step_time_s=np.array([stats[k]["step_time_ms"] * 1e-3 if k in stats else nan for k in t]),
            rope_tension=np.array([uav[k]["rope_tension"] for k in t], dtype=float),
            mission=mission,
            outcome=outcome,
            outcome_detail=detail,
            status=[_status(stats[k].get("status")) if k in stats else None for k in t],
            errors=np.array([bool(stats[k].get("error")) if k in stats else False for k in t]),
            solver_failures=max((s.get("solver_failures", 0) for s in stats.values()), default=0),
            source=str(path),
            modes=[uav[k].get("mode", "") for k in t],
            saturated=np.array(
                [stats[k].get("saturated", [False] * 4) if k in stats else [False] * 4 for k in t], dtype=bool
            ).reshape(len(t), 4)
            if stats
            else None,
            raw_limit_violation=[stats[k].get("raw_limit_violation") if k in stats else None for k in t],
            in_tube=[stats[k].get("in_tube") if k in stats else None for k in t],
            tube_in_first_section=[stats[k].get("tube_in_first_section") if k in stats else None for k in t],
            tube_disturbance_in_W=[stats[k].get("tube_disturbance_in_W") if k in stats else None for k in t],
        )


def _status(value) -> Status | None:
    """The `Status` of a tiltrotor.ControllerStats `status` (None for a value it does not name)."""
    try:
        return Status(value)
    except ValueError:
        return None


def _by_time(messages: list[dict]) -> dict[float, dict]:
    """{t: message}; t rounded to the microsecond so the topics of one step meet."""
    return {round(float(m["t"]), 6): m for m in messages}


# ---------------------------------------------------------------------------- metrics
def metrics(data: FlightData) -> dict:
    """The metrics of `fly`'s summary recomputed from the series, plus obstacle clearances."""
    n = len(data.t)
    lo, hi = np.asarray(data.mission.get("u_min", [-np.inf] * 4)), np.asarray(data.mission.get("u_max", [np.inf] * 4))
    saturated = data.saturated if data.saturated is not None else np.zeros((n, 4), dtype=bool)
    raw = data.raw_limit_violation if len(data.raw_limit_violation) == n else [None] * n
    limits = limit_summary(data.u_cmd, saturated, raw, lo, hi)
    if data.saturated is None:  # a recording without controller stats: saturation unknown
        limits["saturated_steps"], limits["saturated_steps_by_input"] = None, None
    steps = data.step_time_s[np.isfinite(data.step_time_s)]
    clearances = []
    for k, obstacle in enumerate(obstacles_of(data.mission)):
        d_B = obstacle.distance(data.x_uav[:, UAV.qs("x", "y", "z")]) if n else np.array([np.nan])
        d_L = obstacle.distance(data.x_load[:, LOAD.qs("x_L", "y_L", "z_L")]) if n else np.array([np.nan])
        clearances.append(
            {
                "obstacle": k,
                "describe": obstacle.describe(),
                "d_star": float(obstacle.d_star),
                "min_distance_uav_m": float(np.min(d_B)),
                "min_distance_load_m": float(np.min(d_L)),
            }
        )
    return {
        "mission": data.mission.get("name", ""),
        "controller": data.controller,
        "seed": data.mission.get("seed"),
        "outcome": data.outcome or "unknown",
        "outcome_detail": data.outcome_detail,
        "duration_s": min(
            float(data.t[-1] + data.mission.get("period_s", 0.012)),
            float(data.mission.get("duration_s", math.inf)),
        )
        if n
        else 0.0,
        "steps": n,
        "mse": mse(data.tracked(), data.reference()) if n else {},
        "iadu": iadu(data.u) if n else {},
        "step_time_ms": timing(steps),
        **limits,
        **tube_summary(data.in_tube, data.tube_in_first_section, data.tube_disturbance_in_W),
        "solver_failures": int(data.solver_failures),
        "controller_errors": int(np.sum(data.errors)) if data.errors is not None else 0,
        "clearances": clearances,
        **load_summary(
            data.x_uav,
            data.x_load,
            data.modes,
            data.rope_tension,
            data.ref_p,
            data.tracks,
            float(data.mission.get("rope_length_m", 1.0)),
            float(data.mission.get("control_period_s", 0.012)),
        ),
    }


def metrics_markdown(data: FlightData, m: dict | None = None) -> str:
    """The metrics table as Markdown."""
    m = m or metrics(data)
    who = "load" if data.tracks == "load" else "UAV point B"
    lines = [
        f"# Flight report: {m['mission']}",
        "",
        f"controller `{m['controller']}`, seed {m['seed']}, outcome **{m['outcome']}**"
        + (f" ({m['outcome_detail']})" if m["outcome_detail"] else "")
        + f", {m['duration_s']:.2f} s simulated, {m['steps']} control steps; source `{data.source}`",
        "",
        f"| metric | {' | '.join(REGULATED_NAMES)} |",
        "|---|" + "---|" * 4,
        f"| MSE of the {who} (m², rad²) | "
        + " | ".join(f"{m['mse'].get(k, float('nan')):.3e}" for k in REGULATED_NAMES)
        + " |",
        "",
        f"| metric | {' | '.join(INPUT_NAMES)} |",
        "|---|" + "---|" * 4,
        "| IADU (N, N m) | " + " | ".join(f"{m['iadu'].get(k, float('nan')):.4g}" for k in INPUT_NAMES) + " |",
        "",
        "| controller step time | mean | p50 | p99 | max |",
        "|---|---|---|---|---|",
        "| ms | " + " | ".join(f"{m['step_time_ms'][k]:.3f}" for k in ("mean", "p50", "p99", "max")) + " |",
        "",
        "| count | value |",
        "|---|---|",
        f"| input limit violations (steps whose request left the limits) | {m['input_limit_violations']} |",
        f"| saturated steps (an actuator at its limit) | {_fmt(m['saturated_steps'], 'd')} |",
        f"| solver failures | {m['solver_failures']} |",
        f"| controller errors | {m['controller_errors']} |",
    ]
    if m.get("tube_containment") is not None:
        lines += [
            f"| tube containment (outer steps with the mismatch in its reachable set) | {m['tube_containment']:.3f} |",
            f"| mismatch in W (the cross-section the tightening assumed) | "
            f"{_fmt(m.get('tube_first_section_containment'), '.3f')} |",
            f"| one-step disturbance in W | {_fmt(m.get('tube_disturbance_in_W'), '.3f')} |",
        ]
    lines += _load_lines(m)
    if m["clearances"]:
        lines += [
            "",
            "| obstacle | safe distance d* [m] | min distance of B [m] | min distance of the load [m] |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {c['obstacle']}: {c['describe']} | {c['d_star']:g} | {c['min_distance_uav_m']:.3f} | "
            f"{c['min_distance_load_m']:.3f} |"
            for c in m["clearances"]
        ]
    return "\n".join(lines) + "\n"


def _fmt(value, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _load_lines(m: dict) -> list[str]:
    """The load's table: swing (rope from the vertical, while carried), position error, rope tension."""
    swing, error, rope = m["load_swing"], m["load_position_error_m"], m["rope_tension"]
    return [
        "",
        "| the load | RMS | max |",
        "|---|---|---|",
        f"| swing: rope angle from the vertical [rad] ({swing['steps']} carried steps) | "
        f"{_fmt(swing['rms_rad'], '.4f')} | {_fmt(swing['max_rad'], '.4f')} |",
        f"| swing rate [rad/s] | {_fmt(swing['rms_rate_rad_s'], '.4f')} | {_fmt(swing['max_rate_rad_s'], '.4f')} |",
        f"| position error of the load [m] (reference: {error['reference']}) | {_fmt(error['rms'], '.4f')} | "
        f"{_fmt(error['max'], '.4f')} |",
        "",
        "| rope | value |",
        "|---|---|",
        f"| tension range [N] | {_fmt(rope['min_n'], '.3f')} .. {_fmt(rope['max_n'], '.3f')} |",
        f"| slack events (taut -> slack) | {rope['slack_events']} |",
        f"| time slack [s] | {rope['slack_time_s']:.3f} |",
    ]


def obstacles_of(mission: dict) -> list:
    """`missions.obstacles` objects of a tiltrotor.Mission record (null z limits are unbounded)."""
    from missions.obstacles import Cylinder, Prism, Sphere

    out = []
    for o in mission.get("obstacles", []):
        z_min = -math.inf if o.get("z_min") is None else float(o["z_min"])
        z_max = math.inf if o.get("z_max") is None else float(o["z_max"])
        if o["kind"] == "sphere":
            out.append(Sphere(np.asarray(o["centre"], dtype=float), float(o["radius"]), float(o["d_star"])))
        elif o["kind"] == "cylinder":
            out.append(
                Cylinder(np.asarray(o["centre_xy"], dtype=float), float(o["radius"]), z_min, z_max, float(o["d_star"]))
            )
        else:
            out.append(Prism(np.asarray(o["vertices_xy"], dtype=float), z_min, z_max, float(o["d_star"])))
    return out


# ---------------------------------------------------------------------------- figures
def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _title(data: FlightData, what: str) -> str:
    outcome = f", {data.outcome}" if data.outcome else ""
    return f"{data.mission.get('name', '')}: {what} ({data.controller}, seed {data.mission.get('seed', '?')}{outcome})"


def _who(data: FlightData) -> str:
    return "load" if data.tracks == "load" else "UAV (B)"


def _regulated_panels(data: FlightData, axes) -> None:
    actual, ref = data.tracked(), data.reference()
    for i, name in enumerate(REGULATED_NAMES):
        ax = axes[i]
        ax.plot(data.t, actual[:, i], label=_who(data))
        ax.plot(data.t, ref[:, i], "--", label="reference")
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)


def _error_panels(data: FlightData, axes) -> None:
    err = data.errors_tracked()
    for i, name in enumerate(REGULATED_NAMES):
        ax = axes[i]
        ax.plot(data.t, err[:, i], color="tab:red", label=f"{name} - {name}_ref")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(f"error in {name} [{UNITS[name]}]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)


def _input_panels(data: FlightData, axes, commanded: bool = True) -> None:
    """Inputs with their limits. The view zooms on the inputs; a limit outside it is named in the legend."""
    lo, hi = data.mission.get("u_min"), data.mission.get("u_max")
    for i, name in enumerate(INPUT_NAMES):
        ax = axes[i]
        series = [data.u[:, i]]
        if commanded:
            ax.plot(data.t, data.u_cmd[:, i], color="tab:gray", lw=0.8, label="commanded")
            series.append(data.u_cmd[:, i])
        ax.plot(data.t, data.u[:, i], label="applied")
        values = np.concatenate(series)
        values = values[np.isfinite(values)]
        if lo is not None and values.size:
            v_lo, v_hi = float(values.min()), float(values.max())
            pad = max(0.15 * (v_hi - v_lo), 0.02 * (hi[i] - lo[i]))
            view = (max(v_lo - pad, lo[i] - pad), min(v_hi + pad, hi[i] + pad))
            shown = [v for v in (lo[i], hi[i]) if view[0] <= v <= view[1]]
            for k, v in enumerate(shown):
                ax.axhline(v, color="k", lw=0.9, ls=":", label="limit" if k == 0 else None)
            hidden = [f"{v:g}" for v in (lo[i], hi[i]) if v not in shown]
            if hidden:
                ax.plot(
                    [],
                    [],
                    " ",
                    label=f"limits [{lo[i]:g}, {hi[i]:g}] {UNITS[name]}"
                    + (" (outside the view)" if len(hidden) == 2 else ""),
                )
            ax.set_ylim(*view)
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.set_xlabel("t [s]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)


def overview_figure(data: FlightData, path: str | Path, dpi: int = 90) -> Path:
    """3 x 4 panels: regulated variables and reference, errors, inputs with limits (`fly --plot`)."""
    fig = _figure((16, 9))
    axes = fig.subplots(3, 4, sharex=True)
    _regulated_panels(data, axes[0])
    _error_panels(data, axes[1])
    _input_panels(data, axes[2], commanded=False)
    fig.suptitle(_title(data, "tracking and inputs"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def regulated_figure(data: FlightData, path, dpi: int = 100) -> Path:
    fig = _figure((12, 7))
    axes = fig.subplots(2, 2, sharex=True).ravel()
    _regulated_panels(data, axes)
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(data, f"regulated variables of the {_who(data)} and the reference"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def errors_figure(data: FlightData, path, dpi: int = 100) -> Path:
    fig = _figure((12, 7))
    axes = fig.subplots(2, 2, sharex=True).ravel()
    _error_panels(data, axes)
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(data, "tracking errors"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def inputs_figure(data: FlightData, path, dpi: int = 100) -> Path:
    fig = _figure((12, 7))
    axes = fig.subplots(2, 2, sharex=True).ravel()
    _input_panels(data, axes)
    fig.suptitle(_title(data, "inputs and actuator limits"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def remaining_figure(data: FlightData, path, dpi: int = 100) -> Path:
    """The degrees of freedom that are not regulated: attitude, tilts, rope angles, load attitude, tension."""
    fig = _figure((13, 12))
    axes = fig.subplots(6, 2, sharex=True).ravel()
    for ax, (which, name, label) in zip(axes, REMAINING, strict=False):
        x = data.x_uav[:, UAV.q(name)] if which == "uav" else data.x_load[:, LOAD.q(name)]
        ax.plot(data.t, x, label=label)
        ax.set_ylabel(f"{name} [rad]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    ax = axes[len(REMAINING)]
    ax.plot(data.t, data.rope_tension, color="tab:brown", label="rope tension")
    ax.set_ylabel("T [N]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax = axes[len(REMAINING) + 1]
    ax.plot(data.t, data.x_uav[:, UAV.q("psi")], label="yaw psi of the aircraft")
    ax.plot(data.t, data.x_load[:, LOAD.q("psi_L")], "--", label="yaw psi_L of the load")
    ax.set_ylabel("yaw [rad]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    theta_s, rate = swing(data.x_uav, data.x_load) if len(data.t) else (np.zeros(0), np.zeros(0))
    carried = np.array([m == "carried" for m in data.modes], dtype=bool)
    if len(carried) != len(data.t):
        carried = np.ones(len(data.t), dtype=bool)
    for ax, values, label, unit in (
        (axes[len(REMAINING) + 2], theta_s, "swing: rope angle from the vertical theta_s", "rad"),
        (axes[len(REMAINING) + 3], rate, "swing rate |d r_hat / dt|", "rad/s"),
    ):
        ax.plot(data.t, np.where(carried, values, np.nan), color="tab:purple", label=label + " (load carried)")
        ax.set_ylabel(f"[{unit}]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(data, "remaining degrees of freedom"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def trajectory_figure(data: FlightData, path, dpi: int = 110) -> Path:
    """3-D path of B and of the load with the reference, obstacles and safe zones; top view beside."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon

    from missions.obstacles import Cylinder, Sphere
    from missions.plot import OBSTACLE_COLOUR, SAFE_COLOUR, _offset_polygon, draw_world

    B = data.x_uav[:, UAV.qs("x", "y", "z")]
    L = data.x_load[:, LOAD.qs("x_L", "y_L", "z_L")]
    obstacles = obstacles_of(data.mission)
    lo, hi = _bounds(np.vstack([B, L, data.ref_p]), obstacles)
    fig = _figure((16, 9))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.4, 1.0))
    ax = fig.add_subplot(grid[:, 0], projection="3d")
    ax.plot(*data.ref_p.T, color="tab:green", lw=1.5, ls="--", label=f"reference ({_who(data)})")
    ax.plot(*B.T, color="tab:blue", lw=1.5, label="UAV point B")
    ax.plot(*L.T, color="tab:brown", lw=1.5, label="load")
    for k in np.linspace(0, len(B) - 1, 12).astype(int) if len(B) else []:
        ax.plot(*np.vstack([B[k], L[k]]).T, color="0.4", lw=0.6)
    if len(B):
        ax.scatter(*B[0], color="tab:green", marker="o", s=40, depthshade=False, label="start")
        ax.scatter(*B[-1], color="tab:red", marker="s", s=40, depthshade=False, label="end")
    obstacle_handles = draw_world(ax, obstacles, lo, hi, zoom=0.85)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.4", lw=0.6, label="rope (every 1/12 of the flight)"))
    ax.legend(handles=handles + obstacle_handles, loc="upper left", fontsize=8)
    top = fig.add_subplot(grid[0, 1])
    for o in obstacles:
        if isinstance(o, Sphere):
            top.add_patch(Circle(o.centre[:2], o.radius + o.d_star, color=SAFE_COLOUR, alpha=0.25))
            top.add_patch(Circle(o.centre[:2], o.radius, color=OBSTACLE_COLOUR, alpha=0.6))
        elif isinstance(o, Cylinder):
            top.add_patch(Circle(o.centre_xy, o.radius + o.d_star, color=SAFE_COLOUR, alpha=0.25))
            top.add_patch(Circle(o.centre_xy, o.radius, color=OBSTACLE_COLOUR, alpha=0.6))
        else:
            top.add_patch(Polygon(_offset_polygon(o.vertices_xy, o.d_star), color=SAFE_COLOUR, alpha=0.25))
            top.add_patch(Polygon(o.vertices_xy, color=OBSTACLE_COLOUR, alpha=0.6))
    top.plot(data.ref_p[:, 0], data.ref_p[:, 1], color="tab:green", ls="--", label="reference")
    top.plot(B[:, 0], B[:, 1], color="tab:blue", label="UAV point B")
    top.plot(L[:, 0], L[:, 1], color="tab:brown", label="load")
    top.set_xlim(lo[0], hi[0])
    top.set_ylim(lo[1], hi[1])
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("x (east) [m]")
    top.set_ylabel("y (north) [m]")
    top.set_title("top view (obstacles at full extent)", fontsize=9)
    top.legend(loc="best", fontsize=8)
    top.grid(True, alpha=0.3)
    side = fig.add_subplot(grid[1, 1])
    for o in obstacles:
        if isinstance(o, Sphere):
            side.add_patch(Circle(o.centre[[0, 2]], o.radius + o.d_star, color=SAFE_COLOUR, alpha=0.25))
            side.add_patch(Circle(o.centre[[0, 2]], o.radius, color=OBSTACLE_COLOUR, alpha=0.6))
        else:
            xs = (
                [o.centre_xy[0] - o.radius, o.centre_xy[0] + o.radius]
                if isinstance(o, Cylinder)
                else [float(o.vertices_xy[:, 0].min()), float(o.vertices_xy[:, 0].max())]
            )
            z0 = o.z_min if math.isfinite(o.z_min) else lo[2]
            z1 = o.z_max if math.isfinite(o.z_max) else hi[2]
            d = o.d_star
            side.add_patch(
                Polygon(
                    [(xs[0] - d, z0), (xs[1] + d, z0), (xs[1] + d, z1 + d), (xs[0] - d, z1 + d)],
                    color=SAFE_COLOUR,
                    alpha=0.25,
                )
            )
            side.add_patch(
                Polygon([(xs[0], z0), (xs[1], z0), (xs[1], z1), (xs[0], z1)], color=OBSTACLE_COLOUR, alpha=0.6)
            )
    side.plot(data.ref_p[:, 0], data.ref_p[:, 2], color="tab:green", ls="--", label="reference")
    side.plot(B[:, 0], B[:, 2], color="tab:blue", label="UAV point B")
    side.plot(L[:, 0], L[:, 2], color="tab:brown", label="load")
    side.axhline(0.0, color="k", lw=0.8)
    side.set_xlim(lo[0], hi[0])
    side.set_ylim(lo[2], hi[2])
    side.set_aspect("equal", adjustable="box")
    side.set_xlabel("x (east) [m]")
    side.set_ylabel("z (up) [m]")
    side.set_title("side view (ground at z = 0)", fontsize=9)
    side.legend(loc="best", fontsize=8)
    side.grid(True, alpha=0.3)
    fig.suptitle(_title(data, "trajectory of the UAV and the load"))
    fig.savefig(path, dpi=dpi)
    return Path(path)


def _bounds(points: np.ndarray, obstacles: list) -> tuple[np.ndarray, np.ndarray]:
    from types import SimpleNamespace

    from missions.plot import _bounds as mission_bounds

    return mission_bounds(points, SimpleNamespace(obstacles=obstacles))


def write_report(data: FlightData, out_dir: str | Path) -> dict[str, Path]:
    """Every figure and metrics.md in out_dir (created); {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "trajectory_3d.png": trajectory_figure(data, out / "trajectory_3d.png"),
        "regulated.png": regulated_figure(data, out / "regulated.png"),
        "errors.png": errors_figure(data, out / "errors.png"),
        "remaining_dof.png": remaining_figure(data, out / "remaining_dof.png"),
        "inputs.png": inputs_figure(data, out / "inputs.png"),
        "overview.png": overview_figure(data, out / "overview.png"),
    }
    md = out / "metrics.md"
    md.write_text(metrics_markdown(data))
    paths["metrics.md"] = md
    return paths
