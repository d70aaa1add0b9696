"""Maps between the UAV coordinates (A.11) and the load coordinates (A.31) of the same mechanism.

Positions and attitudes (q) map by the kinematics of `plant.model`:
  UAV -> load:  R_L^I = R_B^I Ry(gamma_2) Rx(gamma_1),  xi_L = xi_B - R_L^I [0, 0, l]
  load -> UAV:  R_B^I = R_L^I (Ry(gamma_2) Rx(gamma_1))^T, xi_B = xi_L + R_L^I [0, 0, l]
gamma and alpha are the same numbers in both sets. Rates map by the Jacobian of the position map,
q_dot_L = (d q_L / d q_B) q_dot_B, computed by automatic differentiation. Yaw is unwrapped to the
branch nearest the source yaw, so maps round-trip for any psi.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from plant.coordinates import LOAD, UAV
from plant.model import rope_rotation
from plant.rotations import rot_zyx, wrap_angle


def _euler_near(R, psi_ref):
    theta = -ca.asin(R[2, 0])
    phi = ca.atan2(R[2, 1], R[2, 2])
    psi = psi_ref + wrap_angle(ca.atan2(R[1, 0], R[0, 0]) - psi_ref)
    return phi, theta, psi


class PerspectiveMap:
    """CasADi functions mapping states x = [q, q_dot] between UAV and load coordinates."""

    def __init__(self):
        l = ca.SX.sym("l")
        qB = ca.SX.sym("q_B", UAV.n_q)
        R_B = rot_zyx(qB[UAV.q("phi")], qB[UAV.q("theta")], qB[UAV.q("psi")])
        R_L = R_B @ rope_rotation(qB[UAV.q("gamma_1")], qB[UAV.q("gamma_2")])
        xi_L = qB[UAV.qs("x", "y", "z")] - R_L @ ca.vertcat(0, 0, l)
        eta_L = _euler_near(R_L, qB[UAV.q("psi")])
        qL_of_qB = ca.vertcat(xi_L, *eta_L, qB[UAV.qs("gamma_1", "gamma_2", "alpha_R", "alpha_L")])

        qL = ca.SX.sym("q_L", LOAD.n_q)
        R_L2 = rot_zyx(qL[LOAD.q("phi_L")], qL[LOAD.q("theta_L")], qL[LOAD.q("psi_L")])
        R_B2 = R_L2 @ rope_rotation(qL[LOAD.q("gamma_1")], qL[LOAD.q("gamma_2")]).T
        xi_B = qL[LOAD.qs("x_L", "y_L", "z_L")] + R_L2 @ ca.vertcat(0, 0, l)
        eta_B = _euler_near(R_B2, qL[LOAD.q("psi_L")])
        qB_of_qL = ca.vertcat(xi_B, *eta_B, qL[LOAD.qs("alpha_R", "alpha_L", "gamma_1", "gamma_2")])

        qdB = ca.SX.sym("q_dot_B", UAV.n_q)
        qdL = ca.SX.sym("q_dot_L", LOAD.n_q)
        xB, xL = ca.vertcat(qB, qdB), ca.vertcat(qL, qdL)
        self.uav_to_load = ca.Function(
            "uav_to_load", [xB, l], [ca.vertcat(qL_of_qB, ca.jacobian(qL_of_qB, qB) @ qdB)], ["x_B", "l"], ["x_L"]
        )
        self.load_to_uav = ca.Function(
            "load_to_uav", [xL, l], [ca.vertcat(qB_of_qL, ca.jacobian(qB_of_qL, qL) @ qdL)], ["x_L", "l"], ["x_B"]
        )
        self.jacobian_uav_to_load = ca.Function("dqL_dqB", [qB, l], [ca.jacobian(qL_of_qB, qB)], ["q_B", "l"], ["J"])
        self.jacobian_load_to_uav = ca.Function("dqB_dqL", [qL, l], [ca.jacobian(qB_of_qL, qL)], ["q_L", "l"], ["J"])

    def to_load(self, x_B, l: float) -> np.ndarray:
        """Load-coordinate state of a UAV-coordinate state (rope length l [m])."""
        return np.asarray(self.uav_to_load(x_B, l)).ravel()

    def to_uav(self, x_L, l: float) -> np.ndarray:
        """UAV-coordinate state of a load-coordinate state (rope length l [m])."""
        return np.asarray(self.load_to_uav(x_L, l)).ravel()
