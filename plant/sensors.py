"""Measurement noise: zero-mean Gaussian per signal group, sized by its 3-sigma bound (chapter 3.4).

The thesis's bounds (three standard deviations): position 0.15 m, angles 0.02 rad, velocities
0.01 m/s, angular rates 0.02 rad/s. Angles are the Euler, tilt and rope angles; angular rates are
their time derivatives. Noise is drawn from an explicitly passed `numpy.random.Generator`, and is
added independently to the UAV- and the load-perspective state vectors (each controller uses one).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant.coordinates import LOAD, UAV, Coordinates

POSITION_NAMES = frozenset({"x", "y", "z", "x_L", "y_L", "z_L"})


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """3-sigma bounds of the measurement errors; `enabled=False` measures exactly."""

    enabled: bool = True
    position_3sigma: float = 0.15  # [m]
    angle_3sigma: float = 0.02  # [rad]
    velocity_3sigma: float = 0.01  # [m/s]
    angular_rate_3sigma: float = 0.02  # [rad/s]

    def __post_init__(self):
        for f in ("position_3sigma", "angle_3sigma", "velocity_3sigma", "angular_rate_3sigma"):
            value = getattr(self, f)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{f} must be a finite non-negative number, got {value}")

    def sigma(self, coords: Coordinates) -> np.ndarray:
        """Standard deviation of each entry of the state x = [q, q_dot] of `coords`."""
        q_sigma = [self.position_3sigma if n in POSITION_NAMES else self.angle_3sigma for n in coords.q_names]
        qd_sigma = [self.velocity_3sigma if n in POSITION_NAMES else self.angular_rate_3sigma for n in coords.q_names]
        return np.array(q_sigma + qd_sigma) / 3.0

    def corrupt(self, x: np.ndarray, coords: Coordinates, rng: np.random.Generator) -> np.ndarray:
        """x plus Gaussian noise of the groups' standard deviations (x itself when disabled)."""
        if not self.enabled:
            return np.array(x, dtype=float)
        return np.asarray(x, dtype=float) + rng.normal(0.0, 1.0, size=coords.n_x) * self.sigma(coords)


@dataclasses.dataclass(frozen=True)
class Measurement:
    """What the controller sees at time t: noisy states in both perspectives and the rope length in use."""

    t: float  # [s]
    x_uav: np.ndarray  # UAV-perspective state (A.11), 20
    x_load: np.ndarray  # load-perspective state (A.31), 20
    rope_length: float  # rope length in use l_k [m]


def measure(state, noise: SensorNoise, rng: np.random.Generator) -> Measurement:
    """A Measurement of a simulator `State` with `noise` drawn from `rng`."""
    return Measurement(
        t=state.t,
        x_uav=noise.corrupt(state.x_uav, UAV, rng),
        x_load=noise.corrupt(state.x_load, LOAD, rng),
        rope_length=state.rope_length,
    )
