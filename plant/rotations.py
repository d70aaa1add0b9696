"""Elementary rotations, ZYX Euler angles and angle wrapping, for CasADi symbols and numpy arrays alike.

Conventions of the thesis (A.12): R = Rz(psi) Ry(theta) Rx(phi) maps body to inertial axes; the
body angular velocity is omega^B = W_eta(eta) eta_dot with W_eta of (A.17).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle):
    """The angle [rad] wrapped to [-pi, pi): (angle + pi) mod 2 pi - pi, the one angle wrap of the project.

    A Python or numpy float gives a float, an array (any shape) an array of the same shape, a CasADi
    expression an expression. The CasADi form (C fmod, moved to [0, 2 pi) like Python's and numpy's
    floor-mod) gives the same numbers bit for bit as the numeric one, and d wrap(a) / da = 1 away
    from the cut at a = pi (mod 2 pi). Yaw errors and differences of yaw angles are wrapped with it;
    references and states keep continuous (unwrapped) yaw.
    """
    if isinstance(angle, (ca.SX, ca.MX, ca.DM)):
        m = ca.fmod(angle + math.pi, TWO_PI)  # in (-2 pi, 2 pi), the sign of the dividend
        return ca.if_else(m < 0, m + TWO_PI, m) - math.pi
    if isinstance(angle, (int, float)):
        return (float(angle) + math.pi) % TWO_PI - math.pi
    return (np.asarray(angle, dtype=float) + math.pi) % TWO_PI - math.pi


def _lib(x):
    return ca if isinstance(x, (ca.SX, ca.MX, ca.DM)) else np


def _mat(rows, like):
    if isinstance(like, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    return np.array(rows, dtype=float)


def rot_x(a):
    """Rotation by a [rad] about x."""
    m = _lib(a)
    c, s = m.cos(a), m.sin(a)
    return _mat([[1, 0, 0], [0, c, -s], [0, s, c]], a)


def rot_y(a):
    """Rotation by a [rad] about y."""
    m = _lib(a)
    c, s = m.cos(a), m.sin(a)
    return _mat([[c, 0, s], [0, 1, 0], [-s, 0, c]], a)


def rot_z(a):
    """Rotation by a [rad] about z."""
    m = _lib(a)
    c, s = m.cos(a), m.sin(a)
    return _mat([[c, -s, 0], [s, c, 0], [0, 0, 1]], a)


def rot_zyx(phi, theta, psi):
    """R_B^I of (A.12): Rz(psi) Ry(theta) Rx(phi)."""
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def euler_rate_matrix(phi, theta):
    """W_eta of (A.17): omega^B = W_eta [phi_dot, theta_dot, psi_dot]."""
    m = _lib(phi)
    cf, sf, ct, st = m.cos(phi), m.sin(phi), m.cos(theta), m.sin(theta)
    return _mat([[1, 0, -st], [0, cf, sf * ct], [0, -sf, cf * ct]], phi)


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles [phi, theta, psi] [rad] of a rotation matrix (numpy), theta in (-pi/2, pi/2)."""
    theta = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    phi = np.arctan2(R[2, 1], R[2, 2])
    psi = np.arctan2(R[1, 0], R[0, 0])
    return np.array([phi, theta, psi])


def euler_zyx_sym(R):
    """ZYX Euler angles [phi, theta, psi] of a CasADi rotation matrix expression."""
    theta = -ca.asin(R[2, 0])
    phi = ca.atan2(R[2, 1], R[2, 2])
    psi = ca.atan2(R[1, 0], R[0, 0])
    return ca.vertcat(phi, theta, psi)


def vee(S):
    """The vector w of a skew-symmetric matrix S = S(w) (CasADi or numpy)."""
    if isinstance(S, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def skew(w):
    """S(w), the matrix of the cross product w x (.)."""
    return _mat([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], w)
