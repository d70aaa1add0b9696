"""Reference trajectories: derivatives against finite differences, continuity at joints, window vs at,
holding before the start and after the end, timing laws, yaw profiles and inserted turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from missions.errors import MissionError
from missions.paths import SineGeometry, heading_table
from missions.schema import SegmentsReferenceSpec
from missions.segments import MIN_TURN_TIME, build_reference
from missions.timing import (
    SMOOTHERSTEP_PEAK_RATE,
    LinearTime,
    RampedTime,
    SmoothTime,
    UnitTime,
    compose,
    smootherstep,
)
from plant.rotations import wrap_angle


def build(segments, *, yaw="constant", turn_rate=1.0, start=(0.0, 0.0, 1.5), psi0=0.0, tracks="uav", z_ground=0.1):
    spec = SegmentsReferenceSpec.model_validate({"yaw": yaw, "turn_rate": turn_rate, "segments": segments})
    return build_reference(
        spec.segments,
        tracks=tracks,
        start=np.array(start),
        psi0=psi0,
        z_ground=z_ground,
        default_yaw=spec.yaw,
        turn_rate=spec.turn_rate,
        locate=lambda i: ("test.yaml", f"reference.segments[{i}]"),
    )


CIRCLE = {  # a full circle of radius 1 around (1, 0, 1.5), starting at the origin, with smooth start/stop
    "kind": "sinusoid",
    "centre": [1.0, 0.0, 1.5],
    "amplitude": [1.0, 1.0, 0.0],
    "frequency": [0.1, 0.1, 0.0],
    "phase": [-math.pi / 2, math.pi, 0.0],
    "duration": 14.0,
    "ramp": 2.0,
}

#: One reference per segment kind (each preceded and followed by what it needs to be valid).
KINDS = {
    "hold": [{"kind": "hold", "duration": 3.0, "yaw": {"kind": "ramp", "target": 1.0}}],
    "takeoff": [{"kind": "takeoff", "altitude": 2.5, "speed": 0.4}],
    "land": [{"kind": "land", "duration": 6.0}],
    "line": [{"kind": "line", "to": [2.0, 1.0, 2.0], "speed": 0.7, "yaw": "head_on"}],
    "line_by": [
        {
            "kind": "line",
            "by": [-1.0, 0.5, 0.0],
            "duration": 4.0,
            "yaw": {"kind": "ramp", "target": -2.0, "duration": 2.5},
        }
    ],
    "polynomial_time": [
        {
            "kind": "polynomial",
            "duration": 2.0,
            "coefficients": {
                "x": [0.0, 0.0, 0.0, 0.0, 0.8, -1.6, 1.2, -0.4, 0.05],
                "z": [1.5, 0, 0, 0, 0.4, -0.8, 0.6, -0.2, 0.025],
            },
        },
    ],
    "polynomial_normalised": [
        {
            "kind": "polynomial",
            "duration": 5.0,
            "parameter": "normalised",
            "coefficients": {"x": [0.0, 2.0, -0.5], "y": [0.0, 0.3, 0.6]},
            "yaw": "head_on",
        },
    ],
    "sinusoid_ramped": [CIRCLE | {"yaw": "head_on"}],
    "square_sharp": [{"kind": "square", "side": [2.0, 1.0], "speed": 0.5, "direction": "cw", "yaw": "head_on"}],
    "square_rounded": [
        {
            "kind": "square",
            "side": 2.0,
            "corner_radius": 0.4,
            "duration": 20.0,
            "heading": 0.3,
            "laps": 2,
            "yaw": "head_on",
        }
    ],
    "square_ramp_yaw": [{"kind": "square", "side": 1.5, "speed": 0.5, "yaw": {"kind": "ramp", "target": 3.0}}],
}


def _random_times(ref, n=400, seed=0):
    return np.random.default_rng(seed).uniform(0.0, ref.duration, n)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_derivatives_match_finite_differences(kind):
    ref = build(KINDS[kind])
    h = 1e-5
    t = _random_times(ref)
    mid, plus, minus = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
    for k in range(4):
        fd = (plus.p_d[:, k] - minus.p_d[:, k]) / (2 * h)
        scale = 1.0 + np.max(np.abs(mid.p_d[:, k + 1]))
        assert np.max(np.abs(fd - mid.p_d[:, k + 1])) < 2e-4 * scale, (kind, k)
        fd_yaw = (plus.psi_d[:, k] - minus.psi_d[:, k]) / (2 * h)
        scale = 1.0 + np.max(np.abs(mid.psi_d[:, k + 1]))
        assert np.max(np.abs(fd_yaw - mid.psi_d[:, k + 1])) < 2e-4 * scale, (kind, k)


def _joints_ok(ref, orders=4, tol=1e-7):
    pieces = ref.pieces
    for left, right in zip(pieces[:-1], pieces[1:], strict=False):
        assert right.t0 == pytest.approx(left.t0 + left.T, abs=1e-12)
        p_l, psi_l = left.evaluate(np.array([left.T]))
        p_r, psi_r = right.evaluate(np.array([0.0]))
        for k in range(orders):
            assert np.allclose(p_l[0, k], p_r[0, k], atol=tol * (1 + np.abs(p_l[0, k]).max())), (
                left.label,
                right.label,
                k,
            )
            assert abs(psi_l[0, k] - psi_r[0, k]) < tol * (1 + abs(psi_l[0, k])), (left.label, right.label, k)


def test_every_joint_is_smooth_up_to_the_snap():
    segments = (
        KINDS["hold"]
        + KINDS["takeoff"]
        + [
            {"kind": "line", "to": [2.0, 1.0, 2.5], "speed": 0.7},
            {
                "kind": "polynomial",
                "duration": 5.0,
                "parameter": "normalised",
                "coefficients": {"x": [2.0, 2.0, -0.5], "y": [1.0, 0.3, 0.6]},
            },
            *KINDS["square_rounded"],
            *KINDS["square_sharp"],
            {"kind": "line", "to": [0.0, 0.0, 2.5], "speed": 0.6},
            CIRCLE | {"centre": [1.0, 0.0, 2.5]},
            {"kind": "land", "speed": 0.3},
        ]
    )
    ref = build(segments, yaw="head_on")
    assert len(ref.pieces) > 15
    _joints_ok(ref, orders=5)
    # and from the outside: the window is continuous through every joint
    for piece in ref.pieces[1:]:
        w = ref.sample(np.array([piece.t0 - 1e-7, piece.t0 + 1e-7]))
        for k in range(4):
            assert np.allclose(w.p_d[0, k], w.p_d[1, k], atol=1e-5), k


def test_segments_may_join_moving_when_their_derivatives_match():
    # a rest-to-rest polynomial P(tau) = 2 S(tau / 4), split at tau = 2 into two polynomials in time
    from numpy.polynomial import Polynomial

    from missions.timing import SMOOTHERSTEP

    whole = Polynomial(2.0 * SMOOTHERSTEP / 4.0 ** np.arange(SMOOTHERSTEP.size))
    second = whole(Polynomial([2.0, 1.0]))
    split = build(
        [
            {"kind": "polynomial", "duration": 2.0, "coefficients": {"x": whole.coef.tolist()}},
            {"kind": "polynomial", "duration": 2.0, "coefficients": {"x": second.coef.tolist()}},
        ]
    )
    ref = build([{"kind": "polynomial", "duration": 4.0, "coefficients": {"x": whole.coef.tolist()}}])
    assert split.at(2.0).p_d[1, 0] > 0.5  # the joint is in full motion
    _joints_ok(split, orders=5, tol=1e-6)
    t = np.linspace(0.0, 4.0, 401)
    np.testing.assert_allclose(split.sample(t).p_d, ref.sample(t).p_d, atol=1e-9)


def test_window_equals_repeated_at_including_outside_the_reference():
    ref = build(KINDS["hold"] + KINDS["line"] + KINDS["square_sharp"], yaw="head_on")
    for t0, dt, n in (
        (-1.0, 0.012, 100),
        (3.5, 0.012, 100),
        (ref.duration - 0.6, 0.012, 100),
        (0.0, 0.37, 150),
        (5.0, 0.0, 3),
    ):
        window = ref.window(t0, dt, n)
        assert window.p_d.shape == (n, 5, 3) and window.psi_d.shape == (n, 5) and window.t.shape == (n,)
        for k in range(n):
            sample = ref.at(t0 + k * dt)
            assert sample.t == pytest.approx(window.t[k])
            np.testing.assert_allclose(sample.p_d, window.p_d[k], rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(sample.psi_d, window.psi_d[k], rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(sample.p, window.p[k], rtol=1e-10, atol=1e-10)
            assert sample.tracks == window.tracks == "uav"


def test_a_one_point_window_is_the_vectorised_window_bit_for_bit():
    """`window(t, dt, 1)` (the controllers' sliding samples, in Python floats) gives the numbers of the
    vectorised evaluation exactly, at the intervals' joints and outside the reference too."""
    ref = build(KINDS["hold"] + KINDS["line"] + KINDS["square_sharp"], yaw="head_on")
    times = [-1.0, 0.0, ref.duration, ref.duration + 2.0, *np.linspace(0.0, ref.duration, 301)]
    times += [float(t) for t in ref._starts] + [float(t) + 1e-13 for t in ref._starts]
    for t in times:
        one = ref.window(t, 0.012, 1)
        vectorised = ref._evaluate(t + 0.012 * np.arange(1), monotonic=True)
        assert np.array_equal(one.t, vectorised.t) and one.tracks == vectorised.tracks
        assert np.array_equal(one.p_d, vectorised.p_d) and np.array_equal(one.psi_d, vectorised.psi_d)
        assert not one.p_d.flags.writeable


def test_holds_the_start_before_zero_and_the_last_point_after_the_end():
    ref = build(KINDS["line"] + [{"kind": "hold", "duration": 1.0}], yaw="head_on")
    before, start = ref.at(-3.0), ref.at(0.0)
    np.testing.assert_allclose(before.p, [0.0, 0.0, 1.5])
    assert np.all(before.p_d[1:] == 0.0) and np.all(before.psi_d[1:] == 0.0)
    np.testing.assert_allclose(before.p_d, start.p_d, atol=1e-12)
    after = ref.at(ref.duration + 100.0)
    np.testing.assert_allclose(after.p, [2.0, 1.0, 2.0], atol=1e-12)
    assert np.all(after.p_d[1:] == 0.0) and np.all(after.psi_d[1:] == 0.0)
    assert after.psi == pytest.approx(math.atan2(1.0, 2.0))


def test_window_returns_read_only_arrays():
    window = build(KINDS["line"]).window(0.0, 0.1, 5)
    with pytest.raises(ValueError):
        window.p_d[0, 0, 0] = 1.0


# ------------------------------------------------------------------------------------------ timing
def test_smootherstep_is_rest_to_rest_with_the_stated_peak_rate():
    ends = smootherstep(np.array([0.0, 1.0]))
    np.testing.assert_allclose(ends[:, 0], [0.0, 1.0])
    np.testing.assert_allclose(ends[:, 1:], 0.0, atol=1e-12)
    u = np.linspace(0.0, 1.0, 100001)
    rate = smootherstep(u)[:, 1]
    assert rate.max() == pytest.approx(SMOOTHERSTEP_PEAK_RATE, rel=1e-9)
    assert np.all(rate >= -1e-12)


@pytest.mark.parametrize("law", [SmoothTime(3.0), RampedTime(10.0, 2.5), UnitTime(4.0), LinearTime(2.0)], ids=repr)
def test_time_laws_derivatives_match_finite_differences(law):
    hi = law.T if hasattr(law, "T") else 1.0
    tau = np.random.default_rng(1).uniform(0.0, hi, 300)
    h = 1e-5
    d, dp, dm = law.derivs(tau), law.derivs(tau + h), law.derivs(tau - h)
    for k in range(4):
        np.testing.assert_allclose((dp[:, k] - dm[:, k]) / (2 * h), d[:, k + 1], atol=2e-5)
    lo_hi = law.derivs(np.array([0.0, law.T]))[:, 0]
    np.testing.assert_allclose(lo_hi, law.theta_range, atol=1e-12)


def test_ramped_time_starts_and_ends_at_rest_and_runs_at_unit_rate_between():
    law = RampedTime(10.0, 2.0)
    d = law.derivs(np.array([0.0, 1.0, 5.0, 9.0, 10.0]))
    np.testing.assert_allclose(d[[0, 4], 1:], 0.0, atol=1e-12)
    assert d[2, 1] == 1.0 and np.all(d[2, 2:] == 0.0)
    assert 0.0 < d[1, 1] < 1.0 and 0.0 < d[3, 1] < 1.0


def test_compose_is_the_chain_rule():
    # f(theta) = theta^5, theta(tau) = sin(tau): (sin tau)^5 and its derivatives numerically
    tau = np.linspace(0.1, 2.0, 50)
    theta = np.sin(tau)
    h = np.column_stack([theta, np.cos(tau), -np.sin(tau), -np.cos(tau), np.sin(tau)])
    f = np.column_stack([theta**5, 5 * theta**4, 20 * theta**3, 60 * theta**2, 120 * theta])[:, :, None]
    out = compose(f, h)[:, :, 0]
    step = 1e-4
    g = lambda x: np.sin(x) ** 5  # noqa: E731
    np.testing.assert_allclose(out[:, 1], (g(tau + step) - g(tau - step)) / (2 * step), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(out[:, 2], (g(tau + step) - 2 * g(tau) + g(tau - step)) / step**2, rtol=1e-5, atol=1e-6)
    for k in (3, 4):  # higher orders: finite differences of the order below
        lower = lambda x, k=k: compose(  # noqa: E731
            np.column_stack(
                [np.sin(x) ** 5, 5 * np.sin(x) ** 4, 20 * np.sin(x) ** 3, 60 * np.sin(x) ** 2, 120 * np.sin(x)]
            )[:, :, None],
            np.column_stack([np.sin(x), np.cos(x), -np.sin(x), -np.cos(x), np.sin(x)]),
        )[:, k - 1, 0]
        np.testing.assert_allclose(
            out[:, k], (lower(tau + step) - lower(tau - step)) / (2 * step), rtol=1e-5, atol=1e-6
        )


# -------------------------------------------------------------------------------------- segments
def test_speed_is_the_peak_speed_and_duration_follows():
    ref = build([{"kind": "line", "to": [3.0, 4.0, 1.5], "speed": 0.8}])
    assert ref.duration == pytest.approx(SMOOTHERSTEP_PEAK_RATE * 5.0 / 0.8)
    speed = np.linalg.norm(ref.window(0.0, 0.001, int(ref.duration / 0.001)).p_d[:, 1], axis=1)
    assert speed.max() == pytest.approx(0.8, rel=1e-5)


def test_takeoff_and_land_are_vertical_and_land_ends_at_the_ground_height():
    ref = build(
        [{"kind": "takeoff", "altitude": 2.0, "duration": 5.0}, {"kind": "land", "speed": 0.5}], start=(1.0, 2.0, 0.1)
    )
    p = ref.window(0.0, 0.05, int(ref.duration / 0.05) + 1).p
    np.testing.assert_allclose(p[:, :2], [[1.0, 2.0]] * len(p), atol=1e-12)
    assert p[:, 2].max() == pytest.approx(2.0)
    np.testing.assert_allclose(ref.at(ref.duration).p, [1.0, 2.0, 0.1], atol=1e-12)
    assert ref.pieces[0].T == 5.0 and ref.pieces[1].T == pytest.approx(SMOOTHERSTEP_PEAK_RATE * 1.9 / 0.5)


def test_square_returns_to_its_start_through_its_corners():
    ref = build(KINDS["square_sharp"], start=(0.0, 0.0, 1.5))
    legs = [p for p in ref.pieces if p.label.startswith("square leg")]
    ends = [ref.at(p.t0 + p.T).p for p in legs]
    np.testing.assert_allclose(
        ends, [[2, 0, 1.5], [2, -1, 1.5], [0, -1, 1.5], [0, 0, 1.5]], atol=1e-12
    )  # cw: right turns


def test_rounded_square_corners_are_quarter_circles():
    ref = build([{"kind": "square", "side": 2.0, "corner_radius": 0.5, "speed": 0.5}])
    corner = next(p for p in ref.pieces if p.label == "square corner 1 of 4")
    p = ref.window(corner.t0, corner.T / 50, 51).p
    np.testing.assert_allclose(np.linalg.norm(p[:, :2] - [1.0, 0.5], axis=1), 0.5, atol=1e-12)
    np.testing.assert_allclose(ref.at(ref.duration).p, [0.0, 0.0, 1.5], atol=1e-12)


def test_head_on_yaw_is_the_heading_of_motion():
    for kind in ("sinusoid_ramped", "square_rounded", "line", "polynomial_normalised"):
        ref = build(KINDS[kind])
        w = ref.sample(_random_times(ref, 300, seed=4))
        v = w.p_d[:, 1]
        moving = np.hypot(v[:, 0], v[:, 1]) > 1e-3
        heading = np.arctan2(v[moving, 1], v[moving, 0])
        diff = wrap_angle(w.psi[moving] - heading)
        assert np.max(np.abs(diff)) < 1e-6, kind


def test_head_on_turns_in_place_at_sharp_corners_within_the_turn_rate():
    ref = build(KINDS["square_sharp"], yaw="head_on", turn_rate=0.7)
    turns = [p for p in ref.pieces if p.label == "turn"]
    assert len(turns) == 3  # the first leg is already head-on at the start; 3 corners before legs 2-4
    for turn in turns:
        assert turn.T == pytest.approx(max(MIN_TURN_TIME, SMOOTHERSTEP_PEAK_RATE * (math.pi / 2) / 0.7))
        w = ref.window(turn.t0, turn.T / 200, 201)
        assert np.allclose(w.p_d[:, 1:], 0.0)  # in place
        assert np.abs(w.psi_d[:, 1]).max() == pytest.approx(0.7, rel=1e-4)
    assert ref.at(ref.duration).psi == pytest.approx(-3 * math.pi / 2)  # cw, continuous (not wrapped)


def test_constant_yaw_away_from_the_current_yaw_inserts_a_turn_and_shortest_takes_the_short_way():
    long = build([{"kind": "hold", "duration": 1.0, "yaw": {"kind": "constant", "psi": 2 * math.pi - 0.5}}])
    short = build(
        [{"kind": "hold", "duration": 1.0, "yaw": {"kind": "constant", "psi": 2 * math.pi - 0.5, "shortest": True}}]
    )
    assert long.pieces[0].label == "turn" and long.at(long.duration).psi == pytest.approx(2 * math.pi - 0.5)
    assert short.at(short.duration).psi == pytest.approx(-0.5)
    assert short.duration < long.duration


def test_head_on_keeps_the_yaw_without_horizontal_motion():
    ref = build(
        [{"kind": "takeoff", "altitude": 3.0, "speed": 0.5}, {"kind": "hold", "duration": 2.0}], yaw="head_on", psi0=0.7
    )
    w = ref.window(0.0, 0.1, int(ref.duration / 0.1))
    assert np.all(w.psi == 0.7) and np.all(w.psi_d[:, 1:] == 0.0)


def test_heading_table_refuses_cusps_and_vanishing_tangents():
    along_x = SineGeometry(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    assert heading_table(along_x, (0.0, 6.0)).problem
    vertical = SineGeometry(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), np.zeros(3))
    assert not heading_table(vertical, (0.0, 6.0)).defined
    circle = SineGeometry(
        np.zeros(3), np.array([1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]), np.array([math.pi / 2, 0.0, 0.0])
    )
    table = heading_table(circle, (0.0, 6.0))
    assert table.defined and not table.problem


@pytest.mark.parametrize(
    "segments, field, text",
    [
        (
            [
                {
                    "kind": "sinusoid",
                    "centre": [0, 0, 1.5],
                    "amplitude": [1, 0, 0],
                    "frequency": [0.1, 0, 0],
                    "duration": 5,
                }
            ],
            "reference.segments[0].start",
            "must start at rest",
        ),
        ([{"kind": "hold", "duration": 1}, CIRCLE | {"centre": [5, 0, 1.5]}], "reference.segments[1].start", "apart"),
        ([{"kind": "hold", "duration": 1}, CIRCLE | {"ramp": 0}], "reference.segments[1].start", "velocity jumps"),
        (
            [{"kind": "polynomial", "duration": 2, "coefficients": {"x": [0, 1]}}],
            "reference.segments[0].start",
            "must start at rest",
        ),
        (
            [{"kind": "polynomial", "duration": 2, "coefficients": {"x": [0, 0, 0, 0, 1]}}],
            "reference.segments[0]",
            "must end at rest",
        ),
        ([{"kind": "takeoff", "altitude": 1.0, "speed": 1}], "reference.segments[0].altitude", "not above"),
        (
            [{"kind": "land", "speed": 1}, {"kind": "land", "speed": 1}],
            "reference.segments[1]",
            "already on the ground",
        ),
        ([{"kind": "line", "by": [0, 0, -2], "speed": 1}], "reference.segments[0]", "below the ground"),
        ([{"kind": "line", "by": [0, 0, 0], "speed": 1}], "reference.segments[0].speed", "zero length"),
        (
            [{"kind": "hold", "duration": 2, "yaw": {"kind": "ramp", "target": 1, "duration": 3}}],
            "reference.segments[0].yaw.duration",
            "longer than the segment",
        ),
        (
            [
                {"kind": "hold", "duration": 1},
                {
                    "kind": "sinusoid",
                    "centre": [-1, 0, 1.5],
                    "amplitude": [1, 0, 0],
                    "frequency": [0.25, 0, 0],
                    "phase": [1.5707963267948966, 0, 0],
                    "duration": 8,
                    "ramp": 1,
                    "yaw": "head_on",
                },
            ],
            "reference.segments[1].yaw",
            "head_on is undefined",
        ),
        (
            [{"kind": "line", "to": [1, 0, 1.5], "duration": 2, "start": [0, 1, 1.5]}],
            "reference.segments[0].start",
            "apart",
        ),
    ],
)
def test_segments_that_do_not_fit_are_refused_naming_the_field(segments, field, text):
    with pytest.raises(MissionError) as info:
        build(segments)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"test.yaml: {field}: "), message
    assert text in message, message


# ---------------------------------------------------------------------------------- compiled table
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_compiled_table_agrees_with_the_exact_evaluators(kind):
    from missions.compiled import TOLERANCE

    ref = build(KINDS[kind])
    t = np.concatenate([_random_times(ref, 2000, seed=7), [p.t0 for p in ref.pieces]])
    table, exact = ref.sample(t), ref.sample_exact(t)
    for k in range(5):
        scale = 1.0 + np.abs(exact.p_d[:, k]).max()
        assert np.abs(table.p_d[:, k] - exact.p_d[:, k]).max() <= 2 * TOLERANCE[k] * scale, (kind, k)
        scale = 1.0 + np.abs(exact.psi_d[:, k]).max()
        assert np.abs(table.psi_d[:, k] - exact.psi_d[:, k]).max() <= 2 * TOLERANCE[k] * scale, (kind, k)


def test_polynomial_pieces_are_tabulated_exactly_on_one_interval_each():
    for segments in (
        KINDS["hold"] + KINDS["takeoff"] + KINDS["line"] + [{"kind": "land", "speed": 0.4}],
        KINDS["polynomial_time"],
    ):
        ref = build(segments)
        assert ref.intervals == len(ref.pieces)
        t = np.linspace(-1.0, ref.duration + 1.0, 3001)
        np.testing.assert_allclose(ref.sample(t).p_d, ref.sample_exact(t).p_d, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(ref.sample(t).psi_d, ref.sample_exact(t).psi_d, rtol=1e-11, atol=1e-9)


def test_compiled_table_is_smooth_at_its_own_cuts():
    ref = build(KINDS["square_rounded"] + [CIRCLE | {"centre": [1.0, 0.0, 1.5]}], yaw="head_on")
    assert ref.intervals > 2 * len(ref.pieces)  # arcs and the circle were cut
    starts, ends = ref._starts[1:], ref._starts[1:]
    left = ref.sample(starts - 1e-9)
    right = ref.sample(ends)
    for k, tol in enumerate((1e-8, 1e-7, 1e-6, 1e-5)):
        assert np.abs(left.p_d[:, k] - right.p_d[:, k]).max() < tol, k
        assert np.abs(left.psi_d[:, k] - right.psi_d[:, k]).max() < tol, k


def test_constant_reference_is_a_hold_of_the_same_types():
    """ConstantReference: the point held at rest, exactly what a mission Reference of one hold
    segment gives at every time (the same RefSample / RefWindow types)."""
    from missions.reference import ConstantReference, RefSample, RefWindow

    start = np.array([1.0, -2.0, 1.5])
    hold = build([{"kind": "hold", "duration": 4.0}], start=tuple(start), psi0=0.7, tracks="load")
    const = ConstantReference(start, 0.7, tracks="load")
    assert const.tracks == "load" and const.psi == 0.7 and np.array_equal(const.position, start)
    sample = const.at(12.5)
    assert isinstance(sample, RefSample) and sample.t == 12.5 and sample.psi == 0.7
    np.testing.assert_array_equal(sample.p, start)
    for t in (-1.0, 0.0, 2.0, 9.0):
        np.testing.assert_allclose(const.at(t).p_d, hold.at(t).p_d, atol=1e-12)
        np.testing.assert_allclose(const.at(t).psi_d, hold.at(t).psi_d, atol=1e-12)
    window = const.window(0.5, 0.012, 7)
    assert isinstance(window, RefWindow) and len(window) == 7 and window.tracks == "load"
    np.testing.assert_allclose(window.t, 0.5 + 0.012 * np.arange(7))
    np.testing.assert_allclose(window.p_d, hold.window(0.5, 0.012, 7).p_d, atol=1e-12)
    np.testing.assert_array_equal(window.p_d[:, 1:], 0.0)
    np.testing.assert_array_equal(window.psi, np.full(7, 0.7))
    assert const.sample(np.array([0.0, 3.0])).p_d.shape == (2, 5, 3)
    assert ConstantReference(start).tracks == "uav" and ConstantReference(start).duration == math.inf
    with pytest.raises(ValueError, match="tracks"):
        ConstantReference(start, tracks="rope")
