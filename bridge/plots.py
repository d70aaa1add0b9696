"""Figures of a flight: regulated variables against the reference, tracking errors, inputs and limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.metrics import REGULATED_NAMES
from plant.coordinates import INPUT_NAMES, LOAD, UAV

UNITS = {"x": "m", "y": "m", "z": "m", "psi": "rad", "f_R": "N", "f_L": "N", "tau_alpha_R": "N m", "tau_alpha_L": "N m"}


def flight_figure(result, path: str | Path) -> Path:
    """Write a PNG of the flight (3 x 4 panels): variables and reference, errors, inputs with limits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = result.log.arrays()
    t = a["t"]
    tracks = result.mission.tracks
    if tracks == "load":
        actual = np.column_stack([a["x_load"][:, LOAD.qs("x_L", "y_L", "z_L")], a["x_load"][:, LOAD.q("psi_L")]])
    else:
        actual = np.column_stack([a["x_uav"][:, UAV.qs("x", "y", "z")], a["x_uav"][:, UAV.q("psi")]])
    ref = np.column_stack([a["ref_p"], a["ref_psi"]])
    err = actual - ref
    err[:, 3] = (err[:, 3] + np.pi) % (2 * np.pi) - np.pi
    fig, axes = plt.subplots(3, 4, figsize=(16, 9), sharex=True)
    who = "load" if tracks == "load" else "UAV (B)"
    for i, name in enumerate(REGULATED_NAMES):
        ax = axes[0, i]
        ax.plot(t, actual[:, i], label=f"{who}")
        ax.plot(t, ref[:, i], "--", label="reference")
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.legend(loc="best", fontsize=8)
        axes[1, i].plot(t, err[:, i], color="tab:red")
        axes[1, i].set_ylabel(f"{name} error [{UNITS[name]}]")
    lo, hi = result.vehicle.limits.u_min, result.vehicle.limits.u_max
    for i, name in enumerate(INPUT_NAMES):
        ax = axes[2, i]
        ax.plot(t, a["u"][:, i], label="applied")
        ax.axhline(lo[i], color="k", lw=0.8, ls=":", label="limits")
        ax.axhline(hi[i], color="k", lw=0.8, ls=":")
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.set_xlabel("t [s]")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{result.mission.name}: {result.controller}, seed {result.seed}, {result.outcome.value}")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
