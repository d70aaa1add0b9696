"""The multibody model of Appendix A: tilt-rotor UAV with a suspended load, in CasADi.

One mechanism, three coordinate sets (`plant.coordinates`):
- `Perspective.UAV`  (A.11): the aircraft's pose, tilt angles, rope angles — chapter 4, Appendix B.
- `Perspective.LOAD` (A.31): the load's pose, rope angles, tilt angles — chapter 3.
- `FREE_UAV`: the aircraft alone (8 coordinates) while the rope is slack and the load rests.

The kinematics below (A.12-A.21, A.32-A.34) give every body's centre of mass and rotation; the
Lagrangian (`plant.lagrangian`) turns them into M, C, G and generalized forces, so both
perspectives come from the same Lagrangian and are not typed in by hand (the printed
(A.38)-(A.46) are partly garbled; see README, notes). The rope length l is a symbolic parameter of
every function, because the LTV-MPC uses the rope length in use as a time-varying parameter.

Kinematics (UAV perspective), thesis frames z up:
  R_B^I = Rz(psi) Ry(theta) Rx(phi)                                   (A.12)
  R_C2^B = Rx(-beta) Ry(alpha_R),  R_C3^B = Rx(beta) Ry(alpha_L)       (A.32, thruster groups)
  load: R_C4^B = Ry(gamma_2) Rx(gamma_1), centre at B + R_B^I R_C4^B [0, 0, -l]   (A.20, A.21)
Load perspective: R_B^L = (Ry(gamma_2) Rx(gamma_1))^T (A.32), B = xi_L + R_L^I [0, 0, l] (A.34).

Generalized forces (A.26)-(A.29), (A.40)-(A.48):
  thrusts f_R, f_L along the rotor axes r_R = R_C2^B a_z, r_L = R_C3^B a_z; their moments either as
  printed in (A.27) (`ThrustMoments.PRINTED`, a force at B plus the couple tau_R f_R + tau_L f_L) or
  exact (`ThrustMoments.EXACT`, force at the rotor centre d_Ci^B, drag lambda_i k_tau/b f_i about the
  rotor axis); servo torques tau_alpha between the main body and each thruster group about its
  tilt axis; hinge friction -mu_gamma gamma_dot (A.28); disturbance forces d_B at B (A.29) and d_L
  at the load (A.48), inertial axes.
"""

from __future__ import annotations

import dataclasses
import functools

import casadi as ca
import numpy as np

from plant.aerodynamics import N_AERO, N_WIND, drag_expressions
from plant.coordinates import FREE_UAV, LOAD, N_U, UAV, Coordinates, Perspective
from plant.lagrangian import Body, Lagrangian, spd_solve
from plant.rotations import rot_x, rot_y, rot_zyx
from plant.vehicle import RigidBody, ThrustMoments, Vehicle

N_DIST = 6  # d = [d_B (3), d_L (3)]: inertial disturbance forces at B and at the load [N]
N_MASS_SCALES = 3  # p = [aircraft mass, aircraft inertia, load mass] scales of the plant model [-]
A_Z = ca.DM([0.0, 0.0, 1.0])
A_Y = ca.DM([0.0, 1.0, 0.0])


@dataclasses.dataclass(frozen=True)
class Kinematics:
    """Poses of the frames of the mechanism as CasADi expressions of q (and l)."""

    xi_B: ca.SX  # position of B, inertial [m]
    R_B: ca.SX  # R_B^I
    R_C2_B: ca.SX  # right thruster group relative to B
    R_C3_B: ca.SX  # left thruster group relative to B
    xi_L: ca.SX | None  # load centre of mass, inertial [m] (None: no load)
    R_L: ca.SX | None  # load rotation R_L^I


def thruster_rotations(alpha_R, alpha_L, beta: float):
    """R_C2^B = Rx(-beta) Ry(alpha_R) and R_C3^B = Rx(beta) Ry(alpha_L) (Section A.3.1)."""
    return rot_x(-beta) @ rot_y(alpha_R), rot_x(beta) @ rot_y(alpha_L)


def rope_rotation(gamma_1, gamma_2):
    """R_C4^B = Ry(gamma_2) Rx(gamma_1): the load relative to B; R_B^L is its transpose (A.32)."""
    return rot_y(gamma_2) @ rot_x(gamma_1)


def uav_kinematics(q: ca.SX, l: ca.SX, beta: float) -> Kinematics:
    """Kinematics in UAV coordinates (A.11)."""
    c = UAV
    R_B = rot_zyx(q[c.q("phi")], q[c.q("theta")], q[c.q("psi")])
    xi_B = q[c.qs("x", "y", "z")]
    R_C2_B, R_C3_B = thruster_rotations(q[c.q("alpha_R")], q[c.q("alpha_L")], beta)
    R_C4_B = rope_rotation(q[c.q("gamma_1")], q[c.q("gamma_2")])
    R_L = R_B @ R_C4_B
    xi_L = xi_B - R_L @ ca.vertcat(0, 0, l)
    return Kinematics(xi_B, R_B, R_C2_B, R_C3_B, xi_L, R_L)


def load_kinematics(q: ca.SX, l: ca.SX, beta: float) -> Kinematics:
    """Kinematics in load coordinates (A.31)."""
    c = LOAD
    R_L = rot_zyx(q[c.q("phi_L")], q[c.q("theta_L")], q[c.q("psi_L")])
    xi_L = q[c.qs("x_L", "y_L", "z_L")]
    R_B_L = rope_rotation(q[c.q("gamma_1")], q[c.q("gamma_2")]).T
    R_B = R_L @ R_B_L
    xi_B = xi_L + R_L @ ca.vertcat(0, 0, l)
    R_C2_B, R_C3_B = thruster_rotations(q[c.q("alpha_R")], q[c.q("alpha_L")], beta)
    return Kinematics(xi_B, R_B, R_C2_B, R_C3_B, xi_L, R_L)


def free_uav_kinematics(q: ca.SX, l: ca.SX, beta: float) -> Kinematics:
    """Kinematics of the aircraft alone (rope slack)."""
    c = FREE_UAV
    R_B = rot_zyx(q[c.q("phi")], q[c.q("theta")], q[c.q("psi")])
    R_C2_B, R_C3_B = thruster_rotations(q[c.q("alpha_R")], q[c.q("alpha_L")], beta)
    return Kinematics(q[c.qs("x", "y", "z")], R_B, R_C2_B, R_C3_B, None, None)


def _body(name: str, body: RigidBody, position, rotation, mass_scale, inertia_scale) -> Body:
    """A `Body` of the Lagrangian; with symbolic scales its mass and inertia are expressions of them."""
    if mass_scale is None:
        return Body(name, body.mass, body.inertia, position, rotation)
    return Body(name, body.mass * mass_scale, ca.DM(body.inertia) * inertia_scale, position, rotation)


_KINEMATICS = {"uav": uav_kinematics, "load": load_kinematics, "free_uav": free_uav_kinematics}


def printed_thrust_torques(vehicle: Vehicle, alpha_R, alpha_L):
    """tau_R, tau_L of (A.27) as printed: body-frame moment about B per newton of thrust [m]."""
    sb, cb = np.sin(vehicle.beta), np.cos(vehicle.beta)
    d_y = abs(vehicle.right_thruster.d_B[1])
    d_z = vehicle.right_thruster.d_B[2]
    k = vehicle.k_tau / vehicle.b
    sR, cR, sL, cL = ca.sin(alpha_R), ca.cos(alpha_R), ca.sin(alpha_L), ca.cos(alpha_L)
    tau_R = ca.vertcat(-cR * cb * d_y - k * sR, sR * d_z + k * cR * sb, sR * d_y + k * cR * cb)
    tau_L = ca.vertcat(cL * cb * d_y + k * sL, sL * d_z - k * cL * sb, -sL * d_y - k * cL * cb)
    return tau_R, tau_L


class Model:
    """The Euler-Lagrange model of the vehicle in one coordinate set, as CasADi functions.

    Functions (all take the rope length l [m] as last argument):
      M(q, l)                      inertia matrix (A.6)
      C(q, q_dot, l)               Coriolis matrix by Christoffel symbols (A.8) (built on first use)
      C_qdot(q, q_dot, l)          C(q, q_dot) q_dot
      M_dot(q, q_dot, l)           dM/dt
      G(q, l)                      gravity vector (A.7)
      theta(q, q_dot, u, d, l)     generalized forces (A.26) / (A.40)
      energy(q, q_dot, l)          [K, U]: kinetic and potential energy [J]
      phi(x, u, d, l)              state-space map x_dot (A.30) / (A.49)
      points(q, l)                 [xi_B, xi_L, p_R, p_L_rotor] inertial positions [m] (3 x 4)
      centre_of_mass(q, l)         (p_com [m], J_com = d p_com / d q) of all bodies
    with u = [f_R, f_L, tau_alpha_R, tau_alpha_L] and d = [d_B, d_L] (inertial forces, N).

    plant=True builds the simulator's model: the mass properties become runtime parameters
    p = [aircraft mass scale, aircraft inertia scale, load mass scale] (`plant.vehicle.MassScales`,
    one compiled plant for every mass perturbation of a campaign), and the aerodynamic drag of
    `plant.aerodynamics` in the air velocity w = [w_B, w_L] [m/s] with coefficients k_aero [kg/m]
    (zero: no drag) adds to d. Then M, M_dot, C_qdot, G, energy and centre_of_mass take p after l,
    and theta and phi take (p, w, k_aero) after l. The controllers' models (plant=False) have
    neither, exactly as the thesis.
    """

    def __init__(self, vehicle: Vehicle, coordinates: Coordinates | Perspective = Perspective.UAV, plant: bool = False):
        if isinstance(coordinates, Perspective):
            coordinates = UAV if coordinates is Perspective.UAV else LOAD
        self.vehicle = vehicle
        self.coords = coordinates
        self.plant = plant
        n = coordinates.n_q
        self.q = q = ca.SX.sym("q", n)
        self.qdot = qdot = ca.SX.sym("q_dot", n)
        self.u = u = ca.SX.sym("u", N_U)
        self.d = d = ca.SX.sym("d", N_DIST)
        self.l = l = ca.SX.sym("l")
        kin = _KINEMATICS[coordinates.name](q, l, vehicle.beta)
        self.kin = kin
        v = vehicle
        if plant:  # runtime mass scales p and drag in wind w with coefficients k (see class docstring)
            self.p = ca.SX.sym("p", N_MASS_SCALES)
            self.w = ca.SX.sym("w", N_WIND)
            self.k_aero = ca.SX.sym("k_aero", N_AERO)
            s_m, s_I, s_L = self.p[0], self.p[1], self.p[2]
        else:
            s_m = s_I = s_L = None
        bodies = [
            _body("main_body", v.main_body, kin.xi_B + kin.R_B @ v.main_body.d_B, kin.R_B, s_m, s_I),
            _body(
                "right_thruster",
                v.right_thruster,
                kin.xi_B + kin.R_B @ v.right_thruster.d_B,
                kin.R_B @ kin.R_C2_B,
                s_m,
                s_I,
            ),
            _body(
                "left_thruster",
                v.left_thruster,
                kin.xi_B + kin.R_B @ v.left_thruster.d_B,
                kin.R_B @ kin.R_C3_B,
                s_m,
                s_I,
            ),
        ]
        if kin.xi_L is not None:
            bodies.append(_body("load", v.load, kin.xi_L, kin.R_L, s_L, s_L))
        self.load_mass = bodies[-1].mass if kin.xi_L is not None else 0.0  # m_L [kg] (an expression of p)
        self.lag = lag = Lagrangian(q, qdot, bodies, v.g)
        if plant:
            v_B = ca.jacobian(kin.xi_B, q) @ qdot
            v_L = lag.J_p["load"] @ qdot if kin.xi_L is not None else None
            self.drag_expr = drag_expressions(kin.R_B, v_B, v_L, self.w, self.k_aero)
            self.d_external = d + self.drag_expr
            extra = [self.p]
            names = ["p"]
        else:
            self.d_external = d
            extra, names = [], []
        self.theta_expr = self._generalized_forces(lag, kin, u, self.d_external)
        qddot = spd_solve(lag.M, self.theta_expr - lag.C_qdot - lag.G)
        self.x = ca.vertcat(q, qdot)
        self.phi_expr = ca.cse(ca.vertcat(qdot, qddot))
        forcing = [self.w, self.k_aero] if plant else []
        forcing_names = ["w", "k_aero"] if plant else []
        self._more = {False: (extra, names), True: (extra + forcing, names + forcing_names)}

        def function(name, inputs, input_names, outputs, output_names, forced=False):
            more, more_names = self._more[forced]
            return ca.Function(name, inputs + more, outputs, input_names + more_names, output_names)

        self._function = function

        self.M = function("M", [q, l], ["q", "l"], [lag.M], ["M"])
        self.M_dot = function("M_dot", [q, qdot, l], ["q", "q_dot", "l"], [lag.M_dot], ["M_dot"])
        self.C_qdot = function("C_qdot", [q, qdot, l], ["q", "q_dot", "l"], [lag.C_qdot], ["C_qdot"])
        self.G = function("G", [q, l], ["q", "l"], [lag.G], ["G"])
        self.theta = function(
            "theta", [q, qdot, u, d, l], ["q", "q_dot", "u", "d", "l"], [self.theta_expr], ["theta"], forced=True
        )
        self.energy = function("energy", [q, qdot, l], ["q", "q_dot", "l"], [ca.vertcat(lag.K, lag.U)], ["KU"])
        self.phi = function("phi", [self.x, u, d, l], ["x", "u", "d", "l"], [self.phi_expr], ["x_dot"], forced=True)
        p_R = kin.xi_B + kin.R_B @ v.right_thruster.d_B
        p_Lr = kin.xi_B + kin.R_B @ v.left_thruster.d_B
        xi_L = kin.xi_L if kin.xi_L is not None else kin.xi_B
        self.points = ca.Function("points", [q, l], [ca.horzcat(kin.xi_B, xi_L, p_R, p_Lr)], ["q", "l"], ["P"])
        mass = sum(b.mass for b in bodies)
        com = sum(b.mass * b.position for b in bodies) / mass
        self.centre_of_mass = function(
            "centre_of_mass", [q, l], ["q", "l"], [com, ca.jacobian(com, q)], ["p_com", "J_com"]
        )

    # ---------------------------------------------------------------- generalized forces
    def _generalized_forces(self, lag: Lagrangian, kin: Kinematics, u: ca.SX, d: ca.SX) -> ca.SX:
        v = self.vehicle
        f_R, f_L, tau_aR, tau_aL = u[0], u[1], u[2], u[3]
        r_R = kin.R_C2_B @ A_Z  # rotor axes in B (A.27)
        r_L = kin.R_C3_B @ A_Z
        c = self.coords
        alpha_R, alpha_L = self.q[c.q("alpha_R")], self.q[c.q("alpha_L")]
        if v.thrust_moments is ThrustMoments.PRINTED:
            tau_R, tau_L = printed_thrust_torques(v, alpha_R, alpha_L)
            theta = lag.force_at(kin.xi_B, kin.R_B @ (r_R * f_R + r_L * f_L))
            theta += lag.torque_on("main_body", tau_R * f_R + tau_L * f_L)
        else:
            k = v.k_tau / v.b
            p_R = kin.xi_B + kin.R_B @ v.right_thruster.d_B
            p_L = kin.xi_B + kin.R_B @ v.left_thruster.d_B
            theta = lag.force_at(p_R, kin.R_B @ r_R * f_R) + lag.force_at(p_L, kin.R_B @ r_L * f_L)
            theta += lag.torque_on("right_thruster", v.spin_R * k * f_R * A_Z)
            theta += lag.torque_on("left_thruster", v.spin_L * k * f_L * A_Z)
        # servo torques: internal, between the main body and each group, about the tilt axis
        axis_R = kin.R_B @ kin.R_C2_B @ A_Y
        axis_L = kin.R_B @ kin.R_C3_B @ A_Y
        theta += lag.torque_on_inertial("right_thruster", axis_R * tau_aR)
        theta -= lag.torque_on_inertial("main_body", axis_R * tau_aR)
        theta += lag.torque_on_inertial("left_thruster", axis_L * tau_aL)
        theta -= lag.torque_on_inertial("main_body", axis_L * tau_aL)
        # disturbances (A.29), (A.48)
        theta += lag.force_at(kin.xi_B, d[0:3])
        if kin.xi_L is not None:
            theta += lag.force_at(kin.xi_L, d[3:6])
            # hinge friction (A.28), (A.47): gamma are coordinates in both perspectives
            for name in ("gamma_1", "gamma_2"):
                i = c.q(name)
                theta[i] -= v.mu_gamma * self.qdot[i]
        return theta

    # ---------------------------------------------------------------- derived functions
    @functools.cached_property
    def C(self) -> ca.Function:
        """C(q, q_dot, l) by the Christoffel symbols (A.8); slow to build, for analysis and tests."""
        return self._function("C", [self.q, self.qdot, self.l], ["q", "q_dot", "l"], [self.lag.christoffel_C()], ["C"])

    @functools.cached_property
    def jacobians(self) -> ca.Function:
        """(x, u, d, l) -> (A, B, B_d): exact Jacobians of phi by automatic differentiation."""
        A = ca.jacobian(self.phi_expr, self.x)
        B = ca.jacobian(self.phi_expr, self.u)
        Bd = ca.jacobian(self.phi_expr, self.d)
        return self._function(
            "phi_jacobians", [self.x, self.u, self.d, self.l], ["x", "u", "d", "l"], [A, B, Bd], ["A", "B", "B_d"], True
        )

    @functools.cached_property
    def load_point_jacobian(self) -> ca.Function:
        """(q, l) -> J_L = d xi_L / d q (3 x n_q), the load's translational Jacobian."""
        if "load" not in self.lag.J_p:
            raise ValueError(f"the {self.coords.name} model has no load")
        return ca.Function("J_load", [self.q, self.l], [self.lag.J_p["load"]], ["q", "l"], ["J_L"])

    @functools.cached_property
    def input_matrix(self) -> ca.Function:
        """(q, l) -> B(q): the actuator part of theta is B(q) u (A.27), at zero rates and disturbance."""
        zero_qd = ca.SX.zeros(self.coords.n_q)
        theta_u = ca.substitute(
            self.theta_expr, ca.vertcat(self.qdot, self.d), ca.vertcat(zero_qd, ca.SX.zeros(N_DIST))
        )
        return self._function("B_u", [self.q, self.l], ["q", "l"], [ca.jacobian(theta_u, self.u)], ["B"], True)

    def state_derivative(self, x, u, d=None, l=None) -> np.ndarray:
        """x_dot = phi(x, u, d) as a numpy vector (convenience for analysis, not for loops)."""
        d = np.zeros(N_DIST) if d is None else d
        l = self.vehicle.l if l is None else l
        return np.asarray(self.phi(x, u, d, l)).ravel()
