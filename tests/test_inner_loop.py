"""The inner loop of Appendix B: decoupled model, feedback linearisation, closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import Status
from controllers.inner.decoupled_model import Q1, DecoupledModel, assumption_one_vehicle, q1_indices
from controllers.inner.loop import InnerLoop, InnerTargets
from plant.coordinates import UAV
from plant.model import Model
from plant.sensors import Measurement, SensorNoise, measure
from plant.trim import hover_trim

T_S = 0.012


@pytest.fixture(scope="module")
def inner(vehicle):
    return InnerLoop(vehicle)


@pytest.fixture(scope="module")
def trim(models):
    return hover_trim(models["uav"], (0.0, 0.0, 2.0))


def smoothstep(t: float, t0: float, duration: float, height: float) -> np.ndarray:
    """height * S((t - t0) / duration) with S the 7th-order smoothstep, and derivatives 1..4."""
    from numpy.polynomial import polynomial as P

    s = min(max((t - t0) / duration, 0.0), 1.0)
    c = np.array([0, 0, 0, 0, 35, -84, 70, -20.0])
    out = []
    for k in range(5):
        out.append(height * P.polyval(s, c) / duration**k if (k == 0 or 0.0 < s < 1.0) else 0.0)
        c = P.polyder(c)
    return np.array(out)


def embedded_measurement(t: float, x_bar: np.ndarray) -> Measurement:
    """A measurement whose UAV state holds the decoupled state x_bar[:12] (x = y = gamma = 0)."""
    x = np.zeros(UAV.n_x)
    idx = q1_indices()
    x[idx] = x_bar[:6]
    x[[UAV.n_q + i for i in idx]] = x_bar[6:12]
    return Measurement(t=t, x_uav=x, x_load=np.zeros(UAV.n_x), rope_length=1.0)


# ---------------------------------------------------------------------------- decoupled model
def test_decoupled_model_structure(vehicle):
    """(B.1) under the assumptions: M_q1 symmetric positive definite, z carries the whole mass,
    no z/attitude or attitude/tilt coupling, the tilt inertias are the groups' I_yy, and
    gravity only in z (centre of mass at B, load at the hinge)."""
    model = DecoupledModel(vehicle)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-0.4, 0.4, Q1.n_q)
        M, C, G, B = (np.asarray(a, dtype=float) for a in model.matrices(q, np.zeros(Q1.n_q)))
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        assert np.min(np.linalg.eigvalsh(M)) > 0
        assert M[0, 0] == pytest.approx(vehicle.m_total)
        assert np.all(M[0, 1:] == 0.0)
        np.testing.assert_array_equal(M[1:4, 4:], 0.0)
        assert M[4, 4] == pytest.approx(vehicle.right_thruster.inertia[1, 1])
        np.testing.assert_allclose(G.ravel(), [vehicle.m_total * vehicle.g, 0, 0, 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(np.asarray(C).ravel(), 0.0, atol=1e-15)  # at rest
        # B is the plant's own input matrix (A.27), rows of q1 (x = y = gamma = 0)
        q_full = np.zeros(UAV.n_q)
        q_full[q1_indices()] = q
        B_plant = np.asarray(Model(vehicle, UAV).input_matrix(q_full, vehicle.l))[q1_indices()]
        np.testing.assert_allclose(B, B_plant, atol=1e-14)


def test_assumption_one_vehicle(vehicle):
    v1 = assumption_one_vehicle(vehicle)
    np.testing.assert_array_equal(v1.main_body.d_B, 0.0)
    assert v1.right_thruster.mass == v1.left_thruster.mass
    np.testing.assert_allclose(v1.right_thruster.d_B, -v1.left_thruster.d_B)
    assert v1.right_thruster.d_B[0] == 0.0 and v1.right_thruster.d_B[2] == 0.0
    assert v1.m_total == pytest.approx(vehicle.m_total)


def test_decoupled_model_conserves_energy(vehicle):
    """Unactuated, the decoupled model is a Lagrangian system of its own: K + U is conserved."""
    model = DecoupledModel(vehicle)
    M_fun = model.matrices
    x = np.concatenate([[2.0, 0.1, -0.2, 0.3, 0.1, -0.1], [0.2, 1.0, -0.8, 0.5, 2.0, -1.5]])

    def energy(x):
        M = np.asarray(M_fun(x[:6], x[6:])[0])
        return 0.5 * x[6:] @ M @ x[6:] + vehicle.m_total * vehicle.g * x[0]

    e0 = energy(x)
    h = 1e-3
    f = lambda x: model.state_derivative(x, np.zeros(4))  # noqa: E731
    for _ in range(500):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)  # noqa: E702
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert energy(x) == pytest.approx(e0, rel=1e-9)


# ---------------------------------------------------------------------------- feedback linearisation
def test_delta_and_b_give_the_fourth_derivative(inner, trim):
    """Y[:, 1], Y[:, 2] are the model's rates and accelerations, and d/dt Y[:, 3] along the
    extended dynamics equals b + Delta u_bar (B.12), by central differences."""
    fl = inner.iofl
    rng = np.random.default_rng(7)
    q1 = trim.q[q1_indices()]
    for _ in range(3):
        x_bar = np.concatenate(
            [
                q1 + rng.normal(0, 0.05, 6),
                rng.normal(0, 0.3, 6),
                [10.0 + rng.normal(), rng.normal(), 10.0 + rng.normal(), rng.normal()],
            ]
        )
        u_bar = np.array([rng.normal(0, 50), rng.normal(0, 50), rng.normal(0, 1e-3), rng.normal(0, 1e-3)])
        Y, Delta, b = fl.evaluate(x_bar)
        dx = np.asarray(fl.extended_dynamics(x_bar, u_bar, inner.delta_hat)).ravel()
        y_idx = [Q1.q(n) for n in ("z", "phi", "theta", "psi")]
        np.testing.assert_allclose(Y[:, 0], x_bar[y_idx])
        np.testing.assert_allclose(Y[:, 1], x_bar[6:12][y_idx])
        np.testing.assert_allclose(Y[:, 2], dx[6:12][y_idx], rtol=1e-10, atol=1e-10)
        h = 1e-6
        Yp, _, _ = fl.evaluate(x_bar + h * dx)
        Ym, _, _ = fl.evaluate(x_bar - h * dx)
        y4 = (Yp[:, 3] - Ym[:, 3]) / (2 * h)
        np.testing.assert_allclose(b + Delta @ u_bar, y4, rtol=1e-5, atol=1e-4)
        # y''' does not depend on u_bar (relative degree 4): its rate is the full y''''
        assert np.linalg.matrix_rank(Delta) == 4


def test_outputs_follow_the_designed_linear_error_dynamics(inner, trim):
    """With the exact decoupled model as plant (continuous extension, u_bar held per period) the
    error vector e~ of each output follows e~_{k+1} = (A - B_u K) e~_k from the same initial error."""
    controller = InnerLoop(inner.vehicle, inner.tuning)
    F = controller.iofl.extended_dynamics
    delta_hat = controller.delta_hat
    q1 = trim.q[q1_indices()]
    x_bar = np.concatenate([q1, np.zeros(6), [trim.u[0], 0.0, trim.u[1], 0.0]])
    ref = np.zeros((4, 5))
    ref[:, 0] = [2.0, q1[1], q1[2], 0.0]
    x_bar[:4] += [0.1, 0.03, 0.03, 0.1]  # initial errors in z, phi, theta, psi
    controller.reset(embedded_measurement(0.0, x_bar))
    controller.reset_state(f=x_bar[[12, 14]])
    targets = InnerTargets(*ref)
    f = lambda x, u: np.asarray(F(x, u, delta_hat)).ravel()  # noqa: E731
    sub, errors = 12, []
    h = T_S / sub
    for k in range(int(2.5 / T_S)):
        command = controller.update(k * T_S, embedded_measurement(k * T_S, x_bar), targets)
        assert command.diagnostics.status is Status.OPTIMAL
        errors.append(command.diagnostics.extra["e_tilde"].copy())
        u_bar = command.diagnostics.extra["u_bar"]
        for _ in range(sub):
            k1 = f(x_bar, u_bar)
            k2 = f(x_bar + h / 2 * k1, u_bar)  # noqa: E702
            k3 = f(x_bar + h / 2 * k2, u_bar)
            k4 = f(x_bar + h * k3, u_bar)  # noqa: E702
            x_bar = x_bar + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        # the controller's extension states are the plant's thrusts (exact integration)
        np.testing.assert_allclose(controller._f, x_bar[[12, 14]], atol=1e-9)
    errors = np.array(errors)
    A, B = controller.gains.A, controller.gains.B.reshape(-1, 1)
    for i in range(4):
        A_cl = A - B @ controller.gains.K[i : i + 1]
        e = errors[0, i].copy()
        linear = [e]
        for _ in range(len(errors) - 1):
            e = A_cl @ e
            linear.append(e)
        linear = np.array(linear)
        scale = np.max(np.abs(linear), axis=0)
        deviation = np.max(np.abs(linear - errors[:, i]), axis=0) / scale
        assert deviation[1] < 0.01, (i, deviation)  # the output error itself within 1 %
        assert np.all(deviation < 0.1), (i, deviation)  # every derivative within 10 %
    assert np.max(np.abs(errors[-1, :, 1])) < 0.02 * 0.1  # and it converged


def test_singular_delta_falls_back_and_counts(inner, trim):
    """With both thrusts at zero the tilt torques lose their effect (Delta singular): the step
    must not raise; it falls back, says so and counts it."""
    controller = InnerLoop(inner.vehicle, inner.tuning)
    meas = Measurement(t=0.0, x_uav=trim.x, x_load=np.zeros(20), rope_length=1.0)
    controller.reset(meas)
    controller.reset_state(f=[0.0, 0.0])
    targets = InnerTargets(z=np.array([2.0, 0, 0, 0, 0]), phi=np.zeros(5), theta=np.zeros(5), psi=np.zeros(5))
    command = controller.update(0.0, meas, targets)
    assert command.diagnostics.status is Status.FALLBACK
    assert command.diagnostics.solver_failures == 1
    assert np.all(np.isfinite(command.u))
    assert np.all(command.u >= inner.vehicle.limits.u_min) and np.all(command.u <= inner.vehicle.limits.u_max)
    bad = Measurement(t=0.0, x_uav=np.full(20, np.nan), x_load=np.zeros(20), rope_length=1.0)
    controller.reset_state(f=[10.0, 10.0])
    command = controller.update(0.0, bad, targets)
    assert command.diagnostics.status is Status.FALLBACK and np.all(np.isfinite(command.u))


def test_thrust_body_at_hover_carries_the_weight(inner, trim, models):
    """At the hover trim, R_B^I f^B has a vertical component equal to the weight (A.27)."""
    from plant.rotations import rot_zyx

    controller = InnerLoop(inner.vehicle, inner.tuning)
    meas = Measurement(t=0.0, x_uav=trim.x, x_load=np.zeros(20), rope_length=1.0)
    controller.reset(meas)
    np.testing.assert_allclose(controller._f, trim.u[:2], rtol=1e-6)  # reset finds the trim thrusts
    f_B = controller.thrust_body()
    R = np.asarray(rot_zyx(*trim.q[UAV.qs("phi", "theta", "psi")]), dtype=float)
    f_I = R @ f_B
    assert f_I[2] == pytest.approx(inner.vehicle.m_total * inner.vehicle.g, rel=1e-4)


def test_hover_flight_on_the_full_plant(inner, simulator, trim):
    """On the full nonlinear plant (load on its rope): a 0.3 m climb and a 0.5 rad yaw turn with
    phi_r, theta_r held at trim; z and psi converge, the attitude stays near trim, no input leaves
    its limits, no fallback. x, y drift (no outer loop)."""
    controller = InnerLoop(inner.vehicle, inner.tuning)
    state = simulator.reset_hover((0.0, 0.0, 2.0))
    rng = np.random.default_rng(5)
    noise = SensorNoise(enabled=True)
    phi_eq, theta_eq = trim.q[UAV.q("phi")], trim.q[UAV.q("theta")]
    controller.reset(measure(state, noise, rng))
    limits = inner.vehicle.limits
    worst_tilt = 0.0
    for _ in range(int(6.0 / T_S)):
        t = state.t
        z_r = smoothstep(t, 0.5, 2.0, 0.3)
        z_r[0] += 2.0
        targets = InnerTargets(
            z=z_r,
            phi=np.array([phi_eq, 0, 0, 0, 0]),
            theta=np.array([theta_eq, 0, 0, 0, 0]),
            psi=smoothstep(t, 1.5, 2.0, 0.5),
        )
        command = controller.update(t, measure(state, noise, rng), targets)
        assert command.diagnostics.status is Status.OPTIMAL
        assert np.all(command.u >= limits.u_min) and np.all(command.u <= limits.u_max)
        state = simulator.step(command.u, until_t=t + T_S)
        assert state.outcome is None, state.detail
        x = state.x_uav
        worst_tilt = max(worst_tilt, abs(x[UAV.q("phi")] - phi_eq), abs(x[UAV.q("theta")] - theta_eq))
    x = state.x_uav
    assert abs(x[UAV.q("z")] - 2.3) < 0.02
    assert abs(x[UAV.q("psi")] - 0.5) < 0.02
    assert worst_tilt < 0.1
    assert controller._saturations == 0


def test_inner_loop_flies_and_benches_from_the_registry():
    """`--controller inner-loop`: the hover mission flies (z, psi held, no violation) and
    `tiltrotor bench` times it on recorded states."""
    import dataclasses

    from bridge.commands.bench import bench_controllers
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    mission = load_mission(resolve_mission("hover"))
    result = fly(dataclasses.replace(mission, duration=3.0), "inner-loop")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0 and s["controller_errors"] == 0
    assert s["saturated_steps"] == 0
    assert s["mse"]["z"] < 1e-8 and s["mse"]["psi"] < 1e-8
    report = bench_controllers(["inner-loop"], "hover", 40)
    stats = report["controllers"]["inner-loop"]
    assert stats["steps"] >= 40 and stats["solver_failures"] == 0
    assert 0 < stats["p50"] <= stats["p99"] <= stats["max"]
    assert 0 < stats["cpu_ms"]["p50"] <= stats["cpu_ms"]["max"]


@pytest.mark.slow
def test_inner_loop_alone_tracks_z_and_head_on_yaw_of_the_square_with_gusts():
    """ch4_square_yaw (noise, gusts) with the inner loop alone: z and the head-on yaw turns are
    tracked (x, y are not controlled); no input leaves its limits, no fallback."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    result = fly(load_mission(resolve_mission("ch4_square_yaw")), "inner-loop")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["mse"]["z"] < 1e-3 and s["mse"]["psi"] < 1e-3, s["mse"]
    assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0 and s["controller_errors"] == 0


def test_inner_loop_overrides():
    """Mission `controller_overrides` reach the tuning; unknown ones are refused by name."""
    from controllers.inner.alone import inner_tuning_from

    tuning = inner_tuning_from({"theta": {"bandwidth": 14.0, "weights": [1, 2, 3, 2, 1]}, "compensate_hover": False})
    assert tuning.theta.bandwidth == 14.0 and tuning.theta.weights == (1, 2, 3, 2, 1)
    assert tuning.phi.bandwidth == 10.0
    assert tuning.compensate_hover is False
    with pytest.raises(ValueError, match="unknown controller override 'gain'"):
        inner_tuning_from({"gain": 3})
    with pytest.raises(ValueError, match="bandwidth"):
        inner_tuning_from({"z": {"bandwidth": -1.0}})


def test_attitude_reference_steps_like_the_outer_loop_sends(inner, simulator, trim):
    """phi_r and theta_r jump by 0.2 rad and back (the outer loop holds them for 120 ms, no
    derivatives): the attitude follows within 0.05 rad after 1 s, nothing saturates."""
    controller = InnerLoop(inner.vehicle, inner.tuning)
    state = simulator.reset_hover((0.0, 0.0, 2.0))
    controller.reset(measure(state, SensorNoise(enabled=False), None))
    phi_eq, theta_eq = trim.q[UAV.q("phi")], trim.q[UAV.q("theta")]
    errors = []
    for _ in range(int(4.5 / T_S)):
        t = state.t
        phi_r = phi_eq + (0.2 if 0.5 <= t < 2.0 else 0.0)
        theta_r = theta_eq + (0.2 if 2.5 <= t < 4.0 else 0.0)
        targets = InnerTargets(
            z=np.array([2.0, 0, 0, 0, 0]),
            phi=np.array([phi_r, 0, 0, 0, 0]),
            theta=np.array([theta_r, 0, 0, 0, 0]),
            psi=np.zeros(5),
        )
        command = controller.update(t, measure(state, SensorNoise(enabled=False), None), targets)
        state = simulator.step(command.u, until_t=t + T_S)
        assert state.outcome is None, state.detail
        errors.append((t, state.x_uav[UAV.q("phi")] - phi_r, state.x_uav[UAV.q("theta")] - theta_r))
    errors = np.array(errors)
    after_phi = errors[(errors[:, 0] > 1.5) & (errors[:, 0] < 2.0)]
    after_theta = errors[(errors[:, 0] > 3.5) & (errors[:, 0] < 4.0)]
    assert np.max(np.abs(after_phi[:, 1])) < 0.05
    assert np.max(np.abs(after_theta[:, 2])) < 0.05
    assert np.max(np.abs(errors[:, 1:])) < 0.25  # the step itself is 0.2: overshoot below 0.05
    assert controller._saturations == 0 and controller._failures == 0
