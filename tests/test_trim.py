"""Hover equilibria against the thesis's (4.86) and the independent derivation (notes-model.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridge.cli import main
from plant.coordinates import LOAD, UAV
from plant.perspectives import PerspectiveMap
from plant.trim import feedforward_input, hover_trim

THESIS_4_86 = {
    "phi": -0.000154,
    "theta": -0.0411,
    "alpha_R": 0.0411,
    "alpha_L": 0.0409,
    "gamma_1": 0.000153,
    "f_R": 10.1838,
    "f_L": 10.2197,
}


def test_printed_model_reproduces_equilibrium_4_86(models):
    trim = hover_trim(models["uav"])
    values = {**trim.as_dict()["q"], **trim.as_dict()["u"]}
    for name, expected in THESIS_4_86.items():
        assert values[name] == pytest.approx(expected, abs=1e-3), name
    # to the printed digits of the independent derivation
    assert values["theta"] == pytest.approx(-0.04125, abs=1e-5)
    assert values["gamma_2"] == pytest.approx(0.04125, abs=1e-5)
    assert values["f_R"] == pytest.approx(10.1837, abs=1e-4) and values["f_L"] == pytest.approx(10.2196, abs=1e-4)
    assert abs(values["tau_alpha_R"]) < 1e-12 and abs(values["tau_alpha_L"]) < 1e-12
    # the vertical thrust carries the weight (notes-model.md)
    weight = models["uav"].vehicle.m_total * models["uav"].vehicle.g
    assert (values["f_R"] + values["f_L"]) * np.cos(models["uav"].vehicle.beta) == pytest.approx(weight, abs=2e-3)


def test_exact_model_equilibrium(exact_models):
    values = {**hover_trim(exact_models["uav"]).as_dict()["q"], **hover_trim(exact_models["uav"]).as_dict()["u"]}
    expected = {"theta": -0.0275, "alpha_R": 0.0276, "alpha_L": 0.0271, "f_R": 10.1842, "f_L": 10.2192}
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, abs=1e-4), name


def test_load_perspective_trim_is_the_same_equilibrium(models):
    maps = PerspectiveMap()
    trim_B = hover_trim(models["uav"], (1.0, -2.0, 3.0), 0.4)
    trim_L = hover_trim(models["load"], maps.to_load(trim_B.x, 1.0)[:3], maps.to_load(trim_B.x, 1.0)[LOAD.q("psi_L")])
    assert np.allclose(maps.to_uav(trim_L.x, 1.0), trim_B.x, atol=1e-10)
    assert np.allclose(trim_L.u, trim_B.u, atol=1e-10)
    assert abs(trim_L.q[LOAD.q("phi_L")]) < 1e-12 and abs(trim_L.q[LOAD.q("theta_L")]) < 1e-12  # load hangs plumb


def test_trim_with_yaw_keeps_inputs(models):
    base = hover_trim(models["uav"])
    yawed = hover_trim(models["uav"], (0, 0, 5), 1.2)
    assert np.allclose(base.u, yawed.u, atol=1e-9)
    assert yawed.q[UAV.q("psi")] == 1.2


def test_feedforward_at_hover_is_the_trim_input(models):
    trim = hover_trim(models["uav"])
    u = feedforward_input(models["uav"], trim.q, np.zeros(10), np.zeros(10))
    assert np.allclose(u, trim.u, atol=1e-9)


def test_feedforward_accelerating_needs_more_thrust(models):
    trim = hover_trim(models["uav"])
    q_ddot = np.zeros(10)
    q_ddot[UAV.q("z")] = 1.0  # 1 m/s^2 up, whole system
    q_ddot[UAV.q("gamma_1")] = 0.0
    u = feedforward_input(models["uav"], trim.q, np.zeros(10), q_ddot)
    v = models["uav"].vehicle
    expected = v.m_total * (v.g + 1.0) / np.cos(v.beta)
    assert u[0] + u[1] == pytest.approx(expected, rel=2e-3)


def test_cli_trim_json_matches_4_86(capsys):
    assert main(["trim", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["perspective"] == "uav"
    values = {**result["q"], **result["u"]}
    for name, expected in THESIS_4_86.items():
        assert values[name] == pytest.approx(expected, abs=1e-3), name
    assert set(result["q"]) == {"phi", "theta", "alpha_R", "alpha_L", "gamma_1", "gamma_2"}
    assert set(result["u"]) == {"f_R", "f_L", "tau_alpha_R", "tau_alpha_L"}


def test_cli_trim_load_perspective(capsys):
    assert main(["trim", "--json", "--perspective", "load"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["perspective"] == "load"
    assert set(result["q"]) == {"phi_L", "theta_L", "gamma_1", "gamma_2", "alpha_R", "alpha_L"}
    assert result["u"]["f_R"] == pytest.approx(10.1837, abs=1e-3)
