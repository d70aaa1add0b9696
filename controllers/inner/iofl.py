"""Input-output feedback linearisation with dynamic extension (B.5)-(B.13) of the decoupled model.

Outputs h = [z, phi, theta, psi] (B.5). The thrusts get two integrators each (B.9), (B.10):

    x_bar = [q1 (6), q1_dot (6), f_R, f_R_dot, f_L, f_L_dot]          (16)
    u_bar = [f_R_ddot, f_L_ddot, tau_alpha_R, tau_alpha_L]              (4)

(the thesis prints x_bar = [q, q_dot, f_R, f_L, f_L]; its f_bar (B.9) = [q_dot, q_ddot, f_R_dot, 0,
f_L_dot, 0] fixes the order used here). The outputs then have relative degree 4 each (16 in all,
no internal dynamics), and

    y^(4) = b(x_bar) + Delta(x_bar) u_bar,   Delta_ij = L_gj L_f^3 h_i,  b_i = L_f^4 h_i   (B.12)

so u_bar = Delta^-1 (v - b) (B.11) gives y^(4) = v (+ pi, the model error) (B.13).

Everything is built symbolically from `controllers.inner.decoupled_model.DecoupledModel` and compiled to C
once (`plant.codegen.compile_function`, cached on disk): one native call per step returns the
output derivatives Y = [y, y_dot, y_ddot, y_dddot] (4 x 4, columns by order) and Delta, b.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.inner.decoupled_model import N_Y, OUTPUT_NAMES, Q1, DecoupledModel
from plant.codegen import compile_function
from plant.rotations import wrap_angle

N_XBAR = 16
N_UBAR = 4
# x_bar layout
Q_SLICE = slice(0, 6)
QDOT_SLICE = slice(6, 12)
F_R, F_R_DOT, F_L, F_L_DOT = 12, 13, 14, 15


def extended_state(x1: np.ndarray, f: np.ndarray, f_dot: np.ndarray) -> np.ndarray:
    """x_bar from the decoupled state [q1, q1_dot] (12), thrusts f = [f_R, f_L] and their rates."""
    return np.concatenate([x1, [f[0], f_dot[0], f[1], f_dot[1]]])


class FeedbackLinearization:
    """Delta(x_bar), b(x_bar) and the output derivatives of the decoupled model, compiled.

    `evaluate(x_bar)` -> (Y, Delta, b): Y (4 x 4) with Y[:, j] = d^j y / dt^j [m, rad, ... / s^j],
    Delta (4 x 4), b (4). `extended_dynamics` (CasADi, x_bar, u_bar, delta) -> x_bar_dot for
    simulation and tests.
    """

    def __init__(self, model: DecoupledModel, delta_hat: np.ndarray | None = None, compiled: bool = True):
        """`delta_hat`: a known constant generalized disturbance (6) included in Y and b (default 0)."""
        self.model = model
        self.delta_hat = np.zeros(Q1.n_q) if delta_hat is None else np.asarray(delta_hat, dtype=float)
        d_hat = ca.DM(self.delta_hat)
        xb = ca.SX.sym("x_bar", N_XBAR)
        ub = ca.SX.sym("u_bar", N_UBAR)
        delta = ca.SX.sym("delta", Q1.n_q)
        q, q_dot = xb[Q_SLICE], xb[QDOT_SLICE]
        f = ca.vertcat(xb[F_R], xb[F_L])
        f_dot = ca.vertcat(xb[F_R_DOT], xb[F_L_DOT])
        u = ca.vertcat(f, ub[2], ub[3])
        sub = [model.q, model.q_dot, model.u, model.delta]
        q_ddot = ca.substitute([model.q_ddot], sub, [q, q_dot, u, delta])[0]
        x_bar_dot = ca.vertcat(q_dot, q_ddot, f_dot[0], ub[0], f_dot[1], ub[1])
        self.extended_dynamics = ca.Function(
            "iofl_extended_dynamics", [xb, ub, delta], [x_bar_dot], ["x_bar", "u_bar", "delta"], ["x_bar_dot"]
        )
        drift = ca.substitute(x_bar_dot, ca.vertcat(ub, delta), ca.vertcat(ca.SX.zeros(N_UBAR), d_hat))
        y_idx = [Q1.q(n) for n in OUTPUT_NAMES]
        # the outputs' y_ddot with the decoupled model's own block structure (assumption 3): the
        # servo torques enter only the alpha rows, so y_ddot depends on (q, q_dot, f) alone
        y2 = ca.substitute(q_ddot[y_idx], ca.vertcat(ub, delta), ca.vertcat(ca.SX.zeros(N_UBAR), d_hat))
        y1 = q_dot[y_idx]
        y0 = q[y_idx]
        y3 = ca.jtimes(y2, xb, drift)
        for name, expr in (("y_ddot", y2), ("y_dddot", y3)):
            if ca.depends_on(expr, ub):
                raise AssertionError(f"{name} depends on u_bar: the relative degree is not 4")  # pragma: no cover
        y4 = ca.jtimes(y3, xb, x_bar_dot)
        y4 = ca.substitute(y4, delta, d_hat)
        Delta = ca.jacobian(y4, ub)
        b = ca.substitute(y4, ub, ca.SX.zeros(N_UBAR))
        Y = ca.horzcat(y0, y1, y2, y3)
        self.symbolic = ca.Function("iofl_delta_b", [xb], [Y, Delta, b], ["x_bar"], ["Y", "Delta", "b"])
        self._evaluate = compile_function(self.symbolic) if compiled else None

    def control_law(self) -> ca.Function:
        """The whole law of a step as one CasADi function (compiled by `controllers.inner.loop`):

            (x_bar, R, I, K, A0, B0) -> (e~, u~, u_bar, |Delta columns|, hadamard, I+)

        R (4 x 5): references y_r^(j); I (4): the integrals; K (4 x 5): gains (u~ = -K e~);
        A0 (5), B0: the first row of the chain model. e~ = [I, Y - R[:, :4]] with the yaw error
        wrapped to [-pi, pi) (`plant.rotations.wrap_angle`); u~_i = -K_i e~_i (B.14); u_bar = Delta^-1 (R[:, 4] + u~ - b) (B.11),
        solved with Delta's columns scaled to unit norm; hadamard = det of that scaled Delta (1:
        orthogonal columns, 0: singular); I+ = e~ A0 + B0 u~.
        """
        xb = ca.SX.sym("x_bar", N_XBAR)
        R = ca.SX.sym("R", N_Y, 5)
        integral = ca.SX.sym("I", N_Y)
        K = ca.SX.sym("K", N_Y, 5)
        A0 = ca.SX.sym("A0", 5)
        B0 = ca.SX.sym("B0")
        Y, Delta, b = self.symbolic(xb)
        E = Y - R[:, 0:4]
        psi = OUTPUT_NAMES.index("psi")
        E[psi, 0] = wrap_angle(E[psi, 0])
        e_tilde = ca.horzcat(integral, E)
        u_tilde = -ca.sum2(K * e_tilde)
        norms = ca.sqrt(ca.sum1(Delta * Delta))
        Dn = Delta / ca.repmat(norms, N_Y, 1)
        u_bar = ca.solve(Dn, R[:, 4] + u_tilde - b) / norms.T
        integral_next = e_tilde @ A0 + B0 * u_tilde
        return ca.Function(
            "inner_law",
            [xb, R, integral, K, A0, B0],
            [e_tilde, u_tilde, u_bar, norms.T, ca.det(Dn), integral_next],
            ["x_bar", "R", "I", "K", "A0", "B0"],
            ["e_tilde", "u_tilde", "u_bar", "norms", "hadamard", "I_next"],
        )

    def evaluate(self, x_bar: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Y, Delta, b) at x_bar; Y[:, j] is the j-th derivative of [z, phi, theta, psi]."""
        if self._evaluate is None:
            Y, D, b = self.symbolic(x_bar)
            return np.asarray(Y), np.asarray(D), np.asarray(b).ravel()
        return self._evaluate(x_bar)


__all__ = ["FeedbackLinearization", "extended_state", "N_XBAR", "N_UBAR", "N_Y"]
