"""Thesis frames (ENU-like inertial, FLU body) against MAVLink's NED/FRD."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.frames import (
    attitude_from_ned,
    attitude_to_ned,
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    ned_to_enu,
    quaternion_ned,
)
from plant.rotations import rot_zyx, wrap_angle


def test_positions_and_vectors():
    assert np.allclose(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # east 1, north 2, up 3
    v = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(ned_to_enu(enu_to_ned(v)), v)
    assert np.allclose(flu_to_frd([1.0, 1.0, 1.0]), [1.0, -1.0, -1.0])
    assert np.allclose(frd_to_flu(flu_to_frd(v)), v)


@pytest.mark.parametrize("psi, yaw", [(0.0, np.pi / 2), (np.pi / 2, 0.0), (np.pi, -np.pi / 2), (-np.pi / 2, np.pi)])
def test_heading(psi, yaw):
    """Facing east (psi = 0) is a NED yaw of 90 deg; facing north (psi = pi/2) is 0."""
    roll, pitch, y = attitude_to_ned(0.0, 0.0, psi)
    assert abs(roll) < 1e-12 and abs(pitch) < 1e-12
    assert abs(wrap_angle(y - yaw)) < 1e-12


def test_pitch_and_roll_signs():
    # thesis theta < 0 raises the nose (body x towards +z): MAVLink pitch > 0
    nose = rot_zyx(0.0, -0.2, 0.0) @ np.array([1.0, 0.0, 0.0])
    assert nose[2] > 0
    assert attitude_to_ned(0.0, -0.2, 0.0)[1] == pytest.approx(0.2)
    # thesis phi > 0 raises the left side (body y towards +z): the right wing goes down, MAVLink roll > 0
    left = rot_zyx(0.3, 0.0, 0.0) @ np.array([0.0, 1.0, 0.0])
    assert left[2] > 0
    assert attitude_to_ned(0.3, 0.0, 0.0)[0] == pytest.approx(0.3)


def test_attitude_round_trip_and_quaternion(rng):
    for _ in range(50):
        phi, theta, psi = rng.uniform(-1.0, 1.0), rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)
        roll, pitch, yaw = attitude_to_ned(phi, theta, psi)
        back = attitude_from_ned(roll, pitch, yaw)
        assert np.allclose(wrap_angle(back - [phi, theta, psi]), 0, atol=1e-10)
        w, x, y, z = quaternion_ned(phi, theta, psi)
        R_q = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        assert np.allclose(R_q, rot_zyx(roll, pitch, yaw), atol=1e-10)
