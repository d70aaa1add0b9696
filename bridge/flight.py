"""The in-process lockstep flight: mission -> simulator -> controller, one period at a time.

    state = simulator.reset(...);  controller.reset(measure(state), reference)
    repeat: command = controller.update(t, measure(state), reference); controller.prepare()
            state = simulator.step(command.u)

Deterministic for a given seed (the one `numpy.random.Generator` of the run draws the measurement
noise; a child generator spawned from it draws the mission's turbulence, so the wind of a flight is
fixed by its seed too).

A `PlantVariation` makes the flown plant differ from the mission's vehicle (rope length, mass and
inertia scales: the campaign perturbations of `bridge.campaign.perturb`); the controller is always
built for the mission's vehicle, as a real controller is designed for the nominal model.

A controller that raises does not end the flight: the previous command is held, the error is
logged and counted. The run ends when the mission's duration is reached (COMPLETED), when the
plant reports an outcome (ground impact, NaN, state bound) or when the wall-clock limit passes
(TIMEOUT). Obstacles are solid: the simulator ends the run with COLLISION when a ball of the
vehicle's body or the load touches one (`plant.collision`; the decision in docs/obstacles.md).

An `observer` (`FlightObserver`, e.g. `bridge.telemetry.fly_telemetry.FlightTelemetry`) sees the flight
start, every control step (the state at t, the command for [t, t + T_s) and the step's
`controllers.base.Diagnostics`, before the plant steps) and the result; its time is not counted in
the controller's step time. A step where the controller raised has diagnostics with
`Status.ERROR` and the exception as detail (and no command).

A failing observer never ends a flight either: each call (flight_started, control_step,
flight_ended) and each `progress` / `on_step` call that raises is counted and the first is logged
with its traceback (`ObserverGuard`); the flight goes on with the same commands, so its summary is
the one it has without the observer. The summary's `telemetry_errors` is that count plus the
failures the observer absorbed itself (its `errors`, e.g. `FlightTelemetry.errors`: messages the
publisher or a sink could not write), counted after `flight_ended` (the recording's close included).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from bridge.failures import FailureLog
from bridge.heap import frozen_startup_objects
from controllers.base import Controller, Diagnostics, Status
from controllers.load_metrics import load_summary
from controllers.metrics import DiagnosticsRecord, iadu, mse, timing
from controllers.registry import make_controller
from plant.collision import body_points, clearances, rotations_zyx
from plant.coordinates import LOAD, UAV, Perspective
from plant.outcome import RunOutcome
from plant.sensors import measure
from plant.simulator import PlantCode, Simulator, State
from plant.vehicle import BodyGeometry, MassScales, Vehicle, load_vehicle

LOG = logging.getLogger(__name__)


@dataclasses.dataclass
class FlightLog:
    """Everything recorded at each control period (rows), SI units."""

    t: list = dataclasses.field(default_factory=list)
    x_uav: list = dataclasses.field(default_factory=list)
    x_load: list = dataclasses.field(default_factory=list)
    u_cmd: list = dataclasses.field(default_factory=list)
    u: list = dataclasses.field(default_factory=list)
    ref_p: list = dataclasses.field(default_factory=list)
    ref_psi: list = dataclasses.field(default_factory=list)
    rope_length: list = dataclasses.field(default_factory=list)
    rope_tension: list = dataclasses.field(default_factory=list)
    mode: list = dataclasses.field(default_factory=list)
    step_time_s: list = dataclasses.field(default_factory=list)  # update + prepare [s]
    feedback_time_s: list = dataclasses.field(default_factory=list)  # update alone: measurement -> command [s]
    plant_time_s: list = dataclasses.field(default_factory=list)
    status: list = dataclasses.field(default_factory=list)  # controllers.base.Status of each step
    detail: list = dataclasses.field(default_factory=list)  # its detail text ("" when none)
    saturated: list = dataclasses.field(default_factory=list)  # Diagnostics.saturated (4 bools) of each step
    raw_limit_violation: list = dataclasses.field(default_factory=list)  # Diagnostics.raw_limit_violation (None: none)
    tube_check: list = dataclasses.field(default_factory=list)  # Diagnostics.tube_check (None between outer steps)

    def arrays(self) -> dict[str, np.ndarray]:
        """The numeric columns as numpy arrays."""
        objects = ("mode", "status", "detail", "raw_limit_violation", "tube_check")
        return {k: np.asarray(getattr(self, k)) for k in (f.name for f in dataclasses.fields(self)) if k not in objects}


class FlightObserver(Protocol):
    """What `fly` tells an observer (telemetry publishers, recorders)."""

    def flight_started(self, mission, vehicle: Vehicle, controller: Controller, seed: int, state: State) -> None: ...

    def control_step(self, t: float, state: State, command, u_cmd: np.ndarray, diagnostics: Diagnostics) -> None:
        """command: the controller's `Command` (None when it raised and u_cmd is the held one);
        diagnostics: the command's, or Status.ERROR with the exception as detail when it raised."""

    def flight_ended(self, result: FlightResult) -> None: ...


class ObserverGuard:
    """Calls an observer and the flight's callbacks so that none of them can end the flight: what
    they raise is counted and the first is logged with its traceback (`bridge.failures.FailureLog`).

    `errors`: the calls that raised plus the observer's own count of what it absorbed (its `errors`
    attribute, when it has one) [count].
    """

    def __init__(self, observer: FlightObserver | None):
        self.observer = observer
        self.failures = FailureLog(LOG, "a flight observer")

    def call(self, what: str, function: Callable | None, *args) -> None:
        """function(*args), unless None; `what` names it in the log."""
        if function is None:
            return
        try:
            function(*args)
        except Exception as exc:  # noqa: BLE001 - an observer never ends a flight
            self.failures.record(exc, f"in {what}")

    def notify(self, method: str, *args) -> None:
        """observer.method(*args) (nothing without an observer)."""
        if self.observer is not None:
            self.call(method, getattr(self.observer, method, None), *args)

    @property
    def errors(self) -> int:
        own = 0
        if self.observer is not None:
            try:
                own = int(getattr(self.observer, "errors", 0) or 0)
            except Exception:  # noqa: BLE001 - a broken counter counts as one failure
                own = 1
        return self.failures.count + own


@dataclasses.dataclass(frozen=True)
class FlightResult:
    """The outcome, the log and the summary of a flight."""

    mission: object
    controller: str
    seed: int
    outcome: RunOutcome
    detail: str
    log: FlightLog
    summary: dict
    vehicle: Vehicle


def mission_vehicle(mission) -> Vehicle:
    """The mission's vehicle, with its rope length override applied."""
    vehicle = load_vehicle(mission.vehicle)
    if mission.rope_length is not None:
        vehicle = vehicle.with_rope_length(mission.rope_length)
    return vehicle


@dataclasses.dataclass(frozen=True)
class PlantVariation:
    """How the flown plant differs from the mission's vehicle: rope length l [m] (None: the mission's)
    and mass scales; the controller keeps the mission's vehicle."""

    rope_length: float | None = None
    mass_scales: MassScales = MassScales()


WIND_MARGIN_S = 1.0  # the wind is realised this long past the mission's end (then held) [s]


def wind_generator(seed: int) -> np.random.Generator:
    """The generator of a flight's wind: the first child spawned from the flight's generator
    `default_rng(seed)` (spawning leaves the parent's stream, the measurement noise, untouched)."""
    return np.random.default_rng(seed).spawn(1)[0]


def mission_simulator(
    mission,
    vehicle: Vehicle,
    period_s: float,
    wind_rng: np.random.Generator | None = None,
    plant: PlantVariation | None = None,
    builds: PlantBuilds | None = None,
) -> Simulator:
    """The plant of a mission: `vehicle` (varied by `plant`), control period `period_s` [s], the
    mission's disturbance d(t), its obstacles as solids (touching one ends the run with COLLISION) and
    its wind, realised with `wind_rng` (default: `wind_generator` of the mission's seed). A mission
    with a turbulence entry has the drag of the vehicle file, also when its wind is zero (see
    `plant.aerodynamics`). `builds`: compiled plants kept from earlier flights."""
    plant = plant or PlantVariation()
    if plant.rope_length is not None:
        vehicle = vehicle.with_rope_length(plant.rope_length)
    wind = None
    if mission.wind is not None:
        rng = wind_rng if wind_rng is not None else wind_generator(mission.seed)
        wind = mission.wind.realise(rng, mission.duration + WIND_MARGIN_S)
    code = builds.plant_code(vehicle, period_s) if builds is not None else None
    return Simulator(
        vehicle,
        period_s=period_s,
        disturbance=mission.disturbance,
        wind=wind,
        mass_scales=plant.mass_scales,
        code=code,
        solids=mission.obstacles,
    )


class PlantBuilds:
    """The compiled plants (`plant.simulator.PlantCode`) of one process, by vehicle and period: a
    campaign worker keeps one so that its flights after the first skip generating the plant's code.
    The flights are the same with or without it (the code keeps no state between calls)."""

    def __init__(self) -> None:
        self._codes: dict[str, PlantCode] = {}

    def plant_code(self, vehicle: Vehicle, period_s: float, dt: float = 0.001) -> PlantCode:
        substeps = round(period_s / dt)
        key = PlantCode.key_of(vehicle, substeps, dt, True)
        if key not in self._codes:
            self._codes[key] = PlantCode.build(vehicle, substeps, dt)
        return self._codes[key]

    def __len__(self) -> int:
        return len(self._codes)


def ignored_obstacles_warning(controller_name: str, obstacles) -> str | None:
    """One line warning that controller `controller_name` does not avoid the mission's obstacles
    (`ControllerInfo.avoids_obstacles` False), or None (no obstacles, or a controller that avoids them)."""
    from controllers.registry import REGISTRY

    info = REGISTRY.get(controller_name)
    if not obstacles or info is None or info.avoids_obstacles:
        return None
    return (
        f"warning: controller {controller_name} does not avoid obstacles; the mission has {len(obstacles)}, "
        f"so the flight may end in a collision (obstacle-avoiding controllers: {', '.join(avoiding_controllers())})"
    )


def rest_points(reference, step_s: float = 0.05) -> np.ndarray:
    """Where `reference` (a `missions.Reference`) rests: its start, every sample at rest (speed below
    1 mm/s, sampled every step_s [s]) and its end, (n, 3) [m]."""
    n = int(reference.duration / step_s) + 1
    window = reference.window(0.0, step_s, n)
    p = np.asarray(window.p_d, dtype=float)
    resting = np.linalg.norm(p[:, 1, :], axis=1) < 1e-3
    end = np.asarray(reference.at(reference.duration).p_d[0], dtype=float)
    return np.vstack([p[:1, 0, :], p[resting, 0, :], end[None, :]])


def refusal(controller: Controller, mission) -> str | None:
    """Why `controller` cannot possibly fly `mission` (one line), or None. So far: the REMPC cascade
    (planar avoidance) asked to rest over or under an obstacle (`Rempc.rest_problem`)."""
    if not mission.obstacles:  # before the imports: the cascade and tube modules cost 0.2 s of start-up
        return None
    from controllers.cascade import CascadeController
    from controllers.tube.rempc import Rempc

    if isinstance(controller, CascadeController) and isinstance(controller.outer, Rempc):
        return controller.outer.rest_problem(rest_points(mission.reference))
    return None


def avoiding_controllers() -> list[str]:
    """Names of the registered controllers that avoid obstacles."""
    from controllers.registry import REGISTRY

    return [name for name, info in REGISTRY.items() if info.avoids_obstacles]


def reset_to_initial(simulator: Simulator, mission) -> State:
    """Reset `simulator` to the mission's initial state (on the ground, or hovering in trim)."""
    initial = mission.initial
    if initial.on_ground:
        x, y, _ = initial.uav_position
        return simulator.reset_on_ground(float(x), float(y), float(initial.psi))
    perspective = Perspective.LOAD if initial.tracks == "load" else Perspective.UAV
    return simulator.reset_hover(tuple(initial.position), float(initial.psi), perspective)


def fly(
    mission,
    controller_name: str | None = None,
    seed: int | None = None,
    progress: Callable[[float, float], None] | None = None,
    wall_limit_s: float | None = None,
    on_step: Callable[[State, object], None] | None = None,
    observer: FlightObserver | None = None,
    plant: PlantVariation | None = None,
    builds: PlantBuilds | None = None,
) -> FlightResult:
    """Fly `mission` (a `missions.Mission`) in lockstep and return the result with its summary.

    plant: how the flown plant differs from the mission's vehicle (the controller's model).
    builds: compiled plants to reuse (a campaign worker's `PlantBuilds`).

    BLAS is held to one thread for the flight: the matrices are small and more threads only spin
    against the plant on a small machine (the LTV-MPC step was 5-30x slower with them).
    """
    from threadpoolctl import threadpool_limits

    guard = ObserverGuard(observer)
    with threadpool_limits(limits=1):
        result = _fly(mission, controller_name, seed, progress, wall_limit_s, on_step, guard, plant, builds)
    guard.notify("flight_ended", result)
    result.summary["telemetry_errors"] = guard.errors
    return result


def _fly(
    mission, controller_name, seed, progress, wall_limit_s, on_step, guard: ObserverGuard, plant, builds
) -> FlightResult:
    name = controller_name or mission.controller
    seed = mission.seed if seed is None else int(seed)
    vehicle = mission_vehicle(mission)
    overrides = mission.controller_overrides if name == mission.controller else {}
    controller: Controller = make_controller(name, vehicle, overrides, obstacles=mission.obstacles)
    problem = refusal(controller, mission)
    if problem is not None:
        raise ValueError(problem)  # refused before flying (the command line: one line, exit code 2)
    rng = np.random.default_rng(seed)
    simulator = mission_simulator(mission, vehicle, controller.period_s, rng.spawn(1)[0], plant, builds)
    state = reset_to_initial(simulator, mission)
    noise = mission.noise
    reference = mission.reference
    controller.reset(measure(state, noise, rng), reference)
    guard.notify("flight_started", mission, vehicle, controller, seed, state)
    log = FlightLog()
    u_prev = state.u.copy()
    failures = errors = 0
    record = DiagnosticsRecord(vehicle.limits.u_min, vehicle.limits.u_max)
    wall_start = time.perf_counter()
    outcome, detail = RunOutcome.COMPLETED, ""
    with frozen_startup_objects():  # no full GC walk of the start-up objects (bridge.heap)
        while state.t < mission.duration - 1e-9:
            meas = measure(state, noise, rng)
            t0 = time.perf_counter()
            try:
                command = controller.update(state.t, meas, reference)
                u_cmd, diagnostics = np.asarray(command.u, dtype=float), command.diagnostics
                failures = diagnostics.solver_failures
                if not np.all(np.isfinite(u_cmd)):
                    raise FloatingPointError("non-finite command")
            except Exception as exc:  # noqa: BLE001 - a controller error never ends the flight
                command = None
                errors += 1
                LOG.warning("t=%.3f controller %s failed (%s); holding the previous command", state.t, name, exc)
                u_cmd, diagnostics = u_prev, Diagnostics(status=Status.ERROR, detail=str(exc) or type(exc).__name__)
            step_time = time.perf_counter() - t0
            record.record(diagnostics, u_cmd, raised=command is None)
            log.saturated.append(record.saturated[-1])
            log.raw_limit_violation.append(record.raw[-1])
            log.tube_check.append(diagnostics.tube_check)
            t_prepared = time.perf_counter()
            try:  # the next step's preparation (real-time iteration), after the command
                controller.prepare()
            except Exception as exc:  # noqa: BLE001 - update() prepares again if this failed
                errors += 1
                LOG.warning("t=%.3f controller %s preparation failed (%s)", state.t, name, exc)
            preparation_time = time.perf_counter() - t_prepared
            sample = reference.at(state.t)
            log.t.append(state.t)
            log.x_uav.append(state.x_uav)
            log.x_load.append(state.x_load)
            log.ref_p.append(np.asarray(sample.p_d[0], dtype=float))
            log.ref_psi.append(float(sample.psi_d[0]))
            log.rope_length.append(state.rope_length)
            log.rope_tension.append(state.rope_tension)
            log.mode.append(state.mode.value)
            log.u_cmd.append(u_cmd)
            log.step_time_s.append(step_time + preparation_time)
            log.feedback_time_s.append(step_time)
            log.status.append(diagnostics.status)
            log.detail.append(diagnostics.detail)
            guard.notify("control_step", state.t, state, command, u_cmd, diagnostics)
            t1 = time.perf_counter()
            state = simulator.step(u_cmd, until_t=min(state.t + controller.period_s, mission.duration))
            log.plant_time_s.append(time.perf_counter() - t1)
            log.u.append(state.u)
            u_prev = u_cmd
            guard.call("on_step", on_step, state, command)
            guard.call("progress", progress, state.t, mission.duration)
            if state.outcome is not None:
                outcome, detail = state.outcome, state.detail
                break
            if wall_limit_s is not None and time.perf_counter() - wall_start > wall_limit_s:
                outcome, detail = (
                    RunOutcome.TIMEOUT,
                    f"wall-clock limit of {wall_limit_s} s reached at t = {state.t:.2f} s",
                )
                break
    wall = time.perf_counter() - wall_start
    arrays = log.arrays()
    actual = np.array(
        [_tracked_from_rows(xu, xl, mission.tracks) for xu, xl in zip(log.x_uav, log.x_load, strict=False)]
    )
    reference_rows = np.column_stack([arrays["ref_p"], arrays["ref_psi"]]) if len(log.t) else np.zeros((0, 4))
    summary = {
        "mission": mission.name,
        "mission_file": str(mission.source),
        "controller": name,
        "seed": seed,
        "outcome": outcome.value,
        "outcome_detail": detail or outcome.message,
        "duration_s": round(float(state.t), 9),
        "mse": mse(actual, reference_rows) if len(log.t) else {},
        "iadu": iadu(arrays["u"]) if len(log.t) else {},
        "step_time_ms": {
            name: timing(arrays["step_time_s"]),
            "feedback": timing(arrays["feedback_time_s"]),
            "plant": timing(arrays["plant_time_s"]),
            **record.step_times(),
        },
        **record.summary(),
        "solver_failures": int(failures),
        "controller_errors": errors,
        **obstacle_clearance(arrays, mission.obstacles, vehicle.body, final=state),
        **load_summary(
            arrays["x_uav"].reshape(len(log.t), -1),
            arrays["x_load"].reshape(len(log.t), -1),
            log.mode,
            arrays["rope_tension"],
            arrays["ref_p"].reshape(len(log.t), 3),
            mission.tracks,
            float(simulator.vehicle.l),  # the flown rope (a campaign may vary it from the mission's)
            controller.period_s,
        ),
        "telemetry_errors": 0,  # set by `fly` once the observer has seen the end (ObserverGuard)
        "wall_time_s": wall,
        "real_time_factor": float(state.t) / wall if wall > 0 else None,
    }
    return FlightResult(mission, name, seed, outcome, detail, log, summary, vehicle)


def obstacle_clearance(arrays: dict, obstacles, body: BodyGeometry, final: State | None = None) -> dict:
    """The obstacle metrics of a flight from its logged states (and the `final` state, where the run
    may have ended in a collision):

    `min_obstacle_clearance_m`: the least clearance d_l(p_k) - r_k [m] of every body ball (B, the rotor
    centres, ... of `Vehicle.body`) and of the load's ball to every obstacle over the control steps
    (negative inside; None without obstacles); `no_fly_violations`: the number of those states with
    any ball inside an obstacle; `collisions`: 1 if the run ended in a collision, else 0;
    `collision`: {"obstacle": index in the mission's list, "obstacle_text", "point", "t_s", "depth_m"}
    of that collision, or None.
    """
    contact = final.contact if final is not None else None
    out = {
        "min_obstacle_clearance_m": None,
        "no_fly_violations": 0,
        "collisions": int(contact is not None),
        "collision": None
        if contact is None
        else {
            "obstacle": contact.solid,
            "obstacle_text": contact.solid_text,
            "point": contact.point,
            "t_s": contact.t,
            "depth_m": contact.depth_m,
        },
    }
    x_uav, x_load = np.asarray(arrays["x_uav"]), np.asarray(arrays["x_load"])
    if final is not None:
        x_uav = np.vstack([x_uav.reshape(-1, UAV.n_x), final.x_uav])
        x_load = np.vstack([x_load.reshape(-1, LOAD.n_x), final.x_load])
    if not obstacles or len(x_uav) == 0:
        return out
    c = UAV
    R_B = rotations_zyx(x_uav[:, c.q("phi")], x_uav[:, c.q("theta")], x_uav[:, c.q("psi")])
    points = body_points(body, x_uav[:, c.qs("x", "y", "z")], R_B, x_load[:, LOAD.qs("x_L", "y_L", "z_L")])
    per_step = clearances(obstacles, body, points).min(axis=(1, 2))
    out["min_obstacle_clearance_m"] = float(np.min(per_step))
    out["no_fly_violations"] = int(np.sum(per_step < 0.0))
    return out


def _tracked_from_rows(x_uav, x_load, tracks: str) -> np.ndarray:
    if tracks == "load":
        return np.r_[x_load[LOAD.qs("x_L", "y_L", "z_L")], x_load[LOAD.q("psi_L")]]
    return np.r_[x_uav[UAV.qs("x", "y", "z")], x_uav[UAV.q("psi")]]
