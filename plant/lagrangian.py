"""Euler-Lagrange equations of a chain of rigid bodies, built symbolically with CasADi.

Given the centre-of-mass position p_i(q) and the rotation R_i(q) (body to inertial) of every body as
CasADi expressions of the generalized coordinates q, this module forms (Appendix A.1):

- the kinetic energy K = sum_i 1/2 m_i |p_i_dot|^2 + 1/2 w_i^T I_i w_i            (A.4), (A.6)
  with the body angular velocity w_i = vee(R_i^T R_i_dot) = J_w,i(q) q_dot,
- the inertia matrix M(q) = sum_i m_i J_p,i^T J_p,i + J_w,i^T I_i J_w,i            (A.6)
- the potential energy U = sum_i m_i g z_i and G(q) = dU/dq                         (A.5), (A.7)
- the Coriolis matrix C(q, q_dot) by the Christoffel symbols of the first kind     (A.8)
  and, for the dynamics, the same vector C q_dot from each body's velocity-product
  accelerations (a third of the operations of M_dot q_dot - dK/dq, which equals it):
      C q_dot = sum_i m_i J_p,i^T (J_p,i_dot q_dot) + J_w,i^T (I_i J_w,i_dot q_dot + w_i x I_i w_i),
- the mappings of forces and torques to generalized forces                          (A.9), (A.10).

Nothing here knows about tilt-rotors: `plant.model` supplies the kinematics of both perspectives.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from plant.rotations import vee


@dataclasses.dataclass(frozen=True)
class Body:
    """A rigid body: mass [kg], inertia about its centre of mass in its own axes [kg m^2],
    centre-of-mass position p(q) in the inertial frame [m], rotation R(q) body -> inertial."""

    name: str
    mass: float | ca.SX  # an expression when the plant's masses are runtime parameters
    inertia: np.ndarray | ca.SX
    position: ca.SX
    rotation: ca.SX


def angular_velocity_jacobian(R: ca.SX, q: ca.SX) -> ca.SX:
    """J_w(q) with w^body = J_w q_dot, column k = vee(R^T dR/dq_k) (3 x n)."""
    n = q.numel()
    dR = ca.jacobian(ca.vec(R), q)  # 9 x n, column-major vec
    cols = []
    for k in range(n):
        dRk = ca.reshape(dR[:, k], 3, 3)
        cols.append(vee(R.T @ dRk))
    return ca.horzcat(*cols)


class Lagrangian:
    """Energies, M, C, G and force mappings of a set of bodies in coordinates q (CasADi SX)."""

    def __init__(self, q: ca.SX, qdot: ca.SX, bodies: list[Body], g: float):
        self.q = q
        self.qdot = qdot
        self.bodies = {b.name: b for b in bodies}
        self.g = g
        self.J_p = {b.name: ca.jacobian(b.position, q) for b in bodies}
        self.J_w = {b.name: angular_velocity_jacobian(b.rotation, q) for b in bodies}
        n = q.numel()
        M = ca.SX.zeros(n, n)
        for b in bodies:
            Jp, Jw = self.J_p[b.name], self.J_w[b.name]
            M += b.mass * (Jp.T @ Jp) + Jw.T @ _matrix(b.inertia) @ Jw
        self.M = M
        self.K = 0.5 * ca.dot(qdot, M @ qdot)
        self.U = sum(b.mass * g * b.position[2] for b in bodies)
        self.G = ca.gradient(self.U, q)
        self.M_dot = ca.jtimes(M, q, qdot)
        C_qdot = ca.SX.zeros(n)
        for b in bodies:
            Jp, Jw = self.J_p[b.name], self.J_w[b.name]
            inertia = _matrix(b.inertia)
            w = Jw @ qdot
            C_qdot += b.mass * Jp.T @ ca.jtimes(Jp @ qdot, q, qdot)
            C_qdot += Jw.T @ (inertia @ ca.jtimes(w, q, qdot) + ca.cross(w, inertia @ w))
        self.C_qdot = C_qdot

    def C_qdot_energy_form(self) -> ca.SX:
        """C q_dot as M_dot q_dot - dK/dq (the textbook form; equal to `C_qdot`, for tests)."""
        return ca.jtimes(self.M @ self.qdot, self.q, self.qdot) - ca.gradient(self.K, self.q)

    def christoffel_C(self) -> ca.SX:
        """C(q, q_dot) with entries c_kj = sum_i 1/2 (dm_kj/dq_i + dm_ki/dq_j - dm_ij/dq_k) q_dot_i (A.8)."""
        n = self.q.numel()
        dM = [ca.jacobian(self.M[:, j], self.q) for j in range(n)]  # dM[j][k, i] = d m_kj / d q_i
        C = ca.SX.zeros(n, n)
        for k in range(n):
            for j in range(n):
                c = 0
                for i in range(n):
                    c += 0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * self.qdot[i]
                C[k, j] = c
        return C

    def force_at(self, body_point: ca.SX, force_inertial: ca.SX) -> ca.SX:
        """Generalized force of a force f^I [N] applied at the point p(q): J_p^T f^I (A.9)."""
        return ca.jacobian(body_point, self.q).T @ force_inertial

    def torque_on(self, body: str, torque_body: ca.SX) -> ca.SX:
        """Generalized force of a torque [N m] on `body`, in the body's axes: J_w^T tau^body (A.10)."""
        return self.J_w[body].T @ torque_body

    def torque_on_inertial(self, body: str, torque_inertial: ca.SX) -> ca.SX:
        """Generalized force of a torque [N m] on `body`, in inertial axes."""
        R = self.bodies[body].rotation
        return self.J_w[body].T @ (R.T @ torque_inertial)


def _matrix(inertia):
    """An inertia as a CasADi matrix (numeric DM, or the SX expression it already is)."""
    return inertia if isinstance(inertia, ca.SX) else ca.DM(inertia)


def spd_solve(A: ca.SX, b: ca.SX) -> ca.SX:
    """x = A^-1 b for a symmetric positive definite SX matrix A by an unrolled LDL^T factorization.

    About a third of the operations of CasADi's generic symbolic QR for the dense 10 x 10 inertia
    matrix; M(q) is positive definite wherever the coordinates are regular.
    """
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        D[j] = A[j, j] - sum(L[j][k] * L[j][k] * D[k] for k in range(j)) if j else A[j, j]
        for i in range(j + 1, n):
            s = A[i, j] - sum(L[i][k] * L[j][k] * D[k] for k in range(j)) if j else A[i, j]
            L[i][j] = s / D[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum(L[i][k] * y[k] for k in range(i)) if i else b[i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / D[i] - sum(L[k][i] * x[k] for k in range(i + 1, n)) if i < n - 1 else y[i] / D[i]
    return ca.vertcat(*x)
