"""Obstacles (signed distances with known answers), disturbance profiles, noise settings, geodesy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from missions import ConstantForce, Cylinder, DisturbanceProfile, GustForce, Prism, RampForce, Sphere
from missions.geodesy import LocalFrame, heading_to_psi, psi_to_heading
from missions.obstacles import counter_clockwise, polygon_problem, polygon_signed_distance
from missions.schema import NoiseFileSpec
from plant.coordinates import UAV
from plant.sensors import SensorNoise

INF = math.inf


# ---------------------------------------------------------------------------------------- obstacles
def test_sphere_distance_and_containment():
    s = Sphere(np.array([1.0, 2.0, 3.0]), 0.5, 0.5)
    assert s.distance(np.array([1.0, 2.0, 3.0])) == pytest.approx(-0.5)
    assert s.distance(np.array([1.0, 2.0, 5.0])) == pytest.approx(1.5)
    assert s.contains(np.array([1.2, 2.0, 3.0])) and not s.contains(np.array([1.6, 2.0, 3.0]))
    pts = np.array([[1.0, 2.0, 5.0], [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(s.distance(pts), [1.5, -0.5])
    np.testing.assert_array_equal(s.contains(pts), [False, True])


@pytest.mark.parametrize(
    "point, expected",
    [
        ([0.0, 0.0, 1.0], -1.0),  # on the axis, mid-height: 1 m to the top and bottom, 1 m to the side
        ([0.0, 0.0, 1.8], -0.2),  # near the top
        ([3.0, 0.0, 1.0], 2.0),  # beside
        ([0.0, 0.0, 4.0], 2.0),  # above
        ([4.0, 0.0, 6.0], math.hypot(3.0, 4.0)),  # off the top rim
    ],
)
def test_finite_cylinder_distance(point, expected):
    c = Cylinder(np.array([0.0, 0.0]), 1.0, 0.0, 2.0, 0.5)
    assert c.distance(np.array(point)) == pytest.approx(expected)


def test_unbounded_cylinder_is_a_vertical_column():
    c = Cylinder(np.array([2.0, 0.0]), 1.0, -INF, INF, 0.5)
    z = np.array([-1e3, 0.0, 1e3])
    np.testing.assert_allclose(c.distance(np.column_stack([[2.0] * 3, [0.0] * 3, z])), -1.0)
    np.testing.assert_allclose(c.distance(np.column_stack([[5.0] * 3, [0.0] * 3, z])), 2.0)


def test_prism_distance_inside_outside_and_at_corners():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    p = Prism(square, 0.0, 3.0, 0.5)
    assert p.distance(np.array([1.0, 1.0, 1.5])) == pytest.approx(-1.0)
    assert p.distance(np.array([3.0, 1.0, 1.0])) == pytest.approx(1.0)
    assert p.distance(np.array([3.0, 3.0, 1.0])) == pytest.approx(math.sqrt(2.0))
    assert p.distance(np.array([3.0, 1.0, 5.0])) == pytest.approx(math.sqrt(5.0))
    assert p.distance(np.array([1.0, 1.0, 2.9])) == pytest.approx(-0.1)
    # a concave L-shape: the notch is outside
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    d = polygon_signed_distance(np.array([[1.5, 1.5], [0.5, 0.5], [0.5, 1.5]]), ell)
    np.testing.assert_allclose(d, [0.5, -0.5, -0.5])


def test_polygon_checks_and_orientation():
    assert "cross" in polygon_problem(np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float))
    assert "at least 3" in polygon_problem(np.array([[0, 0], [1, 1]], dtype=float))
    assert "zero area" in polygon_problem(np.array([[0, 0], [1, 1], [2, 2]], dtype=float))
    assert "coincide" in polygon_problem(np.array([[0, 0], [0, 0], [1, 0], [0, 1]], dtype=float))
    assert polygon_problem(np.array([[0, 0], [1, 0], [0, 1]], dtype=float)) == ""
    cw = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], dtype=float)
    np.testing.assert_array_equal(counter_clockwise(cw), cw[::-1])


# ------------------------------------------------------------------------------------- disturbance
def test_gust_is_a_smooth_sustained_1_minus_cosine_pulse():
    g = GustForce("load", np.array([0.2, 0.0, -0.1]), start=2.0, rise=1.0, hold=3.0, fall=2.0)
    profile = DisturbanceProfile((g,))
    t = np.array([0.0, 2.0, 2.5, 3.0, 4.5, 6.0, 7.0, 8.0, 9.0])
    d = profile.sample(t)
    np.testing.assert_allclose(d[:, 3], [0.0, 0.0, 0.1, 0.2, 0.2, 0.2, 0.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d[:, 5], -0.5 * d[:, 3], atol=1e-12)
    assert np.all(d[:, :3] == 0.0)  # nothing on the UAV
    assert g.end == 8.0
    # C^1: the slope is continuous at each corner of the envelope
    for corner in (2.0, 3.0, 6.0, 8.0):
        h = 1e-6
        left = (profile(corner) - profile(corner - h)) / h
        right = (profile(corner + h) - profile(corner)) / h
        np.testing.assert_allclose(left, right, atol=1e-4)


def test_ramp_and_constant_pieces_and_superposition():
    ramp = RampForce("uav", np.array([1.0, 0.0, 0.0]), start=1.0, duration=2.0, end=5.0)
    step = ConstantForce("uav", np.array([0.0, 0.5, 0.0]), start=0.0, end=4.0)
    profile = DisturbanceProfile((ramp, step))
    d = profile.sample(np.array([0.0, 2.0, 3.5, 4.0, 6.0]))
    np.testing.assert_allclose(d[:, 0], [0.0, 0.5, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(d[:, 1], [0.5, 0.5, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(d[:, 3:], 0.0)
    for t in (0.0, 2.0, 3.5):
        np.testing.assert_array_equal(profile(t), profile.sample(np.array([t]))[0])
    assert profile(1.0).shape == (6,) and not profile.is_zero and profile.active_until() == 5.0
    assert DisturbanceProfile().sample(np.arange(3.0)).shape == (3, 6) and DisturbanceProfile().is_zero


def test_pieces_left_out_outside_their_support_change_no_bit():
    """`sample` skips a piece whose `support` a batch of times misses: the numbers are those of every
    piece evaluated, bit for bit, for batches of 1 ms sub-steps across each edge of every piece."""
    pieces = (
        GustForce("load", np.array([0.1, 0.0, 0.0]), start=8.0, rise=2.0, hold=8.0, fall=2.0),
        GustForce("load", np.array([0.0, -0.1, 0.0]), start=24.0, rise=2.0, hold=0.0, fall=None),
        RampForce("uav", np.array([0.0, 0.3, -0.2]), start=3.0, duration=1.5, end=6.0),
        ConstantForce("uav", np.array([-0.4, 0.0, 0.1]), start=1.0, end=2.0),
    )
    profile = DisturbanceProfile(pieces)

    def every_piece(t):
        out = np.zeros((t.shape[0], 6))
        for piece in pieces:
            columns = slice(0, 3) if piece.body == "uav" else slice(3, 6)
            out[:, columns] += piece.envelope(t)[:, None] * piece.force
        return out

    edges = [edge for piece in pieces for edge in (piece.start, piece.end)]
    for edge in edges:
        for offset in (-0.013, -0.012, -0.011, -0.001, 0.0, 0.001):
            t = edge + offset + 0.001 * np.arange(12)
            np.testing.assert_array_equal(profile.sample(t), every_piece(t))
            assert np.array_equal(profile(t[0]), every_piece(t[:1])[0])
    for piece in pieces:  # outside the support the envelope is exactly zero
        t_on, t_off = piece.support
        assert np.all(piece.envelope(np.array([t_on - 1.0, t_on, t_off, t_off + 1.0])) == 0.0)


def test_noise_block_is_the_sensor_noise_with_the_thesis_3_sigma_values():
    """The mission file's `noise` block has exactly the fields of plant.sensors.SensorNoise, the
    thesis's 3-sigma bounds as defaults (3.3.1) and is off unless enabled."""
    assert set(NoiseFileSpec.model_fields) == {f.name for f in dataclasses.fields(SensorNoise)}
    spec = NoiseFileSpec()
    noise = SensorNoise(**spec.model_dump())
    assert noise == SensorNoise(False, 0.15, 0.02, 0.01, 0.02)
    assert SensorNoise(**NoiseFileSpec(enabled=True).model_dump()) == SensorNoise()
    assert SensorNoise().sigma(UAV)[UAV.q("x")] == pytest.approx(0.05)


# ----------------------------------------------------------------------------------------- geodesy
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def test_local_frame_is_enu_with_z_up():
    lat0, lon0 = -19.869, -43.964
    frame = LocalFrame(lat0, lon0, 800.0)
    phi = math.radians(lat0)
    w = math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    meridian = WGS84_A * (1.0 - WGS84_E2) / w**3  # radius of curvature north-south [m]
    normal = WGS84_A / w  # east-west (prime vertical) [m]
    dlat, dlon = 1e-4, 1e-4
    x, y, z = frame.to_local(lat0 + dlat, lon0, 800.0)
    assert float(x) == pytest.approx(0.0, abs=1e-6) and float(y) == pytest.approx(
        (meridian + 800.0) * math.radians(dlat), rel=1e-6
    )  # at 800 m
    x, y, z = frame.to_local(lat0, lon0 + dlon, 800.0)
    assert float(x) == pytest.approx((normal + 800.0) * math.cos(phi) * math.radians(dlon), rel=1e-6)
    x, y, z = frame.to_local(lat0, lon0, 812.5)
    assert (float(x), float(y), float(z)) == pytest.approx((0.0, 0.0, 12.5), abs=1e-6)


def test_local_frame_round_trip():
    frame = LocalFrame(47.397742, 8.545594, 488.0)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-500, -500, -20], [500, 500, 120], (50, 3))
    lat, lon, alt = frame.to_geodetic(*pts.T)
    back = np.column_stack(frame.to_local(lat, lon, alt))
    np.testing.assert_allclose(back, pts, atol=1e-6)


def test_local_frame_refuses_impossible_origins():
    with pytest.raises(ValueError, match="latitude"):
        LocalFrame(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="longitude"):
        LocalFrame(0.0, 181.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        LocalFrame(0.0, 0.0, math.nan)


def test_compass_headings_and_thesis_yaw():
    assert heading_to_psi(90.0) == pytest.approx(0.0)  # east = +x
    assert heading_to_psi(0.0) == pytest.approx(math.pi / 2)  # north = +y, counter-clockwise
    assert heading_to_psi(180.0) == pytest.approx(-math.pi / 2)
    for heading in (0.0, 45.0, 135.0, 270.0, 359.0):
        assert psi_to_heading(heading_to_psi(heading)) == pytest.approx(heading)
