"""Generalized coordinates, state and input orders, with named index helpers.

Two coordinate sets describe the same mechanism (see README, notes):

- UAV perspective (A.11): q_B = [x, y, z, phi, theta, psi, alpha_R, alpha_L, gamma_1, gamma_2]
  (position of B [m], ZYX Euler angles of B [rad], tilt angles [rad], rope angles [rad]).
- Load perspective (A.31): q_L = [x_L, y_L, z_L, phi_L, theta_L, psi_L, gamma_1, gamma_2, alpha_R,
  alpha_L] (position of the load's centre of mass [m], ZYX Euler angles of the load [rad], ...).

The state is x = [q, q_dot] (20 entries); the rate of coordinate `name` is `name + "_dot"`.
The free aircraft (rope slack, load on the ground) uses the 8 coordinates of `FREE_UAV`.
The input is u = [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m).
"""

from __future__ import annotations

import dataclasses
import enum


class Perspective(enum.Enum):
    """Which body the coordinates are attached to."""

    UAV = "uav"
    LOAD = "load"


@dataclasses.dataclass(frozen=True)
class Coordinates:
    """An ordered set of generalized coordinates and the state [q, q_dot] built on it."""

    name: str
    q_names: tuple[str, ...]

    @property
    def n_q(self) -> int:
        """Number of generalized coordinates."""
        return len(self.q_names)

    @property
    def n_x(self) -> int:
        """Number of states (coordinates and their rates)."""
        return 2 * len(self.q_names)

    @property
    def x_names(self) -> tuple[str, ...]:
        """State names: the coordinates, then their rates `<name>_dot`."""
        return self.q_names + tuple(f"{n}_dot" for n in self.q_names)

    def q(self, name: str) -> int:
        """Index of coordinate `name` in q (and in x)."""
        try:
            return self.q_names.index(name)
        except ValueError:
            raise KeyError(f"{self.name} coordinates have no {name!r}; they are {self.q_names}") from None

    def qdot(self, name: str) -> int:
        """Index of the rate of coordinate `name` in x."""
        return self.n_q + self.q(name)

    def qs(self, *names: str) -> list[int]:
        """Indices of several coordinates in q."""
        return [self.q(n) for n in names]

    def qdots(self, *names: str) -> list[int]:
        """Indices of the rates of several coordinates in x."""
        return [self.qdot(n) for n in names]


UAV = Coordinates("uav", ("x", "y", "z", "phi", "theta", "psi", "alpha_R", "alpha_L", "gamma_1", "gamma_2"))
LOAD = Coordinates(
    "load", ("x_L", "y_L", "z_L", "phi_L", "theta_L", "psi_L", "gamma_1", "gamma_2", "alpha_R", "alpha_L")
)
FREE_UAV = Coordinates("free_uav", ("x", "y", "z", "phi", "theta", "psi", "alpha_R", "alpha_L"))

COORDINATES = {Perspective.UAV: UAV, Perspective.LOAD: LOAD}

INPUT_NAMES = ("f_R", "f_L", "tau_alpha_R", "tau_alpha_L")
N_U = len(INPUT_NAMES)
N_D = 3  # a disturbance force has three inertial components [N]


def u_index(name: str) -> int:
    """Index of input `name` in u = [f_R, f_L, tau_alpha_R, tau_alpha_L]."""
    return INPUT_NAMES.index(name)
