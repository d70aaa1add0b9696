"""Compiled fixed-step RK4 integrators for the three contact modes of the simulator.

Each integrator advances N sub-steps of length h inside one compiled call (CasADi `mapaccum`,
generated as C by `plant.codegen`), with the input u held and the disturbance d given per sub-step:

    advance(x0, u, D, W, l, h, p, k) -> (X, S)
      x0: state at the start; u: input (4); D: disturbances d = [d_B, d_L] per sub-step (6 x N) [N];
      W: air velocities w = [w_B, w_L] per sub-step (6 x N) [m/s]; l: rope length [m]; h: sub-step [s];
      p: mass scales (3) [-]; k: drag coefficients (4) [kg/m] (zeros: no aerodynamic force);
      X: state after each sub-step (n_x x N); S: signals at the start of each sub-step (n_s x N).

They are built from the plant models (`Model(..., plant=True)`): the masses are the runtime
parameters p and the drag of `plant.aerodynamics` adds to d, so one compiled plant serves every
mass perturbation and every wind.

Modes and their signals (see `plant.simulator` for the switching logic):
- carried  (UAV coordinates, 20 states): S = [T, z_L, z_L_dot], the rope tension [N] and the height
           [m] and vertical speed [m/s] of the load
- tethered (load coordinates with the load's position held on the ground, 20 states):
           S = [lambda_z, T], the ground's vertical reaction on the load [N] and the rope tension [N]
- free     (the aircraft alone, 8 coordinates, 16 states): S = [z_ddot] of B [m/s^2]

Rope tension: with the load's acceleration xi_L_ddot and the unit vector e from the load to B,
T = (m_L (xi_L_ddot - g^I) - F_L) . e, the pull of the rope on the load (positive when taut), with
F_L the external force on the load (its disturbance d_L plus its drag).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import casadi as ca

from plant.aerodynamics import N_AERO, N_WIND
from plant.codegen import compile_function, compile_memoised
from plant.coordinates import FREE_UAV, LOAD, N_U, UAV
from plant.lagrangian import spd_solve
from plant.model import N_DIST, N_MASS_SCALES, Model


@dataclasses.dataclass(frozen=True)
class Integrators:
    """The compiled N-step integrators of one vehicle."""

    substeps: int
    carried: ca.Function
    tethered: ca.Function
    free: ca.Function


def _rk4_step(name: str, rhs: ca.Function, n_x: int) -> ca.Function:
    """One RK4 step x -> x_next with the signals of the first stage, from rhs(x,u,d,w,l,p,k) -> (x_dot, s)."""
    x = ca.SX.sym("x", n_x)
    u = ca.SX.sym("u", N_U)
    d = ca.SX.sym("d", N_DIST)
    w = ca.SX.sym("w", N_WIND)
    l = ca.SX.sym("l")
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", N_MASS_SCALES)
    k = ca.SX.sym("k", N_AERO)
    k1, s = rhs(x, u, d, w, l, p, k)
    k2, _ = rhs(x + h / 2 * k1, u, d, w, l, p, k)
    k3, _ = rhs(x + h / 2 * k2, u, d, w, l, p, k)
    k4, _ = rhs(x + h * k3, u, d, w, l, p, k)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        name, [x, u, d, w, l, h, p, k], [x_next, s], ["x", "u", "d", "w", "l", "h", "p", "k"], ["x_next", "s"]
    )


def _multi_step(name: str, step: ca.Function, n_x: int, substeps: int) -> ca.Function:
    """`substeps` RK4 steps in one function: (x0, u, D, W, l, h, p, k) -> (X, S)."""
    acc = step.mapaccum(f"{name}_acc", substeps, [0], [0])
    x0 = ca.MX.sym("x0", n_x)
    u = ca.MX.sym("u", N_U)
    D = ca.MX.sym("D", N_DIST, substeps)
    W = ca.MX.sym("W", N_WIND, substeps)
    l = ca.MX.sym("l")
    h = ca.MX.sym("h")
    p = ca.MX.sym("p", N_MASS_SCALES)
    k = ca.MX.sym("k", N_AERO)

    def held(value):
        return ca.repmat(value, 1, substeps)

    X, S = acc(x0, held(u), D, W, held(l), held(h), held(p), held(k))
    return ca.Function(name, [x0, u, D, W, l, h, p, k], [X, S], ["x0", "u", "D", "W", "l", "h", "p", "k"], ["X", "S"])


def _plant_inputs(model: Model) -> list:
    """The inputs of every right-hand side: (x, u, d, w, l, p, k)."""
    return [model.x, model.u, model.d, model.w, model.l, model.p, model.k_aero]


def rope_tension_expr(model: Model, xi_L_ddot: ca.SX, e: ca.SX) -> ca.SX:
    """T = (m_L (xi_L_ddot - g^I) - F_L) . e [N] (see module docstring)."""
    v = model.vehicle
    g_vec = ca.vertcat(0, 0, -v.g)
    return ca.dot(model.load_mass * (xi_L_ddot - g_vec) - model.d_external[3:6], e)


def carried_rhs(model: Model) -> ca.Function:
    """UAV-coordinate dynamics (the cheapest of the two sets) with [T, z_L, z_L_dot] as signals."""
    n = UAV.n_q
    q_ddot = model.phi_expr[n:]
    J_L = model.lag.J_p["load"]
    xi_L_dot = J_L @ model.qdot
    xi_L_ddot = J_L @ q_ddot + ca.jtimes(xi_L_dot, model.q, model.qdot)
    e = model.kin.R_L @ ca.DM([0, 0, 1])
    T = rope_tension_expr(model, xi_L_ddot, e)
    signals = ca.vertcat(T, model.kin.xi_L[2], xi_L_dot[2])
    return ca.Function("carried_rhs", _plant_inputs(model), [model.phi_expr, signals])


def tethered_rhs(model: Model) -> ca.Function:
    """Load-coordinate dynamics with xi_L held (load resting, rope taut) and [lambda_z, T] signals.

    With S = [I_3 0] selecting xi_L, M q_ddot + C q_dot + G = theta + S^T lambda and xi_L_ddot = 0:
    the free coordinates r obey M_rr q_ddot_r = (theta - C q_dot - G)_r and the ground reaction is
    lambda = M_xi,r q_ddot_r - (theta - C q_dot - G)_xi.
    """
    n = LOAD.n_q
    xi = LOAD.qs("x_L", "y_L", "z_L")
    free = [i for i in range(n) if i not in xi]
    lag = model.lag
    rhs = model.theta_expr - lag.C_qdot - lag.G
    M = lag.M
    q_ddot_r = spd_solve(M[free, free], rhs[free])
    lam = M[xi, free] @ q_ddot_r - rhs[xi]
    q_ddot = ca.SX.zeros(n)
    q_ddot[free] = q_ddot_r
    qdot = model.qdot
    qdot_held = ca.SX(qdot)
    for i in xi:
        qdot_held[i] = 0
    # the load is at rest: the gravity, ground reaction and disturbance on it balance the rope's pull
    v = model.vehicle
    e = model.kin.R_L @ ca.DM([0, 0, 1])
    T = -ca.dot(lam + ca.vertcat(0, 0, -model.load_mass * v.g) + model.d_external[3:6], e)
    x_dot = ca.cse(ca.vertcat(qdot_held, q_ddot))
    return ca.Function("tethered_rhs", _plant_inputs(model), [x_dot, ca.vertcat(lam[2], T)])


def free_rhs(model: Model) -> ca.Function:
    """Dynamics of the aircraft alone, with the vertical acceleration of B as signal."""
    n = FREE_UAV.n_q
    z_ddot = model.phi_expr[n + FREE_UAV.q("z")]
    return ca.Function("free_rhs", _plant_inputs(model), [model.phi_expr, z_ddot])


def build_integrators(
    uav_model: Model,
    load_model: Model,
    free_model: Model,
    substeps: int,
    compiled: bool = True,
    cache_dir: Path | None = None,
) -> Integrators:
    """The three N-step integrators of a vehicle, compiled to C and cached unless `compiled` is False.

    The models must be plant models (`Model(vehicle, coordinates, plant=True)`).
    """
    if uav_model.coords is not UAV or load_model.coords is not LOAD or free_model.coords is not FREE_UAV:
        raise ValueError("build_integrators needs the UAV-coordinate, load-coordinate and free-aircraft models")
    if not (uav_model.plant and load_model.plant and free_model.plant):
        raise ValueError("build_integrators needs plant models (Model(..., plant=True))")
    models = {"carried": uav_model, "tethered": load_model, "free": free_model}
    functions = {}
    for name, model in models.items():
        f = integrator_function(name, model, substeps)
        functions[name] = compile_function(f, cache_dir) if compiled else f
    return Integrators(substeps=substeps, **functions)


INTEGRATOR_PARTS = ("carried", "tethered", "free")  # the three sets of dynamics of the plant


def integrator_name(part: str, substeps: int) -> str:
    """The name of the compiled N-step integrator of `part` (one of `INTEGRATOR_PARTS`)."""
    return f"tiltrotor_{part}_{substeps}"


def integrator_function(part: str, model: Model, substeps: int) -> ca.Function:
    """The `substeps`-step RK4 integrator of `part` ("carried": UAV coordinates, "tethered": load
    coordinates, "free": the aircraft alone) from its plant model."""
    rhs, n_x = {
        "carried": (carried_rhs, UAV.n_x),
        "tethered": (tethered_rhs, LOAD.n_x),
        "free": (free_rhs, FREE_UAV.n_x),
    }[part]
    return _multi_step(integrator_name(part, substeps), _rk4_step(f"{part}_rk4", rhs(model), n_x), n_x, substeps)


def memoised_integrators(
    vehicle, coordinates: dict, key: str, substeps: int, cache_dir: Path | None = None
) -> Integrators:
    """The compiled integrators of `vehicle` through the memo of `plant.codegen.compile_memoised`:
    a plant model (`Model(vehicle, coordinates[part], plant=True)`) is built only for a part whose
    library is not known for `key` (what the code depends on: `PlantCode.key_of`) and these sources."""

    def build(part):
        return lambda: integrator_function(part, Model(vehicle, coordinates[part], plant=True), substeps)

    functions = {
        part: compile_memoised(integrator_name(part, substeps), key, build(part), cache_dir=cache_dir)
        for part in INTEGRATOR_PARTS
    }
    return Integrators(substeps=substeps, **functions)
