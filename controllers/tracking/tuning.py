"""Tuning of the chapter 3 MPCs (3.48)-(3.50), shared by the LTI-MPC and the LTV-MPC.

Weights by Bryson's rule. The thesis's (3.49) is cut off in the text after 13 of its 28 diagonal
entries; the visible ones are used as printed for the coordinates (x, y, z: 40, 40, 20 over 2^2;
phi, theta: 5, psi: 10, gamma: 10, alpha: 0.1 over (pi/2)^2), and the rest is our choice after the
same rule with chapter 4's complete (4.108) as pattern: rates 10/2^2 (linear), 1/(pi/2)^2 (angular,
psi_dot 10, alpha_dot 0.1), integrals 10, 10, 10, 5, previous input deviations R/10.
R is (3.50) as printed, with the equilibrium inputs of our model.
State-error bounds (3.48): position errors +-1 m, angle errors +-0.8 rad; rates free; soft by
default, with an exact penalty (see `controllers.linear.soft` and docs/decisions.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.linear.augmented import IncrementalLayout
from plant.coordinates import LOAD

HALF_PI_SQ = (np.pi / 2) ** 2


@dataclasses.dataclass(frozen=True)
class Chapter3Tuning:
    """Horizons, sampling time, weights and bounds of a chapter 3 MPC."""

    N_p: int = 100  # prediction horizon [steps]
    N_c: int = 10  # control horizon [steps]
    period_s: float = 0.012  # sampling time [s]
    backend: str = "daqp"  # QP back-end
    prestabilize: bool = True  # closed-loop parametrisation of the increments (see controllers.linear.condensed)
    terminal_set: bool = True  # the LTI-MPC's terminal constraint x_bar_{k+N_p} in Omega (3.29)
    position_error: float = 1.0  # |x_L - x_tr| etc. bound (3.48) [m]
    angle_error: float = 0.8  # |phi - phi_eq| etc. bound (3.48) [rad]
    delta_u_max: tuple[float, float, float, float] = (1.0, 1.0, 0.2, 0.2)  # V for the terminal set [N, N m]
    position_weight: float = 1.0  # scales the position weights of Q (3.49) [-] (SITL parameter TR_MPC_QPOS)
    input_weight: float = 1.0  # scales R (3.50) and its copy in Q [-] (SITL parameter TR_MPC_R)
    # the state-error rows (3.30)/(3.45) (and the terminal set (3.29)) soft with one slack and an exact
    # penalty (controllers.linear.soft); False: hard, as printed in the thesis
    soft_state_constraints: bool = True
    soft_penalty: float = 1e3  # rho_1 of the slack [cost units per unit of relative violation]

    def weights(self, u_eq: np.ndarray, layout: IncrementalLayout) -> tuple[np.ndarray, np.ndarray]:
        """(Q, R): Q (n_bar x n_bar) of (3.49) completed as documented, R of (3.50)."""
        q_pos = {
            "x_L": self.position_weight * 40 / 4,
            "y_L": self.position_weight * 40 / 4,
            "z_L": self.position_weight * 20 / 4,
        }
        q_ang = {"phi_L": 5, "theta_L": 5, "psi_L": 10, "gamma_1": 10, "gamma_2": 10, "alpha_R": 0.1, "alpha_L": 0.1}
        qd_ang = {"phi_L": 1, "theta_L": 1, "psi_L": 10, "gamma_1": 1, "gamma_2": 1, "alpha_R": 0.1, "alpha_L": 0.1}
        q = [q_pos[n] if n in q_pos else q_ang[n] / HALF_PI_SQ for n in LOAD.q_names]
        qd = [10 / 4 if n in q_pos else qd_ang[n] / HALF_PI_SQ for n in LOAD.q_names]
        integrals = [10.0, 10.0, 10.0, 5.0]
        f_range = 15.0 - np.asarray(u_eq[:2])
        tau_range = 2.0 - np.asarray(u_eq[2:])
        r = self.input_weight * np.concatenate([200.0 / f_range**2, 1000.0 / tau_range**2])
        Q = np.diag(np.concatenate([q, qd, integrals, r / 10.0]))
        if Q.shape[0] != layout.n_bar:
            raise ValueError("weights do not match the incremental layout")
        return Q, np.diag(r)

    def state_bounds(self, layout: IncrementalLayout) -> tuple[np.ndarray, np.ndarray]:
        """(x_min, x_max) on x_bar: (3.48) on the coordinates, free elsewhere."""
        x_max = np.full(layout.n_bar, np.inf)
        for name in LOAD.q_names:
            x_max[LOAD.q(name)] = self.position_error if name in ("x_L", "y_L", "z_L") else self.angle_error
        return -x_max, x_max
