"""Aerodynamic drag of the aircraft and of the load in wind (not in the thesis; our model).

The thesis's plant (A.26)-(A.29) has no aerodynamics: its disturbances are forces d_B, d_L given
directly. To fly in wind (mean wind plus turbulence, `missions.turbulence`), each body feels a
quadratic drag from its velocity relative to the air, with the coefficients of the vehicle file
(`plant.vehicle.Aerodynamics`, k = rho C_D A / 2 [kg/m]):

    aircraft, at B:  v_r = xi_B_dot - w_B,  F_B = -|v_r| R_B diag(k_x, k_y, k_z) R_B^T v_r
    load:            v_r = xi_L_dot - w_L,  F_L = -k_L |v_r| v_r

with w_B, w_L the air velocities at the two bodies (inertial, m/s). The aircraft's drag areas are
along its body axes (the rotor disks seen from above are larger than the fuselage seen from
ahead); its force acts at B (centre of pressure at the geometric centre: no aerodynamic moment),
the load's at its centre. Both enter the Euler-Lagrange equations exactly like the disturbance
forces d_B (A.29) and d_L (A.48), so the plant's external force is d + F. Rotor inflow effects
(induced drag, blade flapping) are not modelled. See docs/decisions.md, "Wind: drag model".

`drag_expressions` builds the forces symbolically for the compiled plant; `drag_forces` evaluates
the same formula with numpy (for the reported state and the slack load).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

N_WIND = 6  # w = [w_B (3), w_L (3)]: air velocity at B and at the load, inertial [m/s]
N_AERO = 4  # k = [k_x, k_y, k_z, k_L]: rho C_D A / 2 of the aircraft's body axes and of the load [kg/m]


def _speed(v):
    return ca.sqrt(ca.dot(v, v))


def drag_expressions(R_B, v_B, v_L, w, k) -> ca.SX:
    """[F_B, F_L] (6,) inertial drag forces [N] as CasADi expressions (v_L None: no load, F_L = 0)."""
    v_r = v_B - w[0:3]
    F_B = -_speed(v_r) * (R_B @ (k[0:3] * (R_B.T @ v_r)))
    if v_L is None:
        return ca.vertcat(F_B, ca.SX.zeros(3))
    v_rL = v_L - w[3:6]
    return ca.vertcat(F_B, -k[3] * _speed(v_rL) * v_rL)


def drag_forces(R_B: np.ndarray, v_B: np.ndarray, v_L: np.ndarray, w: np.ndarray, k: np.ndarray) -> np.ndarray:
    """[F_B, F_L] (6,) inertial drag forces [N] (numpy; the same formula as `drag_expressions`)."""
    v_r = np.asarray(v_B, dtype=float) - w[0:3]
    F_B = -np.linalg.norm(v_r) * (R_B @ (k[0:3] * (R_B.T @ v_r)))
    return np.r_[F_B, load_drag(v_L, w[3:6], float(k[3]))]


def load_drag(v_L: np.ndarray, w_L: np.ndarray, k_L: float) -> np.ndarray:
    """F_L = -k_L |v_r| v_r (3,) [N] of the load moving at v_L in air moving at w_L [m/s]."""
    v_r = np.asarray(v_L, dtype=float) - np.asarray(w_L, dtype=float)
    return -k_L * np.linalg.norm(v_r) * v_r
