"""A small smooth reference for controller tests (missions have the full set; a point held is
`missions.ConstantReference`), with the missions' sample and window types."""

from __future__ import annotations

import numpy as np

from missions.reference import RefWindow


class QuinticMove:
    """Hold p0, then move to p1 in T seconds from t_start with a quintic (rest-to-rest) profile."""

    def __init__(self, p0, p1, t_start=0.5, T=3.0, tracks="load"):
        self.p0, self.p1 = np.asarray(p0, float), np.asarray(p1, float)
        self.t_start, self.T, self.tracks = t_start, T, tracks

    def window(self, t0, dt, n):
        t = t0 + dt * np.arange(n)
        s = np.clip((t - self.t_start) / self.T, 0.0, 1.0)
        moving = ((t > self.t_start) & (t < self.t_start + self.T)).astype(float)
        d, T = self.p1 - self.p0, self.T
        shape = [
            10 * s**3 - 15 * s**4 + 6 * s**5,
            moving * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
            moving * (60 * s - 180 * s**2 + 120 * s**3) / T**2,
            moving * (60 - 360 * s + 360 * s**2) / T**3,
            moving * (-360 + 720 * s) / T**4,
        ]
        p_d = np.zeros((n, 5, 3))
        for k, c in enumerate(shape):
            p_d[:, k, :] = c[:, None] * d
        p_d[:, 0, :] += self.p0
        return RefWindow(t, p_d, np.zeros((n, 5)), self.tracks)

    def at(self, t):
        return self.window(t, 0.0, 1)[0]
