"""Measurement noise settings (section 3.3.1 and 4.4.3 of the thesis).

The thesis models zero-mean Gaussian measurement errors and quotes each as three standard
deviations: positions +-0.15 m, angles +-0.02 rad, velocities +-0.01 m/s, angular rates
+-0.02 rad/s. Those are the defaults. The simulator draws the noise with the mission's seed; this
module only carries the numbers.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise: enabled, and 3-sigma bounds per kind of measured quantity.

    position_3sigma [m], angle_3sigma [rad], velocity_3sigma [m/s], angular_rate_3sigma [rad/s].
    """

    enabled: bool = False
    position_3sigma: float = 0.15
    angle_3sigma: float = 0.02
    velocity_3sigma: float = 0.01
    angular_rate_3sigma: float = 0.02

    def sigmas(self) -> dict[str, float]:
        """Standard deviations (3-sigma / 3) by quantity; all zero when disabled."""
        scale = 1.0 / 3.0 if self.enabled else 0.0
        return {
            "position": self.position_3sigma * scale,
            "angle": self.angle_3sigma * scale,
            "velocity": self.velocity_3sigma * scale,
            "angular_rate": self.angular_rate_3sigma * scale,
        }
