"""plant.rotations.wrap_angle: the project's one angle wrap, known answers on numbers, arrays and CasADi."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from plant.rotations import wrap_angle


@pytest.mark.parametrize(
    "angle, wrapped",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (math.pi, -math.pi),  # the interval is [-pi, pi): +pi goes to -pi
        (-math.pi, -math.pi),
        (3 * math.pi / 2, -math.pi / 2),
        (-3 * math.pi / 2, math.pi / 2),
        (2 * math.pi, 0.0),
        (7.0, 7.0 - 2 * math.pi),
        (-7.0, -7.0 + 2 * math.pi),
        (100.0, 100.0 - 16 * 2 * math.pi),
    ],
)
def test_known_answers(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)
    assert isinstance(wrap_angle(angle), float)


def test_vectorised_idempotent_and_periodic(rng):
    a = rng.uniform(-50.0, 50.0, (7, 11))
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.array_equal(wrap_angle(w), w)  # idempotent
    assert np.allclose(np.cos(w), np.cos(a), atol=1e-12) and np.allclose(np.sin(w), np.sin(a), atol=1e-12)
    for k in (-3, -1, 1, 4):
        assert np.allclose(wrap_angle(a + 2 * math.pi * k), w, atol=1e-12)
    # element by element the same numbers as on floats
    assert all(wrap_angle(float(x)) == y for x, y in zip(a.ravel(), w.ravel(), strict=True))


def test_casadi_expression_gives_the_same_numbers_and_unit_slope(rng):
    a = ca.SX.sym("a")
    w = wrap_angle(a)
    f = ca.Function("wrap", [a], [w, ca.jacobian(w, a)])
    points = np.r_[rng.uniform(-30.0, 30.0, 200), [0.0, math.pi, -math.pi, 3 * math.pi, -1e-17, 1e-17]]
    for x in points:
        value, slope = (float(v) for v in f(x))
        assert value == wrap_angle(float(x))  # bit for bit the numeric branch
        assert slope == 1.0
    dm = wrap_angle(ca.DM(points))
    assert np.array_equal(np.asarray(dm).ravel(), wrap_angle(points))
