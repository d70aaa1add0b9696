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
the previous attitude references are held, the error is logged and counted (status FALLBACK,
`solver_failures`).

Diagnostics (`controllers.base`): every step `loops` (`LoopTimes`: the inner loop's wall and CPU
time; the outer loop's at the outer steps, without the flight tube's containment LP, a diagnostic),
the inner loop's `saturated` and `raw_limit_violation` (the actuators are the inner loop's), and
status OPTIMAL unless a loop fell back (the outer loop's status at its steps, with detail
"outer: ..."). At the outer steps also the outer policy's plan lifted to 3-D (the outer loop is
planar; z is the altitude the inner loop holds, the reference of B at each step's time):
`prediction` (B's nominal, Point.AIRCRAFT, dt_s = the outer period), `tube` (boxes and zonotopes
of R_i around it, z half-width 0: the planar tube does not bound the altitude), `goal` (the
REMPC's xi^goal_k .. xi^goal_{k+N_p}), `in_tube` and `tube_check`; `solve_time_s` is the outer solver's there
and None at the other steps (the inner loop has no solver). extra (private): `phi_r`, `theta_r`,
`Upsilon`, `outer_errors` and the outer policy's extra at the outer steps.
"""

from __future__ import annotations

import copy
import logging
import time

import numpy as np
from scipy.linalg import expm

from controllers.base import Command, Controller, Diagnostics, LoopTimes, Point, Prediction, Status, Tube
from controllers.inner.loop import InnerLoop, InnerTargets
from controllers.tube.outer_model import ATTITUDE_LIMIT, attitude_from_upsilon
from controllers.tube.outer_policy import OuterCommand, OuterPolicy, OuterState
from plant.coordinates import UAV

LOG = logging.getLogger(__name__)


class ReferenceFilter:
    """y = w^4 / (s + w)^4 r, exact ZOH at the period period_s [s]; `derivatives()` -> (5,) y, y', y'', y''', y''''."""

    def __init__(self, bandwidth: float, period_s: float, y0: float = 0.0):
        w = float(bandwidth)
        self._a = np.array([w**4, 4 * w**3, 6 * w**2, 4 * w])  # y'''' = w^4 (r - y) - 4 w^3 y' - ...
        A = np.zeros((4, 4))
        A[:3, 1:] = np.eye(3)
        A[3] = -self._a
        block = np.zeros((5, 5))
        block[:4, :4] = A
        block[3, 4] = w**4
        E = expm(block * period_s)
        self._Ad, self._Bd = E[:4, :4], E[:4, 4]
        self.x = np.array([y0, 0.0, 0.0, 0.0])
        self.r = y0

    def reset(self, y0: float, rate: float = 0.0) -> None:
        """Start at output y0 with rate `rate` (higher derivatives zero), input r = y0."""
        self.x = np.array([y0, rate, 0.0, 0.0])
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
        outer: OuterPolicy,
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
    def with_obstacles(self, obstacles) -> CascadeController | None:
        """This cascade with an outer policy for other obstacles (the policy's `with_obstacles`, e.g.
        the REMPC's), the inner loop shared; None when the outer policy has no such method. The
        copy is reset before it flies (`reset`), the original is not used afterwards."""
        rebuild = getattr(self.outer, "with_obstacles", None)
        if rebuild is None:
            return None
        clone = copy.copy(self)
        clone.outer = rebuild(obstacles)
        clone._phi_filter, clone._theta_filter = copy.deepcopy(self._phi_filter), copy.deepcopy(self._theta_filter)
        return clone

    def reset(self, measurement, reference) -> None:
        self.inner.reset(measurement)
        q2, q2_dot = self.model.measure(measurement.x_uav)
        self._q2_hat = q2.copy()
        # the attitude references start at the measured attitude and rates: a vehicle that is still
        # tilted (braking, turning) when the cascade takes over is not levelled at once (bumpless start)
        x = np.asarray(measurement.x_uav, dtype=float)
        for name, filt in (("phi", self._phi_filter), ("theta", self._theta_filter)):
            filt.reset(float(x[UAV.q(name)]), float(x[UAV.qdot(name)]))
        self._k = 0
        self._last_outer = None
        self._outer_errors = 0
        self.outer.reset(OuterState(measurement.t, q2, q2_dot), reference)

    def _altitude(self, reference, t: float, n: int) -> np.ndarray:
        """(n + 1,): z [m] of B's reference at t + i T_outer, i = 0..n (the altitude the inner loop holds;
        a load reference is lifted by the rope length, as `_inner_targets` does)."""
        z = np.array(reference.window(t, self.outer.period_s, n + 1).p_d, dtype=float)[:, 0, 2]
        return z + self.vehicle.l if reference.tracks == "load" else z

    def _lifted(self, t: float, reference, command: OuterCommand) -> dict:
        """The outer plan as the 3-D typed fields of `Diagnostics` (see the module docstring)."""
        plan = command.plan
        if plan is None:
            return {}
        n = len(plan.nominal_xy)
        z = self._altitude(reference, t, n)  # z[i] at t + i T_outer
        dt = self.outer.period_s
        lifted = {"prediction": Prediction(np.column_stack([plan.nominal_xy, z[1:]]), Point.AIRCRAFT, dt)}
        G = plan.tube_generators_xy
        lifted["tube"] = Tube(
            centres=np.column_stack([plan.tube_centres_xy, z[1:]]),
            half_widths=np.column_stack([plan.tube_half_widths_xy, np.zeros(n)]),
            generators=None if G is None else np.concatenate([G, np.zeros((n, 1, G.shape[2]))], axis=1),
            point=Point.AIRCRAFT,
            dt_s=dt,
        )
        if plan.goal_xy is not None:
            lifted["goal"] = np.column_stack([plan.goal_xy, z[: len(plan.goal_xy)]])
        return lifted

    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        q2, q2_dot = self._estimate(measurement)
        outer_time = outer_cpu = None
        outer_command = None
        outer_failure = ""
        if self._k % self.ratio == 0:
            t_outer, cpu_outer = time.perf_counter(), time.thread_time()
            try:
                outer_command = self._outer_step(t, q2, q2_dot, measurement, reference)
            except Exception as exc:  # noqa: BLE001 - an outer-loop error never stops the inner loop
                self._outer_errors += 1
                LOG.warning("t=%.3f outer policy failed (%s); holding the attitude references", t, exc)
                outer_failure = f"outer policy failed: {exc}; attitude references held"
            else:
                self._last_outer = outer_command
            # the outer step is the control law and (B.30); the tube check (an LP, diagnostics) is not in it
            check_s = outer_command.check_time_s if outer_command is not None else 0.0
            check_cpu_s = outer_command.check_cpu_s if outer_command is not None else 0.0
            outer_time = time.perf_counter() - t_outer - check_s
            outer_cpu = time.thread_time() - cpu_outer - check_cpu_s
        self._k += 1
        phi_t, theta_t = self._phi_filter.derivatives(), self._theta_filter.derivatives()
        t_inner, cpu_inner = time.perf_counter(), time.thread_time()
        inner_cmd = self.inner.update(t, measurement, self._inner_targets(reference, t, phi_t, theta_t))
        inner_time, inner_cpu = time.perf_counter() - t_inner, time.thread_time() - cpu_inner
        self._phi_filter.step()
        self._theta_filter.step()
        inner_diag = inner_cmd.diagnostics
        outer_diag = self._last_outer.diagnostics if self._last_outer is not None else Diagnostics()
        status, detail = inner_diag.status, inner_diag.detail
        extra = {
            "phi_r": float(phi_t[0]),
            "theta_r": float(theta_t[0]),
            "outer_errors": self._outer_errors,
        }
        lifted = {}
        if outer_failure:
            status, detail = Status.FALLBACK, outer_failure
        elif outer_command is not None:
            od = outer_command.diagnostics
            if od.status is not Status.OPTIMAL:
                status, detail = od.status, f"outer: {od.detail}" if od.detail else "outer"
            extra.update(od.extra)
            extra["Upsilon"] = outer_command.Upsilon
            lifted = self._lifted(t, reference, outer_command)
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=inner_diag.iterations if outer_command is None else outer_command.diagnostics.iterations,
            step_time_s=time.perf_counter() - t0,
            solve_time_s=None if outer_command is None else outer_command.diagnostics.solve_time_s,
            solve_cpu_s=None if outer_command is None else outer_command.diagnostics.solve_cpu_s,
            active_constraints=None if outer_command is None else outer_command.diagnostics.active_constraints,
            solver_failures=(inner_diag.solver_failures + outer_diag.solver_failures + self._outer_errors),
            loops=LoopTimes(inner_s=inner_time, inner_cpu_s=inner_cpu, outer_s=outer_time, outer_cpu_s=outer_cpu),
            saturated=inner_diag.saturated,
            raw_limit_violation=inner_diag.raw_limit_violation,
            in_tube=None if outer_command is None else outer_command.diagnostics.in_tube,
            tube_check=None if outer_command is None else outer_command.diagnostics.tube_check,
            extra=extra,
            **lifted,
        )
        return Command(u=inner_cmd.u, diagnostics=diagnostics)
