"""Wind turbulence: the Dryden model (MIL-HDBK-1797 / MIL-F-8785C) realised per flight, in mission files."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from bridge.flight import fly, mission_simulator, wind_generator
from missions import MissionError, load_mission
from missions.turbulence import FOOT, KNOT, W20_BY_INTENSITY, Turbulence, low_altitude_parameters

FS = 100.0  # the series' sample rate [Hz]


def test_low_altitude_intensities_and_scale_lengths():
    # h = 100 ft: L_w = 100 ft, L_u = 100 / (0.177 + 0.0823)^1.2 ft, sigma_u / sigma_w = 1 / (0.2593)^0.4
    sigma, L = low_altitude_parameters(10.0, 100 * FOOT)
    assert L[2] == pytest.approx(100 * FOOT) and L[0] == L[1] == pytest.approx(100 / 0.2593**1.2 * FOOT)
    assert sigma[2] == pytest.approx(1.0) and sigma[0] == sigma[1] == pytest.approx(1.0 / 0.2593**0.4)
    # below 10 ft the model is held at 10 ft (where the standard's low-altitude model starts)
    low, L_low = low_altitude_parameters(10.0, 0.5)
    assert np.allclose(L_low, low_altitude_parameters(10.0, 10 * FOOT)[1]) and L_low[2] == pytest.approx(3.048)
    assert W20_BY_INTENSITY["light"] == pytest.approx(15 * KNOT) and 15 * KNOT == pytest.approx(7.7167, abs=1e-4)


@pytest.fixture(scope="module")
def long_series():
    """2000 s of turbulence passing at V = 20 m/s (short correlation times: many independent samples)."""
    turbulence = Turbulence(np.array([20.0, 0.0, 0.0]), np.array([1.2, 0.9, 0.6]), np.array([40.0, 40.0, 12.0]), 20.0)
    series = turbulence.realise(np.random.default_rng(20250101), 2000.0)
    return turbulence, series.values - turbulence.mean_wind


def test_variance_is_the_dryden_sigma_squared(long_series):
    turbulence, gusts = long_series
    assert np.allclose(gusts.var(axis=0), turbulence.sigma**2, rtol=0.08)
    assert np.allclose(gusts.mean(axis=0), 0.0, atol=0.06)


def _dryden_psd(kind: str, sigma: float, L: float, V: float, omega: np.ndarray) -> np.ndarray:
    """One-sided PSD per rad/s of MIL-F-8785C."""
    x = L * omega / V
    if kind == "u":
        return sigma**2 * 2 * L / (math.pi * V) / (1 + x**2)
    return sigma**2 * L / (math.pi * V) * (1 + 3 * x**2) / (1 + x**2) ** 2


@pytest.mark.parametrize("axis,kind", [(0, "u"), (1, "v"), (2, "w")])
def test_spectrum_matches_the_dryden_formula(long_series, axis, kind):
    turbulence, gusts = long_series
    f, P = welch(gusts[:, axis], fs=FS, nperseg=2**13)
    omega = 2 * math.pi * f
    measured = P / (2 * math.pi)  # per Hz -> per rad/s (one-sided both)
    expected = _dryden_psd(kind, turbulence.sigma[axis], turbulence.scale_lengths[axis], turbulence.airspeed, omega)
    for lo, hi in [(0.1, 1.0), (1.0, 10.0), (10.0, 100.0)]:  # rad/s bands around and above the corner V / L
        band = (omega >= lo) & (omega < hi)
        assert np.mean(measured[band] / expected[band]) == pytest.approx(1.0, abs=0.12), (lo, hi)
    # the shapes differ: the lateral spectrum peaks 12.5 % above its DC value at omega = V / (sqrt(3) L)
    if kind == "v":
        peak = turbulence.airspeed / (math.sqrt(3) * turbulence.scale_lengths[axis])
        near = (omega > 0.8 * peak) & (omega < 1.25 * peak)
        assert np.mean(measured[near]) / np.mean(measured[1:4]) == pytest.approx(1.125, abs=0.1)


def test_autocorrelation_of_the_lateral_gust_crosses_zero_at_two_time_constants(long_series):
    """R_v(tau) = sigma^2 (1 - tau / (2T)) e^(-tau / T): zero at tau = 2T, unlike the longitudinal e^(-tau / T)."""
    turbulence, gusts = long_series
    T = turbulence.scale_lengths[1] / turbulence.airspeed  # 2 s

    def R(x, lag_s):
        k = int(round(lag_s * FS))
        return float(np.mean(x[:-k] * x[k:]))

    s_u, s_v = turbulence.sigma[0] ** 2, turbulence.sigma[1] ** 2
    assert R(gusts[:, 1], T) / s_v == pytest.approx(0.5 * math.exp(-1), abs=0.05)
    assert R(gusts[:, 1], 2 * T) / s_v == pytest.approx(0.0, abs=0.05)
    assert R(gusts[:, 0], T) / s_u == pytest.approx(math.exp(-1), abs=0.05)


def test_every_sample_has_the_stationary_variance():
    """Started from the filters' stationary covariance: already the first sample has variance sigma^2."""
    turbulence = Turbulence(np.zeros(3), np.array([1.0, 1.0, 1.0]), np.array([20.0, 20.0, 3.0]), 1.0)
    first = np.array([turbulence.realise(np.random.default_rng(k), 0.02).values[0] for k in range(1500)])
    assert np.allclose(first.var(axis=0), 1.0, rtol=0.12)


def test_same_seed_same_wind_and_the_axes_follow_the_mean_wind():
    turbulence = Turbulence(np.array([0.0, 3.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([20.0, 20.0, 3.0]), 3.0)
    a = turbulence.realise(np.random.default_rng(5), 10.0).values
    b = turbulence.realise(np.random.default_rng(5), 10.0).values
    c = turbulence.realise(np.random.default_rng(6), 10.0).values
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # only u_g is on, and u_g is along the mean wind (+y): x and z stay still
    assert np.all(a[:, 0] == 0.0) and np.all(a[:, 2] == 0.0) and np.std(a[:, 1]) > 0.1


def test_zero_intensity_and_zero_mean_give_no_wind():
    turbulence = Turbulence.low_altitude(0.0, 2.0)
    assert turbulence.is_zero
    series = turbulence.realise(np.random.default_rng(1), 5.0)
    assert not np.any(series.values) and not np.any(series.sample(np.linspace(0, 5, 17)))


def _mission_file(tmp_path, turbulence: str, name: str = "windy", duration: float = 2.0):
    path = tmp_path / f"{name}.yaml"
    path.write_text(
        f"""version: 1
name: {name}
description: hover in wind
tracks: uav
initial: {{hover: {{position: [0.0, 0.0, 1.5]}}}}
duration: {duration}
reference: {{segments: [{{kind: hold, duration: {duration}}}]}}
disturbance: [{turbulence}]
controller: lti-mpc
seed: 4
"""
    )
    return path


def test_mission_files_give_the_turbulence(tmp_path):
    mission = load_mission(
        _mission_file(tmp_path, "{kind: turbulence, mean_wind: [3.0, 4.0, 0.0], intensity: moderate}")
    )
    w = mission.wind
    sigma, L = low_altitude_parameters(30 * KNOT, 1.5)  # the default altitude: the reference's mean height
    assert np.allclose(w.sigma, sigma) and np.allclose(w.scale_lengths, L) and w.airspeed == pytest.approx(5.0)
    assert mission.disturbance.pieces == ()
    given = load_mission(
        _mission_file(
            tmp_path, "{kind: turbulence, sigma: [0.5, 0.4, 0.3], scale_lengths: [10.0, 10.0, 2.0], airspeed: 2.0}"
        )
    ).wind
    assert (
        np.allclose(given.sigma, [0.5, 0.4, 0.3])
        and np.allclose(given.scale_lengths, [10, 10, 2])
        and given.airspeed == 2.0
    )


@pytest.mark.parametrize(
    "entry,expected",
    [
        ("{kind: turbulence, intensity: light, wind_speed_20ft: 3.0}", "disturbance[0]: give only one of"),
        ("{kind: turbulence, intensity: breezy}", "disturbance[0].intensity"),
        ("{kind: turbulence, sigma: [1.0, -1.0, 1.0]}", "disturbance[0].sigma[1]"),
        ("{kind: turbulence}, {kind: turbulence}", "disturbance[1]: only one turbulence entry"),
    ],
)
def test_bad_turbulence_entries_are_refused_naming_the_field(tmp_path, entry, expected):
    with pytest.raises(MissionError) as err:
        load_mission(_mission_file(tmp_path, entry))
    assert expected in str(err.value) and "\n" not in str(err.value)


def test_a_vehicle_without_drag_areas_cannot_fly_in_wind(tmp_path):
    import yaml

    from plant.vehicle import default_vehicle_path

    data = yaml.safe_load(default_vehicle_path().read_text())
    data.pop("aerodynamics")
    (tmp_path / "still.yaml").write_text(yaml.safe_dump(data))
    path = _mission_file(tmp_path, "{kind: turbulence, intensity: light}")
    path.write_text(path.read_text().replace("tracks: uav", "vehicle: still.yaml\ntracks: uav"))
    with pytest.raises(MissionError, match="disturbance\\[0\\]: the vehicle file .* has no aerodynamics"):
        load_mission(path)


def test_a_flight_in_zero_wind_feels_no_force(tmp_path):
    """Zero intensity and zero mean: the hovering flight is the still-air flight (drag of round-off rates only)."""
    still = load_mission(_mission_file(tmp_path, "{kind: constant, body: uav, force: [0.0, 0.0, 0.0]}", "still"))
    calm = load_mission(_mission_file(tmp_path, "{kind: turbulence, wind_speed_20ft: 0.0}", "calm"))
    a, b = fly(still, "lti-mpc"), fly(calm, "lti-mpc")
    assert np.allclose(np.array(a.log.x_uav), np.array(b.log.x_uav), rtol=0, atol=1e-12)
    sim = mission_simulator(calm, a.vehicle, 0.012)
    assert np.max(np.abs(sim.reset_hover((0.0, 0.0, 1.5)).d)) == 0.0


def test_the_wind_of_a_flight_is_fixed_by_its_seed(tmp_path):
    windy = load_mission(_mission_file(tmp_path, "{kind: turbulence, mean_wind: [1.0, 0.0, 0.0], intensity: light}"))
    short = dataclasses.replace(windy, duration=1.0)
    a, b, c = fly(short, "lti-mpc", seed=2), fly(short, "lti-mpc", seed=2), fly(short, "lti-mpc", seed=3)
    assert np.array_equal(np.array(a.log.x_uav), np.array(b.log.x_uav))
    assert not np.array_equal(np.array(a.log.x_uav), np.array(c.log.x_uav))
    # the wind is drawn by the child of the flight's generator; the autopilot's plant uses the same one
    wind = mission_simulator(short, a.vehicle, 0.012).wind
    again = short.wind.realise(wind_generator(short.seed), short.duration + 1.0)
    assert np.array_equal(wind.values, again.values)
    # a mean wind alone pushes the hovering aircraft downwind
    breeze = load_mission(_mission_file(tmp_path, "{kind: turbulence, mean_wind: [0.0, -3.0, 0.0]}", "breeze", 1.0))
    assert np.array(fly(breeze, "lti-mpc").log.x_uav)[-1, 1] < -1e-3
