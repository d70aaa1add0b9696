"""The one place where the thesis's frames meet MAVLink's.

Thesis (physics): inertial ENU-like frame, x east, y north, z up (`missions.geodesy`); body frame
x forward, y left, z up (FLU); attitude R_B^I = Rz(psi) Ry(theta) Rx(phi) (A.12).
MAVLink/PX4: inertial NED (x north, y east, z down); body FRD (x forward, y right, z down);
attitude as ZYX Euler angles (roll, pitch, yaw) or a quaternion of R_FRD^NED.

    v_NED = T v_ENU with T = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]
    v_FRD = F v_FLU with F = diag(1, -1, -1)
    R_FRD^NED = T R_B^I F

Consequences (tested): roll_NED = phi, pitch_NED = -theta (the thesis's positive theta is nose
down), yaw_NED = pi/2 - psi (north = 0, clockwise); body rates (p, q, r) = (w_x, -w_y, -w_z).

Rates and velocities (for ODOMETRY): body rates <-> the thesis's Euler rates through W_eta (A.17);
inertial velocity <-> body FRD velocity through R_B^I and F.
"""

from __future__ import annotations

import numpy as np

from plant.rotations import euler_rate_matrix, euler_zyx, rot_zyx, wrap_angle

T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v) -> np.ndarray:
    """A vector (or rows of vectors) from the thesis's inertial axes to NED."""
    return np.asarray(v, dtype=float) @ T_NED_ENU.T


def ned_to_enu(v) -> np.ndarray:
    """A vector (or rows of vectors) from NED to the thesis's inertial axes."""
    return np.asarray(v, dtype=float) @ T_NED_ENU  # T is its own inverse


def flu_to_frd(v) -> np.ndarray:
    """A body vector (or rows) from the thesis's body axes (FLU) to FRD; also body rates."""
    return np.asarray(v, dtype=float) @ F_FRD_FLU


frd_to_flu = flu_to_frd  # F is its own inverse


def attitude_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of MAVLink from the thesis's ZYX Euler angles of B [rad]."""
    R = T_NED_ENU @ rot_zyx(phi, theta, psi) @ F_FRD_FLU
    return euler_zyx(R)


def attitude_from_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The thesis's (phi, theta, psi) [rad] from MAVLink's (roll, pitch, yaw) [rad]."""
    R = T_NED_ENU @ rot_zyx(roll, pitch, yaw) @ F_FRD_FLU
    return euler_zyx(R)


def quaternion_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """[w, x, y, z] of R_FRD^NED (MAVLink ATTITUDE_QUATERNION convention), w >= 0."""
    R = T_NED_ENU @ rot_zyx(phi, theta, psi) @ F_FRD_FLU
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def body_rates_from_euler_rates(phi: float, theta: float, eta_dot) -> np.ndarray:
    """Body angular velocity (p, q, r) in FRD [rad/s] from the thesis's Euler rates
    eta_dot = (phi_dot, theta_dot, psi_dot) [rad/s]: omega^B = W_eta(phi, theta) eta_dot (A.17) in
    FLU, then FLU -> FRD."""
    return flu_to_frd(euler_rate_matrix(phi, theta) @ np.asarray(eta_dot, dtype=float))


def euler_rates_from_body_rates(phi: float, theta: float, rates_frd) -> np.ndarray:
    """The thesis's Euler rates (phi_dot, theta_dot, psi_dot) [rad/s] from body FRD rates
    (p, q, r) [rad/s]: the inverse of `body_rates_from_euler_rates` (W_eta is singular at
    theta = +-pi/2, where the ZYX angles themselves are)."""
    return np.linalg.solve(euler_rate_matrix(phi, theta), frd_to_flu(rates_frd))


def velocity_enu_to_frd(phi: float, theta: float, psi: float, v_enu) -> np.ndarray:
    """An inertial velocity [m/s] in the thesis's axes expressed in body FRD axes (MAVLink
    ODOMETRY's child frame): v_FRD = F R_B^I^T v_I."""
    return flu_to_frd(rot_zyx(phi, theta, psi).T @ np.asarray(v_enu, dtype=float))


def velocity_frd_to_enu(phi: float, theta: float, psi: float, v_frd) -> np.ndarray:
    """Inverse of `velocity_enu_to_frd`: v_I = R_B^I F v_FRD [m/s]."""
    return rot_zyx(phi, theta, psi) @ frd_to_flu(v_frd)


def quaternion_to_attitude(q) -> np.ndarray:
    """The thesis's (phi, theta, psi) [rad] from a MAVLink [w, x, y, z] quaternion of R_FRD^NED."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    R_ned = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return euler_zyx(T_NED_ENU @ R_ned @ F_FRD_FLU)


def yaw_ned_from_psi(psi: float) -> float:
    """MAVLink yaw [rad] (from north, clockwise, in [-pi, pi)) of the thesis's psi [rad] (from east, counter-clockwise)."""
    return wrap_angle(np.pi / 2 - psi)


def psi_from_yaw_ned(yaw: float) -> float:
    """The thesis's psi [rad] (in [-pi, pi)) of a MAVLink yaw [rad]; the inverse of `yaw_ned_from_psi`."""
    return wrap_angle(np.pi / 2 - yaw)
