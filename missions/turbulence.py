"""Wind: a mean wind plus Dryden turbulence (MIL-HDBK-1797, MIL-F-8785C), realised per flight.

The turbulence velocities u_g, v_g, w_g (longitudinal, lateral, vertical) are Gaussian processes with
the Dryden power spectral densities (one-sided, per rad/s of temporal frequency omega, airspeed V):

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2
    Phi_w(omega) = the form of Phi_v with sigma_w, L_w

(MIL-F-8785C's scale lengths; MIL-HDBK-1797 writes the same spectra with L_v, L_w halved and 2 L in
the formulas). They are the outputs of the shaping filters, driven by unit white noise,

    H_u(s) = sigma_u sqrt(2 T_u) / (1 + T_u s),   H_v(s) = sigma_v sqrt(T_v) (1 + sqrt(3) T_v s) / (1 + T_v s)^2

with T = L / V, realised here exactly: each filter in state space is discretised on the sample grid
with the matrix exponential and the exact noise covariance (Van Loan), started from its stationary
covariance, so every sample has exactly the variance sigma^2 and the sampled process has exactly the
Dryden autocorrelation. The series is sampled every `sample_period_s` (10 ms: the Dryden corner
frequencies V / L are below 1 rad/s here) and interpolated linearly in between.

Low-altitude model (h < 1000 ft, in feet, h held to at least 10 ft as the standard's model starts
there): L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W_20,
sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, with W_20 the wind speed at 20 ft: light 15 kt,
moderate 30 kt, severe 45 kt. Or the sigmas (and scale lengths) are given.

Axes: u_g along the horizontal mean wind (along x when there is none), v_g horizontal to its left,
w_g up. Airspeed V: the speed at which the frozen turbulence passes the vehicle; a hovering vehicle
sees it carried by the mean wind, so V defaults to |mean wind| with a floor of 1 m/s (our choice; see
docs/decisions.md). The same wind acts on the aircraft and on the load (they are 1 m apart; the
scale lengths are 3 m and more).

`Turbulence.realise(rng, duration_s)` draws one realisation with the flight's generator and returns a
`WindSeries`: w(t) = [w_B, w_L] (6,), the air velocity at B and at the load (inertial, m/s), the
wind input of `plant.simulator.Simulator`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

FOOT = 0.3048  # [m]
KNOT = 1852.0 / 3600.0  # [m/s]
W20_BY_INTENSITY = {"light": 15.0 * KNOT, "moderate": 30.0 * KNOT, "severe": 45.0 * KNOT}  # W_20 [m/s]
MIN_AIRSPEED = 1.0  # floor of the default airspeed V [m/s]
LOW_ALTITUDE_RANGE_FT = (10.0, 1000.0)  # h of the low-altitude model [ft]


def low_altitude_parameters(w20: float, altitude: float) -> tuple[np.ndarray, np.ndarray]:
    """(sigma [u, v, w] [m/s], scale lengths [L_u, L_v, L_w] [m]) of the low-altitude model at `altitude` [m]."""
    h = min(max(altitude / FOOT, LOW_ALTITUDE_RANGE_FT[0]), LOW_ALTITUDE_RANGE_FT[1])
    base = 0.177 + 0.000823 * h
    L_w = h * FOOT
    L_u = h / base**1.2 * FOOT
    sigma_w = 0.1 * w20
    sigma_u = sigma_w / base**0.4
    return np.array([sigma_u, sigma_u, sigma_w]), np.array([L_u, L_u, L_w])


@dataclasses.dataclass(frozen=True, eq=False)
class Turbulence:
    """Mean wind (3,) [m/s, inertial], Dryden sigmas [u, v, w] [m/s], scale lengths [L_u, L_v, L_w] [m],
    airspeed V [m/s], the altitude h of the low-altitude model [m] (None: not used) and the sample
    period of the realised series [s]."""

    mean_wind: np.ndarray
    sigma: np.ndarray
    scale_lengths: np.ndarray
    airspeed: float
    altitude: float | None = None
    sample_period_s: float = 0.01

    @staticmethod
    def default_airspeed(mean_wind) -> float:
        """|mean wind| [m/s], at least `MIN_AIRSPEED`."""
        return max(float(np.linalg.norm(mean_wind)), MIN_AIRSPEED)

    @classmethod
    def low_altitude(
        cls, w20: float, altitude: float, mean_wind=(0.0, 0.0, 0.0), airspeed: float | None = None
    ) -> Turbulence:
        """The low-altitude model for a wind speed at 20 ft `w20` [m/s] at `altitude` [m]."""
        sigma, lengths = low_altitude_parameters(w20, altitude)
        mean = np.asarray(mean_wind, dtype=float)
        V = cls.default_airspeed(mean) if airspeed is None else float(airspeed)
        return cls(mean, sigma, lengths, V, altitude=float(altitude))

    @property
    def is_zero(self) -> bool:
        """True if the wind is always zero (no mean wind, no turbulence)."""
        return not (np.any(self.mean_wind != 0.0) or np.any(self.sigma != 0.0))

    def axes(self) -> np.ndarray:
        """Columns: the directions of u_g, v_g, w_g in the inertial frame."""
        horizontal = np.array([self.mean_wind[0], self.mean_wind[1], 0.0])
        norm = float(np.linalg.norm(horizontal))
        e_u = horizontal / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
        e_w = np.array([0.0, 0.0, 1.0])
        return np.column_stack([e_u, np.cross(e_w, e_u), e_w])

    def filters(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(A, B, C) of the shaping filters of u_g, v_g, w_g (unit white noise in, velocity out)."""
        out = []
        for k, (sigma, L) in enumerate(zip(self.sigma, self.scale_lengths, strict=True)):
            T = float(L) / self.airspeed
            if k == 0:  # H_u = sigma sqrt(2 T) / (1 + T s)
                out.append((np.array([[-1.0 / T]]), np.array([[1.0]]), np.array([[sigma * math.sqrt(2.0 * T) / T]])))
            else:  # H_v = sigma sqrt(T) (1 + sqrt(3) T s) / (1 + T s)^2, controllable canonical form
                A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
                C = np.array([[sigma * math.sqrt(T) / T**2, sigma * math.sqrt(3.0 * T) / T]])
                out.append((A, np.array([[0.0], [1.0]]), C))
        return out

    def realise(self, rng: np.random.Generator, duration_s: float) -> WindSeries:
        """One realisation over [0, duration_s] drawn from `rng` (its stream decides the wind)."""
        from scipy.linalg import solve_continuous_lyapunov  # here: only a flight in wind needs scipy.linalg

        dt = self.sample_period_s
        n = int(math.ceil(max(duration_s, 0.0) / dt)) + 2
        turbulence = np.zeros((n, 3))
        for k, (A, B, C) in enumerate(self.filters()):
            if self.sigma[k] == 0.0:
                continue
            Phi, Q = _discretise(A, B, dt)
            P = solve_continuous_lyapunov(A, -B @ B.T)  # stationary covariance
            x0 = _sqrt_psd(P) @ rng.standard_normal(A.shape[0])
            noise = rng.standard_normal((n, A.shape[0])) @ _sqrt_psd(Q).T
            turbulence[:, k] = _state_sequence(Phi, x0, noise) @ C.ravel()
        values = self.mean_wind + turbulence @ self.axes().T
        values.setflags(write=False)
        return WindSeries(dt, values)


def _discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{A dt} and Q = int_0^dt e^{A s} B B^T e^{A^T s} ds (Van Loan's method)."""
    from scipy.linalg import expm

    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, 0.5 * (Q + Q.T)


def _state_sequence(Phi: np.ndarray, x0: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """X (n, m) with X_0 = x0 and X_{k+1} = Phi X_k + noise_k, vectorised: in the real Schur basis of
    Phi (real eigenvalues: upper triangular) each coordinate is a scalar recursion, solved from the
    last one up by `scipy.signal.lfilter` (imported here: scipy.signal costs about 1 s of start-up
    for every command, and only a flight in wind needs it)."""
    from scipy.linalg import schur
    from scipy.signal import lfilter

    T, Z = schur(Phi, output="real")
    if not np.allclose(np.tril(T, -1), 0.0, atol=1e-12):
        raise ValueError("the shaping filter has complex poles")
    s0, forcing = Z.T @ x0, noise @ Z
    m = len(x0)
    S = np.zeros((noise.shape[0], m))
    for i in reversed(range(m)):
        drive = forcing[:, i] + S[:, i + 1 :] @ T[i, i + 1 :]
        a = T[i, i]
        S[:, i] = s0[i] * a ** np.arange(noise.shape[0]) + lfilter([0.0, 1.0], [1.0, -a], drive)
    return S @ Z.T


def _sqrt_psd(P: np.ndarray) -> np.ndarray:
    """S with S S^T = P for a symmetric positive semi-definite P."""
    values, vectors = np.linalg.eigh(0.5 * (P + P.T))
    return vectors * np.sqrt(np.clip(values, 0.0, None))


@dataclasses.dataclass(frozen=True, eq=False)
class WindSeries:
    """A realised wind sampled every `dt` [s] from t = 0: `values` (n, 3) [m/s], inertial.

    `sample(t)` (n,) -> (n, 6) [w_B, w_L] by linear interpolation (held beyond the ends); `w(t)` (6,).
    """

    dt: float
    values: np.ndarray

    def sample(self, t) -> np.ndarray:
        """w at the times t [s]: (n, 6), the same air velocity at B and at the load [m/s]."""
        t = np.asarray(t, dtype=float).reshape(-1)
        s = np.clip(t / self.dt, 0.0, len(self.values) - 1.0)
        j = np.minimum(s.astype(int), len(self.values) - 2)
        frac = (s - j)[:, None]
        w = self.values[j] * (1.0 - frac) + self.values[j + 1] * frac
        return np.hstack([w, w])

    def __call__(self, t: float) -> np.ndarray:
        """w(t) (6,) [m/s]."""
        return self.sample(np.array([float(t)]))[0]
