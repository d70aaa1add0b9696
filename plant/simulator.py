"""The nonlinear plant simulator: one control period per call, many compiled RK4 sub-steps inside.

`Simulator.step(u, until_t)` holds the (saturated) input u and integrates the Euler-Lagrange model
of Appendix A with fixed-step RK4 (default 1 kHz) until `until_t`, with the disturbance forces
d(t) = [d_B, d_L] (inertial, N) sampled at every sub-step, and returns the new `State`.

Wind (not in the thesis): given `wind`, the air velocities w(t) = [w_B, w_L] (inertial, m/s) are
sampled at every sub-step too and each body feels the quadratic drag of `plant.aerodynamics` from
its velocity relative to the air, with the vehicle file's drag areas (without `wind`: no drag, the
thesis's plant). `mass_scales` (`plant.vehicle.MassScales`) scale the vehicle's masses and inertias:
they are runtime parameters of the one compiled plant, so a campaign that spreads the masses
compiles nothing new.

Contact with the ground (take-off and landing with the load on the ground, chapter 3 scenario 2)
is a hybrid system of three modes (`ContactMode`), all derived from the same Lagrangian:

- CARRIED: rope taut, load in the air — the 10-DOF model (integrated in UAV coordinates, whose
  expression graph is the smallest).
- TETHERED: rope taut, load resting on the ground — the same model with the load's position held
  (the ground's reaction lambda is the constraint force); the load lifts off when lambda_z < 0,
  the rope goes slack when its tension T < 0.
- SLACK: rope slack — the aircraft alone (8-DOF model) and the load as a point that rests on the
  ground or falls ballistically. The rope becomes taut when |B - load| reaches l: a perfectly
  inelastic jerk along the rope (generalized momentum of aircraft and load conserved, kinetic
  energy lost), after which the load is CARRIED, or TETHERED if the jerk does not lift it.
  A load that touches the ground while carried stops (inelastic, sticking); the rope goes slack
  unless the aircraft is moving away from it, in which case the impulse is shared through the taut
  rope (projection of the rates onto J_L q_dot = 0 in the metric of M).
- The aircraft itself rests on the ground (`uav_on_ground`) at the height `ground.clearance` of B;
  it lands when it touches down slower than `max_touchdown_speed` and more level than
  `max_touchdown_tilt` (it is then levelled and stopped), else the run ends with GROUND_IMPACT;
  it lifts off when its free vertical acceleration becomes positive. While it rests, its tilt
  servos are held.

The rope is rigid while taut; in the air it goes slack only if its tension drops below
-`slack_tension` (checked once per sub-step): the aircraft would have to push the load down.

Obstacles are solid (`solids`: plain geometry, `plant.collision.Solid`, e.g. a mission's spheres,
cylinders and prisms): when a ball of the vehicle's body (`Vehicle.body`: B, the rotor centres, ...,
and the load) touches one, the run ends with COLLISION, the `State.contact` saying which obstacle,
which body point and when. The check runs on the state after every sub-step, in every contact mode.

Events are located to the sub-step (1 ms) in which they occur.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from plant.aerodynamics import N_AERO, N_WIND, drag_forces, load_drag
from plant.codegen import InterpretedFunction, compile_function
from plant.collision import Contact, ContactChecker, Solid, rope_rotations, rotations_zyx
from plant.coordinates import FREE_UAV, LOAD, N_U, UAV, Perspective
from plant.integrator import Integrators, build_integrators, memoised_integrators
from plant.model import N_DIST, Model
from plant.outcome import RunOutcome
from plant.perspectives import PerspectiveMap
from plant.rotations import rot_zyx
from plant.trim import Trim, hover_trim
from plant.vehicle import MassScales, Vehicle

LOG = logging.getLogger(__name__)

Disturbance = Callable[[float], np.ndarray]  # d(t) (6,) [N]; an optional .sample(times) -> (n, 6)
Wind = Callable[[float], np.ndarray]  # w(t) = [w_B, w_L] (6,) [m/s]; an optional .sample(times) -> (n, 6)


class ContactMode(enum.Enum):
    """Which model is integrated (see module docstring)."""

    CARRIED = "carried"
    TETHERED = "tethered"
    SLACK = "slack"


@dataclasses.dataclass(frozen=True)
class StateBounds:
    """Physical bounds; leaving them ends the run with STATE_BOUND."""

    max_tilt: float = 1.4  # |phi|, |theta| of the aircraft and of the load [rad]
    max_rope_angle: float = 1.45  # |gamma_1|, |gamma_2| [rad]
    max_speed: float = 50.0  # any linear speed [m/s]
    max_rate: float = 60.0  # any angular rate [rad/s]
    max_distance: float = 1.0e4  # distance from the origin [m]


@dataclasses.dataclass(frozen=True)
class State:
    """The plant at time t, in both perspectives, with its contact mode and rope signals."""

    t: float  # [s]
    x_uav: np.ndarray  # UAV-perspective state (A.11): [q_B, q_dot_B], 20
    x_load: np.ndarray  # load-perspective state (A.31): [q_L, q_dot_L], 20
    mode: ContactMode
    uav_on_ground: bool
    load_on_ground: bool
    rope_length: float  # rope length in use l_k: l when taut, |B - load| when slack [m]
    rope_tension: float  # pull of the rope on the load [N] (0 when slack)
    u: np.ndarray  # input applied over the last period, after saturation
    d: np.ndarray  # external forces [d_B, d_L] at t: the disturbance plus the drag in wind [N]
    outcome: RunOutcome | None = None  # set when the run ended (ground impact, collision, NaN, bound)
    detail: str = ""  # what happened, for people
    contact: Contact | None = None  # the collision that ended the run (outcome COLLISION)

    @property
    def xi_B(self) -> np.ndarray:
        """Position of B [m]."""
        return self.x_uav[UAV.qs("x", "y", "z")]

    @property
    def xi_L(self) -> np.ndarray:
        """Position of the load's centre of mass [m]."""
        return self.x_load[LOAD.qs("x_L", "y_L", "z_L")]


@dataclasses.dataclass(frozen=True, eq=False)
class PlantCode:
    """The compiled parts of a simulator: the three integrators and the two perspective maps.

    They depend on the vehicle's geometry, its nominal masses (the mass scales and the rope length
    are runtime inputs), the number of sub-steps and the step, never on a flight: the functions keep
    no state between calls, so one `PlantCode` serves any number of simulators of that vehicle in
    one thread, one after the other (a campaign worker builds it once; `Simulator(code=...)`).
    Building it generates the C code of every function (about 1 s) unless the codegen memo knows the
    libraries (`plant.codegen.compile_memoised`: the integrators of an unchanged vehicle and model).
    """

    key: str
    integrators: Integrators
    to_uav: object
    to_load: object

    @staticmethod
    def key_of(vehicle: Vehicle, substeps: int, dt: float, compiled: bool) -> str:
        """What the code depends on: the vehicle (rope length and drag areas aside), sub-steps, step."""
        fixed = dataclasses.replace(vehicle, l=1.0, aerodynamics=None, source="")
        return f"{fixed.fingerprint()}|substeps={substeps}|dt={dt!r}|compiled={compiled}"

    @classmethod
    def build(
        cls, vehicle: Vehicle, substeps: int, dt: float, compiled: bool = True, cache_dir: Path | None = None
    ) -> PlantCode:
        """Generate (and compile once, cached on disk) the plant of `vehicle`; compiled, the integrators
        come through the codegen memo (no symbolic model built when their libraries are known)."""
        key = cls.key_of(vehicle, substeps, dt, compiled)
        if compiled:
            coordinates = {"carried": Perspective.UAV, "tethered": Perspective.LOAD, "free": FREE_UAV}
            integrators = memoised_integrators(vehicle, coordinates, key, substeps, cache_dir)
        else:
            integrators = build_integrators(
                Model(vehicle, Perspective.UAV, plant=True),
                Model(vehicle, Perspective.LOAD, plant=True),
                Model(vehicle, FREE_UAV, plant=True),
                substeps,
                compiled,
                cache_dir,
            )
        maps = PerspectiveMap()
        if compiled:
            to_uav, to_load = (
                compile_function(maps.load_to_uav, cache_dir),
                compile_function(maps.uav_to_load, cache_dir),
            )
        else:
            to_uav, to_load = InterpretedFunction(maps.load_to_uav), InterpretedFunction(maps.uav_to_load)
        return cls(key, integrators, to_uav, to_load)


class Simulator:
    """The tilt-rotor with its load, integrated one control period per `step`.

    `vehicle` is the plant as the vehicle file gives it; with `mass_scales` the plant flown is
    `vehicle.scaled(mass_scales)` (`self.vehicle`). `code`: the compiled parts, built before for the
    same vehicle (`PlantCode`); default: built here.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        period_s: float = 0.012,
        dt: float = 0.001,
        disturbance: Disturbance | None = None,
        wind: Wind | None = None,
        mass_scales: MassScales = MassScales(),
        ground_height: float = 0.0,
        bounds: StateBounds = StateBounds(),
        slack_tension: float = 0.05,
        compiled: bool = True,
        cache_dir: Path | None = None,
        code: PlantCode | None = None,
        solids: Sequence[Solid] = (),
    ):
        substeps = round(period_s / dt)
        if substeps < 1 or not math.isclose(substeps * dt, period_s, rel_tol=1e-9):
            raise ValueError(f"period {period_s} s must be a whole number of integration steps dt = {dt} s")
        if wind is not None and vehicle.aerodynamics is None:
            raise ValueError(
                f"wind needs the drag areas of the vehicle: {vehicle.source or vehicle.name} has no aerodynamics"
            )
        self.vehicle = vehicle.scaled(mass_scales)
        self.mass_scales = mass_scales
        self.period_s = period_s
        self.dt = dt
        self.disturbance = disturbance
        self.wind = wind
        self.ground_height = float(ground_height)
        self.bounds = bounds
        self.slack_tension = slack_tension
        if code is None:
            code = PlantCode.build(vehicle, substeps, dt, compiled, cache_dir)
        elif code.key != PlantCode.key_of(vehicle, substeps, dt, compiled):
            raise ValueError("the plant code was built for another vehicle, period or integration step")
        self.code = code
        self.integrators = code.integrators
        self._to_uav, self._to_load = code.to_uav, code.to_load
        self._p = mass_scales.as_array()
        self._k_aero = vehicle.aerodynamics.coefficients() if wind is not None else np.zeros(N_AERO)
        self._bound_rows = {c.name: self._bound_vector(c) for c in (UAV, LOAD, FREE_UAV)}
        self._u_min = vehicle.limits.u_min
        self._u_max = vehicle.limits.u_max
        self._state: State | None = None
        # internal hybrid state
        self._t = 0.0
        self._mode = ContactMode.CARRIED
        self._x = np.zeros(UAV.n_x)  # UAV coords (CARRIED), load coords (TETHERED), free aircraft (SLACK)
        self._load_p = np.zeros(3)  # SLACK: load position [m]
        self._load_v = np.zeros(3)  # SLACK: load velocity [m/s]
        self._load_resting = False
        self._uav_landed = False
        self._tension = 0.0
        self._u = np.zeros(N_U)
        self._outcome: RunOutcome | None = None
        self._detail = ""
        self._contact: Contact | None = None
        self._pending_contact: Contact | None = None  # found by the last check, kept if the event is accepted
        self.set_solids(solids)

    # ------------------------------------------------------------------ models of the plant flown
    @functools.cached_property
    def model_uav(self) -> Model:
        """The plant's model in UAV coordinates (numeric masses; for trim and contact events)."""
        return Model(self.vehicle, Perspective.UAV)

    @functools.cached_property
    def model_load(self) -> Model:
        """The plant's model in load coordinates."""
        return Model(self.vehicle, Perspective.LOAD)

    @functools.cached_property
    def model_free(self) -> Model:
        """The aircraft alone (rope slack)."""
        return Model(self.vehicle, FREE_UAV)

    # ------------------------------------------------------------------ set-up
    def set_solids(self, solids: Sequence[Solid]) -> None:
        """The obstacles the vehicle collides with from now on (`plant.collision.Solid`s; () for none)."""
        self.solids = tuple(solids)
        self._contacts = ContactChecker(self.solids, self.vehicle.body, self.vehicle.l)

    def trim(self, position=(0.0, 0.0, 2.0), psi: float = 0.0, perspective: Perspective = Perspective.UAV) -> Trim:
        """Hover equilibrium with B (UAV) or the load (LOAD) at `position` [m] and yaw `psi` [rad]."""
        model = self.model_uav if perspective is Perspective.UAV else self.model_load
        return hover_trim(model, position, psi)

    def reset_hover(
        self, position=(0.0, 0.0, 2.0), psi: float = 0.0, perspective: Perspective = Perspective.UAV, t0: float = 0.0
    ) -> State:
        """Start hovering in equilibrium (`trim`), the input set to the trim input."""
        trim = self.trim(position, psi, perspective)
        x = trim.x if perspective is Perspective.UAV else self._to_uav(trim.x, self.vehicle.l)[0]
        self.reset_state(x, t0=t0)
        self._u = trim.u.copy()
        self._state = self._make_state()
        return self._state

    def reset_state(self, x_uav, t0: float = 0.0) -> State:
        """Start from a UAV-perspective state with the rope taut and the load in the air."""
        x_uav = np.asarray(x_uav, dtype=float)
        if x_uav.shape != (UAV.n_x,):
            raise ValueError(f"x_uav must have {UAV.n_x} entries, got shape {x_uav.shape}")
        self._clear(t0)
        self._mode = ContactMode.CARRIED
        self._x = x_uav.copy()
        self._tension = self.vehicle.load.mass * self.vehicle.g
        self._state = self._make_state()
        return self._state

    def reset_on_ground(self, x: float = 0.0, y: float = 0.0, psi: float = 0.0, t0: float = 0.0) -> State:
        """Start landed at (x, y) with yaw psi, the load resting on the ground right below B."""
        self._clear(t0)
        self._mode = ContactMode.SLACK
        q8 = np.zeros(FREE_UAV.n_q)
        q8[FREE_UAV.qs("x", "y", "z", "psi")] = [x, y, self.ground_height + self.vehicle.ground.clearance, psi]
        self._x = np.concatenate([q8, np.zeros(FREE_UAV.n_q)])
        self._load_p = np.array([x, y, self.ground_height])
        self._load_v = np.zeros(3)
        self._load_resting = True
        self._uav_landed = True
        self._state = self._make_state()
        return self._state

    def _clear(self, t0: float):
        self._t = float(t0)
        self._u = np.zeros(N_U)
        self._outcome = None
        self._detail = ""
        self._contact = None
        self._contacts.forget()
        self._load_resting = False
        self._uav_landed = False
        self._tension = 0.0

    @property
    def state(self) -> State:
        """The current state (after the last reset or step)."""
        if self._state is None:
            raise RuntimeError("call reset_hover, reset_state or reset_on_ground first")
        return self._state

    # ------------------------------------------------------------------ stepping
    def saturate(self, u) -> np.ndarray:
        """u clipped to the actuator limits of the vehicle."""
        return np.clip(np.asarray(u, dtype=float), self._u_min, self._u_max)

    def step(self, u, until_t: float | None = None) -> State:
        """Hold the saturated input u until `until_t` (default: one period later) and return the state.

        u must be 4 finite numbers [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m). After the
        run ended (state.outcome set) the state no longer changes.
        """
        if self._state is None:
            raise RuntimeError("call reset_hover, reset_state or reset_on_ground first")
        u = np.asarray(u, dtype=float).ravel()
        if u.shape != (N_U,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be {N_U} finite numbers [f_R, f_L, tau_alpha_R, tau_alpha_L], got {u}")
        until_t = self._t + self.period_s if until_t is None else float(until_t)
        self._u = self.saturate(u)
        if self._outcome is not None or until_t <= self._t:
            self._state = self._make_state()
            return self._state
        n = max(1, math.ceil((until_t - self._t) / self.dt - 1e-9))
        h = (until_t - self._t) / n
        done = 0
        while done < n and self._outcome is None:
            chunk = min(self.integrators.substeps, n - done)
            done += self._advance(chunk, h)
        if self._outcome is None:
            self._t = until_t  # remove rounding drift of the sub-step sum
        self._state = self._make_state()
        return self._state

    def _sampled(self, signal, rows: int, chunk: int, h: float) -> np.ndarray:
        """A signal of time (d or w) at the starts of the next `chunk` sub-steps, (rows x substeps)."""
        out = np.zeros((rows, self.integrators.substeps))
        if signal is None:
            return out
        times = self._t + h * np.arange(chunk)
        sample = getattr(signal, "sample", None)
        if sample is not None:
            out[:, :chunk] = np.asarray(sample(times), dtype=float).reshape(chunk, rows).T
        else:
            for j, t in enumerate(times):
                out[:, j] = np.asarray(signal(t), dtype=float).ravel()
        return out

    def _advance(self, chunk: int, h: float) -> int:
        """Advance up to `chunk` sub-steps in the current mode; stop early at an event. Returns sub-steps done."""
        D = self._sampled(self.disturbance, N_DIST, chunk, h)
        W = self._sampled(self.wind, N_WIND, chunk, h)
        if self._mode is ContactMode.CARRIED:
            return self._advance_carried(chunk, h, D, W)
        if self._mode is ContactMode.TETHERED:
            return self._advance_tethered(chunk, h, D, W)
        return self._advance_slack(chunk, h, D, W)

    def _integrate(self, integrator, D: np.ndarray, W: np.ndarray, h: float):
        return integrator(self._x, self._u, D, W, self.vehicle.l, h, self._p, self._k_aero)

    def _accept(self, x: np.ndarray, steps: int, h: float) -> int:
        self._x = x
        self._t += steps * h
        return steps

    def _settle(
        self,
        X: np.ndarray,
        coords,
        chunk: int,
        h: float,
        tension: np.ndarray,
        state_events: dict[str, np.ndarray],
        signal_events: dict[str, np.ndarray],
    ) -> tuple[str | None, int]:
        """Accept the sub-steps up to the earliest event and return (event kind or None, sub-steps done).

        state_events flag the state after each sub-step; signal_events flag the signals at the start of
        each sub-step, i.e. the state before it. A non-finite or out-of-bounds state ends the run.
        """
        events: dict[str, int | None] = {"bad": self._first_bad(X, coords)}
        events.update({k: _first(np.flatnonzero(flags)) for k, flags in state_events.items()})
        events.update(
            {k: (None if not flags.any() else int(np.flatnonzero(flags)[0]) - 1) for k, flags in signal_events.items()}
        )
        kind, j = _earliest(events)
        if kind is None:
            self._tension = float(tension[-1])
            return None, self._accept(X[:, -1], chunk, h)
        x = X[:, j] if j >= 0 else self._x
        self._accept(x, j + 1, h)
        if kind == "bad":
            self._end_bad(x)
        return kind, j + 1

    def _advance_carried(self, chunk: int, h: float, D: np.ndarray, W: np.ndarray) -> int:
        X, S = self._integrate(self.integrators.carried, D, W, h)
        X, (T, z_L, zd_L) = X[:, :chunk], S[:, :chunk]
        kind, done = self._settle(
            X,
            UAV,
            chunk,
            h,
            T,
            state_events={
                "impact": X[UAV.q("z")] <= self.ground_height + self.vehicle.ground.clearance,
                "collision": self._collisions(X[UAV.qs("x", "y", "z")].T, lambda: self._bodies_uav(X)[1:], h),
            },
            signal_events={"touchdown": (z_L <= self.ground_height) & (zd_L < 0), "slack": T < -self.slack_tension},
        )
        if kind == "impact":
            self._end(RunOutcome.GROUND_IMPACT, "the aircraft hit the ground while carrying the load")
        elif kind == "collision":
            self._end_collision()
        elif kind == "touchdown":
            self._load_touchdown()
        elif kind == "slack":
            self._carried_to_slack(resting=False)
        return done

    def _advance_tethered(self, chunk: int, h: float, D: np.ndarray, W: np.ndarray) -> int:
        X, S = self._integrate(self.integrators.tethered, D, W, h)
        X, (lam_z, T) = X[:, :chunk], S[:, :chunk]
        kind, done = self._settle(
            X,
            LOAD,
            chunk,
            h,
            T,
            state_events={
                "impact": self._z_B_load_coords(X) <= self.ground_height + self.vehicle.ground.clearance,
                "collision": self._tethered_collisions(X, h),
            },
            signal_events={"lift": lam_z < 0, "slack": T < 0},
        )
        if kind == "impact":
            self._end(RunOutcome.GROUND_IMPACT, "the aircraft hit the ground with the rope taut")
        elif kind == "collision":
            self._end_collision()
        elif kind == "lift":
            self._x = self._to_uav(self._x, self.vehicle.l)[0]
            self._mode = ContactMode.CARRIED
            LOG.debug("t=%.3f load lifted off", self._t)
        elif kind == "slack":
            self._carried_to_slack(resting=True)
        return done

    def _advance_slack(self, chunk: int, h: float, D: np.ndarray, W: np.ndarray) -> int:
        X, S = self._integrate(self.integrators.free, D, W, h)
        if self._uav_landed:
            if S[0] <= 0:  # thrust does not lift the aircraft: it stays on its gear
                self._fly_load(chunk, h, D, W)
                self._t += chunk * h
                return chunk
            self._uav_landed = False
            LOG.debug("t=%.3f aircraft lifted off", self._t)
        X = X[:, :chunk]
        P, V = self._fly_load(chunk, h, D, W, commit=False)
        bad = self._first_bad(X, FREE_UAV)
        z_B, zd_B = X[FREE_UAV.q("z")], X[FREE_UAV.qdot("z")]
        touchdown = np.flatnonzero((z_B <= self.ground_height + self.vehicle.ground.clearance) & (zd_B < 0))
        r = np.linalg.norm(X[FREE_UAV.qs("x", "y", "z")] - P, axis=0)
        r_before = np.concatenate([[np.linalg.norm(self._x[FREE_UAV.qs("x", "y", "z")] - self._load_p)], r[:-1]])
        taut = np.flatnonzero((r >= self.vehicle.l) & (r > r_before))  # reaching l while separating
        collision = _first(
            np.flatnonzero(self._collisions(X[FREE_UAV.qs("x", "y", "z")].T, lambda: (self._bodies_free(X)[1], P.T), h))
        )
        kind, j = _earliest({"bad": bad, "collision": collision, "touchdown": _first(touchdown), "taut": _first(taut)})
        last = chunk - 1 if kind is None else j
        self._load_p, self._load_v = P[:, last].copy(), V[:, last].copy()
        self._load_resting = bool(self._load_p[2] <= self.ground_height and np.all(self._load_v == 0))
        self._accept(X[:, last], last + 1, h)
        if kind == "bad":
            self._end_bad(X[:, last])
        elif kind == "collision":
            self._end_collision()
        elif kind == "touchdown":
            self._uav_touchdown()
        elif kind == "taut":
            self._rope_jerk()
        return last + 1

    # ------------------------------------------------------------------ collisions
    def _bodies_uav(self, X: np.ndarray):
        """(xi_B (n, 3), R_B (n, 3, 3), xi_L (n, 3)) of UAV-coordinate states X (20, n) (A.20, A.21)."""
        c = UAV
        xi_B = X[c.qs("x", "y", "z")].T
        R_B = rotations_zyx(X[c.q("phi")], X[c.q("theta")], X[c.q("psi")])
        R_L = R_B @ rope_rotations(X[c.q("gamma_1")], X[c.q("gamma_2")])
        return xi_B, R_B, xi_B - self.vehicle.l * R_L[:, :, 2]

    def _bodies_load(self, X: np.ndarray):
        """The same of load-coordinate states (A.32), (A.34): B = xi_L + R_L [0, 0, l]."""
        c = LOAD
        xi_L = X[c.qs("x_L", "y_L", "z_L")].T
        R_L = rotations_zyx(X[c.q("phi_L")], X[c.q("theta_L")], X[c.q("psi_L")])
        R_B = R_L @ rope_rotations(X[c.q("gamma_1")], X[c.q("gamma_2")]).transpose(0, 2, 1)
        return xi_L + self.vehicle.l * R_L[:, :, 2], R_B, xi_L

    def _bodies_free(self, X: np.ndarray):
        """(xi_B, R_B) of free-aircraft states X (16, n); the slack load is a point of its own."""
        c = FREE_UAV
        return X[c.qs("x", "y", "z")].T, rotations_zyx(X[c.q("phi")], X[c.q("theta")], X[c.q("psi")])

    def _tethered_collisions(self, X: np.ndarray, h: float) -> np.ndarray:
        if not self.solids:
            return np.zeros(X.shape[1], dtype=bool)
        xi_B, R_B, xi_L = self._bodies_load(X)
        return self._collisions(xi_B, lambda: (R_B, xi_L), h)

    def _collisions(self, xi_B: np.ndarray, attitude_and_load: Callable, h: float) -> np.ndarray:
        """Flags (n,) of the sub-step states (B at xi_B (n, 3); `attitude_and_load()` -> (R_B, xi_L), only
        called when a solid is near) in contact with a solid: True from the first contact on (whose
        `Contact` is kept for `_end_collision`)."""
        flags = np.zeros(len(xi_B), dtype=bool)
        if not self.solids:
            return flags
        times = self._t + h * np.arange(1, len(xi_B) + 1)
        found = self._contacts.first_contact(xi_B, attitude_and_load, times)
        if found is not None:
            j, self._pending_contact = found
            flags[j:] = True
        return flags

    def _end_collision(self) -> None:
        self._contact = self._pending_contact
        self._end(RunOutcome.COLLISION, self._contact.describe())

    # ------------------------------------------------------------------ events
    def _fly_load(self, chunk: int, h: float, D: np.ndarray, W: np.ndarray, commit: bool = True):
        """Positions and velocities of the slack load after each sub-step (ballistic, with its drag in
        wind held over each sub-step, or resting)."""
        P = np.empty((3, chunk))
        V = np.empty((3, chunk))
        p, v = self._load_p.copy(), self._load_v.copy()
        m_L, g = self.vehicle.load.mass, self.vehicle.g
        resting = self._load_resting
        for j in range(chunk):
            if not resting:
                force = D[3:6, j] + load_drag(v, W[3:6, j], self._k_aero[3]) if self.wind is not None else D[3:6, j]
                a = np.array([0.0, 0.0, -g]) + force / m_L
                p = p + h * v + 0.5 * h * h * a
                v = v + h * a
                if p[2] <= self.ground_height:
                    p[2], v = self.ground_height, np.zeros(3)
                    resting = True
            P[:, j], V[:, j] = p, v
        if commit:
            self._load_p, self._load_v, self._load_resting = p, v, resting
        return P, V

    def _load_touchdown(self):
        """CARRIED -> TETHERED or SLACK: the load stops on the ground (inelastic, sticking).

        A rope cannot push: if B is not moving away from the stopped load (e . v_B <= 0, e the unit
        vector from the load to B), the rope goes slack and the aircraft flies on untouched.
        Otherwise the rope stays taut and the impulse acts through the load's Jacobian J_L:
        q_dot+ = q_dot - M^-1 J_L^T (J_L M^-1 J_L^T)^-1 J_L q_dot, so that J_L q_dot+ = 0.
        """
        l = self.vehicle.l
        q, qd = self._x[: UAV.n_q], self._x[UAV.n_q :]
        P = np.asarray(self.model_uav.points(q, l))
        e = (P[:, 0] - P[:, 1]) / l
        if e @ qd[UAV.qs("x", "y", "z")] <= 0:
            self._carried_to_slack(resting=True)
            self._load_p[2] = self.ground_height
            LOG.debug("t=%.3f load touched down, rope slack", self._t)
            return
        M = np.asarray(self.model_uav.M(q, l))
        J_L = np.asarray(self.model_uav.load_point_jacobian(q, l))
        Minv_Jt = np.linalg.solve(M, J_L.T)
        qd = qd - Minv_Jt @ np.linalg.solve(J_L @ Minv_Jt, J_L @ qd)
        x_load = self._to_load(np.concatenate([q, qd]), l)[0]
        x_load[LOAD.q("z_L")] = self.ground_height  # remove the sub-millimetre penetration
        x_load[LOAD.qdots("x_L", "y_L", "z_L")] = 0.0
        self._x = x_load
        self._mode = ContactMode.TETHERED
        LOG.debug("t=%.3f load touched down, rope taut", self._t)

    def _carried_to_slack(self, resting: bool):
        """CARRIED/TETHERED -> SLACK: the aircraft flies on alone, the load rests or falls."""
        l = self.vehicle.l
        if self._mode is ContactMode.CARRIED:
            x_uav, x_load = self._x, self._to_load(self._x, l)[0]
        else:
            x_uav, x_load = self._to_uav(self._x, l)[0], self._x
        q8 = x_uav[: FREE_UAV.n_q]
        qd8 = x_uav[UAV.n_q : UAV.n_q + FREE_UAV.n_q]
        self._load_p = x_load[LOAD.qs("x_L", "y_L", "z_L")].copy()
        self._load_v = np.zeros(3) if resting else x_load[LOAD.qdots("x_L", "y_L", "z_L")].copy()
        self._load_resting = resting
        self._x = np.concatenate([q8, qd8])
        self._mode = ContactMode.SLACK
        self._tension = 0.0
        LOG.debug("t=%.3f rope went slack", self._t)

    def _rope_jerk(self):
        """SLACK -> CARRIED/TETHERED: the rope snaps taut; inelastic impulse along the rope.

        Post-impact rates q_dot+ = M10^-1 (S8^T M8 q_dot8 + m_L J_L^T v_L): the generalized momentum
        of aircraft and load is kept, so kinetic energy can only be lost.
        """
        l = self.vehicle.l
        q8, qd8 = self._x[: FREE_UAV.n_q], self._x[FREE_UAV.n_q :]
        gamma, _ = self._slack_gamma(q8, self._load_p)  # the rope is exactly l long from now on
        q10 = np.concatenate([q8, gamma])
        M10 = np.asarray(self.model_uav.M(q10, l))
        M8 = np.asarray(self.model_free.M(q8, l))
        J_L = np.asarray(self.model_uav.load_point_jacobian(q10, l))
        p = np.zeros(UAV.n_q)
        p[: FREE_UAV.n_q] = M8 @ qd8
        p += self.vehicle.load.mass * J_L.T @ self._load_v
        qd10 = np.linalg.solve(M10, p)
        was_resting = self._load_resting
        self._x = np.concatenate([q10, qd10])
        self._mode = ContactMode.CARRIED
        self._load_resting = False
        LOG.debug("t=%.3f rope taut", self._t)
        if was_resting and (J_L @ qd10)[2] <= 0:  # the jerk does not lift the load off the ground
            self._load_touchdown()

    def _uav_touchdown(self):
        """The aircraft reaches its gear height: it lands if slow and level enough, else it crashes."""
        g = self.vehicle.ground
        x = self._x.copy()
        speed = -x[FREE_UAV.qdot("z")]
        tilt = max(abs(x[FREE_UAV.q("phi")]), abs(x[FREE_UAV.q("theta")]))
        if speed > g.max_touchdown_speed or tilt > g.max_touchdown_tilt:
            self._end(
                RunOutcome.GROUND_IMPACT,
                f"the aircraft touched down at {speed:.2f} m/s with {tilt:.2f} rad of tilt "
                f"(limits {g.max_touchdown_speed} m/s, {g.max_touchdown_tilt} rad)",
            )
            return
        x[FREE_UAV.qs("z", "phi", "theta")] = [self.ground_height + g.clearance, 0.0, 0.0]
        x[FREE_UAV.n_q :] = 0.0
        self._x = x
        self._uav_landed = True
        LOG.debug("t=%.3f aircraft landed", self._t)

    def _bound_vector(self, coords) -> np.ndarray:
        """Per-entry bound on |x| for a coordinate set (inf where unbounded)."""
        b = self.bounds
        positions = {"x", "y", "z", "x_L", "y_L", "z_L"}
        tilts = {"phi", "theta", "phi_L", "theta_L"}
        rope = {"gamma_1", "gamma_2"}
        q_bound = [
            b.max_distance
            if n in positions
            else b.max_tilt
            if n in tilts
            else b.max_rope_angle
            if n in rope
            else np.inf
            for n in coords.q_names
        ]
        qd_bound = [b.max_speed if n in positions else b.max_rate for n in coords.q_names]
        return np.array(q_bound + qd_bound)[:, None]

    def _first_bad(self, X: np.ndarray, coords) -> int | None:
        """Index of the first column that is not finite or leaves the state bounds."""
        with np.errstate(invalid="ignore"):
            ok = np.all(np.abs(X) <= self._bound_rows[coords.name], axis=0)
        return _first(np.flatnonzero(~ok))

    def _end_bad(self, x: np.ndarray):
        if not np.all(np.isfinite(x)):
            self._end(RunOutcome.NAN, "the integrated state is not finite")
        else:
            self._end(RunOutcome.STATE_BOUND, "the state left its bounds (see StateBounds)")

    def _end(self, outcome: RunOutcome, detail: str):
        self._outcome = outcome
        self._detail = detail
        LOG.info("t=%.3f run ended: %s (%s)", self._t, outcome.message, detail)

    def _z_B_load_coords(self, X: np.ndarray) -> np.ndarray:
        """Height of B from load-coordinate states: z_L + l cos(theta_L) cos(phi_L)."""
        return X[LOAD.q("z_L")] + self.vehicle.l * np.cos(X[LOAD.q("theta_L")]) * np.cos(X[LOAD.q("phi_L")])

    # ------------------------------------------------------------------ output
    def _make_state(self) -> State:
        l = self.vehicle.l
        if self._mode is ContactMode.SLACK:
            x_uav, rope_length = self._slack_uav_state()
            x_load = self._slack_load_state(x_uav)
            tension = 0.0
        elif self._mode is ContactMode.CARRIED:
            x_uav = self._x.copy()
            x_load = self._to_load(x_uav, l)[0]
            rope_length, tension = l, self._tension
        else:
            x_load = self._x.copy()
            x_uav = self._to_uav(x_load, l)[0]
            rope_length, tension = l, self._tension
        d = np.zeros(N_DIST) if self.disturbance is None else np.asarray(self.disturbance(self._t), dtype=float).ravel()
        if self.wind is not None:
            d = d + self._drag(x_uav, x_load)
        return State(
            t=self._t,
            x_uav=x_uav,
            x_load=x_load,
            mode=self._mode,
            uav_on_ground=self._mode is ContactMode.SLACK and self._uav_landed,
            load_on_ground=self._mode is ContactMode.TETHERED
            or (self._mode is ContactMode.SLACK and self._load_resting),
            rope_length=rope_length,
            rope_tension=tension,
            u=self._u.copy(),
            d=d,
            outcome=self._outcome,
            detail=self._detail,
            contact=self._contact,
        )

    def _drag(self, x_uav: np.ndarray, x_load: np.ndarray) -> np.ndarray:
        """[F_B, F_L] the drag forces at the state [N] (the load's true velocity, taut or slack)."""
        w = np.asarray(self.wind(self._t), dtype=float).ravel()
        R_B = rot_zyx(*x_uav[UAV.qs("phi", "theta", "psi")])
        v_B = x_uav[UAV.qdots("x", "y", "z")]
        v_L = x_load[LOAD.qdots("x_L", "y_L", "z_L")]
        return drag_forces(R_B, v_B, v_L, w, self._k_aero)

    def _slack_gamma(self, q8, p_L):
        """Rope angles (gamma_1, gamma_2) of the straight line from B to the load, and its length [m]."""
        xi_B = q8[FREE_UAV.qs("x", "y", "z")]
        R_B = rot_zyx(*q8[FREE_UAV.qs("phi", "theta", "psi")])
        d = R_B.T @ (p_L - xi_B)
        r = float(np.linalg.norm(d))
        if r < 1e-9:
            return np.zeros(2), r
        return np.array([math.asin(np.clip(d[1] / r, -1, 1)), math.atan2(-d[0], -d[2])]), r

    def _slack_uav_state(self):
        """UAV-perspective state while slack: gamma points the (straight) rope at the load."""
        q8, qd8 = self._x[: FREE_UAV.n_q], self._x[FREE_UAV.n_q :]
        gamma, r = self._slack_gamma(q8, self._load_p)
        eps = 1e-4
        g_plus, _ = self._slack_gamma(q8 + eps * qd8, self._load_p + eps * self._load_v)
        g_minus, _ = self._slack_gamma(q8 - eps * qd8, self._load_p - eps * self._load_v)
        gamma_dot = (g_plus - g_minus) / (2 * eps)
        x_uav = np.concatenate([q8, gamma, qd8, gamma_dot])
        return x_uav, min(r, self.vehicle.l)

    def _slack_load_state(self, x_uav: np.ndarray) -> np.ndarray:
        """Load-perspective state while slack: the load's true position and velocity, the attitude of the
        straight rope, the aircraft's tilt and rope angles."""
        x_load = self._to_load(x_uav, self.vehicle.l)[0]
        x_load[LOAD.qs("x_L", "y_L", "z_L")] = self._load_p
        x_load[LOAD.qdots("x_L", "y_L", "z_L")] = self._load_v
        return x_load


def _first(indices: np.ndarray) -> int | None:
    return int(indices[0]) if len(indices) else None


def _earliest(events: dict[str, int | None]) -> tuple[str | None, int]:
    """The event with the smallest index (ties: the order of the dict)."""
    best, best_j = None, None
    for kind, j in events.items():
        if j is not None and (best_j is None or j < best_j):
            best, best_j = kind, j
    return best, (best_j if best_j is not None else -1)
