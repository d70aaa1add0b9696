"""How the load swung: the metrics of the suspended load over a flight (summary, report, campaign rows).

From the control-step rows of both perspectives' states (x_uav (A.11), x_load (A.31)) and the plant's
contact mode of each step:

- Swing (`load_swing`): the rope's angle from the downward vertical,
      theta_s = arccos(-e_z . r_hat),   r = xi_L - xi_B,  r_hat = r / |r|,
  i.e. the cone angle of the rope in the inertial frame (with the rope taut, r_hat = -R_L^I e_z
  (A.34), so cos theta_s = cos phi_L cos theta_L: the load's roll and pitch of (A.31)); and its rate,
  the angular speed of the rope's direction |d r_hat / dt| = |r_dot - (r_dot . r_hat) r_hat| / |r|
  [rad/s] (the swing's angular velocity perpendicular to the rope, well defined also where theta_s
  is 0, where d theta_s / dt is not). RMS and maximum of both over the steps at which the load
  hangs on the taut rope (mode "carried"): resting on the ground or on a slack rope it does not
  swing (decision, docs/decisions.md "Load swing"). None when the load never hung.
- Position error of the load (`load_position_error_m`): |xi_L - xi_L^ref| [m], RMS and maximum over
  the steps; xi_L^ref is the reference itself when the mission tracks the load, and the reference of
  B hung the rope length l below it (the chapter 3 convention (3.57)) when it tracks the aircraft.
- Rope tension (`rope_tension`): the range [min, max] of the tension [N] (0 while slack), the
  number of slack events (steps at which the rope goes from taut, "carried" or "tethered", to
  "slack") and the time spent slack [s].

`flat_columns(summary)` flattens these into the scalar columns of a campaign row.
"""

from __future__ import annotations

import numpy as np

from plant.coordinates import LOAD, UAV

TAUT = ("carried", "tethered")
CARRIED = "carried"
SLACK = "slack"


def rope_vectors(x_uav: np.ndarray, x_load: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r, r_dot) (n, 3): the vector from B to the load's centre [m] and its rate [m/s]."""
    x_uav, x_load = np.atleast_2d(x_uav), np.atleast_2d(x_load)
    r = x_load[:, LOAD.qs("x_L", "y_L", "z_L")] - x_uav[:, UAV.qs("x", "y", "z")]
    r_dot = x_load[:, LOAD.qdots("x_L", "y_L", "z_L")] - x_uav[:, UAV.qdots("x", "y", "z")]
    return r, r_dot


def swing(x_uav: np.ndarray, x_load: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(theta_s (n,) [rad], swing rate (n,) [rad/s]) of each row (see the module docstring)."""
    r, r_dot = rope_vectors(x_uav, x_load)
    length = np.linalg.norm(r, axis=1)
    safe = np.maximum(length, 1e-9)
    r_hat = r / safe[:, None]
    theta = np.arccos(np.clip(-r_hat[:, 2], -1.0, 1.0))
    across = r_dot - np.sum(r_dot * r_hat, axis=1)[:, None] * r_hat
    rate = np.linalg.norm(across, axis=1) / safe
    return theta, rate


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def load_swing(x_uav: np.ndarray, x_load: np.ndarray, modes) -> dict:
    """`load_swing`: {rms_rad, max_rad, rms_rate_rad_s, max_rate_rad_s, steps} over the carried steps
    (values None and steps 0 when the load never hung on the rope)."""
    carried = np.asarray([str(m) == CARRIED for m in modes], dtype=bool)
    if len(carried) == 0 or not carried.any():
        return {"rms_rad": None, "max_rad": None, "rms_rate_rad_s": None, "max_rate_rad_s": None, "steps": 0}
    theta, rate = swing(np.atleast_2d(x_uav)[carried], np.atleast_2d(x_load)[carried])
    return {
        "rms_rad": _rms(theta),
        "max_rad": float(np.max(theta)),
        "rms_rate_rad_s": _rms(rate),
        "max_rate_rad_s": float(np.max(rate)),
        "steps": int(carried.sum()),
    }


def load_reference(ref_p: np.ndarray, tracks: str, rope_length: float) -> np.ndarray:
    """(n, 3) reference positions of the load's centre [m]: the reference itself (tracks "load"), or
    the reference of B with the load hung l below it (tracks "uav", (3.57))."""
    ref_p = np.atleast_2d(np.asarray(ref_p, dtype=float))
    if tracks == "load":
        return ref_p
    return ref_p - np.array([0.0, 0.0, float(rope_length)])


def load_position_error(x_load: np.ndarray, ref_p: np.ndarray, tracks: str, rope_length: float) -> dict:
    """`load_position_error_m`: {rms, max} of |xi_L - xi_L^ref| [m] and `reference` ("tracked" or
    "B reference - l e_z")."""
    reference = "tracked" if tracks == "load" else "B reference - l e_z"
    x_load = np.atleast_2d(x_load)
    if len(x_load) == 0:
        return {"rms": None, "max": None, "reference": reference}
    error = np.linalg.norm(x_load[:, LOAD.qs("x_L", "y_L", "z_L")] - load_reference(ref_p, tracks, rope_length), axis=1)
    return {"rms": _rms(error), "max": float(np.max(error)), "reference": reference}


def rope_tension(tension: np.ndarray, modes, period_s: float) -> dict:
    """`rope_tension`: {min_n, max_n} of the tension [N], `slack_events` (taut -> slack transitions) and
    `slack_time_s` (steps slack times the control period [s])."""
    tension = np.asarray(tension, dtype=float)
    modes = [str(m) for m in modes]
    slack = np.array([m == SLACK for m in modes], dtype=bool)
    events = sum(1 for a, b in zip(modes[:-1], modes[1:], strict=True) if a in TAUT and b == SLACK)
    return {
        "min_n": float(np.min(tension)) if tension.size else None,
        "max_n": float(np.max(tension)) if tension.size else None,
        "slack_events": int(events),
        "slack_time_s": float(slack.sum() * period_s),
    }


def load_summary(x_uav, x_load, modes, tension, ref_p, tracks: str, rope_length: float, period_s: float) -> dict:
    """The three summary entries: `load_swing`, `load_position_error_m`, `rope_tension`."""
    return {
        "load_swing": load_swing(x_uav, x_load, modes),
        "load_position_error_m": load_position_error(x_load, ref_p, tracks, rope_length),
        "rope_tension": rope_tension(tension, modes, period_s),
    }


def flat_columns(summary: dict) -> dict:
    """Scalar columns of the load metrics for a campaign row (None where the summary has none)."""
    swing_ = summary.get("load_swing") or {}
    error = summary.get("load_position_error_m") or {}
    rope = summary.get("rope_tension") or {}
    return {
        "load_swing_rms_rad": swing_.get("rms_rad"),
        "load_swing_max_rad": swing_.get("max_rad"),
        "load_swing_rms_rate_rad_s": swing_.get("rms_rate_rad_s"),
        "load_swing_max_rate_rad_s": swing_.get("max_rate_rad_s"),
        "load_position_error_rms_m": error.get("rms"),
        "load_position_error_max_m": error.get("max"),
        "rope_tension_min_n": rope.get("min_n"),
        "rope_tension_max_n": rope.get("max_n"),
        "slack_events": rope.get("slack_events"),
    }
