"""Hover equilibria and feed-forward inputs.

`hover_trim` solves the equilibrium of the Euler-Lagrange model at rest, G(q) = theta(q, 0, u, 0)
with q_dot = 0, for a given position and yaw, in either perspective (4.86), (3.47). The four
position/yaw coordinates are fixed; the remaining six coordinates and the four inputs are the ten
unknowns of ten equations, solved by Newton's method with the exact CasADi Jacobian.

`feedforward_input` gives the input that best realises a desired acceleration of the generalized
coordinates along a reference, by the left pseudo-inverse of the input matrix (3.58), (4.93):
    u_tr = (B^T B)^-1 B^T (M(q) q_ddot + C(q, q_dot) q_dot + G(q))
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from plant.coordinates import INPUT_NAMES, N_U, Coordinates, Perspective
from plant.model import N_DIST, Model

FIXED_COORDINATES = {
    "uav": ("x", "y", "z", "psi"),
    "load": ("x_L", "y_L", "z_L", "psi_L"),
    "free_uav": ("x", "y", "z", "psi"),
}


class TrimError(RuntimeError):
    """The equilibrium equations have no solution near the initial guess."""


@dataclasses.dataclass(frozen=True)
class Trim:
    """A hover equilibrium: coordinates q [m, rad], input u [N, N, N m, N m], in `coords` order."""

    coords: Coordinates
    q: np.ndarray
    u: np.ndarray
    residual: float  # max |G - theta| at the solution [N or N m]

    @property
    def x(self) -> np.ndarray:
        """The state [q, 0]."""
        return np.concatenate([self.q, np.zeros_like(self.q)])

    def as_dict(self) -> dict:
        """{"perspective", "q": {name: value}, "u": {name: value}} with the free coordinates of q."""
        fixed = FIXED_COORDINATES[self.coords.name]

        def clean(v: float) -> float:  # round-off below 1e-14 printed as 0
            return 0.0 if abs(v) < 1e-14 else float(v)

        return {
            "perspective": self.coords.name,
            "q": {n: clean(v) for n, v in zip(self.coords.q_names, self.q, strict=False) if n not in fixed},
            "u": {n: clean(v) for n, v in zip(INPUT_NAMES, self.u, strict=False)},
        }


def hover_trim(
    model: Model, position=(0.0, 0.0, 0.0), psi: float = 0.0, l: float | None = None, tol: float = 1e-12
) -> Trim:
    """Hover equilibrium of `model` with the body of its perspective at `position` [m], yaw `psi` [rad].

    In the UAV perspective `position` is that of B; in the load perspective, of the load.
    """
    coords = model.coords
    if coords.name not in FIXED_COORDINATES:
        raise ValueError(f"no hover trim is defined for the {coords.name} coordinates")
    l = model.vehicle.l if l is None else float(l)
    fixed_names = FIXED_COORDINATES[coords.name]
    fixed_idx = coords.qs(*fixed_names)
    free_idx = [i for i in range(coords.n_q) if i not in fixed_idx]
    z = ca.SX.sym("z", len(free_idx) + N_U)
    q = ca.SX.zeros(coords.n_q)
    for k, i in enumerate(fixed_idx):
        q[i] = (list(position) + [psi])[k]
    for k, i in enumerate(free_idx):
        q[i] = z[k]
    u = z[len(free_idx) :]
    residual = model.G(q, l) - model.theta(q, ca.SX.zeros(coords.n_q), u, ca.SX.zeros(N_DIST), l)
    g = ca.Function("trim_residual", [z], [residual])
    has_load = "load" in model.lag.bodies
    weight = (model.vehicle.m_total if has_load else model.vehicle.m_uav) * model.vehicle.g
    guess = np.zeros(len(free_idx) + N_U)
    guess[len(free_idx) : len(free_idx) + 2] = weight / 2
    solver = ca.rootfinder("trim", "newton", g, {"abstol": tol, "max_iter": 50, "error_on_fail": False})
    sol = np.asarray(solver(guess)).ravel()
    res = float(np.max(np.abs(np.asarray(g(sol)))))
    if not np.all(np.isfinite(sol)) or res > 1e-8:
        raise TrimError(f"no hover equilibrium found (residual {res:.3g})")
    q_num = np.zeros(coords.n_q)
    q_num[fixed_idx] = list(position) + [psi]
    q_num[free_idx] = sol[: len(free_idx)]
    return Trim(coords=coords, q=q_num, u=sol[len(free_idx) :], residual=res)


def hover_trim_perspective(
    model_uav: Model, model_load: Model, perspective: Perspective, position=(0.0, 0.0, 0.0), psi: float = 0.0
) -> Trim:
    """`hover_trim` in the requested perspective."""
    model = model_uav if perspective is Perspective.UAV else model_load
    return hover_trim(model, position, psi)


def feedforward_input(model: Model, q, q_dot, q_ddot, l: float | None = None) -> np.ndarray:
    """u_tr of (3.58) / (4.93): the least-squares input producing q_ddot at (q, q_dot), no disturbance.

    With M q_ddot + C q_dot + G = B(q) u + theta_fr(q_dot) (A.3), the friction part theta_fr is
    the theta at u = 0; u_tr = pinv(B) (M q_ddot + C q_dot + G - theta_fr), pinv(B) = (B^T B)^-1 B^T.
    """
    l = model.vehicle.l if l is None else float(l)
    q, q_dot, q_ddot = (np.asarray(a, dtype=float) for a in (q, q_dot, q_ddot))
    M = np.asarray(model.M(q, l))
    h = np.asarray(model.C_qdot(q, q_dot, l)).ravel() + np.asarray(model.G(q, l)).ravel()
    theta_0 = np.asarray(model.theta(q, q_dot, np.zeros(N_U), np.zeros(N_DIST), l)).ravel()
    B = np.asarray(model.input_matrix(q, l))
    rhs = M @ q_ddot + h - theta_0
    u, *_ = np.linalg.lstsq(B, rhs, rcond=None)
    return u


def feedforward_function(model: Model) -> ca.Function:
    """CasADi function (q, q_dot, q_ddot, l) -> u_tr of (3.58) / (4.93), for compiling into loops.

    Same formula as `feedforward_input`, with pinv(B) = (B^T B)^-1 B^T formed symbolically.
    """
    lag = model.lag
    zero_u = ca.SX.zeros(N_U)
    zero_d = ca.SX.zeros(N_DIST)
    theta_0 = ca.substitute(model.theta_expr, ca.vertcat(model.u, model.d), ca.vertcat(zero_u, zero_d))
    theta_u = ca.substitute(model.theta_expr, model.d, zero_d)
    B = ca.jacobian(theta_u, model.u)
    q_ddot = ca.SX.sym("q_ddot", model.coords.n_q)
    rhs = lag.M @ q_ddot + lag.C_qdot + lag.G - theta_0
    u = ca.solve(B.T @ B, B.T @ rhs)
    return ca.Function(
        f"feedforward_{model.coords.name}",
        [model.q, model.qdot, q_ddot, model.l],
        [u],
        ["q", "q_dot", "q_ddot", "l"],
        ["u_tr"],
    )


def feedforward_window(model: Model, Q, Q_dot, Q_ddot, l: float | None = None) -> np.ndarray:
    """u_tr along n samples: rows of Q, Q_dot, Q_ddot (n x n_q) -> (n x 4)."""
    return np.array([feedforward_input(model, q, qd, qdd, l) for q, qd, qdd in zip(Q, Q_dot, Q_ddot, strict=False)])
