"""Performance indexes of a flight (3.67), timing statistics and the counts of its control steps.

MSE_i = 1/n sum_k (x_i,k - x_i,k^tr)^2 over the regulated variables x, y, z, psi.
IADU_i = sum_k |u_i,k+1 - u_i,k|: the integrated absolute derivative of each input. The printed
(3.67) sums |u_{k+2} - u_{k+1}| - |u_{k+1} - u_k|, which telescopes to its last minus its first
term; we use the usual definition above (README, notes).
"""

from __future__ import annotations

import numpy as np

from controllers.base import saturation
from plant.coordinates import INPUT_NAMES
from plant.rotations import wrap_angle

REGULATED_NAMES = ("x", "y", "z", "psi")


def mse(actual: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """MSE of x, y, z, psi: actual and reference are (n x 4); the yaw error is wrapped to [-pi, pi)."""
    err = np.asarray(actual, dtype=float) - np.asarray(reference, dtype=float)
    err[:, 3] = wrap_angle(err[:, 3])
    return {name: float(np.mean(err[:, i] ** 2)) for i, name in enumerate(REGULATED_NAMES)}


def iadu(u: np.ndarray) -> dict[str, float]:
    """IADU of each input over the rows of u (n x 4)."""
    d = np.abs(np.diff(np.asarray(u, dtype=float), axis=0)).sum(axis=0) if len(u) > 1 else np.zeros(4)
    return {name: float(d[i]) for i, name in enumerate(INPUT_NAMES)}


def timing(samples_s: np.ndarray) -> dict[str, float]:
    """{mean, p50, p99, max} of a series of durations, in milliseconds."""
    s = np.asarray(samples_s, dtype=float) * 1e3
    if s.size == 0:
        return {"mean": 0.0, "p50": 0.0, "p99": 0.0, "max": 0.0}
    return {
        "mean": float(s.mean()),
        "p50": float(np.median(s)),
        "p99": float(np.percentile(s, 99)),
        "max": float(s.max()),
    }


def limit_summary(u_cmd: np.ndarray, saturated: np.ndarray, raw: list, u_min: np.ndarray, u_max: np.ndarray) -> dict:
    """`input_limit_violations`, `saturated_steps`, `saturated_steps_by_input` of a flight.

    u_cmd (n, 4): the commands sent [N, N, N m, N m]; saturated (n, 4) bool: `Diagnostics.saturated`
    of each step; raw (n,): `Diagnostics.raw_limit_violation` of each step (None where the
    controller has no raw request, or raised); u_min, u_max (4,): the actuator limits.
    A step violates the limits when its raw request did, or, without one, when its command is
    outside them (beyond 1e-9).
    """
    u_cmd = np.asarray(u_cmd, dtype=float).reshape(-1, len(INPUT_NAMES))
    saturated = np.asarray(saturated, dtype=bool).reshape(-1, len(INPUT_NAMES))
    outside = np.any((u_cmd < np.asarray(u_min) - 1e-9) | (u_cmd > np.asarray(u_max) + 1e-9), axis=1)
    violated = [bool(c) if r is None else bool(r) for r, c in zip(raw, outside, strict=True)]
    by_input = saturated.sum(axis=0)
    return {
        "input_limit_violations": int(sum(violated)),
        "saturated_steps": int(np.sum(np.any(saturated, axis=1))),
        "saturated_steps_by_input": {name: int(n) for name, n in zip(INPUT_NAMES, by_input, strict=True)},
    }


def tube_summary(in_tube: list, in_first_section: list, disturbance_in_W: list) -> dict:
    """The tube MPCs' fractions of outer steps (`controllers.tube.flight_tube`; None entries and
    empty series are left out): `tube_containment` (e_k in R_k), `tube_first_section_containment`
    (e_k in W = R_1), `tube_disturbance_in_W` (the one-step residual in W)."""
    out = {}
    for key, values in (
        ("tube_containment", in_tube),
        ("tube_first_section_containment", in_first_section),
        ("tube_disturbance_in_W", disturbance_in_W),
    ):
        known = [bool(v) for v in values if v is not None]
        if known:
            out[key] = float(np.mean(known))
    return out


class DiagnosticsRecord:
    """Per-step values of a flight's `controllers.base.Diagnostics` (typed fields only) and commands,
    and the summary `bridge.flight.fly` and the SITL companion report from them (`summary()`):
    `limit_summary` (the raw request's violations where a controller has one: EMPC, inner loop, the
    cascades through their inner loop; else its command's: the chapter 3 MPCs do not clip;
    `saturated_steps`: any actuator at its limit after the controller's own clipping, from the held
    command at a step where the controller raised), the cascades' loop times
    (`step_times()`: {"inner", "outer"}, each loop's own steps) and the tube MPCs' `tube_summary`.
    """

    def __init__(self, u_min: np.ndarray, u_max: np.ndarray) -> None:
        self.u_min = np.asarray(u_min, dtype=float)
        self.u_max = np.asarray(u_max, dtype=float)
        self.u_cmd: list[np.ndarray] = []
        self.saturated: list[tuple[bool, ...]] = []
        self.raw: list[bool | None] = []
        self.inner_s: list[float] = []
        self.outer_s: list[float] = []
        self.in_tube: list[bool] = []
        self.in_first_section: list[bool] = []
        self.disturbance_in_W: list[bool | None] = []

    def record(self, diagnostics, u_cmd: np.ndarray, raised: bool = False) -> None:
        """One control step: its diagnostics and the command sent (the held one if it raised)."""
        u_cmd = np.asarray(u_cmd, dtype=float)
        self.u_cmd.append(u_cmd)
        if raised:
            self.saturated.append(saturation(u_cmd, self.u_min, self.u_max))
            self.raw.append(None)
            return
        self.saturated.append(tuple(diagnostics.saturated))
        self.raw.append(diagnostics.raw_limit_violation)
        loops = diagnostics.loops
        if loops is not None:
            self.inner_s.append(float(loops.inner_s))
            if loops.outer_s is not None:
                self.outer_s.append(float(loops.outer_s))
        if diagnostics.in_tube is not None:
            self.in_tube.append(bool(diagnostics.in_tube))
        check = diagnostics.tube_check
        if check is not None:
            self.in_first_section.append(bool(check.in_first_section))
            self.disturbance_in_W.append(check.disturbance_in_W)

    def step_times(self) -> dict:
        """{"inner", "outer"} timing statistics of the cascades' loops [ms] (empty for the others)."""
        out = {}
        if self.inner_s:
            out["inner"] = timing(np.array(self.inner_s))
        if self.outer_s:
            out["outer"] = timing(np.array(self.outer_s))
        return out

    def summary(self) -> dict:
        """`limit_summary` and `tube_summary` of the steps recorded so far."""
        return {
            **limit_summary(
                np.array(self.u_cmd).reshape(-1, 4),
                np.array(self.saturated).reshape(-1, 4),
                self.raw,
                self.u_min,
                self.u_max,
            ),
            **tube_summary(self.in_tube, self.in_first_section, self.disturbance_in_W),
        }
