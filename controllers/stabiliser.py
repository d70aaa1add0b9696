"""The built-in stabiliser: LQR with integral action about the hover trim, UAV perspective.

The autopilot flies its own modes (TAKEOFF, HOLD, LAND, RTL, disarmed on the ground) with it, so the
vehicle is always controlled even without a companion; `tiltrotor fly --controller stabiliser`
flies a mission with it.

Control law (UAV coordinates (A.11), sampling time T_s = 12 ms):

    e_k = [R_psi^T (xi_B - xi_r), phi - phi_eq, theta - theta_eq, wrap(psi - psi_r), alpha - alpha_eq,
           gamma - gamma_eq, R_psi^T (xi_B_dot - v_r), ..., psi_dot - r_r, ...]            (20)
    s_{k+1} = s_k + T_s [xi_B - xi_r, wrap(psi - psi_r)]    (world frame, clipped per step)
    u_k = u_eq + K [e_k, R_psi^T s_k (positions), s_k (yaw)]

K is the discrete LQR gain of the zero-order-hold linearisation (`plant.linearize`) at the hover
trim (`plant.trim.hover_trim`, B at the origin, psi = 0) augmented with the integrals of the
position and yaw errors. The model is invariant under translations and yaw rotations (ZYX Euler
angles: phi and theta are relative to the yaw-rotated frame, gamma and alpha to the body), so one
gain serves every position and yaw once the horizontal errors are expressed in the yaw frame
R_psi = Rz(psi_measured) ("gain rotated with yaw").

Ground and load handling (decisions, see README notes):
- While the load does not hang on the rope (rope slack, l_k < l, or the load resting on the
  ground) the rope angles the plant reports point at the load on the ground and say nothing about
  a swing; the stabiliser then sees the rope angles at their hover values (a virtual load hanging
  plumb, as the chapter 3 MPCs do) and feeds forward the trim of the aircraft alone (FREE_UAV).
- The setpoint the stabiliser tracks is rate-limited: a second-order profile with the speed and
  acceleration limits of `StabiliserTuning` moves the internal reference xi_r (with its velocity
  v_r fed to the rate errors) toward the commanded `Setpoint`. Take-off therefore climbs at
  `v_up_max` and landing descends at `v_down_max` (0.5 m/s < 1 m/s touchdown limit). Landing: the
  autopilot commands `landing_setpoint(...)`, a point below the gear height; the descending aircraft
  sets the load down first (it hangs l below B), the rope goes slack, and the aircraft touches down
  at the descent speed.
- The integrals are fed at most `integral_step_m` of error per second and clipped to
  `integral_limit`, so a long climb from the ground or a held aircraft does not wind them up.

Measurement noise: the autopilot flies it on the true state. It has no state filter, so with the
thesis's measurement noise (`fly` of a mission with `noise.enabled`) its thrust commands are noisy
(a few N from step to step); the flight stays controlled.

`reference` (fly): when `update` gets a mission reference, the setpoint is the reference's UAV
position (a load reference is lifted by l), velocity, yaw and yaw rate at t, not rate-limited.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are

from controllers.base import Command, Controller, Diagnostics, Status, saturation
from controllers.offline import cached_arrays
from plant.coordinates import FREE_UAV, UAV, Perspective
from plant.linearize import discretize_zoh, linearize
from plant.model import Model
from plant.rotations import wrap_angle
from plant.trim import hover_trim
from plant.vehicle import Vehicle

POSITION = ("x", "y", "z")
N_INTEGRAL = 4  # integrals of the x, y, z and psi errors


def _rot_z(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True)
class Setpoint:
    """Where the stabiliser flies B: position ENU [m], yaw psi [rad], velocity ENU [m/s], yaw rate [rad/s]."""

    position: tuple[float, float, float]
    psi: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate: float = 0.0

    def __post_init__(self):
        values = [*self.position, self.psi, *self.velocity, self.yaw_rate]
        if len(self.position) != 3 or len(self.velocity) != 3 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"a setpoint needs a finite 3-vector position and velocity and a finite yaw, got {self}")


@dataclasses.dataclass(frozen=True)
class StabiliserTuning:
    """LQR weights (Bryson's rule: 1 / max acceptable error^2) and the setpoint profile limits."""

    period_s: float = 0.012  # sampling time [s]
    position_error: float = 0.3  # [m]
    yaw_error: float = 0.3  # [rad]
    tilt_error: float = 0.3  # phi, theta [rad]
    servo_error: float = 1.0  # alpha_R, alpha_L [rad]
    rope_error: float = 1.0  # gamma_1, gamma_2 [rad]
    velocity_error: float = 0.5  # [m/s]
    rate_error: float = 2.0  # angular rates [rad/s]
    integral_error: float = 0.5  # [m s], [rad s]
    thrust_range: float = 5.0  # acceptable thrust deviation [N]
    torque_range: float = 0.5  # acceptable servo torque deviation [N m]
    v_xy_max: float = 1.0  # horizontal speed of the setpoint profile [m/s]
    v_up_max: float = 0.6  # climb speed [m/s]
    v_down_max: float = 0.5  # descent speed [m/s] (touchdown below the 1 m/s limit)
    a_max: float = 0.4  # acceleration of the profile [m/s^2]
    yaw_rate_max: float = 0.8  # [rad/s]
    yaw_acc_max: float = 1.0  # [rad/s^2]
    integral_step_m: float = 0.3  # largest error fed to the integrals [m], [rad]
    integral_limit: float = 1.0  # |integral| bound [m s], [rad s]
    landing_depth: float = 0.3  # landing setpoint below the gear height [m]

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q, R) of the augmented LQR, Q over [x (20), integrals (4)]."""
        q_max = {
            "x": self.position_error,
            "y": self.position_error,
            "z": self.position_error,
            "phi": self.tilt_error,
            "theta": self.tilt_error,
            "psi": self.yaw_error,
            "alpha_R": self.servo_error,
            "alpha_L": self.servo_error,
            "gamma_1": self.rope_error,
            "gamma_2": self.rope_error,
        }
        qd_max = [self.velocity_error if n in POSITION else self.rate_error for n in UAV.q_names]
        diag = [1 / q_max[n] ** 2 for n in UAV.q_names] + [1 / v**2 for v in qd_max]
        diag += [1 / self.integral_error**2] * N_INTEGRAL
        r = [1 / self.thrust_range**2] * 2 + [1 / self.torque_range**2] * 2
        return np.diag(diag), np.diag(r)


def _profile_axis(
    p: float, v: float, target: float, v_target: float, v_max: float, a_max: float, period_s: float
) -> tuple[float, float]:
    """One step of a speed- and acceleration-limited approach of p to target (speed toward
    target sqrt(2 a |e|), at most v_max, plus the target's own velocity)."""
    e = target - p
    v_des = v_target + math.copysign(min(v_max, math.sqrt(2 * a_max * abs(e)), 4.0 * abs(e)), e)
    dv = max(-a_max * period_s, min(a_max * period_s, v_des - v))
    v = v + dv
    return p + v * period_s, v


class Stabiliser(Controller):
    """LQR + integral about the hover trim, UAV perspective, gain rotated with yaw (module docstring)."""

    name = "stabiliser"
    perspective = Perspective.UAV

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: StabiliserTuning = StabiliserTuning(),
        ground_height: float = 0.0,
        cache_dir: Path | None = None,
    ):
        self.vehicle = vehicle
        self.tuning = tuning
        self.period_s = tuning.period_s
        self.ground_height = float(ground_height)
        model = Model(vehicle, Perspective.UAV)
        self.trim = hover_trim(model, (0.0, 0.0, 0.0), 0.0)
        self.trim_free = hover_trim(Model(vehicle, FREE_UAV), (0.0, 0.0, 0.0), 0.0)
        self.K = self._gain(model, cache_dir)
        self._i_pos = UAV.qs(*POSITION)
        self._i_vel = UAV.qdots(*POSITION)
        self._i_psi = UAV.q("psi")
        self._i_psi_dot = UAV.qdot("psi")
        self._i_gamma = UAV.qs("gamma_1", "gamma_2")
        self._i_gamma_dot = UAV.qdots("gamma_1", "gamma_2")
        self._x_eq = self.trim.x
        self._u_carried = self.trim.u.copy()
        self._u_free = self.trim_free.u.copy()
        self._setpoint: Setpoint | None = None
        self._p_r = np.zeros(3)
        self._v_r = np.zeros(3)
        self._psi_r = 0.0
        self._r_r = 0.0
        self._integral = np.zeros(N_INTEGRAL)
        self._started = False

    def _gain(self, model: Model, cache_dir: Path | None) -> np.ndarray:
        """K (4 x 24) of u - u_eq = K [e, s] from the discrete augmented LQR, kept in the offline cache."""
        lin = discretize_zoh(linearize(model, self.trim.x, self.trim.u), self.tuning.period_s)
        n = UAV.n_x
        C = np.zeros((N_INTEGRAL, n))
        for row, name in enumerate((*POSITION, "psi")):
            C[row, UAV.q(name)] = 1.0
        A = np.block([[lin.A, np.zeros((n, N_INTEGRAL))], [self.tuning.period_s * C, np.eye(N_INTEGRAL)]])
        B = np.vstack([lin.B, np.zeros((N_INTEGRAL, lin.B.shape[1]))])
        Q, R = self.tuning.weights()

        def compute():
            P = solve_discrete_are(A, B, Q, R)
            return {"K": -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)}

        return cached_arrays("stabiliser-lqr", [A, B, Q, R], compute, cache_dir=cache_dir)["K"]

    # ------------------------------------------------------------------ setpoints
    def set_setpoint(self, setpoint: Setpoint) -> None:
        """Fly toward `setpoint` (rate-limited from where the internal reference is now)."""
        self._setpoint = setpoint

    @property
    def setpoint(self) -> Setpoint | None:
        """The commanded setpoint (None: hold where the aircraft was at reset)."""
        return self._setpoint

    @property
    def reference_position(self) -> np.ndarray:
        """The rate-limited reference position xi_r the aircraft is flown to now [m]."""
        return self._p_r.copy()

    def landing_setpoint(self, x: float, y: float, psi: float) -> Setpoint:
        """A setpoint `landing_depth` below the gear height at (x, y): flown to, it descends at
        `v_down_max` until touchdown."""
        z = self.ground_height + self.vehicle.ground.clearance - self.tuning.landing_depth
        return Setpoint((float(x), float(y), z), float(psi))

    # ------------------------------------------------------------------ the loop
    def reset(self, measurement, reference=None) -> None:
        """Start the reference profile at the measured position, velocity, yaw and yaw rate (a vehicle
        taken over while it moves is braked along the profile's acceleration limits, not asked to
        stop at once); integrals zero."""
        x = np.asarray(measurement.x_uav, dtype=float)
        self._p_r = x[self._i_pos].copy()
        self._v_r = x[self._i_vel].copy()
        self._psi_r = float(x[self._i_psi])
        self._r_r = float(x[self._i_psi_dot])
        self._integral = np.zeros(N_INTEGRAL)
        self._started = True

    def _advance_profile(self) -> None:
        sp = self._setpoint
        if sp is None:
            return
        tu = self.tuning
        target = np.asarray(sp.position, dtype=float)
        v_target = np.asarray(sp.velocity, dtype=float)
        # horizontal: one profile along the line to the target
        d = target[:2] - self._p_r[:2]
        dist = float(np.linalg.norm(d))
        direction = d / dist if dist > 1e-9 else np.zeros(2)
        along_v = float(self._v_r[:2] @ direction) if dist > 1e-9 else 0.0
        s_new, v_new = _profile_axis(0.0, along_v, dist, 0.0, tu.v_xy_max, tu.a_max, tu.period_s)
        v_xy = v_new * direction + v_target[:2]
        dv = v_xy - self._v_r[:2]
        dv_norm = float(np.linalg.norm(dv))
        if dv_norm > tu.a_max * tu.period_s:
            dv *= tu.a_max * tu.period_s / dv_norm
        self._v_r[:2] += dv
        self._p_r[:2] += self._v_r[:2] * tu.period_s
        # vertical: asymmetric speed limits
        e_z = target[2] - self._p_r[2]
        v_max = tu.v_up_max if e_z > 0 else tu.v_down_max
        self._p_r[2], self._v_r[2] = _profile_axis(
            self._p_r[2], self._v_r[2], target[2], v_target[2], v_max, tu.a_max, tu.period_s
        )
        # yaw, along the shorter way
        psi_target = self._psi_r + wrap_angle(sp.psi - self._psi_r)
        self._psi_r, self._r_r = _profile_axis(
            self._psi_r, self._r_r, psi_target, sp.yaw_rate, tu.yaw_rate_max, tu.yaw_acc_max, tu.period_s
        )

    def _follow(self, reference, t: float) -> None:
        sample = reference.at(t)
        p = np.asarray(sample.p_d, dtype=float)
        lift = np.array([0.0, 0.0, self.vehicle.l]) if reference.tracks == "load" else np.zeros(3)
        self._p_r = p[0] + lift
        self._v_r = p[1].copy()
        self._psi_r = float(sample.psi_d[0])
        self._r_r = float(sample.psi_d[1])

    def load_hangs(self, measurement) -> bool:
        """True when the load hangs on the taut rope (not slack, not resting on the ground)."""
        if measurement.rope_length < self.vehicle.l - 1e-6:
            return False
        z_L = float(np.asarray(measurement.x_load)[2])
        return z_L > self.ground_height + 0.02

    def update(self, t: float, measurement, reference=None) -> Command:
        start = time.perf_counter()
        if not self._started:
            self.reset(measurement, reference)
        if reference is not None:
            self._follow(reference, t)
        else:
            self._advance_profile()
        x = np.array(measurement.x_uav, dtype=float)
        hangs = self.load_hangs(measurement)
        if not hangs:  # virtual load hanging plumb (module docstring)
            x[self._i_gamma] = self._x_eq[self._i_gamma]
            x[self._i_gamma_dot] = 0.0
        psi = float(x[self._i_psi])
        R_T = _rot_z(psi).T
        e = x - self._x_eq
        e_pos_world = x[self._i_pos] - self._p_r
        e_psi = wrap_angle(psi - self._psi_r)
        e[self._i_pos] = R_T @ e_pos_world
        e[self._i_psi] = e_psi
        e[self._i_vel] = R_T @ (x[self._i_vel] - self._v_r)
        e[self._i_psi_dot] = x[self._i_psi_dot] - self._r_r
        tu = self.tuning
        step = np.clip(np.append(e_pos_world, e_psi), -tu.integral_step_m, tu.integral_step_m)
        self._integral = np.clip(self._integral + tu.period_s * step, -tu.integral_limit, tu.integral_limit)
        s = np.append(R_T @ self._integral[:3], self._integral[3])
        u_eq = self._u_carried if hangs else self._u_free
        u = u_eq + self.K @ np.concatenate([e, s])
        extra = {"load_hangs": hangs, "xi_r": self._p_r.copy(), "psi_r": self._psi_r}
        limits = self.vehicle.limits
        diagnostics = Diagnostics(
            status=Status.OPTIMAL,
            step_time_s=time.perf_counter() - start,
            saturated=saturation(u, limits.u_min, limits.u_max),
            extra=extra,
        )
        return Command(u=u, diagnostics=diagnostics)
