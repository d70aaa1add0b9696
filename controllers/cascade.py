"""The cascade of Appendix B.4: an outer-loop tube MPC (x, y, gamma) over the IOFL inner loop (z, attitude).

`CascadeController(inner, outer, vehicle)` is a `controllers.base.Controller` with the inner loop's
period T_s = 12 ms. At every step:

1. The outer measurement q2 = [x, y, gamma_tilde_1, gamma_tilde_2] (`OuterModel.measure`) is
   filtered (see below).
2. Every 10th step (the outer period, 120 ms) the outer policy (`controllers.tube.rmpc.Rmpc` or
   `controllers.tube.rempc.Rempc`) returns Upsilon; (B.30) turns it into the roll and pitch references
   with the body thrust f^B of the inner loop (`InnerLoop.thrust_body()`), n_x, n_y of (B.27) and the
   measured yaw, saturated to +-0.5 rad about the hover attitude (4.4.2).
3. The inner loop tracks z_r and psi_r of the mission reference (of B; a load reference is lifted by
   the rope length; psi_r is the mission's, head-on where the mission says `yaw: head_on`) and the
   filtered phi_r, theta_r.

Decisions (README, "Tube-based MPC"):

- **Attitude references.** The inner loop needs phi_r, theta_r with four derivatives (B.14); the
  outer loop holds them for 120 ms. They pass through a critically damped 4th-order filter
  w^4 / (s + w)^4 (w = `filter_bandwidth`, 25 rad/s by default), sampled exactly at 12 ms,
  whose state gives the derivatives: smooth references, no torque spikes at the outer steps.
- **Outer measurement filter.** The thesis's position noise (3 sigma = 0.15 m) would reach the
  tube law K(zeta) e (26 N/m) as 4 N steps of Upsilon. A complementary filter at 12 ms,
  q_hat+ = (1 - a)(q_hat + T q_dot) + a q, a = `estimator_gain` (0.1), uses the accurate rates to
  carry the coordinates between samples and the noisy coordinates to correct them: the noise's
  standard deviation drops by sqrt(a / (2 - a)) (x4.4), with no lag on a consistent motion.

An exception in the outer policy (or a non-finite attitude reference) never stops the inner loop:
the previous attitude references are held, the error is logged and counted (`outer_errors` in
diagnostics.extra, and in `solver_failures`).

diagnostics.extra: `step_time_inner_s` (every step), `step_time_outer_s` (outer steps only; None
otherwise; wall clock) and `cpu_time_outer_s` (the same step's CPU time of this thread: on a shared
machine, the part of the wall time that is computation), the outer policy's extra (`in_tube`, `tube_containment`, nominal, mismatch, ...)
at outer steps, and `phi_r`, `theta_r`, `Upsilon`.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from scipy.linalg import expm

from controllers.base import Command, Controller, Diagnostics
from controllers.inner.loop import InnerLoop, InnerTargets
from controllers.tube.outer_model import ATTITUDE_LIMIT, attitude_from_upsilon
from controllers.tube.outer_policy import OuterState
from plant.coordinates import UAV

LOG = logging.getLogger(__name__)


class ReferenceFilter:
    """y = w^4 / (s + w)^4 r, exact ZOH at period T; `derivatives()` -> (5,) y, y', y'', y''', y''''."""

    def __init__(self, bandwidth: float, period: float, y0: float = 0.0):
        w = float(bandwidth)
        self._a = np.array([w**4, 4 * w**3, 6 * w**2, 4 * w])  # y'''' = w^4 (r - y) - 4 w^3 y' - ...
        A = np.zeros((4, 4))
        A[:3, 1:] = np.eye(3)
        A[3] = -self._a
        block = np.zeros((5, 5))
        block[:4, :4] = A
        block[3, 4] = w**4
        E = expm(block * period)
        self._Ad, self._Bd = E[:4, :4], E[:4, 4]
        self.x = np.array([y0, 0.0, 0.0, 0.0])
        self.r = y0

    def reset(self, y0: float) -> None:
        self.x = np.array([y0, 0.0, 0.0, 0.0])
        self.r = y0

    def derivatives(self) -> np.ndarray:
        """(5,): the output and its derivatives 1..4 now, for the held input r."""
        d4 = self._a[0] * (self.r - self.x[0]) - self._a[1:] @ self.x[1:]
        return np.r_[self.x, d4]

    def step(self) -> None:
        self.x = self._Ad @ self.x + self._Bd * self.r


class CascadeController(Controller):
    """Outer tube MPC every 10th step over the inner loop (see the module docstring)."""

    def __init__(
        self,
        inner: InnerLoop,
        outer,
        vehicle,
        name: str = "cascade",
        filter_bandwidth: float = 25.0,
        estimator_gain: float = 0.1,
    ):
        self.inner = inner
        self.outer = outer
        self.vehicle = vehicle
        self.name = name
        self.period_s = inner.period_s
        self.ratio = int(round(outer.period_s / inner.period_s))
        if self.ratio < 1 or abs(self.ratio * inner.period_s - outer.period_s) > 1e-9:
            raise ValueError(f"the outer period {outer.period_s} s is not a multiple of the inner {inner.period_s} s")
        self.model = outer.model
        self.phi_eq, self.theta_eq = self.model.phi_eq, self.model.theta_eq
        if not 0.0 < estimator_gain <= 1.0:
            raise ValueError(f"estimator_gain must be in (0, 1], got {estimator_gain}")
        self.estimator_gain = float(estimator_gain)
        self._phi_filter = ReferenceFilter(filter_bandwidth, self.period_s, self.phi_eq)
        self._theta_filter = ReferenceFilter(filter_bandwidth, self.period_s, self.theta_eq)
        self._k = 0
        self._q2_hat = np.zeros(4)
        self._last_outer = None
        self._outer_errors = 0

    # ------------------------------------------------------------------ helpers
    def _estimate(self, measurement) -> tuple[np.ndarray, np.ndarray]:
        q2, q2_dot = self.model.measure(measurement.x_uav)
        a = self.estimator_gain
        self._q2_hat = (1.0 - a) * (self._q2_hat + self.period_s * q2_dot) + a * q2
        return self._q2_hat.copy(), q2_dot

    def _inner_targets(self, reference, t: float, phi: np.ndarray, theta: np.ndarray) -> InnerTargets:
        sample = reference.at(t)
        z = np.array(sample.p_d, dtype=float)[:, 2].copy()
        if reference.tracks == "load":
            z[0] += self.vehicle.l
        return InnerTargets(z=z, phi=phi, theta=theta, psi=np.array(sample.psi_d, dtype=float).copy())

    def _outer_step(self, t: float, q2, q2_dot, measurement, reference):
        """The outer policy's Upsilon and its attitude references by (B.30), saturated (4.4.2)."""
        command = self.outer.update(OuterState(t, q2, q2_dot), reference)
        x = np.asarray(measurement.x_uav, dtype=float)
        phi, theta, psi = (float(x[UAV.q(n)]) for n in ("phi", "theta", "psi"))
        f_B = self.inner.thrust_body()
        n_xy = self.model.n_xy(q2, q2_dot, f_B, phi, theta, psi)
        phi_r, theta_r = attitude_from_upsilon(command.Upsilon, n_xy, f_B[2], psi)
        if not (np.isfinite(phi_r) and np.isfinite(theta_r)):
            raise FloatingPointError("non-finite attitude reference")
        self._phi_filter.r = float(np.clip(phi_r, self.phi_eq - ATTITUDE_LIMIT, self.phi_eq + ATTITUDE_LIMIT))
        self._theta_filter.r = float(np.clip(theta_r, self.theta_eq - ATTITUDE_LIMIT, self.theta_eq + ATTITUDE_LIMIT))
        return command

    # ------------------------------------------------------------------ Controller
    def reset(self, measurement, reference) -> None:
        self.inner.reset(measurement)
        q2, q2_dot = self.model.measure(measurement.x_uav)
        self._q2_hat = q2.copy()
        self._phi_filter.reset(self.phi_eq)
        self._theta_filter.reset(self.theta_eq)
        self._k = 0
        self._last_outer = None
        self._outer_errors = 0
        self.outer.reset(OuterState(measurement.t, q2, q2_dot), reference)

    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        q2, q2_dot = self._estimate(measurement)
        outer_time = outer_cpu = None
        outer_extra = {}
        if self._k % self.ratio == 0:
            t_outer, cpu_outer = time.perf_counter(), time.thread_time()
            try:
                command = self._outer_step(t, q2, q2_dot, measurement, reference)
            except Exception as exc:  # noqa: BLE001 - an outer-loop error never stops the inner loop
                self._outer_errors += 1
                LOG.warning("t=%.3f outer policy failed (%s); holding the attitude references", t, exc)
                outer_extra = {"outer_status": f"error: {exc}"}
            else:
                self._last_outer = command
                outer_extra = dict(command.diagnostics.extra)
                outer_extra["outer_status"] = command.diagnostics.status
                outer_extra["Upsilon"] = command.Upsilon
            # the outer step is the control law and (B.30); the tube check (an LP, diagnostics) is not in it
            outer_time = time.perf_counter() - t_outer - float(outer_extra.get("tube_check_s", 0.0))
            outer_cpu = time.thread_time() - cpu_outer - float(outer_extra.get("tube_check_cpu_s", 0.0))
        self._k += 1
        phi_t, theta_t = self._phi_filter.derivatives(), self._theta_filter.derivatives()
        t_inner = time.perf_counter()
        inner_cmd = self.inner.update(t, measurement, self._inner_targets(reference, t, phi_t, theta_t))
        inner_time = time.perf_counter() - t_inner
        self._phi_filter.step()
        self._theta_filter.step()
        outer_diag = self._last_outer.diagnostics if self._last_outer is not None else Diagnostics()
        status = inner_cmd.diagnostics.status
        if outer_time is not None and outer_extra.get("outer_status", "optimal") != "optimal":
            status = f"outer {outer_extra['outer_status']}"
        extra = {
            "step_time_inner_s": inner_time,
            "step_time_outer_s": outer_time,
            "cpu_time_outer_s": outer_cpu,
            "phi_r": float(phi_t[0]),
            "theta_r": float(theta_t[0]),
            "outer_errors": self._outer_errors,
            **outer_extra,
        }
        diagnostics = Diagnostics(
            status=status,
            iterations=inner_cmd.diagnostics.iterations,
            step_time_s=time.perf_counter() - t0,
            solve_time_s=(
                (outer_diag.solve_time_s or 0.0) + (inner_cmd.diagnostics.solve_time_s or 0.0)
                if outer_time is not None
                else inner_cmd.diagnostics.solve_time_s
            ),
            solver_failures=(inner_cmd.diagnostics.solver_failures + outer_diag.solver_failures + self._outer_errors),
            predicted=outer_diag.predicted if outer_time is not None else None,
            extra=extra,
        )
        return Command(u=inner_cmd.u, diagnostics=diagnostics)
