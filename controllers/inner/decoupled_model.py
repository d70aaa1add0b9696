"""The decoupled inner-loop model (B.1), (B.4) of q1 = [z, phi, theta, psi, alpha_R, alpha_L].

Appendix B splits the UAV-perspective model (A.22) into the inner subsystem q1 = [z, eta, alpha]
(B.1) and the outer one q2 = [x, y, gamma] (B.2) with M_q1 = I_q1 M I_q1^T, G_q1 = I_q1 G,
B_q1 = I_q1 B (B.3), after four assumptions on the inertia matrix (A.23):

1. the main body's centre of mass at B (d_C1^B = 0), equal rotor groups on the Y^B axis
   (m_2 = m_3, d_C2^B = [0, d_C2y, 0] = -d_C3^B), and m_4 << m: no attitude-position coupling
   (m_12 = 0);
2. no altitude / rope-angle coupling (m_15 = [i j 0] m_15);
3. no attitude / tilt coupling (m_23 = m_24 = 0);
4. no attitude / load coupling (m_25 = 0).

Nothing is typed in: the inertia matrix and gravity come from the project's Lagrangian
(`plant.model.Model`) of the vehicle *modified by assumption 1*, evaluated with x = y = 0 and
gamma = 0, and the input matrix B(q) from the Lagrangian of the *unmodified* vehicle (assumption
1 is about the inertia matrix; the thrust moments of (A.27) keep the vehicle's lever arms).

Decisions (README, "Inner loop (Appendix B)"):

- The load is taken as a point mass at the hinge B (the model is evaluated with rope length 0).
  Assumptions 2 and 4 remove the load's coupling to q1, but the literal sub-matrix I_q1 M I_q1^T at
  l = 1 m keeps the load's m_4 l^2 in the attitude block (0.09 kg m^2 against 0.0017 kg m^2 in
  pitch): the aircraft, whose load hangs on a hinge, does not feel that inertia, and an inversion
  with it over-drives pitch fifty-fold. Its weight stays in the z row (m = m_1 + ... + m_4).
- Assumption 3 is applied in full: besides m_23 = m_24 = 0, the attitude inertia W^T J W is taken
  at alpha = 0 (the tilt-dependence of J is the same attitude / tilt coupling, through the
  Coriolis terms). Then alpha_dot does not enter y_ddot, and the vector relative degree is
  exactly {4, 4, 4, 4} after the dynamic extension (B.9) - (B.10).
- C_q1(q1, q1_dot) q1_dot is formed from the decoupled M_q1 itself (M_dot q_dot - dK/dq), so that
  the decoupled model is a Lagrangian system of its own (M_dot - 2C skew).
- mu_q1 = 0: hinge friction acts on gamma only (A.28).

State-space (B.4): x = [q1, q1_dot] (12), x_dot = [q1_dot, M^-1 (B u + delta - C q1_dot - G)].
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from plant.coordinates import N_U, UAV, Coordinates
from plant.model import Model
from plant.vehicle import RigidBody, Vehicle

Q1 = Coordinates("q1", ("z", "phi", "theta", "psi", "alpha_R", "alpha_L"))
OUTPUT_NAMES = ("z", "phi", "theta", "psi")  # h_q1 of (B.5)
N_Y = len(OUTPUT_NAMES)
TILT_NAMES = ("alpha_R", "alpha_L")


def assumption_one_vehicle(vehicle: Vehicle) -> Vehicle:
    """The vehicle as assumption 1 of B.1 sees it: d_C1 = 0, m_2 = m_3, d_C2 = [0, d_y, 0] = -d_C3."""
    m_rotor = 0.5 * (vehicle.right_thruster.mass + vehicle.left_thruster.mass)
    d_y = 0.5 * (abs(vehicle.right_thruster.d_B[1]) + abs(vehicle.left_thruster.d_B[1]))
    side_R = np.sign(vehicle.right_thruster.d_B[1]) or -1.0
    main = dataclasses.replace(vehicle.main_body, d_B=np.zeros(3))
    right = RigidBody(m_rotor, np.array([0.0, side_R * d_y, 0.0]), vehicle.right_thruster.inertia)
    left = RigidBody(m_rotor, np.array([0.0, -side_R * d_y, 0.0]), vehicle.left_thruster.inertia)
    return dataclasses.replace(vehicle, main_body=main, right_thruster=right, left_thruster=left)


def embed_q1(q1) -> ca.SX:
    """The UAV-perspective q (A.11) with q1 in place and x = y = gamma_1 = gamma_2 = 0."""
    q = ca.SX.zeros(UAV.n_q)
    for k, name in enumerate(Q1.q_names):
        q[UAV.q(name)] = q1[k]
    return q


def q1_indices() -> list[int]:
    """Indices of q1 in the UAV-perspective q (A.11): I_q1 of (B.1) as a list."""
    return UAV.qs(*Q1.q_names)


def x1_from_uav(x_uav: np.ndarray) -> np.ndarray:
    """The decoupled state [q1, q1_dot] (12) from a UAV-perspective state (20)."""
    idx = q1_indices()
    return np.concatenate([x_uav[idx], x_uav[[UAV.n_q + i for i in idx]]])


@dataclasses.dataclass(frozen=True)
class HoverQ1:
    """q1 [m, rad] and u [N, N, N m, N m] of the full model's hover trim."""

    q1: np.ndarray
    u: np.ndarray


class DecoupledModel:
    """The decoupled inner-loop model (B.1) as CasADi expressions and functions.

    Symbols: `q` (6), `q_dot` (6), `u` = [f_R, f_L, tau_alpha_R, tau_alpha_L] (4), `delta` (6,
    generalized disturbance of (B.3)). Expressions: `M` (6 x 6), `C_qdot` (6), `G` (6), `B` (6 x 4).
    Functions: `phi(x, u, delta)` -> x_dot (B.4); `matrices(q, q_dot)` -> (M, C q_dot, G, B).
    """

    coords = Q1

    def __init__(self, vehicle: Vehicle, load_at_hinge: bool = True):
        """`load_at_hinge=False` keeps the load at the end of its rope (the literal I_q1 M I_q1^T
        with gamma = 0), for comparison; see the module docstring."""
        self.vehicle = vehicle
        l_model = 0.0 if load_at_hinge else vehicle.l
        inertial = Model(assumption_one_vehicle(vehicle), UAV)
        actuated = Model(vehicle, UAV)
        self.q = q = ca.SX.sym("q1", Q1.n_q)
        self.q_dot = q_dot = ca.SX.sym("q1_dot", Q1.n_q)
        self.u = u = ca.SX.sym("u", N_U)
        self.delta = delta = ca.SX.sym("delta", Q1.n_q)
        idx = q1_indices()
        q_full = embed_q1(q)
        # assumption 3 in full: the (z, eta) block at alpha = 0, no (z, eta) / alpha coupling
        q_untilted = ca.substitute(q_full, q[[Q1.q(n) for n in TILT_NAMES]], ca.SX.zeros(2))
        M_full = inertial.M(q_full, l_model)
        M_untilted = inertial.M(q_untilted, l_model)
        y_idx = [UAV.q(n) for n in OUTPUT_NAMES]
        a_idx = [UAV.q(n) for n in TILT_NAMES]
        M = ca.SX.zeros(Q1.n_q, Q1.n_q)
        M[0:N_Y, 0:N_Y] = M_untilted[y_idx, y_idx]
        M[N_Y:, N_Y:] = M_full[a_idx, a_idx]
        self.M = M
        kinetic = 0.5 * ca.dot(q_dot, M @ q_dot)
        self.C_qdot = ca.jtimes(M @ q_dot, q, q_dot) - ca.gradient(kinetic, q)
        self.G = inertial.G(q_full, l_model)[idx]
        self.B = actuated.input_matrix(q_full, vehicle.l)[idx, :]
        self.x = ca.vertcat(q, q_dot)
        q_ddot = ca.solve(M, self.B @ u + delta - self.C_qdot - self.G)
        self.q_ddot = q_ddot
        self.phi = ca.Function(
            "decoupled_phi", [self.x, u, delta], [ca.vertcat(q_dot, q_ddot)], ["x", "u", "delta"], ["x_dot"]
        )
        self.matrices = ca.Function(
            "decoupled_matrices",
            [q, q_dot],
            [M, self.C_qdot, self.G, self.B],
            ["q", "q_dot"],
            ["M", "C_qdot", "G", "B"],
        )

    def hover_disturbance(self) -> np.ndarray:
        """delta_hat (6): the generalized force that makes the full model's hover trim (4.86) an
        equilibrium of the decoupled model, delta_hat = G_q1(q1_eq) - B_q1(q1_eq) u_eq [N, N m].

        Assumption 1 moves the main body's centre of mass to B; the aircraft then hovers with
        other tilt angles than the real one (alpha_eq = 0.041 rad gives 26.8 rad/s^2 of pitch
        acceleration in the decoupled model). This constant part of delta_q1 (B.3) is known from
        the full model and is compensated by the inner loop as a known disturbance (as B.3 does
        for the outer loop's remaining thrust projections); the rest is left to the integrators.
        """
        trim = self.hover_q1()
        M, C, G, B = (np.asarray(a, dtype=float) for a in self.matrices(trim.q1, np.zeros(Q1.n_q)))
        return G.ravel() - B @ trim.u

    def hover_q1(self) -> HoverQ1:
        """q1 and u of the full model's hover trim (4.86) at the origin, psi = 0."""
        from plant.trim import hover_trim

        trim = hover_trim(Model(self.vehicle, UAV))
        return HoverQ1(q1=trim.q[q1_indices()], u=trim.u)

    def state_derivative(self, x, u, delta=None) -> np.ndarray:
        """x_dot of (B.4) as a numpy vector (analysis and tests, not for loops)."""
        delta = np.zeros(Q1.n_q) if delta is None else delta
        return np.asarray(self.phi(x, u, delta)).ravel()
