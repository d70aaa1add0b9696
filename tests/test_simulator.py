"""The simulator: trim hold, saturation, disturbances, noise, take-off and landing with the load."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from plant.coordinates import FREE_UAV, LOAD, UAV
from plant.linearize import discretize_zoh, linearize
from plant.outcome import RunOutcome
from plant.sensors import SensorNoise, measure
from plant.simulator import ContactMode
from plant.trim import hover_trim


class FreeAircraftLQR:
    """A test pilot: discrete LQR of the aircraft alone about hover, tracking a height profile.

    It ignores the load (4 % of the mass), which is enough to take off and land with it.
    """

    def __init__(self, simulator):
        model = simulator.model_free
        self.trim = hover_trim(model, (0.0, 0.0, 1.0), 0.0)
        lin = discretize_zoh(linearize(model, self.trim.x, self.trim.u), simulator.period_s)
        Q = np.diag([10, 10, 30, 5, 5, 5, 1, 1, 1, 1, 3, 0.5, 0.5, 0.5, 0.1, 0.1])
        R = 0.5 * np.eye(4)
        P = solve_discrete_are(lin.A, lin.B, Q, R)
        self.K = np.linalg.solve(R + lin.B.T @ P @ lin.B, lin.B.T @ P @ lin.A)
        v = simulator.vehicle
        self.load_ratio = v.m_total / v.m_uav

    def __call__(self, state, z_ref: float, vz_ref: float) -> np.ndarray:
        x_ref = self.trim.x.copy()
        x_ref[FREE_UAV.q("z")], x_ref[FREE_UAV.qdot("z")] = z_ref, vz_ref
        x8 = np.concatenate([state.x_uav[:8], state.x_uav[UAV.n_q : UAV.n_q + 8]])
        u_ff = self.trim.u * (1.0 if state.mode is ContactMode.SLACK else self.load_ratio)
        return u_ff - self.K @ (x8 - x_ref)


def test_trim_holds_the_vehicle_still_for_10s(simulator):
    """At the trim (4.86) the plant does not move: B and the load stay within 1e-8 m for 10 s (the
    drift measured is 1e-10 m, integration round-off; a thrust 1 ppm off the trim would move them 0.5 mm)."""
    state = simulator.reset_hover((1.0, 2.0, 3.0), 0.3)
    x0, u, xi_L0 = state.x_uav.copy(), state.u.copy(), state.xi_L.copy()
    worst = 0.0
    while state.t < 10.0:
        state = simulator.step(u)
        worst = max(worst, np.linalg.norm(state.xi_B - x0[:3]), np.linalg.norm(state.xi_L - xi_L0))
    assert state.outcome is None and state.mode is ContactMode.CARRIED
    assert worst < 1e-8
    assert np.abs(state.x_uav - x0).max() < 1e-8
    assert state.rope_tension == pytest.approx(0.09 * 9.81, rel=1e-6)


def test_actuator_saturation(simulator, vehicle):
    state = simulator.reset_hover()
    state = simulator.step([30.0, -5.0, 3.0, -9.0])
    assert np.allclose(state.u, [15.0, 0.0, 2.0, -2.0])
    with pytest.raises(ValueError, match="finite"):
        simulator.step([np.nan, 0, 0, 0])


@pytest.mark.parametrize("where", ["uav", "load"])
def test_disturbance_accelerates_the_centre_of_mass_by_newtons_law(vehicle, models, where):
    """At trim, thrust and weight cancel: the whole system's centre of mass accelerates by d / m_total,
    wherever the force acts (A.29 at B, A.48 at the load)."""
    from plant.simulator import Simulator

    force = np.array([0.3, -0.2, 0.1])
    d = np.r_[force, 0, 0, 0] if where == "uav" else np.r_[0, 0, 0, force]
    model = models["uav"]
    trim = hover_trim(model, (0, 0, 2))
    q_ddot = model.state_derivative(trim.x, trim.u, d)[UAV.n_q :]
    _, J_com = model.centre_of_mass(trim.q, vehicle.l)
    assert np.allclose(np.asarray(J_com) @ q_ddot, force / vehicle.m_total, atol=1e-12)
    sim = Simulator(vehicle, disturbance=lambda t: d)
    s0 = sim.reset_hover((0, 0, 2))
    s1 = sim.step(s0.u, until_t=0.004)
    assert np.allclose(s1.d, d)
    _, J1 = model.centre_of_mass(s1.x_uav[:10], vehicle.l)
    v_com = np.asarray(J1) @ s1.x_uav[10:]
    # Newton's law to 5e-4 (measured 6e-5: the thrust turns with the body over the 4 ms)
    assert np.allclose(v_com / 0.004, force / vehicle.m_total, rtol=5e-4, atol=1e-7)
    if where == "load":
        assert s1.x_load[LOAD.qdot("x_L")] > 0  # the load moves first


def test_measurement_noise_statistics_and_seed(simulator):
    state = simulator.reset_hover()
    noise = SensorNoise()
    samples = np.array([measure(state, noise, np.random.default_rng(k)).x_uav for k in range(4000)])
    err = samples - state.x_uav
    sigma = noise.sigma(UAV)
    # 4000 samples: the standard error of a standard deviation is 1.1 %, of a mean sigma / 63
    assert np.allclose(err.std(axis=0), sigma, rtol=0.05)  # measured: within 3.6 % on all 20
    assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma / np.sqrt(len(samples)))  # unbiased
    assert sigma[UAV.q("x")] == pytest.approx(0.05) and sigma[UAV.qdot("x")] == pytest.approx(0.01 / 3)
    assert sigma[UAV.q("gamma_1")] == pytest.approx(0.02 / 3) and sigma[UAV.qdot("psi")] == pytest.approx(0.02 / 3)
    a = measure(state, noise, np.random.default_rng(7)).x_load
    b = measure(state, noise, np.random.default_rng(7)).x_load
    assert np.array_equal(a, b)
    exact = measure(state, SensorNoise(enabled=False), np.random.default_rng(7))
    assert np.array_equal(exact.x_uav, state.x_uav)


def test_free_fall_ends_in_ground_impact(simulator):
    state = simulator.reset_hover((0, 0, 3.0))
    while state.outcome is None and state.t < 5:
        state = simulator.step([0, 0, 0, 0])
    assert state.outcome is RunOutcome.GROUND_IMPACT
    t_end = state.t
    assert simulator.step([0, 0, 0, 0]).t == t_end  # the run stays ended
    assert "ground" in state.outcome.message


def test_take_off_lifts_the_load_only_when_the_rope_is_taut(simulator, vehicle):
    pilot = FreeAircraftLQR(simulator)
    state = simulator.reset_on_ground(0.5, -0.5, 0.0)
    assert state.uav_on_ground and state.load_on_ground and state.mode is ContactMode.SLACK
    load_start = state.xi_L.copy()
    lift_t, lift_distance = None, None

    def energy(s):
        return float(np.sum(np.asarray(simulator.model_uav.energy(s.x_uav[:10], s.x_uav[10:], vehicle.l))))

    previous = state
    while state.t < 8.0:
        z_ref = min(0.1 + 0.3 * state.t, 2.0)
        state = simulator.step(pilot(state, z_ref, 0.3 if z_ref < 2.0 else 0.0))
        assert state.outcome is None
        distance = np.linalg.norm(state.xi_B - state.xi_L)
        if state.mode is ContactMode.SLACK:
            assert np.allclose(state.xi_L, load_start)  # the load rests where it was
            assert distance < vehicle.l + 1e-9
            assert state.rope_length == pytest.approx(distance)
        elif lift_t is None:
            lift_t, lift_distance = state.t, distance
            # the jerk conserves momentum and loses energy; over one period the thrust works on it,
            # so compare against that work bound: the kinetic energy may not jump up by more
            assert energy(state) - energy(previous) < 0.15
        previous = state
    assert lift_t is not None and 2.0 < lift_t < 5.0
    assert lift_distance == pytest.approx(vehicle.l, abs=1e-6)
    assert state.mode is ContactMode.CARRIED and state.xi_L[2] > 0.8
    assert state.rope_length == vehicle.l


def test_landing_sets_the_load_down_first(simulator, vehicle):
    pilot = FreeAircraftLQR(simulator)
    state = simulator.reset_hover((0.0, 0.0, 2.0))
    events, z_L_min, z_B_min = [], np.inf, np.inf
    t0 = state.t
    while state.t < 14.0:
        z_ref = max(2.0 - 0.2 * (state.t - t0), 0.0)
        state = simulator.step(pilot(state, z_ref, -0.2 if z_ref > 0 else 0.0))
        assert state.outcome is None, state.detail
        assert np.all(np.isfinite(state.x_uav)) and np.all(np.isfinite(state.x_load))
        z_L_min, z_B_min = min(z_L_min, state.xi_L[2]), min(z_B_min, state.xi_B[2])
        key = (state.mode, state.load_on_ground, state.uav_on_ground)
        if not events or events[-1] != key:
            events.append(key)
    modes = [e[0] for e in events]
    assert modes[0] is ContactMode.CARRIED and modes[-1] is ContactMode.SLACK
    assert events[-1] == (ContactMode.SLACK, True, True)  # both on the ground at the end
    first_load_down = next(i for i, e in enumerate(events) if e[1])
    first_uav_down = next(i for i, e in enumerate(events) if e[2])
    assert first_load_down < first_uav_down
    assert z_L_min >= -1e-9 and z_B_min >= vehicle.ground.clearance - 1e-9  # no penetration


def test_rope_jerk_conserves_momentum_and_loses_energy(simulator, vehicle):
    """White-box: the inelastic jerk when the rope snaps taut (SLACK -> CARRIED)."""
    simulator.reset_on_ground(0.0, 0.0, 0.0)
    sim = simulator
    q8 = np.zeros(8)
    q8[FREE_UAV.qs("x", "y", "z", "theta")] = [0.2, 0.0, vehicle.l * 0.999, 0.1]
    qd8 = np.zeros(8)
    qd8[FREE_UAV.q("z")], qd8[FREE_UAV.q("x")], qd8[FREE_UAV.q("theta")] = 0.8, 0.3, 0.5
    sim._x = np.concatenate([q8, qd8])
    sim._load_p = np.array([0.25, 0.0, 0.0])
    sim._load_v = np.zeros(3)
    sim._load_resting = True
    sim._uav_landed = False
    M8 = np.asarray(sim.model_free.M(q8, vehicle.l))
    K_before = 0.5 * qd8 @ M8 @ qd8
    _, J8 = sim.model_free.centre_of_mass(q8, vehicle.l)
    p_before = vehicle.m_uav * (np.asarray(J8) @ qd8)
    sim._rope_jerk()
    assert sim._mode is ContactMode.CARRIED
    x = sim._x
    M10 = np.asarray(sim.model_uav.M(x[:10], vehicle.l))
    K_after = 0.5 * x[10:] @ M10 @ x[10:]
    _, J10 = sim.model_uav.centre_of_mass(x[:10], vehicle.l)
    p_after = vehicle.m_total * (np.asarray(J10) @ x[10:])
    assert K_after < K_before
    assert np.allclose(p_after, p_before, atol=1e-9)  # no external impulse: momentum is kept
    after = sim._make_state()
    assert np.linalg.norm(after.xi_B - after.xi_L) == pytest.approx(vehicle.l)
    assert after.x_load[LOAD.qdot("z_L")] > 0  # the load is jerked up
    sim.reset_hover()
