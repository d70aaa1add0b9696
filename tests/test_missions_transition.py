"""missions.transition: the brake from a moving start and the way to a plan's start.

Known answers: the brake polynomial meets its ten boundary conditions, its peak deceleration is
35/16 |v0| / T (so BRAKE_ACCELERATION exactly), its velocity never reverses, its stop point is
v0 T / 2 away; a reference flown from a moving start is continuous to the 4th derivative at every
joint and starts with the vehicle's position and velocity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from missions import load_mission, resolve_mission
from missions.transition import (
    BRAKE_ACCELERATION,
    BRAKE_PEAK,
    MovingStart,
    brake_coefficients,
    brake_duration,
    brake_piece,
    from_moving_start,
    prepend,
    stop_point,
)

SPEEDS = {"cruise_speed": 0.6, "climb_speed": 0.4, "descent_speed": 0.3, "turn_rate": 0.8}


def test_brake_polynomial_boundary_conditions_and_peak_deceleration():
    T = 1.7
    p0, v0 = np.array([1.0, -2.0, 2.5]), np.array([0.3, 0.0, 0.61])
    piece = brake_piece(MovingStart(tuple(p0), tuple(v0)))
    tau = np.linspace(0.0, piece.T, 20001)
    p_d = piece.path.eval(tau)
    assert np.allclose(p_d[0, 0], p0) and np.allclose(p_d[0, 1], v0)
    assert np.allclose(p_d[0, 2:], 0.0, atol=1e-12)  # no acceleration, jerk, snap at the start
    assert np.allclose(p_d[-1, 1:], 0.0, atol=1e-9)  # rest at the end, to the snap
    assert np.allclose(p_d[-1, 0], p0 + 0.5 * v0 * piece.T)
    speed = float(np.linalg.norm(v0))
    assert piece.T == pytest.approx(BRAKE_PEAK * speed / BRAKE_ACCELERATION)
    accel = np.linalg.norm(p_d[:, 2], axis=1)
    assert accel.max() == pytest.approx(BRAKE_ACCELERATION, rel=1e-4)  # the peak is exactly the limit
    along = p_d[:, 1] @ (v0 / speed)
    assert along.min() >= -1e-12 and np.all(np.diff(along) <= 1e-12)  # slows monotonically, never reverses
    # the stop fraction 1/2 minimises the peak of |c S'' + B''| (BRAKE_PEAK = 35/16)
    u = np.linspace(0.0, 1.0, 4001)
    for c in (0.4, 0.6):
        coeffs = brake_coefficients([0.0], [1.0], 1.0, [c])[:, 0]
        second = np.polynomial.polynomial.polyval(u, np.polynomial.polynomial.polyder(coeffs, 2))
        assert np.abs(second).max() > BRAKE_PEAK
    assert brake_duration([0.0, 0.0, 1e-4]) == 0.5  # the shortest brake
    T_yaw = brake_duration([0.0, 0.0, 0.0], 0.8)
    assert T_yaw == pytest.approx(BRAKE_PEAK * 0.8)
    assert T > 0


def test_at_rest_there_is_no_brake_and_the_reference_is_unchanged():
    mission = load_mission(resolve_mission("ch4_square_yaw"))
    ref = mission.reference
    start = MovingStart(tuple(mission.initial.position), psi=mission.initial.psi)
    assert brake_piece(start) is None
    assert from_moving_start(start, ref, **SPEEDS) is ref
    assert prepend([], ref) is ref


@pytest.mark.parametrize("v0, psi0", [((0.0, 0.0, 0.61), 0.0), ((0.5, -0.3, -0.2), 3.0), ((0.0, 0.0, 0.0), -2.9)])
def test_flown_from_a_moving_start_is_smooth_and_starts_at_the_state(v0, psi0):
    mission = load_mission(resolve_mission("ch4_square_yaw"))
    ref = mission.reference
    start = MovingStart((0.4, -0.7, 2.4), v0, psi0, 0.1)
    flown = from_moving_start(start, ref, **SPEEDS)
    first = flown.at(0.0)
    assert np.allclose(first.p_d[0], start.p) and np.allclose(first.p_d[1], v0)
    assert math.remainder(first.psi - psi0, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert first.psi_d[1] == pytest.approx(0.1)
    head = [p for p in flown.pieces if p.segment is None and p.label != "turn"]
    assert [p.label for p in head] == ["brake", "way to the mission start"]
    t_join = head[-1].t0 + head[-1].T
    assert flown.duration == pytest.approx(t_join + ref.duration)
    # every joint is continuous to the snap (exact piece evaluators on both sides)
    for piece in flown.pieces[1:]:
        before = flown.sample_exact(np.array([piece.t0 - 1e-9]))
        after = flown.sample_exact(np.array([piece.t0 + 1e-9]))
        assert np.allclose(before.p_d, after.p_d, atol=1e-5), piece.label
        assert np.allclose(before.psi_d, after.psi_d, atol=1e-5), piece.label
    # after the join, the plan itself, shifted
    t = np.linspace(0.0, ref.duration, 57)
    assert np.allclose(flown.sample(t + t_join).p_d, ref.sample(t).p_d, atol=1e-9)
    # segments (item bookkeeping) kept: the inserted pieces have none
    assert [p.segment for p in flown.pieces if p.segment is not None] == [
        p.segment for p in ref.pieces if p.segment is not None
    ]


def test_from_an_item_boundary_drops_the_earlier_pieces():
    ref = load_mission(resolve_mission("ch4_square_yaw")).reference
    cut = ref.pieces[3].t0
    target = ref.at(cut)
    start = MovingStart(tuple(np.asarray(target.p) + [0.005, 0.0, 0.0]), psi=target.psi)  # within the tolerance
    flown = from_moving_start(start, ref, from_t=cut, **SPEEDS)
    assert flown.duration == pytest.approx(ref.duration - cut)
    assert np.allclose(flown.at(0.0).p, target.p)  # a start that close is the plan's point
    with pytest.raises(ValueError, match="not a piece boundary"):
        prepend([], ref, from_t=cut + 0.1)


def test_stop_point_is_half_the_speed_times_the_brake():
    start = MovingStart((0.0, 0.0, 2.5), (0.0, 0.0, 0.61))
    p, psi = stop_point(start)
    assert p[2] == pytest.approx(2.5 + 0.5 * 0.61 * brake_duration(start.v))
    assert psi == 0.0
