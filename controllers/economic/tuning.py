"""Tuning of the whole-body economic MPC (section 4.4.4): weights (4.108)-(4.109), bounds (4.110),
potentials (kappa, lambda, d^*, c), horizons and the solver's settings.

(4.108) is used as printed, in the UAV-perspective order of (A.11)
(x, y, z, phi, theta, psi, alpha_R, alpha_L, gamma_1, gamma_2, then the rates, then the integrals
of the x, y, z and psi errors). (4.109) with our model's equilibrium inputs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant.coordinates import UAV

HALF_PI_SQ = (np.pi / 2) ** 2


@dataclasses.dataclass(frozen=True)
class EmpcTuning:
    """Horizons, weights, bounds and solver settings of the EMPC (section 4.4.4)."""

    N_p: int = 10  # prediction horizon [steps]
    N_c: int = 5  # control horizon [steps]
    period_s: float = 0.012  # sampling time [s]
    kappa: float = 0.1  # attractive weight of (4.9) [1/m^2]
    lam: float = 15.0  # repulsive weight lambda of (4.9) [m^2]
    d_star: float | None = None  # safe distance d_l^* [m]; None: each obstacle's own (0.5 m in the thesis)
    c: int = 10  # look-ahead factor of chi_l (4.10): the reference is checked c N_p steps ahead [-]
    position_error: float = 1.0  # |x - x^goal| etc. bound (4.110) [m]
    angle_error: float = 0.5  # |phi - phi_eq| etc. bound (4.110) [rad]
    backend: str = "daqp"  # QP back-end of the sequential QP
    terminal_set: bool = True  # Delta x_tilde_{k+N_p} in Omega (4.18)
    prestabilize: bool = True  # closed-loop parametrisation delta_u = K x + z (see controllers.linear.condensed)
    avoid_load: str = "load"  # no-fly rows and repulsion beyond B: "rope" (the vertical segment B..B - l e_z),
    #                          "load" (the load's predicted centre, exact kinematics), "off" (B only, as the thesis)
    no_fly_margin: float = 0.05  # the no-fly zones are the obstacles grown by this margin [m]
    fence_swing_margin: float = 0.15  # extra margin of B at vertically unbounded obstacles (geofences), for the
    #                                   load's swing, which has no rows there [m]
    ground_clearance: float = 0.3  # the goal never puts the plumb load lower than this above the ground
    #                               (or than the reference does) [m]
    d_curvature: float = 0.3  # damped Gauss-Newton: the repulsive residual's slope 1/d^2 is capped at
    #                          1/d_curvature^2 in the QP (0: exact slope) [m]
    repel: str = "vehicle"  # what the repulsive potential acts on: "goal" (xi^goal and the load plumb below it)
    #                     or "vehicle" (the predicted B and load, as (4.9) prints it; noise-sensitive, see README)
    coordinate_filter_gain: float = 0.1  # complementary filter of the measured coordinates with the measured
    #                                     rates (1: raw measurements; see README) [-]
    goal_velocity: bool = False  # x^goal carries the goal's own velocity (True) or the reference's (4.106) [-]
    climb_rate_max: float | None = None  # bound on B's predicted vertical speed while avoiding (soft) [m/s]
    aircraft_floor: bool = False  # B's prediction kept as high as the goal's floor too (soft rows) [-]
    sqp_iterations: int = 1  # QPs per control step (1: real-time iteration)
    qp_iteration_limit: int = 300  # DAQP iterations per QP, the bound on a step's work; reached: fallback [-]
    slack_weight: float = 1e4  # quadratic weight rho_2 of the no-fly rows' slack [1/m^2]
    slack_linear_weight: float = 1e4  # linear weight rho_1 of the no-fly rows' slack [1/m]
    goal_speed_max: float = 1.0  # bound on the goal's horizontal speed relative to the path, per axis [m/s]
    goal_climb_speed_max: float = 0.25  # bound on the goal's vertical speed relative to the path [m/s]
    goal_decay_s: float = 1.0  # time constant of the goal's return to the path once no obstacle is switched on [s]
    terminal_input_fraction: float = 0.9  # |K x| bounded by this fraction of the input margins at hover in Omega [-]

    def weights(self, u_eq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Q, R): Q (24 x 24) of (4.108) as printed, R (4 x 4) of (4.109)."""
        q_coord = {
            "x": 10 / 4,
            "y": 10 / 4,
            "z": 10 / 4,
            "phi": 1 / HALF_PI_SQ,
            "theta": 1 / HALF_PI_SQ,
            "psi": 15 / HALF_PI_SQ,
            "alpha_R": 1 / HALF_PI_SQ,
            "alpha_L": 1 / HALF_PI_SQ,
            "gamma_1": 30 / HALF_PI_SQ,
            "gamma_2": 30 / HALF_PI_SQ,
        }
        q_rate = {
            "x": 5 / 4,
            "y": 5 / 4,
            "z": 5 / 4,
            "phi": 1 / 4,
            "theta": 1 / (np.pi / 3) ** 2,
            "psi": 1 / (np.pi / 3) ** 2,
            "alpha_R": 1 / (np.pi / 4) ** 2,
            "alpha_L": 1 / (3 * np.pi) ** 2,
            "gamma_1": 15 / (3 * np.pi) ** 2,
            "gamma_2": 15 / (3 * np.pi) ** 2,
        }
        integrals = [10.0, 10.0, 10.0, 5.0]
        Q = np.diag([q_coord[n] for n in UAV.q_names] + [q_rate[n] for n in UAV.q_names] + integrals)
        u_eq = np.asarray(u_eq, dtype=float)
        R = np.diag(np.concatenate([1.0 / (15.0 - u_eq[:2]) ** 2, 0.1 / (2.0 - u_eq[2:]) ** 2]))
        return Q, R

    def state_bounds(self, n_hat: int) -> tuple[np.ndarray, np.ndarray]:
        """(x_min, x_max) on Delta x_tilde (24): (4.110) on the coordinates, rates and integrals free."""
        x_max = np.full(n_hat, np.inf)
        for name in UAV.q_names:
            x_max[UAV.q(name)] = self.position_error if name in ("x", "y", "z") else self.angle_error
        return -x_max, x_max
