"""The inner loop of the cascade (Appendix B): IOFL with dynamic extension + the PID-like law (B.14).

Every T_s = 12 ms, from the measured UAV-perspective state (`measurement.x_uav`):

1. x_bar = [q1, q1_dot, f_R, f_R_dot, f_L, f_L_dot]: q1 = [z, phi, theta, psi, alpha_R, alpha_L]
   and its rates measured, the thrusts and their rates the controller's own dynamic-extension
   states (B.9).
2. Y, Delta, b = the IOFL functions (`controllers.inner.iofl`): Y[:, j] is the j-th derivative of
   y = [z, phi, theta, psi] implied by the decoupled model (B.12). Steps 2-4 are one compiled
   native call (`FeedbackLinearization.control_law`); Python integrates and clips the thrusts.
3. Per output (B.14): e~ = [int e, e, e', e'', e'''] with e^(j) = y^(j) - y_r^(j);
   v = y_r'''' + u~, u~ = -K e~ (the gains of `controllers.inner.tuning`, mixed H2/H-inf).
4. u_bar = Delta^-1 (v - b) = [f_R'', f_L'', tau_alpha_R, tau_alpha_L] (B.11).
5. The extension is integrated exactly over the period with f'' held:
   f+ = f + T f' + T^2/2 f'', f'+ = f' + T f''. The command holds the *mean* thrust of the period,
   f + T/2 f' + T^2/6 f'' (the plant's inputs are held constant over a period; the mean gives the
   same impulse as the ramp the linearisation assumes). The integral is propagated with the chain
   model itself (the first row of e~+ = A e~ + B u~), exact for the linearised error dynamics.

Never raises in flight: when Delta is singular (thrusts near zero, e.g. on the ground: a column
of Delta below 1e-6 of its norm at the hover trim, or the Hadamard ratio |det Delta| / prod
|column| below `delta_hadamard_min`) or the step produces a non-finite number, the fallback
holds the thrusts, damps their rates (f'' = -f'/T) and commands zero servo torques; it is counted
in `Diagnostics.solver_failures` (status "fallback").
Saturation: thrusts are clipped to the vehicle's limits in the extension state too (their rate
zeroed when pushing outward), servo torques clipped; the integrals are frozen while saturated
(anti-windup).
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from controllers.base import Command, Diagnostics, Status, saturation
from controllers.inner.decoupled_model import Q1, DecoupledModel, q1_indices, x1_from_uav
from controllers.inner.iofl import FeedbackLinearization
from controllers.inner.tuning import CHAIN, InnerGains, InnerLoopTuning, inner_gains
from plant.codegen import compile_function
from plant.coordinates import UAV

N_OUT = 4
OUTPUTS = ("z", "phi", "theta", "psi")


@dataclasses.dataclass(frozen=True)
class InnerTargets:
    """References of the inner loop's outputs, each (5,): value and derivatives 1..4."""

    z: np.ndarray  # (5,) z_r [m] and its derivatives 1..4 (m/s, m/s^2, m/s^3, m/s^4)
    phi: np.ndarray  # (5,) phi_r [rad] and derivatives 1..4 (zeros where unknown)
    theta: np.ndarray  # (5,) theta_r [rad] and derivatives 1..4
    psi: np.ndarray  # (5,) psi_r [rad] and derivatives 1..4

    def matrix(self) -> np.ndarray:
        """(4 x 5): rows z, phi, theta, psi; columns derivative orders 0..4."""
        return np.vstack(
            [
                np.asarray(self.z, dtype=float),
                np.asarray(self.phi, dtype=float),
                np.asarray(self.theta, dtype=float),
                np.asarray(self.psi, dtype=float),
            ]
        )


class InnerLoop:
    """The feedback-linearising inner loop of Appendix B (see module docstring)."""

    period_s: float = 0.012
    name = "inner-loop"

    def __init__(self, vehicle, tuning: InnerLoopTuning | None = None):
        self.vehicle = vehicle
        self.tuning = tuning or InnerLoopTuning()
        self.period_s = self.tuning.period_s
        self.model = DecoupledModel(vehicle, load_at_hinge=self.tuning.load_at_hinge)
        self.delta_hat = self.model.hover_disturbance() if self.tuning.compensate_hover else np.zeros(Q1.n_q)
        # the step uses only the compiled law; `iofl.evaluate` stays interpreted (analysis, tests)
        self.iofl = FeedbackLinearization(self.model, self.delta_hat, compiled=False)
        self._law = compile_function(self.iofl.control_law())  # (B.11), (B.14) and the IOFL in one call
        self.gains: InnerGains = inner_gains(self.tuning)
        self._K = self.gains.K  # (4 x 5)
        self._A0 = self.gains.A[0]  # first row of the chain model (integral propagation)
        self._B0 = float(self.gains.B[0])
        self._u_min = vehicle.limits.u_min
        self._u_max = vehicle.limits.u_max
        self._f_lo, self._f_hi = [float(a) for a in self._u_min[:2]], [float(a) for a in self._u_max[:2]]
        self._tau_lo, self._tau_hi = self._u_min[2:].copy(), self._u_max[2:].copy()
        self._x1_idx = np.array(q1_indices() + [UAV.n_q + i for i in q1_indices()])
        self._alpha_idx = np.array([Q1.q("alpha_R"), Q1.q("alpha_L")])
        self._x_bar = np.zeros(16)
        self._sin_beta, self._cos_beta = np.sin(vehicle.beta), np.cos(vehicle.beta)
        self._balance = ca.Function(
            "hover_balance", [self.model.q], [self.model.B[[Q1.q("z"), Q1.q("phi")], 0:2], self.model.G]
        )
        # Delta's column norms at the hover trim: a column below 1e-6 of its hover norm is lost
        trim_q1 = self.model.hover_q1()
        x_bar_trim = np.concatenate([trim_q1.q1, np.zeros(Q1.n_q), [trim_q1.u[0], 0.0, trim_q1.u[1], 0.0]])
        Delta_trim = self.iofl.evaluate(x_bar_trim)[1]
        self._delta_column_min = 1e-6 * np.sqrt(np.einsum("ij,ij->j", Delta_trim, Delta_trim))
        self.reset_state()

    # ------------------------------------------------------------------ state
    def reset_state(self, f=None) -> None:
        """Clear the integrals and failure counters; thrusts f (2,) [N] (default: half the weight)."""
        weight = self.vehicle.m_total * self.vehicle.g
        self._f = np.full(2, weight / 2) if f is None else np.array(f, dtype=float)
        self._f_dot = np.zeros(2)
        self._integral = np.zeros(N_OUT)
        self._failures = 0
        self._saturations = 0
        self._alpha = np.zeros(2)
        self._f_cmd = self._f.copy()

    def reset(self, measurement) -> None:
        """Prepare for a flight from `measurement`: thrusts that balance weight and roll at the
        measured attitude in the decoupled model, zero thrust rates, zero integrals."""
        x1 = x1_from_uav(np.asarray(measurement.x_uav, dtype=float))
        q1 = x1[: Q1.n_q]
        Bzp, G = (np.asarray(a, dtype=float) for a in self._balance(q1))
        G = G.ravel() - self.delta_hat
        try:
            f = np.linalg.solve(Bzp, np.array([float(G[Q1.q("z")]), float(G[Q1.q("phi")])]))
        except np.linalg.LinAlgError:
            f = None
        if f is None or not np.all(np.isfinite(f)):
            f = None
        else:
            f = np.clip(f, self._u_min[:2], self._u_max[:2])
        self.reset_state(f)
        self._alpha = q1[[Q1.q("alpha_R"), Q1.q("alpha_L")]].copy()

    # ------------------------------------------------------------------ step
    def update(self, t: float, measurement, targets: InnerTargets) -> Command:
        """The command [f_R, f_L, tau_alpha_R, tau_alpha_L] to hold over [t, t + T_s)."""
        t0 = time.perf_counter()
        T = self.period_s
        status = Status.OPTIMAL
        x1 = np.asarray(measurement.x_uav, dtype=float)[self._x1_idx]
        self._alpha = x1[self._alpha_idx]
        ref = targets.matrix()
        x_bar = self._x_bar
        x_bar[:12] = x1
        x_bar[12], x_bar[13], x_bar[14], x_bar[15] = self._f[0], self._f_dot[0], self._f[1], self._f_dot[1]
        u_bar = None
        e_tilde, u_tilde, integral_next = np.zeros((N_OUT, CHAIN)), np.zeros(N_OUT), self._integral
        try:
            e_tilde, u_tilde, u_bar, norms, hadamard, integral_next = self._law(
                x_bar, ref, self._integral, self._K, self._A0, self._B0
            )
            if not (
                np.isfinite(u_bar).all()
                and (norms > self._delta_column_min).all()
                and abs(float(hadamard)) > self.tuning.delta_hadamard_min
            ):
                u_bar = None
        except (RuntimeError, FloatingPointError, ValueError):
            u_bar = None
        if u_bar is None:
            self._failures += 1
            status = Status.FALLBACK
            u_bar = np.array([-self._f_dot[0] / T, -self._f_dot[1] / T, 0.0, 0.0])
        saturated = False  # anything clipped, the extension state included (anti-windup)
        requested = False  # the command itself (the period's mean thrusts, the torques) was clipped
        f_cmd = np.empty(2)
        for i in range(2):
            f, f_dot, f_ddot = float(self._f[i]), float(self._f_dot[i]), float(u_bar[i])
            lo, hi = self._f_lo[i], self._f_hi[i]
            f_mean = f + 0.5 * T * f_dot + (T * T / 6.0) * f_ddot
            f_next = f + T * f_dot + 0.5 * T * T * f_ddot
            f_dot_next = f_dot + T * f_ddot
            if f_mean < lo or f_mean > hi:
                saturated = requested = True
                f_mean = min(max(f_mean, lo), hi)
            if f_next < lo or f_next > hi:
                saturated = True
                f_next = min(max(f_next, lo), hi)
                if (f_next <= lo and f_dot_next < 0.0) or (f_next >= hi and f_dot_next > 0.0):
                    f_dot_next = 0.0
            f_cmd[i] = f_mean
            self._f[i], self._f_dot[i] = f_next, f_dot_next
        tau = u_bar[2:]
        tau_cmd = np.minimum(np.maximum(tau, self._tau_lo), self._tau_hi)
        if tau_cmd[0] != tau[0] or tau_cmd[1] != tau[1]:
            saturated = requested = True
        if saturated:
            self._saturations += 1
        elif status is Status.OPTIMAL:
            # the integral state of the chain model: first row of e~+ = A e~ + B u~
            self._integral = integral_next
        self._f_cmd = f_cmd
        u = np.array([f_cmd[0], f_cmd[1], tau_cmd[0], tau_cmd[1]])
        diagnostics = Diagnostics(
            status=status,
            detail="" if status is Status.OPTIMAL else "Delta singular or non-finite step: thrusts held",
            iterations=0,
            step_time_s=time.perf_counter() - t0,
            solver_failures=self._failures,
            saturated=saturation(u, self._u_min, self._u_max),
            raw_limit_violation=requested,
            extra={
                "u_bar": u_bar.copy(),
                "e_tilde": e_tilde,
                "saturations": self._saturations,
                "f": self._f.copy(),
                "f_dot": self._f_dot.copy(),
            },
        )
        return Command(u=u, diagnostics=diagnostics)

    # ------------------------------------------------------------------ for the outer loop
    def thrust_body(self) -> np.ndarray:
        """f^B = r_R f_R + r_L f_L [N] in the body frame (A.27), from the thrusts commanded for the
        current period and the last measured tilt angles; (B.29)-(B.30) use its components."""
        sR, cR = np.sin(self._alpha[0]), np.cos(self._alpha[0])
        sL, cL = np.sin(self._alpha[1]), np.cos(self._alpha[1])
        r_R = np.array([sR, cR * self._sin_beta, cR * self._cos_beta])
        r_L = np.array([sL, -cL * self._sin_beta, cL * self._cos_beta])
        return r_R * self._f_cmd[0] + r_L * self._f_cmd[1]
